"""Shared set-up of the walking benchmarks: the plant, controller and initial state that
`analysis.walking.walk` builds (same defaults), and the per-tick snapshots of the Pinocchio
plant along a walk (to time its step from real walking states, grouped by active corners)."""

from __future__ import annotations

import numpy as np

from stridelab.analysis.walking import initial_state, walk_settings
from stridelab.controllers.reference_gait import ReferenceGait
from stridelab.controllers.wang2012 import parse_m1
from stridelab.core.plant import PlantSettings
from stridelab.core.registry import make_controller, make_plant
from stridelab.core.robot import RobotParams
from stridelab.core.stance import StanceChain


def rig(backend: str, dt: float | None = None, perturb=None, **options):
    """(plant, controller, initial state, duration of one step) as `walk` builds them."""
    robot = RobotParams()
    gait = ReferenceGait.load()
    dt, sink, opts = walk_settings(backend, dt, None, options)
    ctrl = make_controller("wang2012", robot, reference=gait, m1=parse_m1("default").tolist())
    s0 = initial_state(StanceChain(robot), gait, perturb, sink=sink)
    plant = make_plant(backend, robot, PlantSettings(dt=dt), **opts)
    return plant, ctrl, s0, gait.duration


def step_snapshots(steps: int = 2, dt: float | None = None, **options):
    """Walk ``steps`` steps on Pinocchio; per tick (snapshot before the step, torques)."""
    from stridelab.core.simulation import simulate

    plant, ctrl, s0, T = rig("pinocchio", dt, **options)
    out = []
    orig = plant.step

    def step(tau):
        out.append((plant.snapshot(), np.array(tau, float)))
        orig(tau)

    plant.step = step
    simulate(plant, ctrl, s0, "right", steps * T * 1.6 + 0.5, max_steps=steps)
    del plant.step
    return plant, out
