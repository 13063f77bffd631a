# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False, nonecheck=False
"""Compiled rigid-ground step of the Pinocchio backend around the LCP: `RigidStep` is
`contact.RigidStepNumpy` (read its docstring for the method) without the
Python/numpy call overhead, with the same numbers bit for bit:

* every dot product, factorisation and triangular solve calls the very BLAS / LAPACK routine
  that the numpy twin calls through scipy's wrappers (``dpotrf``, ``dpotrs``, ``dtrsm``,
  ``dsyrk``, ``dgemv`` of scipy.linalg.cython_blas / cython_lapack, taken from their capsules
  at import time), with the same arguments on arrays of the same shapes;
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

cdef dgemv_t _dgemv = NULL
cdef dtrsm_t _dtrsm = NULL
cdef dsyrk_t _dsyrk = NULL
cdef dgesv_t _dgesv = NULL
cdef dpotrf_t _dpotrf = NULL
cdef dpotrs_t _dpotrs = NULL


cdef void *_capsule(module, str name) except NULL:
    cap = module.__pyx_capi__[name]
    return PyCapsule_GetPointer(cap, PyCapsule_GetName(cap))


_dgemv = <dgemv_t>_capsule(_cython_blas, "dgemv")
_dtrsm = <dtrsm_t>_capsule(_cython_blas, "dtrsm")
_dsyrk = <dsyrk_t>_capsule(_cython_blas, "dsyrk")
_dgesv = <dgesv_t>_capsule(_cython_lapack, "dgesv")
_dpotrf = <dpotrf_t>_capsule(_cython_lapack, "dpotrf")
_dpotrs = <dpotrs_t>_capsule(_cython_lapack, "dpotrs")

# the interface backends/pinocchio/plant.py expects; bump it with any change of RigidStep, so that a
# stale build (the .pyx changed, not rebuilt) is not used
API = 3

cdef enum:
    NC = 8  # corners, right sole then left
    NF = 4  # corners per sole


cdef void _gemv(char trans, double[::1, :] a, double *x, double beta, double *y) noexcept nogil:
    """y = a x + beta y (or aᵀ x), a Fortran."""
    cdef int m = <int>a.shape[0], n = <int>a.shape[1], inc = 1
    cdef double one = 1.0
    _dgemv(&trans, &m, &n, &one, &a[0, 0], &m, x, &inc, &beta, y, &inc)


cdef class RigidStep:
    """See `contact.RigidStepNumpy`: the same interface and numbers."""

    cdef public object local, sole_offset, tau, tau_idx, v_free, P, centres, idx, A, c
    cdef public Py_ssize_t nv, m
    cdef public double mu, threshold, correction
    cdef double[:, ::1] D
    cdef object _U, _Ja, _G, _MinvJT, _za
    cdef double _dt
    cdef double[::1, :] Jn8
    cdef double[:, ::1] r

    def __init__(self, int nv, D, double mu, double threshold, double correction):
        self.nv = nv
        self.D = np.ascontiguousarray(D, dtype=float)
        self.m = self.D.shape[1]
        self.mu, self.threshold, self.correction = mu, threshold, correction
        self.local = self.sole_offset = self.tau_idx = None  # set by the plant
        self.tau = np.zeros(nv)
        self.Jn8 = np.empty((NC, nv), order="F")
        self.r = np.empty((NC, 3))

    def prepare(self, M, nle, tau_j, v, double dt, Jr, Jl, Rr, tr, Rl, tl):
        """Everything up to the LCP; returns the number k of active corners, -1 if the joint
        torques ``tau_j`` (14, canonical order) are not all finite, -2 if M is not positive
        definite."""
        cdef Py_ssize_t nv = self.nv, i, j, a, f, s, t, k, K, N, mm = self.m, l
        cdef const double[::1, :] Mv = M
        cdef const double[:] nlev = nle, tjv = tau_j, vv = v
        cdef const Py_ssize_t[::1] tix = self.tau_idx
        cdef double[::1] tauv = self.tau
        cdef const double[:, ::1] loc = self.local
        cdef const double[:, :] R
        cdef const double[:] tv
        cdef const double[:, :] Jf
        cdef const double[:, :] Jrv = Jr, Jlv = Jl
        cdef int n = <int>nv, one = 1, info = 0
        cdef char up = b'U'
        if Mv.shape[0] != nv or Mv.shape[1] != nv or tjv.shape[0] != tix.shape[0]:
            raise ValueError("RigidStep.prepare: M or the torques have the wrong shape")
        for i in range(tix.shape[0]):
            if not fabs(tjv[i]) <= DBL_MAX:  # inf or NaN
                return -1
            tauv[tix[i]] = tjv[i]
        U = np.empty((nv, nv), order="F")
        cdef double[::1, :] Uv = U
        for j in range(nv):
            for i in range(nv):
                Uv[i, j] = Mv[i, j]
        _dpotrf(&up, &n, &Uv[0, 0], &n, &info)
        if info != 0:  # M not positive definite (a state gone non-finite): not this step
            return -2
        self._U = U
        x = np.empty(nv)
        cdef double[::1] xv = x
        for i in range(nv):
            xv[i] = tauv[i] - nlev[i]
        _dpotrs(&up, &n, &one, &Uv[0, 0], &n, &xv[0], &n, &info)
        vf = np.empty(nv)
        cdef double[::1] vfv = vf
        for i in range(nv):
            vfv[i] = vv[i] + dt * xv[i]
        self.v_free = vf
        P = np.empty((NC, 3))
        cdef double[:, ::1] Pv = P
        cdef double[:, ::1] r = self.r
        cdef double[::1, :] Jn8 = self.Jn8
        for f in range(2):
            R = Rr if f == 0 else Rl
            tv = tr if f == 0 else tl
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
            R = Rr if f == 0 else Rl
            tv = tr if f == 0 else tl
            for a in range(3):
                cen[f, a] = ((off[f, 0] * R[a, 0] + off[f, 1] * R[a, 1]) + off[f, 2] * R[a, 2]
                             + tv[a])
        self.centres = centres
        cdef double vn[NC]
        cdef double zero = 0.0
        _gemv(b'N', Jn8, &vfv[0], zero, &vn[0])
        cdef Py_ssize_t act[NC]
        k = 0
        for i in range(NC):
            if Pv[i, 2] + dt * (vn[i] if vn[i] < 0.0 else 0.0) <= self.threshold:
                act[k] = i
                k += 1
        idx = np.empty(k, dtype=np.intp)
        cdef Py_ssize_t[::1] idxv = idx
        for a in range(k):
            idxv[a] = act[a]
        self.idx = idx
        if k == 0:
            return 0
        cdef int nr = <int>(3 * k)
        Ja = np.empty((nr, nv), order="F")
        W = np.empty((nv, nr), order="F")
        cdef double[::1, :] Jav = Ja, Wv = W
        cdef double rx, ry, rz
        for a in range(k):
            i = act[a]
            Jf = Jrv if i < NF else Jlv
            rx, ry, rz = r[i, 0], r[i, 1], r[i, 2]
            for j in range(nv):
                Jav[3 * a, j] = (Jf[0, j] + rz * Jf[4, j]) - ry * Jf[5, j]
                Jav[3 * a + 1, j] = (Jf[1, j] - rz * Jf[3, j]) + rx * Jf[5, j]
                Jav[3 * a + 2, j] = Jn8[i, j]
        for a in range(nr):
            for j in range(nv):
                Wv[j, a] = Jav[a, j]
        cdef char left = b'L', tr_t = b'T', tr_n = b'N', nodiag = b'N'
        cdef double done = 1.0
        _dtrsm(&left, &up, &tr_t, &nodiag, &n, &nr, &done, &Uv[0, 0], &n, &Wv[0, 0], &n)
        G = np.zeros((nr, nr), order="F")
        cdef double[::1, :] Gv = G
        _dsyrk(&up, &tr_t, &nr, &n, &done, &Wv[0, 0], &n, &zero, &Gv[0, 0], &nr)
        for j in range(nr):
            for i in range(j + 1, nr):
                Gv[i, j] = Gv[j, i]
        MinvJT = np.empty((nv, nr), order="F")
        cdef double[::1, :] MJv = MinvJT
        for a in range(nr):
            for j in range(nv):
                MJv[j, a] = Wv[j, a]
        _dtrsm(&left, &up, &tr_n, &nodiag, &n, &nr, &done, &Uv[0, 0], &n, &MJv[0, 0], &n)
        self._MinvJT = MinvJT
        g = np.empty(nr)
        cdef double[::1] gv = g
        _gemv(b'N', Jav, &vfv[0], zero, &gv[0])
        za = np.empty(k)
        cdef double[::1] zav = za
        cdef double zi, gn
        for a in range(k):
            zi = Pv[act[a], 2]
            zav[a] = zi
            gn = gv[3 * a + 2]
            if zi > 0.0 and zi + dt * gn >= 0.0:
                gv[3 * a + 2] = gn + zi / dt
        self._Ja, self._G, self._za, self._dt = Ja, G, za, dt
        # the pyramid LCP, entry by entry as `contact._pyramid`
        K = k + k * mm
        N = K + k
        A = np.zeros((N, N))
        c = np.zeros(N)
        cdef double[:, ::1] Av = A
        cdef double[::1] cv = c
        cdef double[:, ::1] D = self.D
        cdef Py_ssize_t b
        cdef double h0, h1
        for i in range(k):
            for j in range(k):
                Av[i, j] = Gv[3 * i + 2, 3 * j + 2]
                for l in range(mm):
                    Av[i, k + mm * j + l] = (Gv[3 * i + 2, 3 * j] * D[0, l]
                                             + Gv[3 * i + 2, 3 * j + 1] * D[1, l])
                for b in range(mm):
                    Av[k + mm * i + b, j] = (D[0, b] * Gv[3 * i, 3 * j + 2]
                                             + D[1, b] * Gv[3 * i + 1, 3 * j + 2])
                for l in range(mm):
                    h0 = Gv[3 * i, 3 * j] * D[0, l] + Gv[3 * i, 3 * j + 1] * D[1, l]
                    h1 = Gv[3 * i + 1, 3 * j] * D[0, l] + Gv[3 * i + 1, 3 * j + 1] * D[1, l]
                    for b in range(mm):
                        Av[k + mm * i + b, k + mm * j + l] = D[0, b] * h0 + D[1, b] * h1
        for i in range(k):
            for b in range(mm):
                Av[k + mm * i + b, K + i] = 1.0
                Av[K + i, k + mm * i + b] = -1.0
            Av[K + i, i] = self.mu
            cv[i] = gv[3 * i + 2]
            for l in range(mm):
                cv[k + mm * i + l] = gv[3 * i] * D[0, l] + gv[3 * i + 1] * D[1, l]
        self.A, self.c = A, c
        return k

    def guess(self, basis8, had8):
        """The previous step's basis of the active corners in the LCP's [λ_n, β, γ] order
        (``_to_lcp_layout``), or None if none of them was in contact."""
        cdef const unsigned char[:, ::1] b = basis8.view(np.uint8)
        cdef const unsigned char[::1] h = had8.view(np.uint8)
        cdef const Py_ssize_t[::1] idx = self.idx
        cdef Py_ssize_t k = idx.shape[0], mm = self.m, i, l, K = k + k * mm
        cdef bint any_had = False
        for i in range(k):
            if h[idx[i]]:
                any_had = True
        if not any_had:
            return None
        out = np.empty(K + k, dtype=bool)
        cdef unsigned char[::1] o = out.view(np.uint8)
        for i in range(k):
            o[i] = b[idx[i], 0]
            for l in range(mm):
                o[k + mm * i + l] = b[idx[i], 1 + l]
            o[K + i] = b[idx[i], mm + 1]
        return out

    def store(self, basis8, had8, lcp_basis):
        """Keep ``lcp_basis`` (LCP order) as the per-corner warm start; only the active
        corners are marked in contact."""
        cdef unsigned char[:, ::1] b = basis8.view(np.uint8)
        cdef unsigned char[::1] h = had8.view(np.uint8)
        cdef const unsigned char[::1] s = np.ascontiguousarray(lcp_basis).view(np.uint8)
        cdef const Py_ssize_t[::1] idx = self.idx
        cdef Py_ssize_t k = idx.shape[0], mm = self.m, i, l, K = k + k * mm
        b[:, :] = 0
        h[:] = 0
        for i in range(k):
            h[idx[i]] = 1
            b[idx[i], 0] = s[i]
            for l in range(mm):
                b[idx[i], 1 + l] = s[k + mm * i + l]
            b[idx[i], mm + 1] = s[K + i]

    def solve_warm(self, guess, double tol):
        """What `lcp.lemke` answers without pivoting: (z, basis, warm) when c ≥ 0
        (z = 0) or when the principal system of ``guess`` is feasible (``_try_basis``:
        LAPACK ``dgesv``, the same check); None otherwise, and when the LCP is not finite
        (`lemke` then raises)."""
        cdef const double[:, ::1] A = self.A
        cdef const double[::1] c = self.c
        cdef Py_ssize_t n = c.shape[0], i, j, ns = 0
        cdef double amax = 0.0, cmax = 0.0, cmin = c[0], v
        for i in range(n):
            for j in range(n):
                v = fabs(A[i, j])
                if not v <= DBL_MAX:
                    return None
                if v > amax:
                    amax = v
            v = c[i]
            if not fabs(v) <= DBL_MAX:
                return None
            if fabs(v) > cmax:
                cmax = fabs(v)
            if v < cmin:
                cmin = v
        if cmin >= 0.0:
            return np.zeros(n), np.zeros(n, dtype=bool), False
        if guess is None:
            return None
        cdef const unsigned char[::1] bm = guess.view(np.uint8)
        S_a = np.empty(n, dtype=np.intp)
        cdef Py_ssize_t[::1] S = S_a
        for i in range(n):
            if bm[i]:
                S[ns] = i
                ns += 1
        z = np.zeros(n)
        cdef double[::1] zv = z
        cdef int nsi = <int>ns, one = 1, info = 0
        cdef double[::1, :] Ms
        cdef double[::1] rhs
        cdef int[::1] ipiv
        if ns:
            Ms = np.empty((ns, ns), order="F")
            rhs = np.empty(ns)
            ipiv = np.empty(ns, dtype=np.intc)
            for j in range(ns):
                for i in range(ns):
                    Ms[i, j] = A[S[i], S[j]]
                rhs[j] = -c[S[j]]
            _dgesv(&nsi, &one, &Ms[0, 0], &nsi, &ipiv[0], &rhs[0], &nsi, &info)
            if info != 0:
                return None
            for i in range(ns):
                zv[S[i]] = rhs[i]
        # the feasibility check of `_try_basis` (w = A z + c summed in row order here)
        cdef double zmin = zv[0], zmax = zv[0], wmin = INFINITY, sz, wi
        for i in range(n):
            v = zv[i]
            if v != v:
                return None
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
                return None
            if wi < wmin:
                wmin = wi
        if not (zmin >= -tol * sz and wmin >= -tol * (cmax + amax * sz)):
            return None
        if zmin < 0.0:
            for i in range(n):
                if zv[i] < 0.0:
                    zv[i] = 0.0
        return z, np.array(guess, dtype=bool), True

    def finish(self, zlcp):
        """(forces (8, 3): the impulses / dt of the active corners, v⁺, the velocity of the
        position update)."""
        cdef const double[:] z = zlcp
        cdef Py_ssize_t k = len(self.idx), mm = self.m, nv = self.nv, i, j, t, a, nfix
        cdef double[:, ::1] D = self.D
        imp = np.empty((k, 3))
        cdef double[:, ::1] iv = imp
        cdef double acc
        for i in range(k):
            for t in range(2):
                acc = z[k + mm * i] * D[t, 0]
                for j in range(1, mm):
                    acc = acc + z[k + mm * i + j] * D[t, j]
                iv[i, t] = acc
            iv[i, 2] = z[i]
        cdef double[::1, :] MJ = self._MinvJT
        vn = np.array(self.v_free, dtype=float)
        cdef double[::1] vnv = vn
        _gemv(b'N', MJ, &iv[0, 0], 1.0, &vnv[0])
        v_pos = vn
        if self.correction == 0.0:
            return self._forces(iv), vn, v_pos
        cdef double[::1, :] Ja = self._Ja
        cdef double[::1] za = self._za
        cdef double u[3 * NC]
        cdef double zend[NC]
        cdef Py_ssize_t fix[NC]
        cdef double dt = self._dt, worst = 0.0
        _gemv(b'N', Ja, &vnv[0], 0.0, &u[0])
        nfix = 0
        for i in range(k):
            zend[i] = za[i] + dt * u[3 * i + 2]
            if iv[i, 2] > 0.0 or zend[i] < 0.0:
                fix[nfix] = i
                nfix += 1
                if fabs(zend[i]) > worst or worst != worst:
                    worst = fabs(zend[i])
        if nfix == 0 or not (worst > 1e-10):
            return self._forces(iv), vn, v_pos
        cdef double[::1, :] G = self._G
        cdef double gnn[NC * NC]
        cdef double rhs[NC]
        cdef double y[NC]
        for i in range(nfix):
            for j in range(nfix):
                gnn[i * nfix + j] = G[3 * fix[i] + 2, 3 * fix[j] + 2]
            rhs[i] = -self.correction * zend[fix[i]] / dt
        _psd_solve(gnn, rhs, y, nfix, 1e-10)
        cols = np.empty((nv, nfix), order="F")
        cdef double[::1, :] cl = cols
        for a in range(nfix):
            for j in range(nv):
                cl[j, a] = MJ[j, 3 * fix[a] + 2]
        v_pos = np.array(vn)
        cdef double[::1] vpv = v_pos
        _gemv(b'N', cl, &y[0], 1.0, &vpv[0])
        return self._forces(iv), vn, v_pos


    cdef object _forces(self, double[:, ::1] iv):
        forces = np.zeros((NC, 3))
        cdef double[:, ::1] fv = forces
        cdef const Py_ssize_t[::1] idx = self.idx
        cdef Py_ssize_t a, t
        for a in range(idx.shape[0]):
            for t in range(3):
                fv[idx[a], t] = iv[a, t] / self._dt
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


def foot_wrenches(P, forces, centres):
    """`contact.foot_wrenches_numpy`: the wrench of each sole's loaded corners
    (f_z > 0) about its centre, with `FootContact.from_points`'s sums (sequential, as numpy
    sums these few terms), and the loaded mask."""
    cdef const double[:, :] Pv = P, Fv = forces, Cv = centres
    W = np.zeros((2, 6))
    loaded = np.zeros(NC, dtype=bool)
    cdef double[:, ::1] w = W
    cdef unsigned char[::1] ld = loaded.view(np.uint8)
    cdef Py_ssize_t f, j, i, a
    cdef double rx, ry, rz, fx, fy, fz, mx, my, mz
    cdef bint first
    for f in range(2):
        first = True
        for j in range(NF):
            i = NF * f + j
            if not (Fv[i, 2] > 0.0):
                continue
            ld[i] = 1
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
    return W, loaded
