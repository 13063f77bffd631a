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
        res = simulate(_plant(robot), ctrl, sl.RobotState.standing(robot), "right", duration=0.2)
        assert res.reason == "done" and res.detail == "target reached"
        assert not res.fell
        # the torques of the 20th tick are not applied: 19 ticks recorded
        assert len(res.trajectory) == 19
        assert res.trajectory.events[-1]["reason"] == "done"


def test_no_finished_runs_the_duration():
    robot = sl.RobotParams()
    res = simulate(
        _plant(robot), _stand(robot), sl.RobotState.standing(robot), "right", duration=0.02
    )
    assert res.reason == "duration" and len(res.trajectory) == 20
    assert 0 < res.wall_time < 60 and res.realtime_factor > 0


def test_profile_sums_the_phases_of_every_tick():
    robot = sl.RobotParams()
    prof = {}
    res = simulate(
        _plant(robot),
        _stand(robot),
        sl.RobotState.standing(robot),
        "right",
        duration=0.02,
        profile=prof,
    )
    assert prof["ticks"] == len(res.trajectory) == 20
    assert set(prof) >= {
        "state",
        "contacts",
        "checks",
        "body",
        "controller",
        "diagnostics",
        "record",
        "step",
    }
    assert all(v >= 0 for v in prof.values())


def test_derived_fields_are_the_per_tick_formulas_bit_for_bit():
    """The loop records raw arrays and derives ZMP and sole corners after the run: they
    must be the numbers of the per-tick formulas (`combined_wrench` about the stance sole
    centre + `zmp_from_wrench`; forward kinematics + foot frame placement) exactly."""
    import numpy as np

    import stridelab.backends.pinocchio as bp
    from stridelab.analysis.walking import walk
    from stridelab.core.contact_geometry import combined_wrench, zmp_from_wrench
    from stridelab.core.models import FloatingModel
    from stridelab.core.robot import SIDES

    seen = []  # the sole centres the plant reported at each tick

    orig = bp.PinocchioPlant.foot_contacts

    def foot_contacts(self):
        c = orig(self)
        seen.append((self.time, [c[s].origin.copy() for s in SIDES]))
        return c

    bp.PinocchioPlant.foot_contacts = foot_contacts
    try:
        tr = walk("pinocchio", "wang2012", 1).sim.trajectory
    finally:
        bp.PinocchioPlant.foot_contacts = orig
    origins = {t: o for t, o in seen}
    fm = FloatingModel(sl.RobotParams())
    sc = fm.robot.sole_corners_in_foot()
    n_zmp = 0
    for i in range(0, len(tr), 7):
        o = origins[tr.time[i]]
        st = int(tr.stance[i])
        zmp = np.full(3, np.nan)
        if tr.in_contact[i].any():
            total = combined_wrench(tr.wrenches[i], o, o[st])
            if total[2] > 1e-6:
                zmp = zmp_from_wrench(total, o[st])
                n_zmp += 1
        assert np.array_equal(zmp, tr.zmp[i], equal_nan=True)
        fm.update(tr.state(i))
        for j, side in enumerate(SIDES):
            M = fm.data.oMf[fm.foot_frame[side]]
            assert np.array_equal((M.rotation @ sc.T).T + M.translation, tr.sole_corners[i, j])
    assert n_zmp > 100
