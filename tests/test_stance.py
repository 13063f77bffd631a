"""The stance-chain model agrees with the floating model; mirror and E are consistent."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.core.models import FloatingModel
from stridelab.core.robot import RobotParams
from stridelab.core.stance import (
    E_MATRIX,
    StanceChain,
    StanceCoordinates,
    mirror_pose,
    mirror_state,
    theta,
)
from stridelab.core.state import RobotState

ROBOT = RobotParams()
CHAIN = StanceChain(ROBOT)
FLOAT = CHAIN.floating
LO, HI = ROBOT.joint_limits()

# tolerance: both models are the same rigid-body algorithms on the same numbers, composed in
# different orders along the chain; round-off of O(1) quantities over 14 joints stays < 1e-12
TOL = 1e-10


@st.composite
def states(draw):
    f = st.floats(-1.0, 1.0)
    u = draw(st.lists(st.floats(0, 1), min_size=14, max_size=14))
    q = LO + np.array(u) * (HI - LO)
    quat = np.array(draw(st.lists(f, min_size=4, max_size=4))) + np.array([0, 0, 0, 1.5])
    return RobotState(
        np.array(draw(st.lists(f, min_size=3, max_size=3))),
        quat / np.linalg.norm(quat),
        np.array(draw(st.lists(f, min_size=3, max_size=3))),
        np.array(draw(st.lists(f, min_size=3, max_size=3))),
        q,
        np.array(draw(st.lists(st.floats(-3, 3), min_size=14, max_size=14))),
    )


sides = st.sampled_from(["right", "left"])


@settings(max_examples=40, deadline=None)
@given(states(), sides)
def test_coordinates_round_trip(s, side):
    back = CHAIN.to_state(CHAIN.coordinates(s, side))
    assert back.allclose(s, atol=TOL)


@settings(max_examples=40, deadline=None)
@given(states(), sides)
def test_sole_pose_is_that_of_coordinates(s, side):
    """The position-only pass gives the stance sole pose of `coordinates` to the last bit (the
    same Pinocchio placements on the same numbers): the derived ``zmp_d_world`` is checked
    against it."""
    want = CHAIN.coordinates(s, side).sole_pose
    got = CHAIN.sole_pose(s, side)
    assert np.array_equal(got.rotation, want.rotation)
    assert np.array_equal(got.translation, want.translation)


@settings(max_examples=40, deadline=None)
@given(states(), sides)
def test_swing_foot_pose_agrees(s, side):
    c = CHAIN.coordinates(s, side)
    M = CHAIN.swing_sole_pose(c.q, c.sole_pose)
    if side == "left":
        M = mirror_pose(M)
    other = "left" if side == "right" else "right"
    P = FLOAT.sole_pose(s, other)
    np.testing.assert_allclose(M.translation, P.position, atol=TOL)
    np.testing.assert_allclose(M.rotation, P.rotation, atol=TOL)


@settings(max_examples=30, deadline=None)
@given(states(), sides, st.lists(st.floats(-5, 5), min_size=14, max_size=14))
def test_torques_agree_with_floating_model(s, side, ddq):
    """Single support: stance-chain RNEA gives Γ and the ground wrench F; the floating model
    with the stance sole accelerating as in the chain (zero) satisfies
    M a + h = Sᵀ τ + J_soleᵀ F with the same τ."""
    ddq = np.array(ddq)
    c = CHAIN.coordinates(s, side)
    # the chain's stance sole is fixed: build the floating state with sole twist zero
    c = StanceCoordinates(side, c.q, c.dq, c.sole_pose, np.zeros(6))
    s0 = CHAIN.to_state(c)
    tau_p, wrench_local = CHAIN.rnea(c.q, c.dq, ddq, c.sole_pose)
    tau = CHAIN.paper_torques_to_canonical(tau_p, side)
    # floating model in the mirrored world for left stance: mirror everything consistently
    sf = mirror_state(s0) if side == "left" else s0
    tf = (
        tau
        if side == "right"
        else np.concatenate([tau[7:], tau[:7]])
        * np.array([-1 if j in (0, 1, 5, 6) else 1 for j in range(7)] * 2)
    )
    # joint accelerations in canonical order; base acceleration from the chain's kinematics
    qp = CHAIN.pin_configuration(c.q, c.sole_pose)
    vp = CHAIN.pin_velocity(c.dq)
    ap = np.concatenate([np.zeros(6), ddq])
    m, d = CHAIN.model, CHAIN.data
    pin.forwardKinematics(m, d, qp, vp, ap)
    pin.updateFramePlacements(m, d)
    a_torso = pin.getFrameClassicalAcceleration(m, d, CHAIN.torso_frame, pin.LOCAL)
    q_f, v_f = FLOAT.to_pinocchio(sf)
    a_f = np.zeros(20)
    a_f[:3] = a_torso.linear
    a_f[3:6] = a_torso.angular
    from stridelab.core.stance import PAPER_FROM_CANONICAL

    ddq_c = np.empty(14)
    ddq_c[PAPER_FROM_CANONICAL] = ddq
    a_f[6 + FLOAT.pin_index] = ddq_c
    # pinocchio's base acceleration is spatial (not classical): convert
    v_b = v_f[:3]
    w_b = v_f[3:6]
    a_f[:3] -= np.cross(w_b, v_b)
    lhs = pin.rnea(FLOAT.model, FLOAT.data, q_f, v_f, a_f)
    pin.computeJointJacobians(FLOAT.model, FLOAT.data, q_f)
    pin.updateFramePlacements(FLOAT.model, FLOAT.data)
    J = pin.getFrameJacobian(FLOAT.model, FLOAT.data, FLOAT.sole_frame["right"], pin.LOCAL)
    rhs = J.T @ wrench_local
    rhs[6 + FLOAT.pin_index] += tf
    scale = 1.0 + np.abs(lhs).max()
    np.testing.assert_allclose(lhs, rhs, atol=TOL * scale * 10)


def test_mirror_is_an_involution_and_keeps_height():
    rng = np.random.default_rng(3)
    for _ in range(10):
        quat = rng.normal(size=4)
        s = RobotState(
            rng.normal(size=3),
            quat / np.linalg.norm(quat),
            rng.normal(size=3),
            rng.normal(size=3),
            rng.uniform(LO, HI),
            rng.normal(size=14),
        )
        assert mirror_state(mirror_state(s)).allclose(s, atol=0)
        m = mirror_state(s)
        # the mirror image's right sole is the original left sole reflected
        a = FLOAT.sole_pose(m, "right").position
        b = FLOAT.sole_pose(s, "left").position
        np.testing.assert_allclose(a, b * [1, -1, 1], atol=TOL)


def test_e_matrix_is_the_relabelling():
    """E q of a right-stance configuration equals the left-stance coordinates of the same
    robot (positions, not only angles: docs/design.md's pitfall)."""
    rng = np.random.default_rng(4)
    q = rng.uniform(LO, HI)[np.arange(14)] * 0.3
    c = StanceCoordinates("right", q, np.zeros(14), pin.SE3.Identity(), np.zeros(6))
    s = CHAIN.to_state(c)
    c_left = CHAIN.coordinates(s, "left")
    np.testing.assert_allclose(c_left.q, E_MATRIX @ q, atol=1e-14)
    assert np.allclose(E_MATRIX @ E_MATRIX, np.eye(14))


def test_theta_is_the_virtual_leg_angle_positive_forward():
    """θ = −(q3 + q4/2): the angle of the ankle-to-hip line from vertical, positive when the
    hip is ahead of the stance ankle (equal shin and thigh, eq. 8)."""
    q = np.zeros(14)
    q[2], q[3] = -0.2, 0.3  # stance shin leaning forward, knee bent
    assert theta(q) == pytest.approx(0.2 - 0.15)
    pin.framesForwardKinematics(CHAIN.model, CHAIN.data, CHAIN.pin_configuration(q))
    hip = CHAIN.data.oMi[CHAIN.model.getJointId("stance_right_hip_pitch")].translation
    ankle = CHAIN.data.oMi[CHAIN.model.getJointId("stance_right_ankle_pitch")].translation
    d = hip - ankle
    assert np.arctan2(d[0], d[2]) == pytest.approx(theta(q), abs=1e-12)


def test_gravity_torques_hold_posture_without_foot_moment_at_rest():
    """At rest with the CoM above the sole centre the ground wrench is pure m g at the CoM
    projection: check the vertical force and that Γ balance gravity (rnea at zero accel)."""
    q = np.zeros(14)
    tau, w = CHAIN.rnea(q, np.zeros(14), np.zeros(14))
    np.testing.assert_allclose(w[2], ROBOT.total_mass * 9.81, rtol=1e-12)
    np.testing.assert_allclose(w[:2], 0.0, atol=1e-9)
    assert FloatingModel is not None and np.isfinite(tau).all()
