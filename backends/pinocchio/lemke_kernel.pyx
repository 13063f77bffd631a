# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False, nonecheck=False
"""Compiled pivoting loop of Lemke's method: the pivot sequence of ``_lemke_run_numpy`` in
backends/lcp.py, operation for operation, without the Python/numpy call overhead.

Identity with the numpy path is by construction, not by tolerance:

* the rank-1 update of B⁻¹ and the entering column ``-B⁻¹ a`` call the very BLAS routines
  that scipy's Python wrappers call (``dger``, ``dgemv`` of scipy.linalg.cython_blas, taken
  from its capsules at import time, so scipy is not needed to build), on the same arrays
  with the same arguments;
* every other operation is one IEEE double operation per element, in numpy's order (build
  with ``-ffp-contract=off`` so that ``x - d * xr`` is not fused into an FMA);
* ties, the argmin (first minimum, NaN first), ``max(d.max(), 1.0)`` and the lexicographic
  rule (``np.round`` = ``rint`` on the 1e-12 grid, Python's list order) follow the numpy
  and Python semantics, NaN included.

`try_basis` is ``_try_basis_numpy`` likewise (the LAPACK ``dgesv`` of scipy, ``A @ z + c``
by numpy itself). The rest of the terminal checks (`_finish`) stays in Python: the kernel calls ``finish(basic, x)``
(``x`` None for the z0 near-tie trial) and returns its answer.
"""

from cpython.pycapsule cimport PyCapsule_GetName, PyCapsule_GetPointer
from libc.math cimport INFINITY, NAN, fabs, rint
from libc.stdint cimport int64_t

import numpy as np
from scipy.linalg import cython_blas as _cython_blas
from scipy.linalg import cython_lapack as _cython_lapack

ctypedef void (*dger_t)(int *m, int *n, double *alpha, double *x, int *incx, double *y,
                        int *incy, double *a, int *lda) noexcept nogil
ctypedef void (*dgemv_t)(char *trans, int *m, int *n, double *alpha, double *a, int *lda,
                         double *x, int *incx, double *beta, double *y,
                         int *incy) noexcept nogil

ctypedef void (*dgesv_t)(int *n, int *nrhs, double *a, int *lda, int *ipiv, double *b,
                         int *ldb, int *info) noexcept nogil

cdef dger_t _dger = NULL
cdef dgemv_t _dgemv = NULL
cdef dgesv_t _dgesv = NULL


cdef void *_capsule(module, str name) except NULL:
    cap = module.__pyx_capi__[name]
    return PyCapsule_GetPointer(cap, PyCapsule_GetName(cap))


_dger = <dger_t>_capsule(_cython_blas, "dger")
_dgemv = <dgemv_t>_capsule(_cython_blas, "dgemv")
_dgesv = <dgesv_t>_capsule(_cython_lapack, "dgesv")

# the interface backends/lcp.py expects; bump it with any change of the functions below, so
# that a stale build (the .pyx changed, not rebuilt) is not used
API = 1

# status codes of lemke_run
SOLVED = 0
INFEASIBLE = 1
CAP = 2
RAY = 3


cdef inline bint _lex_less(double[::1, :] B, double[::1] d, Py_ssize_t a, Py_ssize_t b,
                           double f, Py_ssize_t n) noexcept nogil:
    """Python's ``Qa < Qb`` for the rounded rows Q = rint((B[i] / d[i]) * f)."""
    cdef Py_ssize_t k
    cdef double qa, qb
    for k in range(n):
        qa = rint((B[a, k] / d[a]) * f)
        qb = rint((B[b, k] / d[b]) * f)
        if not (qa == qb):
            return qa < qb
    return False


cdef double _absmax2(const double[:, :] A):
    """float(np.abs(A).max()) (NaN propagating)."""
    cdef Py_ssize_t i, j
    cdef double am = 0.0, v
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            v = fabs(A[i, j])
            if v != v:
                return v
            if v > am:
                am = v
    return am


cdef object _finish(A, c, basic, x, double tol, double amax, fallback):
    """``_finish`` of backends/lcp.py: the polished (z, w, basis) of a terminal basis, or
    None; the rare case where the principal solve fails and the tableau values ``x`` are
    to be tried is left to ``fallback`` (the Python ``_finish``)."""
    cdef const int64_t[:] bas = basic
    cdef Py_ssize_t n = bas.shape[0], i
    basis = np.zeros(n, dtype=bool)
    cdef unsigned char[::1] bm = basis.view(np.uint8)
    for i in range(n):
        if n <= bas[i] < 2 * n:
            bm[bas[i] - n] = 1
    got = try_basis(A, c, basis, tol, amax)
    if got is not None:
        return got[0], got[1], basis
    if x is None:
        return None
    return fallback(A, c, basic, x, tol)


def lemke_run(AF, c, basic, Binv, x, d0, Py_ssize_t r, Py_ssize_t cap, double tol,
              double pivot_tol, A, fallback):
    """Pivot from the almost-complementary start (basic, B⁻¹, x) whose first pivot brings
    z0 (column ``d0``) into row ``r``. ``AF``: the LCP matrix in Fortran order; ``basic``
    (int64), ``Binv`` (Fortran) and ``x`` are updated in place.

    ``A``: the LCP matrix as given (for the terminal checks); ``fallback``: the Python
    ``_finish`` (see `_finish`).

    Returns ``(status, got, pivots)``: status SOLVED with ``got`` the answer of ``_finish``,
    or INFEASIBLE (the terminal basis failed `finish`), CAP or RAY with ``got`` None.
    """
    cdef const double[::1, :] AFv = AF
    cdef double[::1, :] B = Binv
    cdef int64_t[::1] bas = basic
    cdef double[::1] xv = x
    cdef const double[:] cv = c
    cdef const double[:] d0v = d0
    cdef Py_ssize_t n = cv.shape[0]
    if AFv.shape[0] != n or AFv.shape[1] != n or B.shape[0] != n or B.shape[1] != n \
            or bas.shape[0] != n or xv.shape[0] != n or d0v.shape[0] != n:
        raise ValueError("lemke_run: inconsistent shapes")
    if not (0 <= r < n):
        raise ValueError("lemke_run: pivot row out of range")
    d = np.empty(n)
    pr = np.empty(n)
    cand_a = np.empty(n, dtype=np.intp)
    tie_a = np.empty(n, dtype=np.intp)
    cdef double[::1] dv = d
    cdef double[::1] prv = pr
    cdef Py_ssize_t[::1] cand = cand_a
    cdef Py_ssize_t[::1] ties = tie_a
    cdef Py_ssize_t i, j, k, ncand, ntie, best
    cdef int64_t leaving, entering, z0_var = 2 * n
    cdef Py_ssize_t z0row = r, pivots = 0
    cdef double xscale = 0.0, amax, eps, slack, dr, xr, dmax, dtol, theta, ratio, dz, s, v, f
    cdef bint nan_d, nan_theta, z0_tied
    cdef int ni = <int>n, inc = 1
    cdef double minus_one = -1.0, zero = 0.0
    cdef char trans = b'N'

    for i in range(n):
        xscale = max(xscale, fabs(cv[i]))
    amax = _absmax2(AFv)
    eps = 1e-11 * xscale
    slack = 1e-7 * xscale
    for i in range(n):
        dv[i] = d0v[i]
    entering = z0_var
    while True:
        # pivot on (r, entering): B⁻¹ -= (d - e_r) (B⁻¹_r / d_r), x -= (d - e_r) (x_r / d_r)
        dr = dv[r]
        for j in range(n):
            prv[j] = B[r, j] / dr
        xr = xv[r] / dr
        dv[r] -= 1.0
        _dger(&ni, &ni, &minus_one, &dv[0], &inc, &prv[0], &inc, &B[0, 0], &ni)
        for i in range(n):
            xv[i] = xv[i] - dv[i] * xr
        leaving = bas[r]
        bas[r] = entering
        if entering == z0_var:
            z0row = r
        pivots += 1
        if leaving == z0_var:
            got = _finish(A, c, basic, x, tol, amax, fallback)
            if got is None:
                return INFEASIBLE, None, pivots
            return SOLVED, got, pivots
        if pivots > cap:
            return CAP, None, pivots
        entering = leaving + n if leaving < n else leaving - n
        if entering < n:
            for i in range(n):
                dv[i] = B[i, entering]
        else:
            for i in range(n):
                dv[i] = 0.0
            _dgemv(&trans, &ni, &ni, &minus_one, &B[0, 0], &ni,
                   <double *>&AFv[0, entering - n], &inc, &zero, &dv[0], &inc)
        # dtol = pivot_tol * max(d.max(), 1.0), NaN propagating as in numpy / Python
        dmax = dv[0]
        nan_d = False
        for i in range(n):
            v = dv[i]
            if v != v:
                nan_d = True
            elif v > dmax:
                dmax = v
        if nan_d:
            dmax = NAN
        dtol = pivot_tol * (1.0 if 1.0 > dmax else dmax)
        ncand = 0
        for i in range(n):
            if dv[i] > dtol:
                cand[ncand] = i
                ncand += 1
        if ncand == 0:
            return RAY, None, pivots
        # argmin of the ratios: first minimum, or the first NaN
        j = 0
        theta = xv[cand[0]] / dv[cand[0]]
        nan_theta = theta != theta
        if not nan_theta:
            for k in range(1, ncand):
                ratio = xv[cand[k]] / dv[cand[k]]
                if ratio != ratio:
                    j = k
                    theta = ratio
                    break
                if ratio < theta:
                    j = k
                    theta = ratio
        # z0 leaves if it is (nearly) tied for the minimum
        dz = dv[z0row]
        if dz > dtol and xv[z0row] - theta * dz <= slack:
            trial = basic.copy()
            trial[z0row] = entering
            got = _finish(A, c, trial, None, tol, amax, fallback)
            if got is not None:
                return SOLVED, got, pivots + 1
        ntie = 0
        z0_tied = False
        for k in range(ncand):
            i = cand[k]
            if xv[i] - theta * dv[i] <= eps:
                ties[ntie] = i
                ntie += 1
                if i == z0row:
                    z0_tied = True
        if ntie > 1:
            if bas[z0row] == z0_var and z0_tied:
                r = z0row
            else:
                # lexicographic minimum of B⁻¹_i / d_i on the grid 1e-12 of the largest
                s = 0.0
                nan_d = False
                for k in range(ntie):
                    i = ties[k]
                    for j in range(n):
                        v = fabs(B[i, j] / dv[i])
                        if v != v:
                            nan_d = True
                        elif v > s:
                            s = v
                # max(1.0, nan) is 1.0 in Python
                if nan_d or not (s > 1.0):
                    s = 1.0
                f = 1e12 / s
                best = 0
                for k in range(1, ntie):
                    if _lex_less(B, dv, ties[k], ties[best], f, n):
                        best = k
                r = ties[best]
        else:
            r = cand[j]



def try_basis(A, c, basis, double tol, amax=None):
    """``_try_basis_numpy`` of backends/lcp.py with the same results bit for bit: the
    principal system of ``basis`` (bool mask of basic z) solved by scipy's LAPACK
    ``dgesv`` (as ``scipy.linalg.lapack.dgesv`` calls it), ``w = A @ z + c`` by numpy;
    (z, w) if feasible, else None."""
    cdef const double[:, :] Av = A
    cdef const double[:] cv = c
    cdef const unsigned char[:] bm = np.asarray(basis, dtype=bool).view(np.uint8)
    cdef Py_ssize_t n = cv.shape[0], i, j, ns = 0
    if Av.shape[0] != n or Av.shape[1] != n or bm.shape[0] != n:
        raise ValueError("try_basis: inconsistent shapes")
    S_a = np.empty(n, dtype=np.intp)
    cdef Py_ssize_t[::1] S = S_a
    for i in range(n):
        if bm[i]:
            S[ns] = i
            ns += 1
    z = np.zeros(n)
    cdef double[::1] zv = z
    cdef double[::1, :] M
    cdef double[::1] rhs
    cdef int[::1] ipiv
    cdef int nsi = <int>ns, one = 1, info = 0
    if ns:
        M_a = np.empty((ns, ns), order="F")
        rhs_a = np.empty(ns)
        ipiv_a = np.empty(ns, dtype=np.intc)
        M = M_a
        rhs = rhs_a
        ipiv = ipiv_a
        for j in range(ns):
            for i in range(ns):
                M[i, j] = Av[S[i], S[j]]
            rhs[j] = -cv[S[j]]
        _dgesv(&nsi, &one, &M[0, 0], &nsi, &ipiv[0], &rhs[0], &nsi, &info)
        if info != 0:
            return None
        for i in range(ns):
            zv[S[i]] = rhs[i]
    w = A @ z + c
    cdef const double[:] wv = w
    cdef double am, cm = 0.0, zmin, zmax, wmin, sz, v
    am = _absmax2(Av) if amax is None else amax
    for i in range(n):
        cm = max(cm, fabs(cv[i]))
    # z.min(), z.max(), w.min() propagate NaN in numpy; any NaN fails the check
    zmin = zv[0]
    zmax = zv[0]
    for i in range(n):
        v = zv[i]
        if v != v:
            return None
        if v < zmin:
            zmin = v
        if v > zmax:
            zmax = v
    wmin = wv[0]
    for i in range(n):
        v = wv[i]
        if v != v:
            return None
        if v < wmin:
            wmin = v
    sz = zmax if not (-zmin > zmax) else -zmin
    if not (zmin >= -tol * sz and wmin >= -tol * (cm + am * sz)):
        return None
    if zmin < 0.0:
        np.maximum(z, 0.0, out=z)
        w = A @ z + c
    return z, w


def cold_start(c, cover, double pivot_tol):
    """``_cold_start`` of backends/lcp.py: (basic, B⁻¹, x, d, r) of the all-slack basis
    with covering vector ``cover``."""
    cdef const double[:] cv = c
    cdef const double[:] ev = cover
    cdef Py_ssize_t n = cv.shape[0], i, r = -1
    cdef double t, tmax = -INFINITY, thr
    if ev.shape[0] != n or n == 0:
        raise ValueError("cold_start: inconsistent shapes")
    tmax = -cv[0] / ev[0]
    for i in range(n):
        t = -cv[i] / ev[i]
        if t != t:
            tmax = t
            break
        if t > tmax:
            tmax = t
    thr = tmax - pivot_tol * fabs(tmax)
    for i in range(n):
        if -cv[i] / ev[i] >= thr:
            r = i
    if r < 0:
        raise IndexError("cold_start: no entering row")
    return np.arange(n), np.eye(n, order="F"), np.array(c, dtype=float), -np.asarray(cover), r
