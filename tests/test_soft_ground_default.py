"""The default soft ground (core/grounds.py) is one the robot stands on, on one leg; the former
default (GroundModel's own 3.4e4 N/m, 300 N s/m) is still reachable by parameters, and on it
the one-legged robot tips its sole past the walking loop's flat-foot limit."""

from __future__ import annotations

import numpy as np
import pytest

import stridelab as sl
from stridelab.controllers.stand import StandController
from stridelab.core.grounds import SOFT_DAMPING, SOFT_STIFFNESS
from stridelab.core.models import FloatingModel
from stridelab.core.plant import GroundModel
from stridelab.core.registry import make_ground
from stridelab.core.simulation import LoopSettings, simulate
from stridelab.testing.conformance import one_leg_posture

ROBOT = sl.RobotParams()
OLD = {"stiffness": 3.4e4, "damping": 300.0}


def test_default_and_old_grounds():
    g = make_ground("soft")
    assert (g.kind, g.stiffness, g.damping) == ("soft", SOFT_STIFFNESS, SOFT_DAMPING)
    old = make_ground("soft", **OLD)
    assert (old.stiffness, old.damping) == (GroundModel.stiffness, GroundModel.damping)
    # the damping ratio c / (2 sqrt(n k m)) is the old ground's, to the rounding of c (0.1 %)
    assert g.damping / np.sqrt(g.stiffness) == pytest.approx(
        old.damping / np.sqrt(old.stiffness), rel=1e-3
    )


def _one_leg_tilt(ground: GroundModel, roll_rate: float = 0.05, duration: float = 2.5):
    """Largest tilt (m) across the right sole of the robot standing on it alone under the
    `stand` controller, started with a roll rate ``roll_rate`` (rad/s) on the torso."""
    q = one_leg_posture(ROBOT)
    st0 = FloatingModel(ROBOT).standing_state(q)
    sink = ROBOT.total_mass * 9.81 / (4 * ground.stiffness)
    st0 = sl.RobotState(
        st0.base_pos - [0, 0, sink],
        st0.base_quat,
        st0.base_lin_vel,
        np.array([roll_rate, 0.0, 0.0]),
        st0.q,
        st0.dq,
    )
    plant = sl.make_plant("pinocchio", ROBOT, sl.PlantSettings(dt=5e-4, ground=ground))
    with plant:
        res = simulate(plant, StandController(ROBOT, posture=q), st0, "right", duration=duration)
    z = res.trajectory.sole_corners[:, 0, :, 2]
    return res, float(np.ptp(z, axis=1).max())


def test_one_legged_robot_stands_on_the_default_but_not_on_the_old():
    """A 0.05 rad/s roll kick, 2.5 s: on the default ground the sole tilts 0.146 mm
    (measured), a tenth of the 1.5 mm at which the loop calls a stance foot rotated
    (`LoopSettings.max_stance_lift`); on the old one it passes that at 1.9 s, 1.76 mm at 2.4 s
    (its roll stiffness under one sole, 4 k (w/2)² = 218 N m/rad, is the robot's m g h)."""
    limit = LoopSettings().max_stance_lift
    res, tilt = _one_leg_tilt(make_ground("soft"))
    assert res.reason == "duration"
    assert tilt < 0.2 * limit
    _, tilt_old = _one_leg_tilt(make_ground("soft", **OLD))
    assert tilt_old > limit
