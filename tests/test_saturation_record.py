"""The loop records the actuators' saturation (issue 20): per tick which joints were commanded
beyond the plant's limit, the limits in the trajectory's meta, what the engine applied, and a
summary in the run's figures; saved and loaded with the trajectory."""

from __future__ import annotations

import numpy as np
import pytest

import stridelab as sl
from stridelab.core.controller import Controller
from stridelab.core.robot import JOINT_NAMES
from stridelab.core.simulation import simulate
from stridelab.core.trajectory import Trajectory

ROBOT = sl.RobotParams()
#: commanded torques (N m): alternately 3 and 12, so an 8 N m limit saturates every other joint
COMMAND = np.where(np.arange(14) % 2 == 0, 3.0, 12.0) * np.where(np.arange(14) % 4 < 2, 1, -1)


class _Constant(Controller):
    name = "constant"

    def torques(self, state, contacts, t):
        return COMMAND.copy()


@pytest.mark.parametrize("backend", ["pinocchio", "pybullet", "dart"])
def test_a_low_limit_is_recorded_tick_by_tick_and_summarised(backend, tmp_path):
    plant = sl.make_plant(backend, ROBOT, sl.PlantSettings(dt=1e-3, torque_limit=8.0))
    try:
        res = simulate(plant, _Constant(ROBOT), sl.RobotState.standing(ROBOT), "right", 0.03)
    finally:
        plant.close()
    tr = res.trajectory
    assert tr.meta["torque_limits"] == [8.0] * 14
    expected = np.abs(tr.torques) > 8.0
    # the loop's record is the plant's own `saturated`, which is |commanded| > limit
    assert np.array_equal(tr.saturated, expected)
    # the odd joints, on every tick
    assert np.array_equal(expected, np.broadcast_to(np.arange(14) % 2 == 1, expected.shape))
    assert np.all(np.abs(tr.applied_torques) <= 8.0)
    s = res.summary()["saturation"]
    assert s["ticks"] == int(expected.any(axis=1).sum())
    assert s["per_joint"] == {
        JOINT_NAMES[j]: int(expected[:, j].sum()) for j in range(14) if expected[:, j].any()
    }
    assert s["max_torque_over_limit"] == pytest.approx(np.abs(tr.torques).max() / 8.0)
    back = Trajectory.load(tr.save(tmp_path / "run.npz"))
    assert np.array_equal(back.saturated, tr.saturated)
    assert back.saturation() == tr.saturation()


def test_the_robots_limit_by_default_and_none_lifts_it():
    for limit, expected in (("robot", ROBOT.limits.effort), ("none", None)):
        plant = sl.make_plant("pinocchio", ROBOT, sl.PlantSettings(dt=1e-3, torque_limit=limit))
        res = simulate(plant, _Constant(ROBOT), sl.RobotState.standing(ROBOT), "right", 0.005)
        lim = res.trajectory.meta["torque_limits"]
        assert lim == [expected] * 14
        # 12 N m is far below 150 N m: nothing saturates
        assert res.summary()["saturation"]["ticks"] == 0


def test_a_file_written_before_the_limits_loads_with_no_saturation(tmp_path):
    plant = sl.make_plant("pinocchio", ROBOT, sl.PlantSettings(dt=1e-3))
    tr = simulate(
        plant, sl.make_controller("stand", ROBOT), sl.RobotState.standing(ROBOT), "right", 0.005
    ).trajectory
    path = tr.save(tmp_path / "old.npz")
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if k != "saturated"}
    old = tmp_path / "older.npz"
    np.savez(old, **arrays)
    back = Trajectory.load(old)
    assert back.saturated.shape == (len(tr), 14) and not back.saturated.any()


def test_take_slices_every_per_tick_array_saturation_included():
    """`Trajectory.take` (the viewer's head of a run, the report's decimation) keeps the
    per-tick saturation aligned with the states it keeps."""
    plant = sl.make_plant("pinocchio", ROBOT, sl.PlantSettings(dt=1e-3, torque_limit=8.0))
    tr = simulate(plant, _Constant(ROBOT), sl.RobotState.standing(ROBOT), "right", 0.01).trajectory
    idx = np.array([0, 3, 9])
    part = tr.take(idx)
    assert len(part) == 3 and part.saturated.shape == (3, 14)
    assert np.array_equal(part.saturated, tr.saturated[idx])
    assert np.array_equal(part.states, tr.states[idx])
    head = tr.take(slice(0, 4))
    assert len(head) == 4 and len(head.saturated) == 4 and head.events == tr.events
