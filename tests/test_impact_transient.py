"""The impact transient of wang2012 (issue 20, item 2): the projected joint rates, and what a
landing from a perturbed state asks of the actuators, on a real engine."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.analysis.impact_transient import replay
from stridelab.analysis.runspec import RunSpec, run
from stridelab.controllers.reference_gait import ReferenceGait
from stridelab.controllers.wang2012 import ROBUST_LAW, Wang2012Controller
from stridelab.core.errors import InvalidParameter
from stridelab.core.impact import impact_map
from stridelab.core.robot import RobotParams
from stridelab.core.stance import StanceChain, StanceCoordinates, mirror_state

ROBOT = RobotParams()
GAIT = ReferenceGait.load()
CHAIN = StanceChain(ROBOT)


def _law(**kw) -> Wang2012Controller:
    return Wang2012Controller(ROBOT, reference=GAIT, m1="default", **kw)


@settings(max_examples=20, deadline=None)
@given(
    twist=st.lists(st.floats(-2.0, 2.0), min_size=6, max_size=6),
    side=st.sampled_from(["right", "left"]),
    s=st.floats(0.05, 0.95),
)
def test_projected_rates_are_the_flat_foot_impact_map(twist, side, s):
    """The projection is eq. (7) for the stance sole: the joint rates core.impact.impact_map
    gives (KKT on the floating model, an independent construction) for the same state."""
    q, dq = (np.asarray(x, float) for x in GAIT.state_at_s(s)[:2])
    state = CHAIN.to_state(
        StanceCoordinates("right", q, dq, pin.SE3.Identity(), np.asarray(twist, float))
    )
    if side == "left":  # the same motion seen as a left stance: its mirror image
        state = mirror_state(state)
    law = _law(velocity="projected")
    co = CHAIN.coordinates(state, side)
    got = law.project_velocity(co.q, co.dq, co.sole_pose, co.sole_twist)
    post = impact_map(CHAIN.floating, state, side).state
    want = CHAIN.coordinates(post, side)
    # both solve the same linear system (M of the same robot); the tolerance is round-off of a
    # 20x20 KKT solve against a 14x14 one, on rates of order 1-10 rad/s
    assert np.allclose(got, want.dq, atol=1e-9, rtol=1e-9)
    assert np.abs(want.sole_twist).max() < 1e-9  # the impact map stops the sole


def test_projection_leaves_a_resting_sole_untouched():
    """A sole at rest: the projected law is the paper's law bit for bit."""
    q, dq = (np.asarray(x, float) for x in GAIT.initial_state())
    law = _law(velocity="projected")
    assert np.array_equal(law.project_velocity(q, dq, pin.SE3.Identity(), np.zeros(6)), dq)


def test_velocity_choice_is_validated():
    with pytest.raises(InvalidParameter, match="valid: measured, projected"):
        _law(velocity="filtered")
    with pytest.raises(InvalidParameter, match="mass_feedback"):
        _law(mass_feedback=-1.0)
    with pytest.raises(InvalidParameter, match="speed_gain"):
        _law(speed_gain="fast")
    with pytest.raises(InvalidParameter, match="joint_noise"):
        _law(joint_noise=-1e-3)


#: a 50 N lateral push on the trunk for 0.1 s at 0.3 s on pinocchio, run through the first
#: landing (0.76 s, where the paper's law asks 857 N m) and 90 ms on (limits enforced: the
#: robot's 150 N m, the `PlantSettings.torque_limit` default)
PUSHED = dict(
    backend="pinocchio",
    steps=None,
    duration=0.85,
    pushes=({"body": "torso", "force": [0.0, 50.0, 0.0], "start": 0.3, "duration": 0.1},),
)


@pytest.fixture(scope="module")
def pushed_runs():
    return {
        name: run(RunSpec(**PUSHED, params=law))
        for name, law in (
            ("paper", {}),
            ("robust", {**ROBUST_LAW, "joint_noise": 1e-3, "noise_seed": 3}),
        )
    }


def test_a_landing_after_a_push_asks_torques_within_the_limits(pushed_runs):
    """The pushed robot lands with its new stance sole still turning. The paper's law, fitted
    to the rates read mid-impact, asks more than the 150 N m the actuators have (and the plant
    records the saturation); with the rates projected onto a resting sole (the robust law,
    here with ±1 mrad of sensor noise too) the same landing asks less than the limit on
    every tick."""
    paper, proj = pushed_runs["paper"], pushed_runs["robust"]
    lim = np.asarray(paper.sim.trajectory.torque_limits)
    assert np.all(lim == ROBOT.limits.effort)
    tp, tq = paper.sim.trajectory, proj.sim.trajectory
    assert np.abs(tp.torques).max() > lim[0]
    assert tp.saturated.any()  # what was asked beyond the limit is recorded as saturated
    over = np.abs(tp.torques) > lim
    assert np.array_equal(over, tp.saturated)
    assert proj.metrics["reason"] == "duration" and proj.metrics["steps_completed"] == 1
    assert np.abs(tq.torques).max() < lim[0]
    assert not tq.saturated.any()


def test_replay_gives_the_recorded_torques_and_shows_the_cause(pushed_runs):
    """The replay reproduces every recorded torque (it raises otherwise), and around the paper
    law's worst tick the joint rows' share dominates while the sole is still moving."""
    tr = pushed_runs["paper"].sim.trajectory
    i = int(np.argmax(np.abs(tr.torques).max(axis=1)))
    t = float(tr.time[i])
    rep = replay(tr, (t - 0.003, t + 1e-9))
    k = int(np.argmax(rep["tau"]))
    assert rep["tau"][k] == pytest.approx(float(np.abs(tr.torques[i]).max()))
    assert rep["sole_speed"][k] > 0.02  # the new stance sole is not at rest (rest_speed)


def test_robust_law_replays_exactly(pushed_runs):
    """Mass feedback and sensor noise depend on what the law read; the replay feeds it the
    recorded wrenches and the same seed, and gets the same torques (raises otherwise)."""
    tr = pushed_runs["robust"].sim.trajectory
    rep = replay(tr, (0.74, 0.78))
    assert len(rep["time"]) == 81  # 40 ms at 0.5 ms, both ends
    # cond(A) is 50-100 along the gait; the paper law's failing landings reach 1e3-1e4 (the
    # correction slope u_c' fitted to mid-impact rates makes S - (S h' + u_c') c^T near singular)
    assert rep["cond"].max() < 1e3
