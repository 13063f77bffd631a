"""The flat-foot impact map (eq. 7)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.core.impact import impact_map
from stridelab.core.robot import RobotParams
from stridelab.core.stance import E_MATRIX, StanceChain, StanceCoordinates

ROBOT = RobotParams()
CHAIN = StanceChain(ROBOT)
FLOAT = CHAIN.floating


def _pre_impact(draw_q, draw_dq):
    """A right-stance state with the swing (left) sole somewhere, any joint velocities."""
    c = StanceCoordinates("right", draw_q, draw_dq, pin.SE3.Identity(), np.zeros(6))
    return CHAIN.to_state(c)


postures = st.lists(st.floats(-0.3, 0.3), min_size=14, max_size=14).map(np.array)
rates = st.lists(st.floats(-2, 2), min_size=14, max_size=14).map(np.array)


@settings(max_examples=40, deadline=None)
@given(postures, rates)
def test_impact_stops_new_sole_and_conserves_admissible_momentum(q, dq):
    pre = _pre_impact(q, dq)
    res = impact_map(FLOAT, pre, "left")
    # the new stance sole stops: 6D velocity zero (KKT solved to round-off of a 26x26 system)
    np.testing.assert_allclose(FLOAT.sole_twist(res.state, "left"), 0.0, atol=1e-10)
    # positions do not change
    np.testing.assert_array_equal(res.state.q, pre.q)
    np.testing.assert_array_equal(res.state.base_pos, pre.base_pos)
    # generalised momentum along every velocity the constraint admits is conserved:
    # for w with J w = 0, wᵀ M v⁺ = wᵀ M v⁻ (the impulse Jᵀ Λ does no work on w)
    qp, v_minus = FLOAT.to_pinocchio(pre)
    _, v_plus = FLOAT.to_pinocchio(res.state)
    M = pin.crba(FLOAT.model, FLOAT.data, qp)
    M = np.triu(M) + np.triu(M, 1).T
    pin.computeJointJacobians(FLOAT.model, FLOAT.data, qp)
    pin.updateFramePlacements(FLOAT.model, FLOAT.data)
    J = pin.getFrameJacobian(
        FLOAT.model, FLOAT.data, FLOAT.sole_frame["left"], pin.LOCAL_WORLD_ALIGNED
    )
    _, _, vt = np.linalg.svd(J)
    null = vt[6:].T
    scale = 1.0 + np.abs(M @ v_minus).max()
    np.testing.assert_allclose(null.T @ M @ v_plus, null.T @ M @ v_minus, atol=1e-10 * scale)
    # and the momentum change is exactly the ground impulse
    np.testing.assert_allclose(M @ (v_plus - v_minus), J.T @ res.impulse, atol=1e-10 * scale)
    # inelastic: kinetic energy never increases
    assert v_plus @ M @ v_plus <= v_minus @ M @ v_minus + 1e-10 * scale


def test_release_is_reported():
    """A swing sole landing while the stance foot is pulled up releases it; pushing the old
    stance foot down (its corners would go into the ground) is reported as not released."""
    q = np.zeros(14)
    q[2], q[3], q[4] = -0.2, 0.4, -0.2  # stance leg bent
    up = np.zeros(14)
    up[4] = 1.0  # stance hip pitch rate: torso moves
    up[9] = -1.0
    a = impact_map(FLOAT, _pre_impact(q, up), "left")
    b = impact_map(FLOAT, _pre_impact(q, -up), "left")
    assert a.released != b.released
    for r in (a, b):
        assert r.old_corner_vz.shape == (4,)
        assert r.released == bool(np.all(r.old_corner_vz >= -1e-9))


def test_e_relabels_post_impact_coordinates():
    """After impact the left-stance coordinates are E q⁻ (positions unchanged, relabelled)."""
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.3, 0.3, 14)
    res = impact_map(FLOAT, _pre_impact(q, rng.uniform(-1, 1, 14)), "left")
    c = CHAIN.coordinates(res.state, "left")
    np.testing.assert_allclose(c.q, E_MATRIX @ q, atol=1e-13)
