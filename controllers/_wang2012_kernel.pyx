# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
"""Compiled assembly and solve of the 14 rows of `wang2012` (eq. 11, 16-17/28, 21-22/29, 30-31)
from the model quantities Pinocchio has computed: the same arithmetic as the numpy path of
`controllers.wang2012.Wang2012Controller.rows`, in loops instead of ~60 small numpy calls
(numpy's per-call overhead, ~1 µs, not the arithmetic, is the cost at this size), and the
same LAPACK dgesv as scipy.linalg.lapack.dgesv without its wrapper.
tests/test_wang2012.py checks it against the numpy path on hypothesis-drawn states.
"""

from scipy.linalg.cython_lapack cimport dgesv

#: bumped when the interface changes, so that a stale build is not used
API = 3


cdef inline void _correction(double th, bint active, double th0, double thm,
                             const double[:] y0, const double[:] b, double* p, double* dp,
                             double* ddp, Py_ssize_t n) noexcept:
    """p, dp/dθ, d²p/dθ² of `controllers.reference.Correction` (eq. 26-27) at θ."""
    cdef Py_ssize_t i
    cdef double L, w, x, w2, ab
    if not active or th >= thm:
        for i in range(n):
            p[i] = 0.0
            dp[i] = 0.0
            ddp[i] = 0.0
        return
    L = thm - th0
    w = 1.0 - (th - th0) / L
    x = 1.0 - w
    w2 = w * w
    for i in range(n):
        ab = y0[i] + b[i] * x
        p[i] = (w2 * w) * ab
        dp[i] = (-3.0 * w2 / L) * ab + (w2 * w / L) * b[i]
        ddp[i] = (6.0 * w / (L * L)) * ab + (-6.0 * w2 / (L * L)) * b[i]


cdef class Law:
    """The rows A q̈ + B = 0 of eq. (30) and q̈ = -A⁻¹ B, on arrays bound once. Per tick:
    `state` (q, q̇ into the model's configuration), `desired` (h_d(θ) and its rates into the
    desired one), Pinocchio on both, `assemble`, `solve`.

    Bound at construction (Pinocchio's own storage, which every call overwrites in place):
    M, nle: ``data.M`` (crba, upper triangle) and ``data.nle`` of the stance chain (20
    coordinates: 6 free-flyer at the stance sole, then q1..q14); J, Jd: ``data.J`` (6 x 20,
    world axes, computeJointJacobians) at q and at h_d(θ), of which the angular rows of the
    first ``support`` joint columns are the frame after q13's (the later columns are not in
    its support: zero in its Jacobian); R, Rd: that frame's rotations (``data.oMi[j]``); S:
    u = S q; c: θ = cᵀq; the gains; the outputs A (14 x 14), B (14), ξ_xy (2); and the
    stance chain's configuration, velocity and acceleration vectors (20 or 21) at q and at
    h_d(θ), whose joint parts `state` and `desired` write.
    """

    cdef const double[:, :] M, J, Jd, R, Rd, S
    cdef const double[:] nle, c, kd, kp
    cdef double[:, :] A
    cdef double[:] B, xi, qp, vp, qpd, vpd, apd
    cdef const double[:] q, dq, h, dh, ddh
    cdef double k1, k2
    cdef Py_ssize_t support
    cdef double lu[196]
    cdef double x[14]
    cdef int ipiv[14]

    def __init__(self, M, nle, J, Jd, R, Rd, Py_ssize_t support, S, c, double k1, double k2,
                 kd, kp, A, B, xi, qp, vp, qpd, vpd, apd):
        self.M, self.nle, self.J, self.Jd, self.R, self.Rd = M, nle, J, Jd, R, Rd
        self.support = support
        self.S, self.c, self.k1, self.k2, self.kd, self.kp = S, c, k1, k2, kd, kp
        self.A, self.B, self.xi = A, B, xi
        self.qp, self.vp, self.qpd, self.vpd, self.apd = qp, vp, qpd, vpd, apd

    def state(self, const double[:] q, const double[:] dq):
        """q, q̇ into the joint parts of the configuration and velocity; returns (θ, θ̇)."""
        cdef Py_ssize_t j
        cdef double th = 0.0, dth = 0.0
        self.q, self.dq = q, dq
        for j in range(14):
            self.qp[7 + j] = q[j]
            self.vp[6 + j] = dq[j]
            th += self.c[j] * q[j]
            dth += self.c[j] * dq[j]
        return th, dth

    def desired(self, const double[:] h, const double[:] dh, const double[:] ddh, double dth):
        """q_d = h, q̇_d = h' θ̇, q̈_d(θ̈ = 0) = h'' θ̇² into the desired configuration."""
        cdef Py_ssize_t j
        cdef double dth2 = dth * dth
        self.h, self.dh, self.ddh = h, dh, ddh
        for j in range(14):
            self.qpd[7 + j] = h[j]
            self.vpd[6 + j] = dh[j] * dth
            self.apd[6 + j] = ddh[j] * dth2

    def assemble(self, const double[:] w, const double[:] wd, const double[:] acc,
                 const double[:] accd, double px, double py, u_c, xi_c):
        """Fill A, B and ξ_xy at the last `state` and `desired` from the bound model terms.
        w, wd, acc, accd: the frame after q13's world-aligned angular velocities and
        velocity-product accelerations at q and at h_d(θ); px, py: ZMP_d; u_c, xi_c: the
        corrections (`controllers.reference.Correction`)."""
        cdef const double[:] q = self.q
        cdef const double[:] dq = self.dq
        cdef const double[:] h = self.h
        cdef const double[:] dh = self.dh
        cdef const double[:] ddh = self.ddh
        cdef const double[:, :] M = self.M
        cdef const double[:, :] J = self.J
        cdef const double[:, :] Jd = self.Jd
        cdef const double[:, :] R = self.R
        cdef const double[:, :] Rd = self.Rd
        cdef const double[:, :] S = self.S
        cdef const double[:] nle = self.nle
        cdef const double[:] c = self.c
        cdef double[:, :] A = self.A
        cdef double[:] B = self.B
        cdef double[:] xi = self.xi
        cdef Py_ssize_t i, j, k, r
        cdef Py_ssize_t ns = self.support
        cdef double th = 0.0, dth = 0.0, dth2, g, s, sdh, sddh, y, dy
        cdef double s21 = 0.0, s12 = 0.0, s02 = 0.0, s20 = 0.0
        cdef double dqd[14]
        cdef double uc[10]
        cdef double duc[10]
        cdef double dduc[10]
        cdef double xic[2]
        cdef double dxic[2]
        cdef double ddxic[2]
        cdef double Ja[2][14]
        cdef double Jda[2][14]
        for j in range(14):
            th += c[j] * q[j]
            dth += c[j] * dq[j]
        _correction(th, u_c.active, u_c.theta0, u_c.theta_m, u_c.y0, u_c.coefficient_b,
                    uc, duc, dduc, 10)
        _correction(th, xi_c.active, xi_c.theta0, xi_c.theta_m, xi_c.y0, xi_c.coefficient_b,
                    xic, dxic, ddxic, 2)
        dth2 = dth * dth
        for j in range(14):
            dqd[j] = dh[j] * dth
        # the frame's angular Jacobian rows x, y over q1..q14 (zero past its support)
        for i in range(2):
            for j in range(14):
                if j < ns:
                    Ja[i][j] = J[3 + i, 6 + j]
                    Jda[i][j] = Jd[3 + i, 6 + j]
                else:
                    Ja[i][j] = 0.0
                    Jda[i][j] = 0.0
        # ZMP rows: moment about P = (px, py, 0) of the root wrench M_r q̈ + h_r
        for j in range(14):
            A[0, j] = M[3, 6 + j] - py * M[2, 6 + j]
            A[1, j] = M[4, 6 + j] + px * M[2, 6 + j]
        B[0] = nle[3] - py * nle[2]
        B[1] = nle[4] + px * nle[2]
        # swing ankle: ξ_xy = ½ vex(R_d Rᵀ − R R_dᵀ)_xy
        for k in range(3):
            s21 += Rd[2, k] * R[1, k]
            s12 += Rd[1, k] * R[2, k]
            s02 += Rd[0, k] * R[2, k]
            s20 += Rd[2, k] * R[0, k]
        xi[0] = 0.5 * (s21 - s12)
        xi[1] = 0.5 * (s02 - s20)
        for i in range(2):
            g = -dxic[i]
            for j in range(14):
                g += Jda[i][j] * dh[j]
            for j in range(14):
                A[2 + i, j] = g * c[j] - Ja[i][j]
            B[2 + i] = ((accd[i] - acc[i]) - ddxic[i] * dth2
                        + self.k1 * ((wd[i] - w[i]) - dxic[i] * dth) + self.k2 * (xi[i] - xic[i]))
        # partial joints: u = S q tracks u_d + u_c
        for r in range(10):
            sdh = 0.0
            sddh = 0.0
            y = -uc[r]
            dy = -duc[r] * dth
            for j in range(14):
                s = S[r, j]
                sdh += s * dh[j]
                sddh += s * ddh[j]
                y += s * (q[j] - h[j])
                dy += s * (dq[j] - dqd[j])
            g = sdh + duc[r]
            for j in range(14):
                A[4 + r, j] = S[r, j] - g * c[j]
            B[4 + r] = -(sddh + dduc[r]) * dth2 + self.kd[r] * dy + self.kp[r] * y

    def solve(self, double[:] ddq):
        """q̈ = -A⁻¹ B (eq. 31) into ``ddq`` by LAPACK dgesv on a column-major copy of A (what
        scipy.linalg.lapack.dgesv hands it); returns dgesv's info (> 0: A is singular)."""
        cdef const double[:, :] A = self.A
        cdef const double[:] B = self.B
        cdef int n = 14, nrhs = 1, info = 0
        cdef Py_ssize_t i, j
        for j in range(14):
            for i in range(14):
                self.lu[j * 14 + i] = A[i, j]
            self.x[j] = B[j]
        dgesv(&n, &nrhs, self.lu, &n, self.ipiv, self.x, &n, &info)
        for i in range(14):
            ddq[i] = -self.x[i]
        return info
