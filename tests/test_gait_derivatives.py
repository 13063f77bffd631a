"""The gait program's exact Jacobians (`GaitProblem.jacobian`, `impact_map_derivative`) against
finite differences of the program itself.

An exact derivative J and a difference quotient differ by the quotient's truncation and
rounding errors, and those have known forms: a forward difference with step h is
J + (h/2) f'' + O(h²) + O(noise/h), a central one J + O(h²) + O(noise/h). The tests check
those forms rather than one loose tolerance: a wrong derivative would leave a residual that
does not shrink with h.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.analysis.gait.impact import impact_map_derivative, impact_map_paper
from stridelab.analysis.gait.params import GaitParams
from stridelab.analysis.gait.problem import N_VAR, GaitProblem
from stridelab.analysis.gait.solver import FD_STEP, X_SCALE, CachedProgram
from stridelab.analysis.gait.start import shapes, starting_point
from stridelab.controllers.reference_gait import ReferenceGait


@pytest.fixture(scope="module")
def problem():
    g = ReferenceGait.load()
    return GaitProblem(GaitParams(**g.params), g.robot, cost_scale=1e3), g


def _values(e) -> np.ndarray:
    return np.concatenate([[e.f], e.eq, e.ineq])


def _stacked(J) -> np.ndarray:
    gf, Je, Ji = J
    return np.vstack([gf[None], Je, Ji])


def _central(pr: GaitProblem, x: np.ndarray, h: float) -> np.ndarray:
    """Central differences in x of [f, eq, ineq], (1 + 6 + m, 70)."""
    X = np.concatenate([x + h * np.eye(N_VAR), x - h * np.eye(N_VAR)])
    ev = pr.evaluate_many(X)
    return np.array([_values(ev[i]) - _values(ev[N_VAR + i]) for i in range(N_VAR)]).T / (2 * h)


@pytest.mark.parametrize("where", ["shipped optimum", "start 1"])
def test_exact_jacobian_is_the_forward_difference_minus_its_truncation(problem, where):
    """The existing forward-difference Jacobian (step FD_STEP in the scaled variables) is the
    exact one plus its truncation error (h/2) f'' (f'' from a second difference with step
    1e-4): what is left is below 2e-5, where the raw difference reaches 1e-3 (entries up
    to ~700). The 2e-5 is 10x the residual measured (2.2e-6, the impact map's rows): rounding
    noise of the program (~1e-12, the impact map solves two ill-conditioned systems) divided
    by the step 1e-6."""
    pr, g = problem
    x = (
        g.variables
        if where == "shipped optimum"
        else starting_point(pr.chain, pr.params, shapes(4, 0)[1])
    )
    z = x / X_SCALE
    fwd = _stacked(CachedProgram(pr, X_SCALE, derivatives="forward").jacobian(z))
    exact = _stacked(CachedProgram(pr, X_SCALE, derivatives="exact").jacobian(z))
    H = 1e-4
    Z = np.concatenate([z + H * np.eye(N_VAR), z - H * np.eye(N_VAR)])
    ev = pr.evaluate_many(Z * X_SCALE)
    f0 = _values(pr.evaluate(x))
    d2 = np.array([_values(ev[i]) - 2 * f0 + _values(ev[N_VAR + i]) for i in range(N_VAR)]).T
    d2 /= H * H
    assert np.abs(fwd - exact).max() > 1e-4  # the truncation is really there ...
    np.testing.assert_allclose(fwd - FD_STEP / 2 * d2, exact, rtol=0, atol=2e-5)  # ... and only it


@settings(max_examples=5, deadline=None, derandomize=True)
@given(
    start=st.integers(0, 3),
    seed=st.integers(0, 2**31 - 1),
    size=st.floats(0.0, 0.05),
)
def test_exact_jacobian_matches_extrapolated_central_differences_anywhere(
    problem, start, seed, size
):
    """At a start (perturbed by up to 0.05 rad), the exact Jacobian agrees with Richardson-
    extrapolated central differences (4 D(h/2) - D(h)) / 3, h = 1e-4: truncation O(h^4),
    ~1e-12 relative; rounding noise / h, ~4e-8 on the impact map's rows; tolerance 1e-7
    (measured: at most 3.9e-8 over 150 random examples, on entries up to ~700). (Plain central
    differences of step 1e-5 are off by h^2 f'''/6: up to 8e-6 on the ZMP rows, whose third
    derivative is large.) The landing orientation's rows (log3 of the swing sole's rotation, /
    0.01) also carry Pinocchio's own inconsistency between ``Jlog3`` and the derivative of its
    ``log3``: up to 3e-9 relative at rotation angles of 1.5e-4 to 2e-4 rad (one of its small-
    angle branches; measured on 400 random rotations from 1e-6 to 0.1 rad, below 1e-13 outside
    that band), so there the tolerance adds 5e-9 of the row's largest entry (hypothesis found a
    start at 1.5e-4 rad: 2.0e-7 on entries of 100). Entries whose function has a kink of
    max/clip within the step (the two central differences disagree beyond their O(h^2)
    truncation; the exact Jacobian takes the branch in use) are left out, and must be under 0.1 %
    of the Jacobian: at the shipped optimum, where there are none within 1e-3,
    `test_exact_jacobian_errors_of_central_differences_fall_as_h_squared` checks all."""
    pr, _ = problem
    x = starting_point(pr.chain, pr.params, shapes(4, 0)[start])
    x = x + size * np.random.default_rng(seed).uniform(-1.0, 1.0, N_VAR)
    x = np.clip(x, *pr.bounds)
    exact = _stacked(pr.jacobian(x))
    c1, c2 = _central(pr, x, 1e-4), _central(pr, x, 5e-5)
    richardson = (4.0 * c2 - c1) / 3.0
    # a max/clip kink within the step: the two differences disagree at O(1) there, where
    # smooth entries agree to their O(h^2) truncation (below 1e-5 of the entry)
    kink = np.abs(c1 - c2) > 1e-6 + 1e-5 * np.abs(c2)
    assert kink.mean() < 1e-3  # a few constraints' samples (measured: at most 4 of 150570)
    exact[kink] = richardson[kink] = 0.0
    rot = slice(4, 7)  # rows [f, eq[0:3] (position), eq[3:6] (log3 of the rotation), ineq]
    # Jlog3's error (3e-9 on entries of ~1) reaches a row through the sole's whole Jacobian:
    # it is relative to the row's largest entries, not to each entry
    for r in range(rot.start, rot.stop):
        tol = 1e-7 + 5e-9 * np.abs(richardson[r]).max()
        np.testing.assert_allclose(exact[r], richardson[r], rtol=0, atol=tol)
    exact[rot] = richardson[rot] = 0.0
    np.testing.assert_allclose(exact, richardson, rtol=0, atol=1e-7)


def test_exact_jacobian_errors_of_central_differences_fall_as_h_squared(problem):
    """Central differences' distance to the exact Jacobian falls ~100x when the step falls
    10x (1e-3 -> 1e-4): second-order truncation, nothing left over (a wrong derivative
    would leave a floor; the shipped optimum has no kink of max/clip within 1e-3)."""
    pr, g = problem
    x = g.variables
    exact = _stacked(pr.jacobian(x))
    e3 = np.abs(_central(pr, x, 1e-3) - exact).max()
    e4 = np.abs(_central(pr, x, 1e-4) - exact).max()
    assert e3 / e4 > 50.0, (e3, e4)


def test_impact_map_derivative_is_second_order_consistent(problem):
    """`impact_map_derivative` against central differences of `impact_map_paper` at the
    shipped q_f: the error falls ~100x per 10x smaller step (1e-3: 9e-5, 1e-4: 9e-7 on
    entries up to 13), i.e. the difference quotient converges to it."""
    pr, g = problem
    q = np.asarray(g.variables[:14])
    D = impact_map_derivative(pr.chain, q)
    for name in ("joint", "relabel", "root", "impulse"):
        errs = []
        for h in (1e-3, 1e-4):
            fd = np.stack(
                [
                    getattr(impact_map_paper(pr.chain, q + h * e), name)
                    - getattr(impact_map_paper(pr.chain, q - h * e), name)
                    for e in np.eye(14)
                ],
                axis=-1,
            ) / (2 * h)
            errs.append(np.abs(fd - getattr(D, name)).max())
        assert errs[0] / errs[1] > 50.0 and errs[1] < 1e-5, (name, errs)


def test_unknown_derivatives_name_the_options(problem):
    """A bad ``derivatives`` is one line naming the valid ones."""
    from stridelab.core.errors import InvalidInput

    with pytest.raises(InvalidInput, match="valid exact, forward"):
        CachedProgram(problem[0], X_SCALE, derivatives="complex")


def test_design_rejects_unknown_derivatives():
    """`design` checks ``derivatives`` before any work, one line naming the valid ones."""
    from stridelab.analysis.gait.design import design
    from stridelab.core.errors import InvalidInput

    with pytest.raises(InvalidInput, match="valid exact, forward"):
        design(derivatives="central")
