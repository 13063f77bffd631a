"""The gait program evaluated for a batch of iterates (what the forward-difference Jacobian
asks) gives, row for row, the numbers of separate evaluations: to the last bit, so that the
designed gait does not depend on how the Jacobian was batched."""

from __future__ import annotations

import numpy as np
import pytest

from stridelab.analysis.gait.params import GaitParams
from stridelab.analysis.gait.problem import GaitProblem
from stridelab.analysis.gait.solver import FD_STEP, CachedProgram
from stridelab.analysis.gait.start import shapes, starting_point
from stridelab.controllers.reference_gait import ReferenceGait

SCALE = np.concatenate([np.full(14, 0.5), np.full(14, 1.0), np.full(42, 0.5)])


@pytest.fixture(scope="module")
def problem():
    g = ReferenceGait.load()
    return GaitProblem(GaitParams(**g.params), g.robot, cost_scale=1e3), g


def test_a_batch_evaluates_each_row_as_alone(problem):
    pr, g = problem
    # the shipped optimum and two of the design's starting points (far from it)
    X = np.array(
        [g.variables] + [starting_point(pr.chain, pr.params, s) for s in shapes(4, 0)[1:3]]
    )
    for x, e in zip(X, pr.evaluate_many(X), strict=True):
        one = pr.evaluate(x)
        assert (e.f, e.cost, e.violation) == (one.f, one.cost, one.violation)
        np.testing.assert_array_equal(e.eq, one.eq)
        np.testing.assert_array_equal(e.ineq, one.ineq)


def test_jacobian_is_the_one_at_a_time_forward_difference(problem):
    pr, g = problem
    z = np.asarray(g.variables) / SCALE
    gf, Je, Ji = CachedProgram(pr, SCALE, derivatives="forward").jacobian(z)
    e0 = pr.evaluate(z * SCALE)
    for i in (0, 13, 14, 27, 28, 69):  # q_f (through the impact map), q̇_f T, via-points
        zi = z.copy()
        zi[i] += FD_STEP
        e = pr.evaluate(zi * SCALE)
        assert gf[i] == (e.f - e0.f) / FD_STEP
        np.testing.assert_array_equal(Je[:, i], (e.eq - e0.eq) / FD_STEP)
        np.testing.assert_array_equal(Ji[:, i], (e.ineq - e0.ineq) / FD_STEP)
