# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
"""Compiled scalar part of `controllers.reference_gait.ReferenceGait`'s query at one θ (every
tick of a walk): s(θ) by interpolation on the uniform θ grid and two Newton steps, and the 28
weights of one s whose product with the stacked coefficients gives h, h', h''. The same
double operations in the same order as the Python path of `ReferenceGait._s_scalar` and
`ReferenceGait._path_at_s` (Python floats are C doubles; built with -ffp-contract=off, so no
fused multiply-adds), without the interpreter's ~50 ns per operation.
tests/test_perf_ctrl_gait_kernel.py checks it against that path bit for bit.
"""

#: bumped when the interface changes, so that a stale build is not used
API = 1


cdef class Query:
    """Bound once per gait: ``s_u`` (s at the uniform θ grid from ``lo`` to ``hi``,
    ``inv_dth`` grid points per rad), the θ(s) polynomial and its two s-derivatives
    (``cth``, ``cth1``, ``cth2``, highest power first) and the weights' buffer ``w`` (28)."""

    cdef const double[:] s_u, cth, cth1, cth2
    cdef double lo, hi, inv_dth
    cdef double[:] w

    def __init__(self, s_u, cth, cth1, cth2, double lo, double hi, double inv_dth, w):
        self.s_u, self.cth, self.cth1, self.cth2 = s_u, cth, cth1, cth2
        self.lo, self.hi, self.inv_dth = lo, hi, inv_dth
        self.w = w

    def s(self, double th):
        """s(θ), clipped to [0, 1] (the end's s at or past an end)."""
        cdef const double[:] S = self.s_u
        cdef const double[:] c = self.cth
        cdef Py_ssize_t n = S.shape[0], i, k, it
        cdef double u, s, v, d
        if th <= self.lo:
            return S[0]
        if th >= self.hi:
            return S[n - 1]
        u = (th - self.lo) * self.inv_dth
        i = <Py_ssize_t>u
        if i > n - 2:
            i = n - 2
        s = S[i] + (u - <double>i) * (S[i + 1] - S[i])
        for it in range(2):  # Newton from a < 1e-8 start: round-off after the second step
            v = c[0]
            d = 0.0
            for k in range(1, c.shape[0]):
                d = d * s + v
                v = v * s + c[k]
            s -= (v - th) / d
        if s > 1.0:
            return 1.0
        if s < 0.0:
            return 0.0
        return s

    def weights(self, double s):
        """The 28 weights of `ReferenceGait._path_at_s` at s into the bound buffer."""
        cdef double[:] w = self.w
        cdef Py_ssize_t k
        cdef double t1 = 0.0, t2 = 0.0, a, c, b, p
        for k in range(self.cth1.shape[0]):
            t1 = t1 * s + self.cth1[k]
        for k in range(self.cth2.shape[0]):
            t2 = t2 * s + self.cth2[k]
        a = 1.0 / t1
        c = a * a
        b = -t2 * c * a
        # powers as the Python path forms them: s2 = s s, s3 = s2 s, ..., s6 = s5 s (1 s = s)
        p = 1.0
        for k in range(7):
            w[k] = p
            if k < 6:
                w[7 + k] = a * p
                w[14 + k] = b * p
            if k < 5:
                w[21 + k] = c * p
            p = p * s
        w[13] = 0.0
        w[20] = 0.0
        w[26] = 0.0
        w[27] = 0.0
