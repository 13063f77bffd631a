# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False, nonecheck=False
"""Compiled rigid-ground step of the Pinocchio backend around the LCP, and its state read:
`RigidStep` is `contact.RigidStepNumpy` (read its docstring for the method) without the
Python/numpy call overhead, `foot_report` is `contact.foot_report_numpy`, `state_arrays`
is `plant.state_arrays_numpy`, with the same numbers bit for bit:

* every dot product, factorisation and triangular solve calls the very BLAS / LAPACK routine
  that the numpy twin calls through scipy's wrappers (``dpotrf``, ``dpotrs``, ``dtrsm``,
  ``dsyrk``, ``dgemv``, ``ddot`` of scipy.linalg.cython_blas / cython_lapack, taken from
  their capsules at import time), with the same arguments on arrays of the same shapes
  (numpy's own ``@`` and ``np.linalg.norm`` of the state read go to the same OpenBLAS
  kernels: tests/test_backend_pinocchio.py compares them on random states);
* every other operation is one IEEE double operation per element in the numpy twin's order
  (built with ``-ffp-contract=off``, so that no product and sum is fused into an FMA).

tests/test_backend_pinocchio.py walks both and compares the trajectories.
"""

from cpython.pycapsule cimport PyCapsule_GetName, PyCapsule_GetPointer
from libc.float cimport DBL_MAX
from libc.math cimport INFINITY, fabs, sqrt

import numpy as np
from scipy.linalg import cython_blas as _cython_blas
from scipy.linalg import cython_lapack as _cython_lapack

ctypedef double (*ddot_t)(int *n, double *x, int *incx, double *y, int *incy) noexcept nogil
ctypedef void (*dgemv_t)(char *trans, int *m, int *n, double *alpha, double *a, int *lda,
                         double *x, int *incx, double *beta, double *y,
                         int *incy) noexcept nogil
ctypedef void (*dtrsm_t)(char *side, char *uplo, char *transa, char *diag, int *m, int *n,
                         double *alpha, double *a, int *lda, double *b,
                         int *ldb) noexcept nogil
ctypedef void (*dsyrk_t)(char *uplo, char *trans, int *n, int *k, double *alpha, double *a,
                         int *lda, double *beta, double *c, int *ldc) noexcept nogil
ctypedef void (*dgesv_t)(int *n, int *nrhs, double *a, int *lda, int *ipiv, double *b,
                         int *ldb, int *info) noexcept nogil
ctypedef void (*dpotrf_t)(char *uplo, int *n, double *a, int *lda, int *info) noexcept nogil
ctypedef void (*dpotrs_t)(char *uplo, int *n, int *nrhs, double *a, int *lda, double *b,
                          int *ldb, int *info) noexcept nogil

cdef ddot_t _ddot = NULL
cdef dgemv_t _dgemv = NULL
cdef dtrsm_t _dtrsm = NULL
cdef dsyrk_t _dsyrk = NULL
cdef dgesv_t _dgesv = NULL
cdef dpotrf_t _dpotrf = NULL
cdef dpotrs_t _dpotrs = NULL


cdef void *_capsule(module, str name) except NULL:
    cap = module.__pyx_capi__[name]
    return PyCapsule_GetPointer(cap, PyCapsule_GetName(cap))


_ddot = <ddot_t>_capsule(_cython_blas, "ddot")
_dgemv = <dgemv_t>_capsule(_cython_blas, "dgemv")
_dtrsm = <dtrsm_t>_capsule(_cython_blas, "dtrsm")
_dsyrk = <dsyrk_t>_capsule(_cython_blas, "dsyrk")
_dgesv = <dgesv_t>_capsule(_cython_lapack, "dgesv")
_dpotrf = <dpotrf_t>_capsule(_cython_lapack, "dpotrf")
_dpotrs = <dpotrs_t>_capsule(_cython_lapack, "dpotrs")

# the interface backends/pinocchio/plant.py expects; bump it with any change of RigidStep, so that a
# stale build (the .pyx changed, not rebuilt) is not used
API = 5

cdef enum:
    NC = 8  # corners, right sole then left
    NF = 4  # corners per sole


cdef inline void _gemv(char trans, int m, int n, const double *a, const double *x, double beta,
                       double *y) noexcept nogil:
    """y = a x + beta y (or aᵀ x), a: m × n Fortran, packed (lda = m)."""
    cdef int inc = 1
    cdef double one = 1.0
    _dgemv(&trans, &m, &n, &one, <double *>a, &m, <double *>x, &inc, &beta, y, &inc)


cdef class RigidStep:
    """See `contact.RigidStepNumpy`: the same interface and numbers. The work arrays are
    allocated once (for up to eight active corners) and used packed, with the shapes and
    leading dimensions of the numpy twin's arrays; only what leaves the step (v_free, the
    corners and centres, the LCP, forces and velocities) is a new array per call."""

    cdef public object local, sole_offset, tau, tau_idx, v_free, P, centres, A, c
    cdef public Py_ssize_t nv, m
    cdef public double mu, threshold, correction
    cdef double[:, ::1] D
    cdef double _dt
    cdef Py_ssize_t _k
    cdef Py_ssize_t _act[NC]
    cdef double[:, ::1] _Av
    cdef double[::1] _cv
    # U (nv × nv); the eight corners' normal rows and lever arms; for the active corners:
    # J (3k × nv), W and M⁻¹ Jᵀ (nv × 3k), G (3k × 3k), g (3k), heights, impulses (3k), the
    # projection's columns (nv × k); Lemke's warm try (n ≤ 8 (m + 2) unknowns)
    cdef double[::1, :] _U, _Jn8
    cdef double[:, ::1] _r
    cdef double[::1] _x, _Ja, _W, _MJ, _G, _g, _za, _imp, _cols, _z, _Ms, _rhs
    cdef Py_ssize_t[::1] _S
    cdef int[::1] _ipiv
    cdef unsigned char[::1] _basis

    def __init__(self, int nv, D, double mu, double threshold, double correction):
        self.nv = nv
        self.D = np.ascontiguousarray(D, dtype=float)
        self.m = self.D.shape[1]
        self.mu, self.threshold, self.correction = mu, threshold, correction
        self.local = self.sole_offset = self.tau_idx = None  # set by the plant
        self.tau = np.zeros(nv)
        self._U = np.empty((nv, nv), order="F")
        self._Jn8 = np.empty((NC, nv), order="F")
        self._r = np.empty((NC, 3))
        self._x = np.empty(nv)
        self._Ja = np.empty(3 * NC * nv)
        self._W = np.empty(3 * NC * nv)
        self._MJ = np.empty(3 * NC * nv)
        self._G = np.empty(9 * NC * NC)
        self._g = np.empty(3 * NC)
        self._za = np.empty(NC)
        self._imp = np.empty(3 * NC)
        self._cols = np.empty(NC * nv)
        cdef Py_ssize_t n = NC * (self.m + 2)
        self._z = np.empty(n)
        self._Ms = np.empty(n * n)
        self._rhs = np.empty(n)
        self._S = np.empty(n, dtype=np.intp)
        self._ipiv = np.empty(n, dtype=np.intc)
        self._basis = np.empty(n, dtype=np.uint8)
        self._k = 0

    def prepare(self, M, nle, tau_j, v, double dt, Jr, Jl, Rr, tr, Rl, tl):
        """Everything up to the LCP; returns the number k of active corners, -1 if the joint
        torques ``tau_j`` (14, canonical order) are not all finite, -2 if M is not positive
        definite."""
        cdef Py_ssize_t nv = self.nv, i, j, a, f, s, k, K, N, mm = self.m, l, b
        cdef const double[::1, :] Mv = M
        cdef const double[:] nlev = nle, tjv = tau_j, vv = v
        cdef const Py_ssize_t[::1] tix = self.tau_idx
        cdef double[::1] tauv = self.tau
        cdef const double[:, ::1] loc = self.local
        cdef const double[:, :] R
        cdef const double[:] tv
        cdef const double[:, :] Jf
        cdef const double[:, :] Rrv = Rr, Rlv = Rl
        cdef const double[:] trv = tr, tlv = tl
        cdef const double[:, :] Jrv = Jr, Jlv = Jl
        cdef int n = <int>nv, one = 1, info = 0
        cdef char up = b'U'
        if Mv.shape[0] != nv or Mv.shape[1] != nv or tjv.shape[0] != tix.shape[0]:
            raise ValueError("RigidStep.prepare: M or the torques have the wrong shape")
        for i in range(tix.shape[0]):
            if not fabs(tjv[i]) <= DBL_MAX:  # inf or NaN
                return -1
            tauv[tix[i]] = tjv[i]
        cdef double *U = &self._U[0, 0]
        for j in range(nv):
            for i in range(nv):
                U[i + nv * j] = Mv[i, j]
        _dpotrf(&up, &n, U, &n, &info)
        if info != 0:  # M not positive definite (a state gone non-finite): not this step
            return -2
        cdef double *x = &self._x[0]
        for i in range(nv):
            x[i] = tauv[i] - nlev[i]
        _dpotrs(&up, &n, &one, U, &n, x, &n, &info)
        vf = np.empty(nv)
        cdef double[::1] vfv = vf
        for i in range(nv):
            vfv[i] = vv[i] + dt * x[i]
        self.v_free = vf
        P = np.empty((NC, 3))
        cdef double[:, ::1] Pv = P
        cdef double[:, ::1] r = self._r
        cdef double[::1, :] Jn8 = self._Jn8
        for f in range(2):
            R = Rrv if f == 0 else Rlv
            tv = trv if f == 0 else tlv
            Jf = Jrv if f == 0 else Jlv
            for s in range(NF):
                i = NF * f + s
                for a in range(3):
                    r[i, a] = (loc[s, 0] * R[a, 0] + loc[s, 1] * R[a, 1]) + loc[s, 2] * R[a, 2]
                    Pv[i, a] = r[i, a] + tv[a]
                for j in range(nv):
                    Jn8[i, j] = (Jf[2, j] + r[i, 1] * Jf[3, j]) - r[i, 0] * Jf[4, j]
        self.P = P
        centres = np.empty((2, 3))
        cdef double[:, ::1] cen = centres
        cdef const double[:, ::1] off = self.sole_offset
        for f in range(2):
            R = Rrv if f == 0 else Rlv
            tv = trv if f == 0 else tlv
            for a in range(3):
                cen[f, a] = ((off[f, 0] * R[a, 0] + off[f, 1] * R[a, 1]) + off[f, 2] * R[a, 2]
                             + tv[a])
        self.centres = centres
        cdef double vn[NC]
        _gemv(b'N', NC, n, &Jn8[0, 0], &vfv[0], 0.0, &vn[0])
        k = 0
        for i in range(NC):
            if Pv[i, 2] + dt * (vn[i] if vn[i] < 0.0 else 0.0) <= self.threshold:
                self._act[k] = i
                k += 1
        self._k = k
        if k == 0:
            return 0
        cdef int nr = <int>(3 * k)
        cdef double *Ja = &self._Ja[0]
        cdef double *W = &self._W[0]
        cdef double rx, ry, rz
        for a in range(k):
            i = self._act[a]
            Jf = Jrv if i < NF else Jlv
            rx, ry, rz = r[i, 0], r[i, 1], r[i, 2]
            for j in range(nv):
                Ja[3 * a + nr * j] = (Jf[0, j] + rz * Jf[4, j]) - ry * Jf[5, j]
                Ja[3 * a + 1 + nr * j] = (Jf[1, j] - rz * Jf[3, j]) + rx * Jf[5, j]
                Ja[3 * a + 2 + nr * j] = Jn8[i, j]
        for a in range(nr):
            for j in range(nv):
                W[j + nv * a] = Ja[a + nr * j]
        cdef char left = b'L', tr_t = b'T', tr_n = b'N', nodiag = b'N'
        cdef double done = 1.0, zero = 0.0
        _dtrsm(&left, &up, &tr_t, &nodiag, &n, &nr, &done, U, &n, W, &n)
        cdef double *G = &self._G[0]
        _dsyrk(&up, &tr_t, &nr, &n, &done, W, &n, &zero, G, &nr)
        for j in range(nr):
            for i in range(j + 1, nr):
                G[i + nr * j] = G[j + nr * i]
        cdef double *MJ = &self._MJ[0]
        for a in range(nv * nr):
            MJ[a] = W[a]
        _dtrsm(&left, &up, &tr_n, &nodiag, &n, &nr, &done, U, &n, MJ, &n)
        cdef double *g = &self._g[0]
        _gemv(b'N', nr, n, Ja, &vfv[0], 0.0, g)
        cdef double *za = &self._za[0]
        cdef double zi, gn
        for a in range(k):
            zi = Pv[self._act[a], 2]
            za[a] = zi
            gn = g[3 * a + 2]
            if zi > 0.0 and zi + dt * gn >= 0.0:
                g[3 * a + 2] = gn + zi / dt
        self._dt = dt
        # the pyramid LCP, entry by entry as `contact._pyramid` (G[p, q] = G[p + nr q])
        K = k + k * mm
        N = K + k
        A = np.zeros((N, N))
        c = np.zeros(N)
        cdef double[:, ::1] Av = A
        cdef double[::1] cv = c
        cdef double[:, ::1] D = self.D
        cdef double h0, h1
        for i in range(k):
            for j in range(k):
                Av[i, j] = G[3 * i + 2 + nr * (3 * j + 2)]
                for l in range(mm):
                    Av[i, k + mm * j + l] = (G[3 * i + 2 + nr * (3 * j)] * D[0, l]
                                             + G[3 * i + 2 + nr * (3 * j + 1)] * D[1, l])
                for b in range(mm):
                    Av[k + mm * i + b, j] = (D[0, b] * G[3 * i + nr * (3 * j + 2)]
                                             + D[1, b] * G[3 * i + 1 + nr * (3 * j + 2)])
                for l in range(mm):
                    h0 = (G[3 * i + nr * (3 * j)] * D[0, l]
                          + G[3 * i + nr * (3 * j + 1)] * D[1, l])
                    h1 = (G[3 * i + 1 + nr * (3 * j)] * D[0, l]
                          + G[3 * i + 1 + nr * (3 * j + 1)] * D[1, l])
                    for b in range(mm):
                        Av[k + mm * i + b, k + mm * j + l] = D[0, b] * h0 + D[1, b] * h1
        for i in range(k):
            for b in range(mm):
                Av[k + mm * i + b, K + i] = 1.0
                Av[K + i, k + mm * i + b] = -1.0
            Av[K + i, i] = self.mu
            cv[i] = g[3 * i + 2]
            for l in range(mm):
                cv[k + mm * i + l] = g[3 * i] * D[0, l] + g[3 * i + 1] * D[1, l]
        self.A, self.c = A, c
        self._Av, self._cv = Av, cv
        return k

    def solve(self, basis8, had8, bint warm, double tol):
        """`guess`, `solve_warm`, `finish` and `store` in one call: (forces, v⁺, the velocity
        of the position update, whether the warm basis solved it), or None when the LCP
        needs Lemke's pivoting (nothing is stored then)."""
        cdef unsigned char[:, ::1] b = basis8.view(np.uint8)
        cdef unsigned char[::1] h = had8.view(np.uint8)
        cdef unsigned char *g = NULL
        cdef Py_ssize_t i
        if warm and self._guess(&b[0, 0], &h[0], &self._basis[0]):
            g = &self._basis[0]
        cdef int got = self._solve_warm(g, tol, &self._z[0])
        if got < 0:
            return None
        out = self._finish(&self._z[0])
        if got == 0:  # z = 0: the all-slack basis
            for i in range(self._k * (self.m + 2)):
                self._basis[i] = 0
        self._store(&b[0, 0], &h[0], &self._basis[0])
        return (*out, got == 1)

    cdef bint _guess(self, const unsigned char *b, const unsigned char *h,
                     unsigned char *out) noexcept:
        cdef Py_ssize_t k = self._k, mm = self.m, i, l, K = k + k * mm, c
        cdef bint any_had = False
        for i in range(k):
            if h[self._act[i]]:
                any_had = True
        if not any_had:
            return False
        for i in range(k):
            c = self._act[i]
            out[i] = b[c * (mm + 2)]
            for l in range(mm):
                out[k + mm * i + l] = b[c * (mm + 2) + 1 + l]
            out[K + i] = b[c * (mm + 2) + mm + 1]
        return True

    def guess(self, basis8, had8):
        """The previous step's basis of the active corners in the LCP's [λ_n, β, γ] order
        (``_to_lcp_layout``), or None if none of them was in contact."""
        cdef const unsigned char[:, ::1] b = basis8.view(np.uint8)
        cdef const unsigned char[::1] h = had8.view(np.uint8)
        out = np.empty(self._k * (self.m + 2), dtype=bool)
        cdef unsigned char[::1] o = out.view(np.uint8)
        return out if self._guess(&b[0, 0], &h[0], &o[0]) else None

    cdef void _store(self, unsigned char *b, unsigned char *h, const unsigned char *s) noexcept:
        cdef Py_ssize_t k = self._k, mm = self.m, i, l, K = k + k * mm, c
        for i in range(NC * (mm + 2)):
            b[i] = 0
        for i in range(NC):
            h[i] = 0
        for i in range(k):
            c = self._act[i]
            h[c] = 1
            b[c * (mm + 2)] = s[i]
            for l in range(mm):
                b[c * (mm + 2) + 1 + l] = s[k + mm * i + l]
            b[c * (mm + 2) + mm + 1] = s[K + i]

    def store(self, basis8, had8, lcp_basis):
        """Keep ``lcp_basis`` (LCP order) as the per-corner warm start; only the active
        corners are marked in contact."""
        cdef unsigned char[:, ::1] b = basis8.view(np.uint8)
        cdef unsigned char[::1] h = had8.view(np.uint8)
        cdef const unsigned char[::1] s = np.ascontiguousarray(lcp_basis).view(np.uint8)
        self._store(&b[0, 0], &h[0], &s[0])

    cdef int _solve_warm(self, const unsigned char *bm, double tol, double *zv) noexcept:
        """0: c ≥ 0, z = 0; 1: the principal system of the basis ``bm`` (NULL: none) is
        feasible, z its solution; -1 otherwise, and when the LCP is not finite."""
        cdef double[:, ::1] A = self._Av
        cdef double[::1] c = self._cv
        cdef Py_ssize_t n = c.shape[0], i, j, ns = 0
        cdef double amax = 0.0, cmax = 0.0, cmin = c[0], v
        for i in range(n):
            for j in range(n):
                v = fabs(A[i, j])
                if not v <= DBL_MAX:
                    return -1
                if v > amax:
                    amax = v
            v = c[i]
            if not fabs(v) <= DBL_MAX:
                return -1
            if fabs(v) > cmax:
                cmax = fabs(v)
            if v < cmin:
                cmin = v
        for i in range(n):
            zv[i] = 0.0
        if cmin >= 0.0:
            return 0
        if bm == NULL:
            return -1
        cdef Py_ssize_t *S = &self._S[0]
        for i in range(n):
            if bm[i]:
                S[ns] = i
                ns += 1
        cdef int nsi = <int>ns, one = 1, info = 0
        cdef double *Ms = &self._Ms[0]
        cdef double *rhs = &self._rhs[0]
        if ns:
            for j in range(ns):
                for i in range(ns):
                    Ms[i + ns * j] = A[S[i], S[j]]
                rhs[j] = -c[S[j]]
            _dgesv(&nsi, &one, Ms, &nsi, &self._ipiv[0], rhs, &nsi, &info)
            if info != 0:
                return -1
            for i in range(ns):
                zv[S[i]] = rhs[i]
        # the feasibility check of `_try_basis` (w = A z + c summed in row order here)
        cdef double zmin = zv[0], zmax = zv[0], wmin = INFINITY, sz, wi
        for i in range(n):
            v = zv[i]
            if v != v:
                return -1
            if v < zmin:
                zmin = v
            if v > zmax:
                zmax = v
        sz = zmax if not (-zmin > zmax) else -zmin
        for i in range(n):
            wi = 0.0
            for j in range(n):
                wi = wi + A[i, j] * zv[j]
            wi = wi + c[i]
            if wi != wi:
                return -1
            if wi < wmin:
                wmin = wi
        if not (zmin >= -tol * sz and wmin >= -tol * (cmax + amax * sz)):
            return -1
        if zmin < 0.0:
            for i in range(n):
                if zv[i] < 0.0:
                    zv[i] = 0.0
        return 1

    def solve_warm(self, guess, double tol):
        """What `lcp.lemke` answers without pivoting: (z, basis, warm) when c ≥ 0
        (z = 0) or when the principal system of ``guess`` is feasible (``_try_basis``:
        LAPACK ``dgesv``, the same check); None otherwise, and when the LCP is not finite
        (`lemke` then raises)."""
        cdef Py_ssize_t n = self._cv.shape[0]
        cdef const unsigned char[::1] bm
        cdef const unsigned char *g = NULL
        if guess is not None:
            bm = guess.view(np.uint8)
            g = &bm[0]
        z = np.empty(n)
        cdef double[::1] zv = z
        cdef int got = self._solve_warm(g, tol, &zv[0])
        if got < 0:
            return None
        if got == 0:
            return z, np.zeros(n, dtype=bool), False
        return z, np.array(guess, dtype=bool), True

    def finish(self, zlcp):
        """(forces (8, 3): the impulses / dt of the active corners, v⁺, the velocity of the
        position update)."""
        cdef const double[::1] z = np.ascontiguousarray(zlcp, dtype=float)
        return self._finish(&z[0])

    cdef tuple _finish(self, const double *z):
        cdef Py_ssize_t k = self._k, mm = self.m, nv = self.nv, i, j, t, a, nfix
        cdef int n = <int>nv, nr = <int>(3 * k)
        cdef double[:, ::1] D = self.D
        cdef double *imp = &self._imp[0]
        cdef double acc
        for i in range(k):
            for t in range(2):
                acc = z[k + mm * i] * D[t, 0]
                for j in range(1, mm):
                    acc = acc + z[k + mm * i + j] * D[t, j]
                imp[3 * i + t] = acc
            imp[3 * i + 2] = z[i]
        cdef double *MJ = &self._MJ[0]
        vn = np.array(self.v_free, dtype=float)
        cdef double[::1] vnv = vn
        _gemv(b'N', n, nr, MJ, imp, 1.0, &vnv[0])
        v_pos = vn
        if self.correction == 0.0:
            return self._forces(imp), vn, v_pos
        cdef double *za = &self._za[0]
        cdef double u[3 * NC]
        cdef double zend[NC]
        cdef Py_ssize_t fix[NC]
        cdef double dt = self._dt, worst = 0.0
        _gemv(b'N', nr, n, &self._Ja[0], &vnv[0], 0.0, &u[0])
        nfix = 0
        for i in range(k):
            zend[i] = za[i] + dt * u[3 * i + 2]
            if imp[3 * i + 2] > 0.0 or zend[i] < 0.0:
                fix[nfix] = i
                nfix += 1
                if fabs(zend[i]) > worst or worst != worst:
                    worst = fabs(zend[i])
        if nfix == 0 or not (worst > 1e-10):
            return self._forces(imp), vn, v_pos
        cdef double *G = &self._G[0]
        cdef double gnn[NC * NC]
        cdef double rhs[NC]
        cdef double y[NC]
        for i in range(nfix):
            for j in range(nfix):
                gnn[i * nfix + j] = G[3 * fix[i] + 2 + nr * (3 * fix[j] + 2)]
            rhs[i] = -self.correction * zend[fix[i]] / dt
        _psd_solve(gnn, rhs, y, nfix, 1e-10)
        cdef double *cl = &self._cols[0]
        for a in range(nfix):
            for j in range(nv):
                cl[j + nv * a] = MJ[j + nv * (3 * fix[a] + 2)]
        v_pos = np.array(vn)
        cdef double[::1] vpv = v_pos
        _gemv(b'N', n, <int>nfix, cl, &y[0], 1.0, &vpv[0])
        return self._forces(imp), vn, v_pos

    cdef object _forces(self, const double *imp):
        forces = np.zeros((NC, 3))
        cdef double[:, ::1] fv = forces
        cdef Py_ssize_t a, t
        for a in range(self._k):
            for t in range(3):
                fv[self._act[a], t] = imp[3 * a + t] / self._dt
        return forces


cdef void _psd_solve(double *a, double *b, double *out, Py_ssize_t n,
                     double rtol) noexcept nogil:
    """`contact.psd_solve` (a: n × n row-major, overwritten)."""
    cdef Py_ssize_t piv[NC]
    cdef double y[NC]
    cdef Py_ssize_t i, j, p, c, rank = 0
    cdef double dmax = 0.0, tol, ljj, s, tmp
    for i in range(n):
        piv[i] = i
        if i == 0 or a[i * n + i] > dmax:
            dmax = a[i * n + i]
    tol = rtol * dmax
    for j in range(n):
        p = j
        for i in range(j + 1, n):
            if a[i * n + i] > a[p * n + p]:
                p = i
        if not (a[p * n + p] > tol):
            break
        if p != j:
            for c in range(n):
                tmp = a[j * n + c]
                a[j * n + c] = a[p * n + c]
                a[p * n + c] = tmp
            for c in range(n):
                tmp = a[c * n + j]
                a[c * n + j] = a[c * n + p]
                a[c * n + p] = tmp
            i = piv[j]
            piv[j] = piv[p]
            piv[p] = i
        ljj = sqrt(a[j * n + j])
        a[j * n + j] = ljj
        for i in range(j + 1, n):
            a[i * n + j] = a[i * n + j] / ljj
            a[j * n + i] = a[i * n + j]
        for c in range(j + 1, n):
            for i in range(c, n):
                a[i * n + c] = a[i * n + c] - a[i * n + j] * a[c * n + j]
                a[c * n + i] = a[i * n + c]
        rank = j + 1
    for i in range(rank):
        y[i] = b[piv[i]]
    for i in range(rank):
        s = y[i]
        for j in range(i):
            s = s - a[i * n + j] * y[j]
        y[i] = s / a[i * n + i]
    for i in range(rank - 1, -1, -1):
        s = y[i]
        for j in range(i + 1, rank):
            s = s - a[j * n + i] * y[j]
        y[i] = s / a[i * n + i]
    for i in range(n):
        out[i] = 0.0
    for i in range(rank):
        out[piv[i]] = y[i]


def foot_report(P, forces, centres):
    """`contact.foot_report_numpy`: the wrench of each sole's loaded corners (f_z > 0) about
    its centre, with `FootContact.from_points`'s sums (sequential, as numpy sums these few
    terms), the loaded mask, and per sole the loaded corners' positions and forces (k x 3
    copies of their rows): all read-only."""
    cdef const double[:, :] Pv = P, Fv = forces, Cv = centres
    W = np.zeros((2, 6))
    loaded = np.zeros(NC, dtype=bool)
    cdef double[:, ::1] w = W
    cdef unsigned char[::1] ld = loaded.view(np.uint8)
    cdef double[:, ::1] pk, fk
    cdef Py_ssize_t f, j, i, a, k
    cdef double rx, ry, rz, fx, fy, fz, mx, my, mz
    cdef bint first
    feet = []
    for f in range(2):
        first = True
        k = 0
        for j in range(NF):
            i = NF * f + j
            if not (Fv[i, 2] > 0.0):
                continue
            ld[i] = 1
            k += 1
            rx = Pv[i, 0] - Cv[f, 0]
            ry = Pv[i, 1] - Cv[f, 1]
            rz = Pv[i, 2] - Cv[f, 2]
            fx, fy, fz = Fv[i, 0], Fv[i, 1], Fv[i, 2]
            mx = ry * fz - rz * fy
            my = rz * fx - rx * fz
            mz = rx * fy - ry * fx
            if first:
                w[f, 0], w[f, 1], w[f, 2], w[f, 3], w[f, 4], w[f, 5] = fx, fy, fz, mx, my, mz
                first = False
            else:
                w[f, 0] = w[f, 0] + fx
                w[f, 1] = w[f, 1] + fy
                w[f, 2] = w[f, 2] + fz
                w[f, 3] = w[f, 3] + mx
                w[f, 4] = w[f, 4] + my
                w[f, 5] = w[f, 5] + mz
        pos, frc = np.empty((k, 3)), np.empty((k, 3))
        pk, fk = pos, frc
        k = 0
        for j in range(NF):
            i = NF * f + j
            if ld[i]:
                for a in range(3):
                    pk[k, a] = Pv[i, a]
                    fk[k, a] = Fv[i, a]
                k += 1
        pos.setflags(write=False)
        frc.setflags(write=False)
        feet.append((pos, frc))
    W.setflags(write=False)
    loaded.setflags(write=False)
    return W, loaded, feet[0], feet[1]


def state_arrays(q, v, pin_index):
    """`plant.state_arrays_numpy`: the six arrays of the plant's `RobotState` from
    Pinocchio's (q, v), by the same operations (the quaternion's norm a BLAS ``ddot``, as
    ``np.linalg.norm``; Eigen's ``toRotationMatrix``, term by term; R v a ``dgemv``, as
    numpy's ``@``)."""
    cdef const double[::1] qv = q, vv = v
    cdef const Py_ssize_t[::1] pix = pin_index
    cdef Py_ssize_t nj = pix.shape[0], i
    cdef int four = 4, three = 3, inc = 1
    cdef char tr_t = b'T'
    cdef double one = 1.0, zero = 0.0
    cdef double nrm = sqrt(_ddot(&four, <double *>&qv[3], &inc, <double *>&qv[3], &inc))
    pos, quat, lin, ang = np.empty(3), np.empty(4), np.empty(3), np.empty(3)
    qj, dqj = np.empty(nj), np.empty(nj)
    cdef double[::1] pv = pos, uv = quat, lv = lin, av = ang, qjv = qj, dqv = dqj
    for i in range(3):
        pv[i] = qv[i]
    for i in range(4):
        uv[i] = qv[3 + i] / nrm
    cdef double x = uv[0], y = uv[1], z = uv[2], w = uv[3]
    cdef double tx = 2.0 * x, ty = 2.0 * y, tz = 2.0 * z
    cdef double twx = tx * w, twy = ty * w, twz = tz * w, txx = tx * x, txy = ty * x
    cdef double txz = tz * x, tyy = ty * y, tyz = tz * y, tzz = tz * z
    cdef double R[9]  # row-major: the Fortran matrix Rᵀ, so that dgemv 'T' gives R v
    R[0], R[1], R[2] = 1.0 - (tyy + tzz), txy - twz, txz + twy
    R[3], R[4], R[5] = txy + twz, 1.0 - (txx + tzz), tyz - twx
    R[6], R[7], R[8] = txz - twy, tyz + twx, 1.0 - (txx + tyy)
    _dgemv(&tr_t, &three, &three, &one, &R[0], &three, <double *>&vv[0], &inc, &zero, &lv[0],
           &inc)
    _dgemv(&tr_t, &three, &three, &one, &R[0], &three, <double *>&vv[3], &inc, &zero, &av[0],
           &inc)
    for i in range(nj):
        qjv[i] = qv[7 + pix[i]]
        dqv[i] = vv[6 + pix[i]]
    return pos, quat, lin, ang, qj, dqj
