"""The DART backend: one step of the standing robot with each LCP solver, one foot_contacts().

The robot stands on both flat soles (ODE detector: 4 contact points per sole, 8 in the LCP),
settled for 0.5 s under the joint PD of tests/test_backend_dart.py; each timed step applies
the PD torque of the settled state and every 100 steps the settled snapshot is restored (the
restore is amortised into the figure, about 0.2 us per step), so the robot never drifts from
the posture being measured.
"""

from __future__ import annotations

import numpy as np

from stridelab.core.models import FloatingModel
from stridelab.core.plant import PlantSettings
from stridelab.core.registry import make_plant
from stridelab.core.robot import N_JOINTS, RobotParams
from stridelab.core.state import RobotState

KP = 2000.0


def _kd(robot: RobotParams, dt: float) -> np.ndarray:
    model = FloatingModel(robot)
    M = model.mass_matrix(RobotState.standing(robot))
    m = 1.0 / np.diag(np.linalg.inv(M))[6:]
    return np.minimum(50.0, 0.5 * m / dt)


def _standing(solver: str, robot: RobotParams):
    p = make_plant("dart", settings=PlantSettings(), lcp_solver=solver)
    kd = _kd(robot, p.dt)
    p.reset(RobotState.standing(robot))
    for _ in range(500):
        s = p.state()
        p.step(-KP * s.q - kd * s.dq)
    s = p.state()
    return p, -KP * s.q - kd * s.dq


def _stepper(plant, tau):
    snap = plant.snapshot()
    count = [0]

    def step():
        count[0] += 1
        if count[0] % 100 == 0:
            plant.restore(snap)
        plant.step(tau)

    return step


def cases():
    robot = RobotParams()
    for solver in ("dantzig", "pgs"):
        p, tau = _standing(solver, robot)
        yield f"dart: step, standing robot (8 contacts), {solver}", _stepper(p, tau), 200

    p, tau = _standing("dantzig", robot)
    p.step(tau)

    def contacts():
        p._contacts = None  # drop the per-step cache: time the full report of one step
        return p.foot_contacts()

    def contacts_and_points():
        return [c.points for c in contacts().values()]  # built on first reading

    def state():
        p._state = None  # state() builds one state per step and caches it
        return p.state()

    yield "dart: foot_contacts() of one step (standing, 8 points)", contacts, 500
    yield "dart: foot_contacts() + .points (standing, 8 points)", contacts_and_points, 500

    air = make_plant("dart")
    air.reset(RobotState.standing(robot, base_pos=(0.0, 0.0, 100.0)))
    yield "dart: step in the air (no contact)", _stepper(air, np.zeros(N_JOINTS)), 200
    yield "dart: state() (the one a step builds)", state, 1000
    yield "dart: the stderr capture around a step, alone", lambda: p._stderr.run(int), 1000
    yield "dart: mass_matrix() + bias_forces()", lambda: (p.mass_matrix(), p.bias_forces()), 200
    yield "dart: snapshot() + restore()", lambda: p.restore(p.snapshot()), 500
