"""Steering (§7): the term u_s, the event-based law, the extended map and its DLQR design,
the tasks on the Pinocchio engine."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

from stridelab.analysis.steering import (
    DESIGN_PATH,
    ExtendedPoincareMap,
    SteeringDesign,
    default_design,
    design,
    design_key,
    steer,
)
from stridelab.analysis.walking import initial_state, walk
from stridelab.cli import main
from stridelab.controllers.reference import SteeringCorrection
from stridelab.controllers.reference_gait import ReferenceGait
from stridelab.controllers.steering import (
    DirectionTask,
    DoorTask,
    GoalTask,
    PathTask,
    SteeringController,
)
from stridelab.controllers.wang2012 import Wang2012Controller
from stridelab.core.heading import heading, mean_angle, wrap
from stridelab.core.models import FloatingModel
from stridelab.core.robot import RobotParams
from stridelab.core.stance import StanceChain, mirror_state, mirror_torques
from stridelab.core.state import RobotState

GAIT = ReferenceGait.load()
ROBOT = RobotParams()


@pytest.fixture(scope="module")
def shipped():
    return default_design()


# ---------------------------------------------------------------------------- u_s


@given(st.floats(-1, 1), st.floats(0.0, 1.3))
def test_steering_correction_meets_eq45_and_is_c2_at_theta_s(b, s):
    """u_s = 0 up to θ_s with zero slope and curvature there, β at θ_f, and its derivatives
    are those of the polynomial (central differences, step 1e-6: error O(1e-12) relative)."""
    ts, tf = 0.05, 0.27
    beta = np.full(10, b)
    c = SteeringCorrection(ts, tf, beta)
    np.testing.assert_allclose(c(tf)[0], beta, rtol=1e-12, atol=1e-15)
    for v in c(ts):
        assert np.all(v == 0)
    th = ts + s * (tf - ts)
    h = 1e-6
    if th - h > ts:
        p, dp, ddp = c(th)
        np.testing.assert_allclose(
            dp, (c(th + h)[0] - c(th - h)[0]) / (2 * h), atol=1e-8 * (1 + abs(b))
        )
        np.testing.assert_allclose(
            ddp, (c(th + h)[1] - c(th - h)[1]) / (2 * h), atol=1e-6 * (1 + abs(b))
        )


def test_zero_beta_leaves_the_rows_bit_for_bit():
    """set_steering(0) must not change one bit of A, B (the plain law is the β = 0 law)."""
    ctrl = Wang2012Controller(ROBOT, reference=GAIT, m1="default")
    th = ctrl.theta_section + 0.05
    q, dq = GAIT.h(th) + 0.003, GAIT.dh(th) * 0.6
    q[2] = GAIT.h(th)[2]
    ctrl.skip_corrections()
    r0 = ctrl.rows(q, dq)
    A0, B0 = r0.A.copy(), r0.B.copy()
    ctrl.set_steering(np.zeros(10))
    r1 = ctrl.rows(q, dq)
    assert np.array_equal(A0, r1.A) and np.array_equal(B0, r1.B)
    ctrl.set_steering(np.full(10, 0.01))
    r2 = ctrl.rows(q, dq)
    assert not np.array_equal(B0, r2.B)  # and a β that is not zero does act
    np.testing.assert_array_equal(A0[:4], r2.A[:4])  # on the partial-joint rows only


def test_the_steered_outputs_obey_eq43():
    """With β set, the solved q̈ makes y3cs = u − u_d − u_c − u_s obey the PD law of eq. (29):
    ÿ + Kd/ε ẏ + Kp/ε² y = 0, with ÿ computed from q̈ and the reference's θ-derivatives
    (rounding of the 14 x 14 solve: 1e-8 of the terms' size)."""
    ctrl = Wang2012Controller(ROBOT, reference=GAIT, m1="default")
    th0 = ctrl.theta_section
    th = th0 + 0.08
    rng = np.random.default_rng(3)
    q = GAIT.h(th) + rng.normal(0, 2e-3, 14)
    dq = GAIT.dh(th) * 0.6 + rng.normal(0, 1e-2, 14)
    ctrl.skip_corrections()
    beta = rng.normal(0, 0.02, 10)
    ctrl.set_steering(beta)
    ddq, _ = ctrl.accelerations(q, dq)
    c = np.zeros(14)
    c[2], c[3] = -1.0, -0.5
    t, dt_, ddt = c @ q, c @ dq, c @ ddq
    S = ctrl.S_u
    us, dus, ddus = ctrl.mem.u_s(t)
    h, dh, ddh = GAIT.h(t), GAIT.dh(t), GAIT.ddh(t)
    y = S @ (q - h) - us
    dy = S @ (dq - dh * dt_) - dus * dt_
    ddy = S @ (ddq - ddh * dt_**2 - dh * ddt) - ddus * dt_**2 - dus * ddt
    kd, kp = ctrl.gains.joint_gains()
    res = ddy + kd * dy + kp * y
    scale = np.abs(ddy).max() + np.abs(kd * dy).max() + np.abs(kp * y).max()
    assert np.abs(res).max() < 1e-8 * scale


# ---------------------------------------------------------------------------- the law


def _section_state() -> RobotState:
    """A right-stance state on the section, slightly off the gait (so β is not zero)."""
    m = ExtendedPoincareMap(GAIT)
    q, dq = m.pmap.state_on_section(m.x_star[:3] + np.array([0.004, -0.01, 0.02]))
    import pinocchio as pin

    from stridelab.core.stance import StanceCoordinates

    yaw = pin.utils.rpyToMatrix(0.0, 0.0, 0.1)  # heading 0.1 rad off the task's 0
    pose = pin.SE3(yaw, np.array([0.3, -0.2, 0.0]))
    return m.chain.to_state(StanceCoordinates("right", q, dq, pose, np.zeros(6)))


def test_left_stance_is_the_mirror_image_of_right_stance(shipped):
    """The law on the mirror image of a right-stance state, in left stance, gives the mirror
    image of its torques and the same β: u_s is mirrored with the outputs (the paper's E)
    and the heading error enters with its sign flipped (agreement to rounding, 1e-9 N m)."""
    s = _section_state()
    K = shipped.gain(5.0)
    out = {}
    for side, state in (("right", s), ("left", mirror_state(s))):
        ctrl = SteeringController(
            ROBOT, gain=K, reference=GAIT, m1="default", x_star=shipped.x_star
        )
        ctrl.reset(state, side)
        tau = ctrl.torques(state, {}, 0.0)
        out[side] = (tau, ctrl.sections[-1])
    (tr, sr), (tl, sl) = out["right"], out["left"]
    np.testing.assert_allclose(tl, mirror_torques(tr), atol=1e-9)
    np.testing.assert_allclose(sl["beta"], sr["beta"], atol=1e-12)
    assert sr["heading_error"] == pytest.approx(-sl["heading_error"], abs=1e-12)
    assert np.abs(sr["beta"]).max() > 1e-4


def test_zero_gain_walks_exactly_like_wang2012():
    """K = 0 gives β = 0 at every section: the trajectory is the plain law's, bit for bit
    (one step and a half: a section, an impact, the next section)."""
    kw = dict(steps=2, perturb={"q2": 0.01})
    a = walk("pinocchio", "wang2012", **kw)
    b = walk("pinocchio", "wang2012-steer", controller_params={"gain": np.zeros((10, 4))}, **kw)
    ta, tb = a.sim.trajectory, b.sim.trajectory
    assert len(b.controller.sections) == 2
    assert np.array_equal(ta.states, tb.states) and np.array_equal(ta.torques, tb.torques)


def test_steering_controller_rejects_bad_parameters():
    from stridelab.core.errors import InvalidParameter

    with pytest.raises(InvalidParameter, match="10 x 4"):
        SteeringController(ROBOT, gain=np.zeros((4, 10)), reference=GAIT)
    with pytest.raises(InvalidParameter, match="DLQR"):
        SteeringController(ROBOT, reference=GAIT)
    with pytest.raises(InvalidParameter, match="positive"):
        SteeringController(ROBOT, gain=np.zeros((10, 4)), reference=GAIT, qsat=0)
    with pytest.raises(InvalidParameter, match="waypoints"):
        PathTask([[1.0]])
    with pytest.raises(InvalidParameter, match="finite"):
        DirectionTask(float("nan"))


# ---------------------------------------------------------------------------- heading


def test_heading_is_the_mean_of_the_feet_directions_through_180_degrees():
    assert abs(wrap(mean_angle(np.pi - 0.1, -np.pi + 0.1) - np.pi)) < 1e-12  # not 0
    assert mean_angle(0.2, -0.1) == pytest.approx(0.05)
    assert wrap(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    chain = StanceChain(ROBOT)
    s = initial_state(chain, GAIT)
    ql, qr, q0, mid = heading(FloatingModel(ROBOT), s)
    # the gait starts with both soles along +x, hip width apart (DESIGN: landing is 6D)
    assert abs(ql) < 1e-9 and abs(qr) < 1e-9 and abs(q0) < 1e-9
    assert abs(mid[0]) == pytest.approx(0.5 * GAIT.step_length, abs=0.01)  # the old stance behind


# ---------------------------------------------------------------------------- the map


def test_extended_map_fixed_point_and_heading_offset():
    """At x_e* the map returns x* and turns the heading from q0* to −q0* (world, one
    right-stance step): the section's heading alternates by the swing foot's yaw ψ* while
    the walk goes straight; residual of the ideal map at x*: 1e-8 (integration)."""
    m = ExtendedPoincareMap(GAIT)
    x1 = m(m.x_star)
    np.testing.assert_allclose(x1[:3], m.x_star[:3], atol=1e-7)
    assert x1[3] == pytest.approx(-m.x_star[3], abs=1e-7)
    assert abs(m.x_star[3]) > 1e-3  # the offset is real, not a rounding


def test_shipped_design_is_current_and_its_structure_is_eq42(shipped):
    """The shipped A_e, F were made for the shipped gait, default M1 and gains; A_e has A_z
    top-left (the ideal map's own, to the central differences' 1e-6), a zero top-right
    column and 1 bottom-right (eq. 42: heading invariance), so eigenvalue 1 with A_z's."""
    assert shipped.meta == design_key(GAIT, "default", None, 1e-4, 1e-3)
    A = shipped.A_e
    assert np.all(A[:3, 3] == 0) and A[3, 3] == 1.0
    ev = np.sort(np.abs(np.linalg.eigvals(A)))
    assert np.isclose(ev, 1.0, atol=1e-12).sum() == 1
    from stridelab.analysis.poincare import RestrictedPoincareMap

    Az = RestrictedPoincareMap(GAIT, m1="default").linearize().A
    np.testing.assert_allclose(A[:3, :3], Az, atol=1e-6)


def test_dlqr_closed_loop_is_stable_and_the_heading_is_otherwise_marginal(shipped):
    """Without feedback the per-step map has |λ| = 1 (the heading); with K(r = 5) all four
    closed-loop eigenvalues are inside the unit circle, and K is the DARE solution (the
    Riccati residual is rounding, 1e-9 of P)."""
    Am, Fm = shipped.A_m, shipped.F_m
    assert np.isclose(np.abs(np.linalg.eigvals(Am)).max(), 1.0, atol=1e-12)
    ev = shipped.closed_loop_eigenvalues(5.0)
    assert np.abs(ev).max() < 1.0
    from scipy.linalg import solve_discrete_are

    P = solve_discrete_are(Am, Fm, np.eye(4), 5.0 * np.eye(10))
    K = shipped.gain(5.0)
    resid = Am.T @ P @ Am - P - Am.T @ P @ Fm @ K + np.eye(4)
    assert np.abs(resid).max() < 1e-9 * np.abs(P).max()
    with pytest.raises(Exception, match="positive"):
        shipped.gain(0.0)


def test_f_is_the_first_order_effect_of_beta(shipped):
    """P(x*, β) − P(x*, 0) = F β + O(|β|²). Measured with β = b·sign(F[q0 row]) in every
    output: the part F misses is 26 % of the change at b = 5e-3, 5.9 % at 1e-3, 3.2 % at 5e-4
    (the steering map is far from linear at a degree per step), so at b = 5e-4 it must be
    under 5 %, and halving b must shrink it by at least a third (it is second order)."""
    m = ExtendedPoincareMap(GAIT)
    p0 = m(m.x_star)

    def miss(b: float) -> float:
        beta = np.full(10, b) * np.sign(shipped.F[3])
        d = m(m.x_star, beta) - p0
        return float(np.abs(d - shipped.F @ beta).max() / np.abs(d).max())

    e1, e2 = miss(5e-4), miss(2.5e-4)
    assert e1 < 0.05
    assert e2 < 0.67 * e1


@pytest.mark.slow
def test_the_shipped_design_is_reproduced(shipped):
    """`design()` at the shipped settings gives the shipped matrices (same code, same
    arithmetic: identical to rounding, 1e-9)."""
    d = design(jobs=2)
    np.testing.assert_allclose(d.A_e, shipped.A_e, atol=1e-9)
    np.testing.assert_allclose(d.F, shipped.F, atol=1e-9)
    again = SteeringDesign.from_dict(json.loads(DESIGN_PATH.read_text()))
    assert again.meta == d.meta


# ---------------------------------------------------------------------------- engines


def test_heading_invariance_on_the_engine():
    """Rotating the whole start about z by 90° changes nothing but the heading, on the
    Pinocchio engine (where, unlike the ideal map, it is not built in): the section states
    agree and the heading is shifted by 90°, both to 1e-5.

    90°, not any angle: the engine's friction pyramid has 4 edges along the world axes, so
    only quarter turns map it onto itself. Rotated by 20°, the second section moved by
    5.1e-4 (measured): the pyramid's anisotropy at the impact.

    Why 1e-5 and not rounding: the two runs round differently, and the engine's contact
    step decides its active set by thresholds (a corner force or gap within rounding of
    zero). With the law's torques computed as M q̈ + nle instead of by RNEA (the same to
    round-off; tried and not kept) the two runs agreed to 3e-12 until t = 0.667 s, where on
    one tick the stance sole's LCP chose differently (its normal force 0.011 N apart). That
    moved the second section by 3.8e-7 and the heading by 5.2e-7 rad, and a 1e-9 tolerance
    failed. 1e-5 is 25x that, and 50x below the 20° anisotropy."""
    import pinocchio as pin

    chain = StanceChain(ROBOT)
    s0 = initial_state(chain, GAIT, {"q2": 0.01})
    R = pin.utils.rpyToMatrix(0, 0, np.pi / 2)

    def rotated(s: RobotState) -> RobotState:
        quat = pin.Quaternion(R @ pin.Quaternion(*s.base_quat[[3, 0, 1, 2]]).matrix())
        return s.replace(
            base_pos=R @ s.base_pos,
            base_quat=quat.coeffs(),
            base_lin_vel=R @ s.base_lin_vel,
            base_ang_vel=R @ s.base_ang_vel,
        )

    from stridelab.core.plant import PlantSettings
    from stridelab.core.registry import make_controller, make_plant
    from stridelab.core.simulation import simulate

    out = []
    for s in (s0, rotated(s0)):
        ctrl = make_controller("wang2012", ROBOT, reference=GAIT, m1="default")
        with make_plant("pinocchio", ROBOT, PlantSettings(dt=5e-4)) as plant:
            sim = simulate(plant, ctrl, s, "right", 2.0, max_steps=2)
        out.append(sim)
    from stridelab.analysis.walking import poincare_crossings

    xa = [c["x"] for c in poincare_crossings(out[0].trajectory, chain, ctrl.theta_section)]
    xb = [c["x"] for c in poincare_crossings(out[1].trajectory, chain, ctrl.theta_section)]
    assert len(xa) == len(xb) == 2
    np.testing.assert_allclose(xa, xb, rtol=0, atol=1e-5)
    fm = FloatingModel(ROBOT)
    qa = heading(fm, out[0].end_state)[2]
    qb = heading(fm, out[1].end_state)[2]
    assert wrap(qb - qa - np.pi / 2) == pytest.approx(0.0, abs=1e-5)


def test_without_steering_the_heading_drifts_and_with_it_returns(shipped):
    """Fig. 18 vs Fig. 20 on the Pinocchio engine, 6 steps from the paper's perturbation: the
    plain law leaves the walking direction where the perturbation turned it (above 1°),
    the steering law brings it back to within 1° (the issue's goal) by the 6th section."""
    kw = dict(perturb={"q2": 0.01, "dq2": 0.01, "dtheta": 0.01})
    r = steer(DirectionTask(0.0), "pinocchio", 6, design_=shipped, **kw)
    m = r.metrics
    assert m["steps_completed"] == 6, m["detail"]
    assert abs(m["heading_deg"][0]) > 1.0  # the perturbation turned it
    assert abs(m["final_heading_deg"]) < 1.0
    plain = walk(
        "pinocchio", "wang2012-steer", 6, controller_params={"gain": np.zeros((10, 4))}, **kw
    )
    h = [s["walking_heading"] for s in plain.controller.sections]
    assert abs(np.degrees(h[-1])) > 1.0


@pytest.mark.slow
@pytest.mark.parametrize(
    "task,steps,check",
    [
        (DirectionTask(180.0), 60, "turn"),
        (DoorTask(-0.5, 0.8), 40, "door"),
        (GoalTask(6.0, 1.0), 30, "goal"),
        (GoalTask(6.0, -1.0), 30, "goal"),
    ],
)
def test_steering_tasks_on_pinocchio(shipped, task, steps, check):
    """The paper's tasks from its perturbation on the Pinocchio engine, with the issue's
    targets: turn round to within 2° of 180° and keep walking; the door within 5 cm of y_d
    with |q0 − 0| < 1°; the goals within 0.2 m."""
    r = steer(
        task, "pinocchio", steps, design_=shipped, perturb={"q2": 0.01, "dq2": 0.01, "dtheta": 0.01}
    )
    m = r.metrics
    assert m["reason"] in ("steps", "done"), m["detail"]
    if check == "turn":
        assert m["steps_completed"] == steps
        assert abs(wrap(np.radians(m["final_heading_deg"] - 180.0))) < np.radians(2.0)
    elif check == "door":
        assert abs(m["lateral_error"]) < 0.05
        assert abs(m["final_heading_deg"]) < 1.0
    else:
        assert m["reason"] == "done"
        assert m["goal_distance"] < 0.2


# ---------------------------------------------------------------------------- CLI


@pytest.mark.parametrize(
    "args,msg",
    [
        (["--task", "spin"], "unknown task 'spin'; valid: direction, door, goal, path"),
        (["--task", "path", "--waypoints", "1,2;3"], "--waypoints needs"),
        (["--r", "0"], "--r must be a positive number"),
        (["--qsat", "-1"], "--qsat must be a positive"),
        (["--heading", "north"], "north"),
    ],
)
def test_steer_bad_input_is_one_line_and_exit_2(args, msg):
    res = CliRunner().invoke(main, ["steer", *args])
    assert res.exit_code == 2, res.output
    assert msg in res.output
