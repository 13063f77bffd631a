"""The public strategies produce what they promise."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.core.models import FloatingModel
from stridelab.core.robot import RobotParams
from stridelab.testing import strategies as sls

ROBOT = RobotParams()
FM = FloatingModel(ROBOT)
LO, HI = ROBOT.joint_limits()


@settings(max_examples=50, deadline=None)
@given(sls.joint_configurations(ROBOT, margin=0.05))
def test_joint_configurations_inside_limits(q):
    assert q.shape == (14,)
    assert np.all(q >= LO + 0.05 - 1e-12) and np.all(q <= HI - 0.05 + 1e-12)


@settings(max_examples=50, deadline=None)
@given(sls.robot_states(ROBOT, max_lin_vel=0.5, max_joint_vel=2.0, height=(1.0, 1.5)))
def test_robot_states_respect_caps(s):
    assert abs(np.linalg.norm(s.base_quat) - 1) < 1e-12
    assert np.all(np.abs(s.base_lin_vel) <= 0.5) and np.all(np.abs(s.dq) <= 2.0)
    assert 1.0 <= s.base_pos[2] <= 1.5
    assert np.all(s.q >= LO - 1e-12) and np.all(s.q <= HI + 1e-12)


@settings(max_examples=30, deadline=None)
@given(sls.torques(20.0))
def test_torques_capped(t):
    assert t.shape == (14,) and np.all(np.abs(t) <= 20.0)


@settings(max_examples=25, deadline=None)
@given(
    st.sampled_from(["right", "left"]).flatmap(
        lambda side: sls.standing_postures(ROBOT, margin=0.02, stance=side)
    )
)
def test_standing_postures_put_com_over_target_with_flat_stance_sole(p):
    s = p.state
    corners = FM.sole_corners(s, p.stance)
    # the stance sole is flat on the ground (built at the identity pose: round-off only)
    np.testing.assert_allclose(corners[:, 2], 0.0, atol=1e-12)
    other = "left" if p.stance == "right" else "right"
    assert FM.sole_corners(s, other)[:, 2].min() > 0.03
    qp, _ = FM.to_pinocchio(s)
    com = pin.centerOfMass(FM.model, FM.data, qp)
    np.testing.assert_allclose(com[:2], p.cop[:2], atol=1e-9)  # Newton tolerance 1e-10
    centre = corners.mean(axis=0)
    local = np.abs(p.cop[:2] - centre[:2])
    assert local[0] <= ROBOT.foot_length / 2 - 0.02 + 1e-9
    assert local[1] <= ROBOT.foot_width / 2 - 0.02 + 1e-9


@settings(max_examples=20, deadline=None)
@given(sls.contact_scenarios(max_slope_deg=20))
def test_contact_scenarios_in_range(c):
    assert 0 <= c.slope <= np.radians(20) and 0.2 <= c.friction <= 1.2
    assert 0 <= c.drop_height <= 0.05 and -1 <= c.landing_velocity <= 0
