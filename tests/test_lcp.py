"""Lemke's method and the friction-pyramid contact LCP (backends/lcp.py), and the agreement
of Lemke with Pinocchio's cone solvers (backends/pinocchio/cone.py) on sticking contact."""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stridelab.backends.pinocchio.cone import PinConeSolver, pgs_relaxation
from stridelab.backends.pinocchio.lcp import (
    ContactProblem,
    friction_directions,
    lcp_residuals,
    lemke,
    pyramid_lcp,
    solve_pyramid,
)
from stridelab.core.errors import SolverFailure

# Lemke's answer is polished by an LU solve of the final principal system; its residuals are
# round-off times the condition number of that system. Contact LCPs here have conditions up
# to ~1e6 (light feet against a heavy body), so 1e-8 relative to the problem's scale holds
# with margin while a wrong pivot shows up at O(1).
REL_TOL = 1e-8


def _skew(r: np.ndarray) -> np.ndarray:
    return np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])


def _problem(
    rng: np.random.Generator, k: int, nv: int, redundant: bool, mu: float, soft: bool
) -> tuple[ContactProblem, np.ndarray, np.ndarray]:
    """A physical contact problem: a floating base (first 6 velocities: linear, angular
    twist) with ``k`` points on the ground plane below it (normal +z), the rest articulated.
    ``redundant``: the points do not see the joints (a rigid sole: 4 coplanar corners make
    the normal rows rank 3). Returns the problem, J and M⁻¹."""
    r = np.column_stack(
        [rng.uniform(-0.15, 0.15, k), rng.uniform(-0.15, 0.15, k), np.full(k, -0.8)]
    )
    J = np.zeros((3 * k, nv))
    for i in range(k):
        J[3 * i : 3 * i + 3, :3] = np.eye(3)
        J[3 * i : 3 * i + 3, 3:6] = -_skew(r[i])
        if not redundant:
            J[3 * i : 3 * i + 3, 6:] = rng.normal(0, 0.5, (3, nv - 6))
    B = rng.normal(size=(nv, nv))
    M = B @ B.T / nv + np.diag(rng.uniform(0.05, 2.0, nv))
    M[:3, :3] += 20.0 * np.eye(3)  # the base carries most of the mass
    Minv = np.linalg.inv(M)
    G = J @ Minv @ J.T
    G = 0.5 * (G + G.T)
    g = J @ rng.normal(0, 0.3, nv)
    # normal bias: touching (0), a gap closing within the step (> 0), or a penetration
    # correction (< 0), as the backend builds them
    kind = rng.integers(0, 3, k)
    g[2::3] += np.where(
        kind == 1, rng.uniform(0, 0.2, k), np.where(kind == 2, -rng.uniform(0, 0.05, k), 0.0)
    )
    R = np.zeros(3 * k)
    if soft:
        R[:] = rng.uniform(0.5, 5.0) * np.trace(G) / (3 * k)
        g += rng.normal(0, 0.05, 3 * k)
    return ContactProblem(G, g, np.full(k, mu), R), J, Minv


contact_cases = st.tuples(
    st.integers(1, 8),  # contacts
    st.integers(8, 20),  # velocity dimension
    st.booleans(),  # redundant (rigid sole)
    st.floats(0.0, 1.5),  # friction
    st.sampled_from([3, 4, 6, 8]),  # pyramid edges
    st.booleans(),  # soft (compliance on the diagonal)
    st.integers(0, 2**32 - 1),  # seed
)


def _check_pyramid_solution(p: ContactProblem, D: np.ndarray, sol) -> None:
    A, c = sol.lcp
    z = sol.z
    res = lcp_residuals(A, c, z)
    sz = max(float(np.abs(z).max()), 1e-300)
    sw = float(np.abs(c).max()) + float(np.abs(A).max()) * sz
    assert res["z_neg"] == 0.0  # negative parts are clipped: z ≥ 0 exactly
    assert res["w_neg"] <= REL_TOL * sw, res
    assert res["comp"] <= REL_TOL * sz * sw, res
    lam = sol.impulses
    k = p.k
    # the pyramid: Σβ ≤ μ λ_n (the γ rows of w), hence |λ_t| ≤ μ λ_n (inscribed in the cone)
    beta = z[k : k + k * D.shape[1]].reshape(k, -1)
    assert np.all(beta.sum(axis=1) <= p.mu * lam[:, 2] + REL_TOL * sz)
    assert np.all(np.hypot(lam[:, 0], lam[:, 1]) <= p.mu * lam[:, 2] + REL_TOL * sz)
    # the normal velocity (shifted by the bias and compliance) is not negative
    sigma = (p.G + np.diag(p.R)) @ lam.ravel() + p.g
    assert np.all(sigma[2::3] >= -REL_TOL * sw)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(contact_cases)
def test_lemke_solves_contact_problems(case):
    k, nv, redundant, mu, m, soft, seed = case
    p, _, _ = _problem(np.random.default_rng(seed), k, nv, redundant, mu, soft)
    D = friction_directions(m)
    sol = solve_pyramid(p, D)
    _check_pyramid_solution(p, D, sol)


@settings(max_examples=40, deadline=None)
@given(contact_cases)
def test_warm_start_reuses_basis(case):
    """The basis of a solution solves the same problem again with no pivot."""
    k, nv, redundant, mu, m, soft, seed = case
    p, _, _ = _problem(np.random.default_rng(seed), k, nv, redundant, mu, soft)
    D = friction_directions(m)
    cold = solve_pyramid(p, D)
    warm = solve_pyramid(p, D, basis_guess=cold.basis)
    _check_pyramid_solution(p, D, warm)
    assert warm.pivots == 0
    # the same basis polished by the same principal solve (up to Lemke's tableau fallback)
    np.testing.assert_allclose(warm.z, cold.z, atol=REL_TOL * max(np.abs(cold.z).max(), 1e-300))


@settings(max_examples=40, deadline=None)
@given(contact_cases, st.floats(0.001, 0.05))
def test_warm_lemke_from_a_neighbouring_basis(case, perturbation):
    """Started from the basis of a nearby problem (the previous step's), Lemke pivots only
    the part of the basis that changed and still solves the LCP."""
    k, nv, redundant, mu, m, soft, seed = case
    rng = np.random.default_rng(seed)
    p, _, _ = _problem(rng, k, nv, redundant, mu, soft)
    D = friction_directions(m)
    basis = solve_pyramid(p, D).basis
    q = ContactProblem(p.G, p.g + rng.normal(0, perturbation, p.g.shape), p.mu, p.R)
    warm = solve_pyramid(q, D, basis_guess=basis)
    _check_pyramid_solution(q, D, warm)


def _brute_force(A: np.ndarray, c: np.ndarray) -> np.ndarray:
    n = len(c)
    for bits in itertools.product([False, True], repeat=n):
        S = np.flatnonzero(bits)
        z = np.zeros(n)
        if S.size:
            z[S] = np.linalg.solve(A[np.ix_(S, S)], -c[S])
        w = A @ z + c
        if z.min() >= -1e-12 and w.min() >= -1e-12:
            return z
    raise AssertionError("no solution")


@settings(max_examples=80, deadline=None)
@given(st.integers(1, 6), st.integers(0, 2**32 - 1))
def test_lemke_matches_enumeration_on_p_matrices(n, seed):
    """A P-matrix LCP has one solution; Lemke must find the one enumeration finds."""
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(n, n))
    S = rng.normal(size=(n, n))
    A = B @ B.T + 0.1 * np.eye(n) + (S - S.T)  # positive definite (non-symmetric): P-matrix
    c = rng.normal(size=n)
    z = lemke(A, c).z
    # both are exact solutions of a linear system of size <= 6 with condition <= ~1e4
    np.testing.assert_allclose(z, _brute_force(A, c), atol=1e-9)


def test_degenerate_resting_sole():
    """A rigid sole resting flat: four coplanar corners (normal rows of rank 3), equal
    normal velocities (every ratio ties), zero tangential velocity (every friction row is
    degenerate). Lemke's lexicographic rule must still terminate with the weight carried."""
    rng = np.random.default_rng(7)
    a, b = 0.1035, 0.04
    corners = np.array([[a, b, -0.8], [a, -b, -0.8], [-a, -b, -0.8], [-a, b, -0.8]])
    nv = 6
    J = np.zeros((12, nv))
    for i, r in enumerate(corners):
        J[3 * i : 3 * i + 3, :3] = np.eye(3)
        J[3 * i : 3 * i + 3, 3:6] = -_skew(r)
    m = 27.8
    inertia = np.diag([2.0, 2.0, 0.5])
    M = np.zeros((6, 6))
    M[:3, :3] = m * np.eye(3)
    M[3:, 3:] = inertia
    Minv = np.linalg.inv(M)
    dt = 1e-3
    v_free = np.zeros(nv)
    v_free[2] = -9.81 * dt
    G = J @ Minv @ J.T
    p = ContactProblem(0.5 * (G + G.T), J @ v_free, np.full(4, 0.7), np.zeros(12))
    for m_edges in (4, 8):
        D = friction_directions(m_edges)
        sol = solve_pyramid(p, D)
        _check_pyramid_solution(p, D, sol)
        # the body stops: the generalised impulse is exactly the weight over the step
        # (an LU solve on a 12-variable system: round-off)
        v_plus = v_free + Minv @ J.T @ sol.impulses.ravel()
        np.testing.assert_allclose(v_plus, 0.0, atol=1e-12)
        assert sol.impulses[:, 2].sum() == pytest.approx(m * 9.81 * dt, rel=1e-12)
    del rng


def test_failure_carries_the_lcp():
    """w = −z − 1 ≥ 0 has no solution with z ≥ 0: Lemke ends on a ray and the error carries
    the LCP to replay it."""
    A = np.array([[-1.0, 0.0], [0.0, 1.0]])
    c = np.array([-1.0, -1.0])
    with pytest.raises(SolverFailure) as info:
        lemke(A, c)
    np.testing.assert_array_equal(info.value.problem["M"], A)
    np.testing.assert_array_equal(info.value.problem["q"], c)
    with pytest.raises(SolverFailure) as info:
        lemke(np.array([[np.nan]]), np.array([-1.0]))
    assert "M" in info.value.problem and "q" in info.value.problem


def test_trivial_and_pivot_cap():
    A = np.eye(3)
    z = lemke(A, np.array([1.0, 0.0, 2.0]))
    assert z.pivots == 0 and np.all(z.z == 0)
    p, _, _ = _problem(np.random.default_rng(3), 8, 20, False, 0.7, False)
    A, c = pyramid_lcp(p, friction_directions(4))
    with pytest.raises(SolverFailure) as info:
        lemke(A, c, max_pivots=2)
    assert info.value.problem["M"].shape == A.shape


# ---------------------------------------------------------------------- Lemke vs the cone
def _standing_problem():
    """The contact problem of the standing robot's first step (8 sole corners, rigid)."""
    from stridelab.backends.pinocchio.contact import SoleCorners
    from stridelab.core.models import FloatingModel
    from stridelab.core.robot import RobotParams
    from stridelab.core.state import RobotState

    fm = FloatingModel(RobotParams())
    m, d = fm.model, fm.model.createData()
    q, v = fm.to_pinocchio(RobotState.standing(fm.robot))
    pin.computeAllTerms(m, d, q, v)
    pin.updateFramePlacements(m, d)
    pin.cholesky.decompose(m, d)
    Minv = pin.cholesky.computeMinv(m, d)
    dt = 1e-3
    v_free = v + dt * Minv @ (-d.nle)
    _, Jc, _ = SoleCorners(fm).evaluate(d)
    J = Jc.reshape(24, m.nv)
    G = J @ Minv @ J.T
    joints = [m.frames[fm.foot_frame[s]].parentJoint for s in ("right", "left")]
    return (
        ContactProblem(0.5 * (G + G.T), J @ v_free, np.full(8, 0.7), np.zeros(24)),
        J,
        Minv,
        v_free,
        m,
        [j for j in joints for _ in range(4)],
    )


@pytest.mark.parametrize("kind", ["pgs", "admm"])
def test_lemke_and_cone_agree_on_resting_feet(kind):
    """Standing still, every corner sticks: the pyramid and the exact cone give the same
    step. Per-corner impulses are not unique (four coplanar corners per sole), but the
    generalised impulse Jᵀλ and the post-step velocity are."""
    p, J, Minv, v_free, model, joints = _standing_problem()
    lem = solve_pyramid(p, friction_directions(4))
    cone = PinConeSolver(model, kind, joints, 0.7, 1e-12, 5000).solve(p, np.arange(8), None)
    gi_l = J.T @ lem.impulses.ravel()
    gi_c = J.T @ cone.impulses.ravel()
    # the cone solvers stop at 1e-12 absolute on O(1e-2) impulses and velocities; the
    # generalised impulse (O(0.3) N s on the base) agrees to 1e-8 of its size
    np.testing.assert_allclose(gi_c, gi_l, atol=1e-8 * np.abs(gi_l).max())
    for lam in (lem.impulses, cone.impulses):
        v_plus = v_free + Minv @ J.T @ lam.ravel()
        np.testing.assert_allclose(J @ v_plus, 0.0, atol=1e-8)  # corners stopped (m/s)
    assert not lem.sliding.any() and not cone.sliding.any()


def test_pgs_relaxation_keeps_pinocchio_pgs_convergent():
    """Pinocchio 4.1's PGS steps both tangents of a point by ω / min(G_xx, G_yy); a sole
    corner's block is anisotropic, and ω = 1 stalls (documented in backends/pinocchio/cone.py)."""
    p, J, Minv, v_free, model, joints = _standing_problem()
    assert pgs_relaxation(p.G) < 1.0
    sol = PinConeSolver(model, "pgs", joints, 0.7, 1e-10, 5000).solve(p, np.arange(8), None)
    assert sol.converged
    from stridelab.core.robot import RobotParams

    # the weight over one step, to the solver's 1e-10 tolerance on O(1e-2) impulses
    weight_impulse = RobotParams().total_mass * 9.81 * 1e-3
    assert sol.impulses[:, 2].sum() == pytest.approx(weight_impulse, rel=1e-6)


@pytest.mark.parametrize("edges", [4, 8, 16])
@pytest.mark.parametrize("heading", [0.0, np.pi / 8, np.pi / 4, 2.0])
def test_pyramid_is_inscribed_in_the_cone(heading, edges):
    """A point mass sliding fast on the plane: the friction of the m-edge pyramid is never
    above Coulomb's μ f_n and never below cos(π/m) μ f_n (the pyramid is inscribed, exact
    along its edges), and it dissipates: it never points along the motion."""
    m, mu, dt = 2.0, 0.5, 1e-3
    v_free = np.array([np.cos(heading), np.sin(heading), -9.81 * dt])
    p = ContactProblem(np.eye(3) / m, v_free, np.array([mu]), np.zeros(3))
    lam = solve_pyramid(p, friction_directions(edges)).impulses[0]
    fn = m * 9.81 * dt
    assert lam[2] == pytest.approx(fn, rel=1e-12)  # the vertical motion stops
    ratio = np.hypot(*lam[:2]) / (mu * fn)
    # LU round-off on a 1-contact LCP
    assert np.cos(np.pi / edges) - 1e-12 <= ratio <= 1.0 + 1e-12
    if heading == 0.0:
        np.testing.assert_allclose(lam[:2], [-mu * fn, 0.0], atol=1e-15)
    assert lam[:2] @ v_free[:2] < 0.0
