"""The simulation loop's own rules (engine-neutral): a controller that ends the run."""

from __future__ import annotations

import stridelab as sl
from stridelab.core.simulation import END_REASONS, simulate


def _stand(robot):
    return sl.make_controller("stand", robot)


def _plant(robot):
    return sl.make_plant("pinocchio", robot, sl.PlantSettings(dt=1e-3))


class _Method:
    """Wraps a controller; ``finished()`` says why after ``n`` ticks."""

    def __init__(self, inner, n, attr=False):
        self._inner, self._n, self._k, self._attr = inner, n, 0, attr
        self.finished = None if attr else self._method

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def torques(self, state, contacts, t):
        self._k += 1
        if self._attr and self._k >= self._n:
            self.finished = "target reached"
        return self._inner.torques(state, contacts, t)

    def _method(self):
        return "target reached" if self._k >= self._n else ""


def test_controller_finished_ends_the_run_as_done_not_a_fall():
    robot = sl.RobotParams()
    assert "done" in END_REASONS
    for attr in (False, True):
        ctrl = _Method(_stand(robot), 20, attr=attr)
        res = simulate(_plant(robot), ctrl, sl.RobotState.standing(robot), "right",
                       duration=0.2)
        assert res.reason == "done" and res.detail == "target reached"
        assert not res.fell
        # the torques of the 20th tick are not applied: 19 ticks recorded
        assert len(res.trajectory) == 19
        assert res.trajectory.events[-1]["reason"] == "done"


def test_no_finished_runs_the_duration():
    robot = sl.RobotParams()
    res = simulate(_plant(robot), _stand(robot), sl.RobotState.standing(robot), "right",
                   duration=0.02)
    assert res.reason == "duration" and len(res.trajectory) == 20
