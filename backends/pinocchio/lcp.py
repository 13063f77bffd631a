"""Lemke's method and the Stewart–Trinkle / Anitescu contact LCP with a friction pyramid.

The contact problem, for ``k`` active contact points with world-frame rows ``(x, y, z)`` per
point (z is the ground normal), is stated on impulses ``λ`` (N s)::

    σ = (G + diag(R)) λ + g,     G = J M⁻¹ Jᵀ (Delassus),  g = J v_free + b

``σ`` is the contact velocity after the step shifted by a bias ``b`` (gap and penetration
terms for rigid ground, spring terms for compliant ground) and a compliance ``R`` (zero on
rigid ground). Coulomb's law is approximated by a pyramid of ``m`` edges ``d_j`` in the
tangent plane, ``λ_t = Σ β_j d_j``, and maximum dissipation by a slack ``γ`` (the sliding
speed)::

    w_n = σ_n                  ≥ 0  ⟂  λ_n ≥ 0
    w_β = D_jᵀ σ_t + γ         ≥ 0  ⟂  β_j ≥ 0
    w_γ = μ λ_n − Σ_j β_j      ≥ 0  ⟂  γ   ≥ 0

which is the LCP ``w = A z + c`` in ``z = [λ_n, β, γ]`` (`pyramid_lcp`). The pyramid with
edges at angles ``2πj/m`` is inscribed in the cone: along an edge it reaches μ exactly, in
between it is smaller by at most ``cos(π/m)``.

`lemke` solves it with complementary pivoting on an explicitly kept basis inverse (rank-1
updates in place by BLAS: one ``dgemv`` and one ``dger`` per pivot) and the lexicographic
ratio test, which cannot cycle on degenerate problems (four coplanar corners of a sole make
every resting foot degenerate: normal rows of rank 3, every friction row tied at zero). In
floating point the exact ties of a degenerate problem are smeared by round-off; two guards
keep Lemke on track: the artificial variable leaves as soon as it is (nearly) tied, if the
basis it leaves passes the feasibility check, and a run that still ends on a spurious ray
is restarted with two fixed, slightly non-uniform covering vectors (none of 6000 random
contact problems, a third of them rank-deficient, nor of 2000 of the robot's, failed;
without the guards 1 in 300 and 1 in 100 did). The answer is polished by re-solving the
principal system of the final basis (LAPACK ``dgesv``), so complementarity holds to
round-off.

Warm starts: a previous basis is tried first (`basis_guess`: one principal solve; for a
resting contact that settles the step). If it is not feasible, Lemke starts *from* it with
the covering vector ``B e`` (B the basis matrix): the artificial variable makes it feasible
at once and only the part of the basis that changed is pivoted (2–3 pivots on average for
a perturbed 8-contact problem, against ~17 cold). Speed: numpy calls cost 1–4 µs each on
the reference machine and a pivot takes about a dozen, so a pivot costs 20–40 µs and a cold
8-contact solve 0.7–4 ms on the numpy path. The compiled kernel (`lemke_kernel.pyx` beside
this file, built by pip install; see setup.py) runs the same pivots, bit for bit, at about 2 µs each
(cold 8-contact solve 0.18–0.37 ms); the numpy path is kept as the fallback when it is not
built. See benchmarks/bench_pinocchio.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.blas import dgemv as _dgemv
from scipy.linalg.blas import dger as _dger
from scipy.linalg.lapack import dgesv as _dgesv

from ...core.errors import SolverFailure

try:  # the compiled pivoting loop (backends/pinocchio/lemke_kernel.pyx); see `_lemke_run` below
    from . import lemke_kernel as _lemke_kernel
except ImportError:  # not built (no C compiler at install time): the numpy loop is used
    _lemke_kernel = None
if getattr(_lemke_kernel, "API", None) != 1:  # not built, or a stale build (pip install -e .)
    _lemke_kernel = None


@dataclass(frozen=True)
class LemkeResult:
    """Solution ``z`` and ``w = A z + c`` of an LCP; ``basis`` marks the z that are basic
    (reuse as the next `basis_guess`); ``pivots`` is 0 when the guess or ``c ≥ 0`` solved it."""

    z: np.ndarray
    w: np.ndarray
    basis: np.ndarray
    pivots: int
    warm: bool


def lcp_residuals(A: np.ndarray, c: np.ndarray, z: np.ndarray) -> dict[str, float]:
    """Worst violations of ``z ≥ 0``, ``w ≥ 0`` and ``|z_i w_i|`` for ``w = A z + c``."""
    w = A @ z + c
    return {
        "z_neg": float(max(0.0, -z.min(initial=0.0))),
        "w_neg": float(max(0.0, -w.min(initial=0.0))),
        "comp": float(np.max(np.abs(z * w), initial=0.0)),
    }


def _try_basis_numpy(A, c, basis, tol, amax=None):
    """Solve the principal system of a complementary basis; (z, w) if feasible, else None.

    Feasible means z ≥ −tol·max|z| and w ≥ −tol·(max|c| + max|A| max|z|); the small
    negative parts allowed are then clipped from z.
    """
    S = np.flatnonzero(basis)
    z = np.zeros(len(c))
    if S.size:
        _, _, zs, info = _dgesv(A[S[:, None], S], -c[S])
        if info != 0:
            return None
        z[S] = zs
    w = A @ z + c
    if amax is None:
        amax = float(np.abs(A).max())
    zmin = z.min()
    sz = max(float(z.max()), -zmin)
    # written so that NaN fails
    if not (zmin >= -tol * sz and w.min() >= -tol * (float(np.abs(c).max()) + amax * sz)):
        return None
    if zmin < 0.0:
        np.maximum(z, 0.0, out=z)
        w = A @ z + c
    return z, w


def lemke(
    A: np.ndarray,
    c: np.ndarray,
    *,
    basis_guess: np.ndarray | None = None,
    max_pivots: int | None = None,
    tol: float = 1e-9,
    pivot_tol: float = 1e-12,
) -> LemkeResult:
    """Solve ``w = A z + c``, ``w, z ≥ 0``, ``wᵀz = 0`` by Lemke's method (lexicographic
    minimum ratio rule).

    The covering vector is first the vector of ones; if floating-point near-ties on a
    degenerate problem end on a (spurious) ray, Lemke is restarted with two fixed, slightly
    non-uniform covering vectors, which take different pivot paths. Every candidate answer
    is accepted only after the principal-system polish passes the feasibility check.

    Parameters
    ----------
    A, c : the LCP (n × n, n).
    basis_guess : boolean mask of basic z; tried first (one principal solve). If it is not
        feasible, Lemke starts from it with the covering vector ``B e`` (B its basis
        matrix), so that the artificial variable makes it feasible at once and only the
        wrong part of the guess is pivoted out; if that run fails, Lemke runs cold.
    max_pivots : pivot cap per run (default ``50 n + 100``, far above the ~n seen on
        contact LCPs).
    tol : relative feasibility tolerance of the accepted solution (negative parts of z and
        w below ``tol`` times their scale are clipped).
    pivot_tol : relative size below which a column entry is not a pivot candidate.

    Raises
    ------
    SolverFailure
        When every covering vector ends on a ray, the pivot cap or an infeasible answer;
        carries ``M`` and ``q`` (the LCP as ``w = M z + q``) to replay it.
    """
    A = np.asarray(A, float)
    c = np.asarray(c, float)
    n = c.shape[0]
    if A.shape != (n, n) or not np.isfinite(A.sum() + c.sum()):
        raise SolverFailure(
            f"LCP data not finite or mis-shaped: M {A.shape}, q {c.shape}", M=A.copy(), q=c.copy()
        )
    if n == 0 or c.min() >= 0.0:
        return LemkeResult(np.zeros(n), c.copy(), np.zeros(n, bool), 0, False)
    cap = 50 * n + 100 if max_pivots is None else max_pivots
    errors = []
    total = 0
    if basis_guess is not None and len(basis_guess) == n:
        guess = np.asarray(basis_guess, bool)
        got = _try_basis(A, c, guess, tol, float(np.abs(A).max()))
        if got is not None:
            return LemkeResult(got[0], got[1], guess.copy(), 0, True)
        start = _warm_start(A, c, guess)
        if start is not None:
            try:
                z, w, basis, piv = _lemke_run(A, c, *start, cap, tol, pivot_tol)
                return LemkeResult(z, w, basis, piv, True)
            except _RunFailed as e:
                errors.append(f"warm: {e}")
                total += e.pivots
    for cover in _covers(n):
        try:
            z, w, basis, piv = _lemke_run(
                A, c, *_cold_start(c, cover, pivot_tol), cap, tol, pivot_tol
            )
        except _RunFailed as e:
            errors.append(str(e))
            total += e.pivots
            continue
        return LemkeResult(z, w, basis, total + piv, False)
    raise SolverFailure("Lemke failed: " + "; ".join(errors), M=A.copy(), q=c.copy())


class _RunFailed(Exception):
    def __init__(self, msg: str, pivots: int) -> None:
        super().__init__(msg)
        self.pivots = pivots


def _covers(n: int):
    yield np.ones(n)
    i = np.arange(n)
    yield 1.0 + 0.5 * np.sin(1.0 + 2.3 * i) ** 2
    yield 1.0 + 0.5 * np.cos(0.7 + 1.9 * i) ** 2


def _cold_start_numpy(c, cover, pivot_tol):
    """All-slack basis with covering vector ``cover``: (basic, B⁻¹, x, d, r) for the first
    pivot of z0 (column −cover) into row r."""
    n = len(c)
    # z0 enters at the row where -c_i/cover_i is largest; ties go to the last row, which
    # keeps every row of [x, B⁻¹] lexicographically positive
    t = -c / cover
    tmax = t.max()
    r = int(np.flatnonzero(t >= tmax - pivot_tol * abs(tmax))[-1])
    return np.arange(n), np.eye(n, order="F"), c.copy(), -cover, r


def _warm_start(A, c, guess):
    """The complementary basis ``guess`` (basic z where True, w elsewhere) with covering
    vector B e: B⁻¹ (c + B e z0) = x_B + e z0, so z0 enters at the most negative x_B.
    Returns (basic, B⁻¹, x, d, r) or None if the guess's principal block is singular."""
    n = len(c)
    S = np.flatnonzero(guess)
    N = np.flatnonzero(~guess)
    basic = np.arange(n)
    basic[S] += n
    Binv = np.zeros((n, n), order="F")
    if S.size:
        _, _, inv, info = _dgesv(A[S[:, None], S], np.eye(S.size))
        if info != 0 or not np.all(np.isfinite(inv)):
            return None
        # B = [[-A_SS, 0], [-A_NS, I]] in (S, N) order: B⁻¹ = [[-A_SS⁻¹, 0], [-A_NS A_SS⁻¹, I]]
        Binv[S[:, None], S] = -inv
        Binv[N[:, None], S] = -(A[N[:, None], S] @ inv)
    Binv[N, N] = 1.0
    x = Binv @ c
    xmin = x.min()
    r = int(np.flatnonzero(x <= xmin + 1e-12 * abs(xmin))[-1])
    return basic, Binv, x, -np.ones(n), r


def _lemke_run_numpy(A, c, basic, Binv, x, d, r, cap, tol, pivot_tol):
    """Lemke's complementary pivoting from the almost-complementary start (basic, B⁻¹, x)
    whose first pivot brings z0 (column d = B⁻¹ a_z0) into row r; returns
    (z, w, basis, pivots).

    The basis inverse is kept explicitly (Fortran order) and updated in place by BLAS:
    one ``dgemv`` for the entering column and one ``dger`` rank-1 update per pivot.
    Variables: 0..n-1 = w, n..2n-1 = z, 2n = z0.
    """
    n = len(c)
    z0_var = 2 * n
    AF = np.asfortranarray(A)
    xscale = float(np.max(np.abs(c)))
    eps = 1e-11 * xscale  # rows whose ratio residual x_i - θ d_i is below eps are tied
    slack = 1e-7 * xscale
    entering = z0_var
    z0row = r
    pivots = 0
    while True:
        # pivot on (r, entering), d = B⁻¹ a_entering; with d_r -> d_r - 1 both updates are
        # rank-1: B⁻¹ -= (d - e_r) (B⁻¹_r / d_r),  x -= (d - e_r) (x_r / d_r)
        dr = d[r]
        pr = Binv[r] / dr
        xr = x[r] / dr
        d[r] -= 1.0
        _dger(-1.0, d, pr, a=Binv, overwrite_a=1)
        x -= d * xr
        leaving = int(basic[r])
        basic[r] = entering
        if entering == z0_var:
            z0row = r
        pivots += 1
        if leaving == z0_var:
            got = _finish(A, c, basic, x, tol)
            if got is None:
                raise _RunFailed(f"final basis infeasible after {pivots} pivots", pivots)
            return (*got, pivots)
        if pivots > cap:
            raise _RunFailed(f"pivot cap {cap} reached", pivots)
        entering = leaving + n if leaving < n else leaving - n
        if entering < n:
            d = Binv[:, entering].copy()
        else:
            d = _dgemv(-1.0, Binv, AF[:, entering - n])
        dtol = pivot_tol * max(d.max(), 1.0)
        cand = np.flatnonzero(d > dtol)
        if cand.size == 0:
            raise _RunFailed(f"ray termination after {pivots} pivots", pivots)
        xc = x[cand]
        dc = d[cand]
        ratios = xc / dc
        j = int(ratios.argmin())
        theta = ratios[j]
        # z0 leaves if it is (nearly) tied for the minimum: on degenerate problems the exact
        # tie is smeared by round-off; `_finish` checks the answer before it is accepted.
        dz = d[z0row]
        if dz > dtol and x[z0row] - theta * dz <= slack:
            trial = basic.copy()
            trial[z0row] = entering
            got = _finish(A, c, trial, None, tol)
            if got is not None:
                return (*got, pivots + 1)
        tied = (xc - theta * dc) <= eps
        if np.count_nonzero(tied) > 1:
            ties = cand[tied]
            if basic[z0row] == z0_var and z0row in ties:
                r = z0row
            else:
                r = _lexico(Binv, d, ties)
        else:
            r = int(cand[j])


def _lemke_run_compiled(A, c, basic, Binv, x, d, r, cap, tol, pivot_tol):
    """`_lemke_run_numpy` by the compiled kernel (backends/pinocchio/lemke_kernel.pyx): the same
    pivots, operation for operation (same BLAS calls, same tie and lexicographic rules);
    the terminal checks are `_finish`'s, compiled but for its rare tableau fallback."""
    status, got, pivots = _lemke_kernel.lemke_run(
        np.asfortranarray(A), c, basic, Binv, x, d, r, cap, tol, pivot_tol, A, _finish
    )
    if status == _lemke_kernel.SOLVED:
        return (*got, pivots)
    if status == _lemke_kernel.INFEASIBLE:
        raise _RunFailed(f"final basis infeasible after {pivots} pivots", pivots)
    if status == _lemke_kernel.CAP:
        raise _RunFailed(f"pivot cap {cap} reached", pivots)
    raise _RunFailed(f"ray termination after {pivots} pivots", pivots)


# The pivoting loop, the principal solve and the cold start, chosen here and only here: the
# compiled kernel when it was built (pip install compiles it; see setup.py), else numpy
# (`_lemke_kernel` is None). Both give the same pivots and the same answers, bit for bit.
if _lemke_kernel is None:
    _lemke_run, _try_basis, _cold_start = _lemke_run_numpy, _try_basis_numpy, _cold_start_numpy
else:
    _lemke_run = _lemke_run_compiled
    _try_basis, _cold_start = _lemke_kernel.try_basis, _lemke_kernel.cold_start
PIVOTING = "numpy" if _lemke_kernel is None else "compiled"


def _finish(A, c, basic, x, tol):
    """Polished (z, w, basis) of a terminal basis, or None if infeasible."""
    n = len(c)
    basis = np.zeros(n, bool)
    zb = (basic >= n) & (basic < 2 * n)
    basis[basic[zb] - n] = True
    got = _try_basis(A, c, basis, tol)
    if got is not None:
        return got[0], got[1], basis
    if x is None:
        return None
    # the principal solve failed the check: try the tableau values themselves
    z = np.zeros(n)
    z[basic[zb] - n] = x[zb]
    w = A @ z + c
    sz = float(np.abs(z).max())
    sw = float(np.abs(c).max()) + float(np.abs(A).max()) * sz
    if not (z.min() >= -tol * sz and w.min() >= -tol * sw):
        return None
    np.maximum(z, 0.0, out=z)
    return z, A @ z + c, basis


def _lexico(Binv: np.ndarray, d: np.ndarray, rows: np.ndarray) -> int:
    """Lexicographic minimum of the rows of B⁻¹ / d among tied ``rows``.

    Entries are compared on a grid of 1e-12 of their largest magnitude (round-off below it
    counts as a tie); the comparison itself is Python's lexicographic list order (a few
    rows of n numbers: cheaper than any column-by-column numpy loop).
    """
    R = Binv[rows] / d[rows, None]
    Q = np.round(R * (1e12 / max(1.0, float(np.abs(R).max())))).tolist()
    return int(rows[min(range(len(Q)), key=Q.__getitem__)])


# ---------------------------------------------------------------------- contact formulation
def friction_directions(n_edges: int) -> np.ndarray:
    """Unit edge directions of the friction pyramid in the tangent plane, shape (2, m),
    at angles 2πj/m (j = 0 along +x)."""
    a = 2.0 * np.pi * np.arange(n_edges) / n_edges
    D = np.vstack([np.cos(a), np.sin(a)])
    D[np.abs(D) < 1e-15] = 0.0
    return D


@dataclass(frozen=True)
class ContactProblem:
    """One step's contact problem, rows ``(x, y, z)`` per contact (normal z last).

    ``G``: Delassus matrix (3k × 3k); ``g``: free contact velocity plus bias (3k);
    ``mu``: friction coefficient per contact (k); ``R``: compliance per row (3k, zeros on
    rigid ground).
    """

    G: np.ndarray
    g: np.ndarray
    mu: np.ndarray
    R: np.ndarray

    @property
    def k(self) -> int:
        return len(self.mu)


def pyramid_lcp(p: ContactProblem, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The LCP ``(A, c)`` in ``z = [λ_n, β, γ]`` of `ContactProblem` ``p`` on the pyramid
    with edges ``D`` (2 × m); β is contact-major and ``λ_t[i] = D @ β[i]``.

    With T mapping a contact velocity σ (3k) to ``[σ_n; Dᵀ σ_t]``, the upper-left block of A
    is ``T (G + R) Tᵀ`` and the rest (E, μ, −Eᵀ) is a constant template.
    """
    T, template = _structure(p.k, D, p.mu)
    K = T.shape[0]
    A = template.copy()
    GR = p.G + np.diag(p.R) if p.R.any() else p.G
    A[:K, :K] = T @ GR @ T.T
    c = np.zeros(template.shape[0])
    c[:K] = T @ p.g
    return A, c


_STRUCT: dict[tuple[int, bytes, bytes], tuple[np.ndarray, np.ndarray]] = {}


def _structure(k: int, D: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """T ((k + km) × 3k: σ -> [σ_n; Dᵀ σ_t]) and the LCP matrix template holding
    E (km × k, ones on each contact's β rows), diag(μ) and −Eᵀ, cached per problem shape."""
    key = (k, D.tobytes(), mu.tobytes())
    got = _STRUCT.get(key)
    if got is None:
        m = D.shape[1]
        nb = k * m
        T = np.zeros((k + nb, 3 * k))
        T[np.arange(k), 3 * np.arange(k) + 2] = 1.0
        for i in range(k):
            T[k + m * i : k + m * (i + 1), 3 * i : 3 * i + 2] = D.T
        E = np.kron(np.eye(k), np.ones((m, 1)))
        N = k + nb + k
        A = np.zeros((N, N))
        A[k : k + nb, k + nb :] = E
        A[k + nb :, :k] = np.diag(mu)
        A[k + nb :, k : k + nb] = -E.T
        T.setflags(write=False)
        A.setflags(write=False)
        if len(_STRUCT) > 256:
            _STRUCT.clear()
        got = _STRUCT[key] = (T, A)
    return got


def sliding_flags(p: ContactProblem, impulses: np.ndarray) -> np.ndarray:
    """Contacts that carry load and slide: a tangential σ (velocity, with the compliance and
    bias terms) above 1e-7 of the problem's velocity scale. Decided on σ, not on the impulse
    reaching the cone's edge: redundant corners of one sole can carry internal friction on
    the edge while the sole sticks."""
    sigma = (p.G @ impulses.ravel() + p.R * impulses.ravel() + p.g).reshape(-1, 3)
    scale = max(float(np.abs(p.g).max()), 1e-12)
    return (impulses[:, 2] > 0) & (np.hypot(sigma[:, 0], sigma[:, 1]) > 1e-7 * scale)


@dataclass(frozen=True)
class PyramidSolution:
    """Impulses per contact (k × 3, world x, y, z), sliding flags, and Lemke's basis in
    per-contact layout (k × (m + 2): λ_n, β_1..β_m, γ) for warm starts."""

    impulses: np.ndarray
    sliding: np.ndarray
    basis: np.ndarray
    pivots: int
    warm: bool
    lcp: tuple[np.ndarray, np.ndarray]
    z: np.ndarray


def solve_pyramid(
    p: ContactProblem,
    D: np.ndarray,
    *,
    basis_guess: np.ndarray | None = None,
    tol: float = 1e-9,
    max_pivots: int | None = None,
) -> PyramidSolution:
    """Solve the contact problem on the friction pyramid by `lemke`.

    ``basis_guess``: per-contact basis (k × (m + 2)) from a previous solution, or None.
    """
    k, m = p.k, D.shape[-1]
    A, c = pyramid_lcp(p, D)
    guess = None
    if basis_guess is not None:
        guess = _to_lcp_layout(np.asarray(basis_guess, bool), k, m)
    res = lemke(A, c, basis_guess=guess, tol=tol, max_pivots=max_pivots)
    beta = res.z[k : k + k * m].reshape(k, m)
    lam_t = beta @ D.T if D.ndim == 2 else (D @ beta[:, :, None])[:, :, 0]
    imp = np.column_stack([lam_t, res.z[:k]])
    # γ is the sliding speed (in the pyramid's metric): positive exactly when sliding
    sliding = (imp[:, 2] > 0) & (res.z[k + k * m :] > 1e-7 * max(float(np.abs(c).max()), 1e-12))
    return PyramidSolution(
        imp, sliding, _to_contact_layout(res.basis, k, m), res.pivots, res.warm, (A, c), res.z
    )


_LAYOUT: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def _layout(k: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Index maps between the per-contact layout (k × (m + 2), row-major) and the LCP's
    [λ_n, β, γ] order, both ways."""
    got = _LAYOUT.get((k, m))
    if got is None:
        base = np.arange(k) * (m + 2)
        to_lcp = np.concatenate([base, (base[:, None] + 1 + np.arange(m)).ravel(), base + m + 1])
        got = _LAYOUT[(k, m)] = (to_lcp, np.argsort(to_lcp))
    return got


def _to_lcp_layout(b: np.ndarray, k: int, m: int) -> np.ndarray:
    return b.ravel()[_layout(k, m)[0]]


def _to_contact_layout(b: np.ndarray, k: int, m: int) -> np.ndarray:
    return b[_layout(k, m)[1]].reshape(k, m + 2)
