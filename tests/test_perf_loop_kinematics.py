"""The loop's one kinematics pass per tick (`core.guards.FootKinematics`) and the record it
feeds: the foot placements are Pinocchio's own, the sole corners derived after the run are
the per-tick products bit for bit, the stance-lift heights are those corners' z, the
section crossing's θ is the paper coordinates' θ, and the record keeps a diagnostics key
that comes late or goes missing as NaN on those ticks."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import stridelab as sl
from stridelab.core.guards import FootKinematics, SectionCrossing, StanceLift, Tick, Touchdown
from stridelab.core.models import FloatingModel
from stridelab.core.plant import FootContact
from stridelab.core.robot import SIDES
from stridelab.core.stance import paper_joint_coordinates, theta
from stridelab.core.trajectory import Recorder, sole_corners_of_poses

ROBOT = sl.RobotParams()
FM = FloatingModel(ROBOT)


def _states(seed: int, n: int) -> list[sl.RobotState]:
    """Random poses within the joint limits, any orientation, any height."""
    rng = np.random.default_rng(seed)
    lo, hi = ROBOT.joint_limits()
    out = []
    for _ in range(n):
        quat = rng.normal(size=4)
        out.append(
            sl.RobotState(
                rng.normal(size=3),
                quat / np.linalg.norm(quat),
                rng.normal(size=3),
                rng.normal(size=3),
                rng.uniform(lo, hi),
                rng.normal(size=14),
            )
        )
    return out


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_corners_from_the_pass_are_the_per_tick_products(seed):
    """Per state: the pass's placements are `FloatingModel.update`'s (exactly: the same
    Pinocchio calls on the same q), and the corners `sole_corners_of_poses` derives for all
    ticks at once equal ``(R @ corners.T).T + p`` of each tick to the last bit."""
    states = _states(seed, 5)
    kin = FootKinematics(FM)
    sc = ROBOT.sole_corners_in_foot()
    poses, per_tick = [], []
    for s in states:
        kin.update(s.as_vector())
        poses.append(kin.poses_t.copy())
        FM.update(s)
        rows = []
        for i, side in enumerate(SIDES):
            M = FM.data.oMf[FM.foot_frame[side]]
            assert np.array_equal(kin.poses_t[i], M.homogeneous.T)
            rows.append((M.rotation @ sc.T).T + M.translation)
        per_tick.append(rows)
    derived = sole_corners_of_poses(np.array(poses), sc)
    assert derived.shape == (len(states), 2, 4, 3)
    assert np.array_equal(derived, np.array(per_tick))


def test_stance_lift_heights_are_the_corners_z():
    """`StanceLift.heights` is the z of the stance sole's corners of the tick's pass (to
    1e-15 m: one product in homogeneous coordinates instead of rotation then translation,
    rounding of numbers below 2 m), and a stance sole 2 mm up ends the run, 1 mm does not."""
    kin = FootKinematics(FM)
    lift = StanceLift(kin, 1.5e-3, Touchdown(14.0, 0.05, 3, 0.03))
    for s in _states(7, 10):
        kin.update(s.as_vector())
        for side in SIDES:
            want = FM.sole_corners(s, side)[:, 2]
            np.testing.assert_allclose(lift.heights(side), want, rtol=0, atol=1e-15)
    flat = FM.standing_state(np.zeros(14))
    kin.update(flat.as_vector())
    tick = Tick(0.0, flat, flat.as_vector(), None, "right", 0, True)
    assert lift.check(tick) is None
    # the standing robot raised 1 mm: within the limit; 2 mm: beyond it
    for dz, ends in ((1e-3, False), (2e-3, True)):
        up = flat.replace(base_pos=flat.base_pos + [0.0, 0.0, dz])
        kin.update(up.as_vector())
        end = lift.check(Tick(0.0, up, up.as_vector(), None, "right", 0, True))
        assert (end is not None) == ends
    assert end is not None and end.reason == "fell" and "stance foot rotated" in end.detail


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(SIDES))
def test_section_theta_is_the_paper_theta(seed, side):
    """The crossing's θ, read from two joints, is `theta` of the paper coordinates exactly,
    and a section at that θ is crossed (at or past), one just above it is not."""
    s = _states(seed, 1)[0]
    qp, dqp = paper_joint_coordinates(s, side)
    th = theta(qp)
    tick = Tick(0.0, s, s.as_vector(), None, side, 0, True)
    assert SectionCrossing(np.nextafter(th, np.inf)).check(tick) is None
    c = SectionCrossing(th).check(tick)
    assert c is not None and c.theta == th and c.x[0] == float(qp[1])


def _contacts():
    return {s: FootContact(s, True, np.arange(6.0), np.zeros(3)) for s in SIDES}


def test_recorder_extras_late_and_missing_keys_are_nan_and_rows_survive_growth():
    """A diagnostics key first given on tick 3 is NaN before; one left out on tick 5 is NaN
    there; the record grows past its preallocated ticks without losing rows."""
    rec = Recorder(2)
    vec = FM.standing_state(np.zeros(14)).as_vector()
    for k in range(8):
        extras = {"a": np.array([k, -k], float)}
        if k >= 3:
            extras["b"] = float(k)
        if k == 5:
            del extras["a"]
        rec.add(0.1 * k, vec, np.full(14, k), _contacts(), 0, k, extras)
    tr = rec.freeze({}, ROBOT.sole_corners_in_foot())
    assert len(tr) == 8 and np.array_equal(tr.step_index, np.arange(8))
    assert np.array_equal(tr.torques[:, 0], np.arange(8.0))
    a, b = tr.extras["a"], tr.extras["b"]
    assert a.shape == (8, 2) and b.shape == (8,)
    assert np.isnan(a[5]).all() and np.array_equal(a[6], [6.0, -6.0])
    assert np.isnan(b[:3]).all() and np.array_equal(b[3:], np.arange(3.0, 8.0))
    # no foot poses given: the sole corners are zeros, as documented
    assert not tr.sole_corners.any()


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_derived_zmp_d_world_is_the_controllers_sole_point(seed):
    """``zmp_d_world``, derived after the run from a controller's ``zmp_d`` (stance-sole
    frame) and the recorded foot placements, is the point the controllers computed per tick
    before (`controllers.reference.sole_point_world` of `StanceChain.sole_pose`, the mirror
    image's for left stance), for either stance; a ``zmp_d_world`` the controller records
    itself is kept as recorded."""
    from stridelab.controllers.reference import sole_point_world
    from stridelab.core.stance import StanceChain

    rng = np.random.default_rng(seed)
    states = _states(seed, 6)
    chain = StanceChain(ROBOT)
    kin = FootKinematics(FM)
    rec, own = Recorder(2), Recorder(2)
    expected = []
    for k, s in enumerate(states):
        side = int(rng.integers(0, 2))
        zd = rng.uniform(-0.15, 0.15, 2)
        kin.update(s.as_vector())
        rec.add(0.0, s.as_vector(), np.zeros(14), _contacts(), side, 0, {"zmp_d": zd}, kin)
        own.add(0.0, s.as_vector(), np.zeros(14), _contacts(), side, 0,
                {"zmp_d": zd, "zmp_d_world": np.full(3, float(k))}, kin)  # fmt: skip
        expected.append(sole_point_world(chain.sole_pose(s, SIDES[side]), SIDES[side], zd))
    sc, centre = ROBOT.sole_corners_in_foot(), ROBOT.sole_center_in_foot()
    got = rec.freeze({}, sc, centre).extras["zmp_d_world"]
    # two kinematics paths (foot frame and centre offset; the chain's sole frame, mirrored
    # for left stance) to points O(1 m) from the origin: round-off ~1e-15, a wrong frame,
    # sign or mirror is O(0.01 m)
    np.testing.assert_allclose(got, np.array(expected), rtol=0, atol=1e-12)
    # the default centre (the corners' mean) is the same point to round-off
    np.testing.assert_allclose(rec.freeze({}, sc).extras["zmp_d_world"], got, rtol=0, atol=1e-12)
    assert np.array_equal(own.freeze({}, sc, centre).extras["zmp_d_world"][:, 0], np.arange(6.0))
    # a tick without zmp_d, or recorded without the foot placements, has none
    rec.add(0.0, states[0].as_vector(), np.zeros(14), _contacts(), 0, 0, {"theta": 0.0}, kin)
    rec.add(0.0, states[0].as_vector(), np.zeros(14), _contacts(), 0, 0, {"zmp_d": zd})
    tail = rec.freeze({}, sc, centre).extras["zmp_d_world"][-2:]
    assert np.isnan(tail).all()
