"""PyBullet backend: one step of the standing robot, one foot_contacts() call, and the rest.

Set-up (plant construction, 0.5 s of settling) happens here and is not timed. The standing
robot is held by a joint PD whose gains are capped by each joint's effective inertia (see
tests/test_backend_pybullet.py); computing it costs a few microseconds of each step case.
The plants stay open for the life of the process (the harness times the cases after
``cases()`` returns).
"""

from __future__ import annotations

import numpy as np

from stridelab.backends.pybullet import PyBulletPlant
from stridelab.core.models import FloatingModel
from stridelab.core.plant import GroundModel, PlantSettings
from stridelab.core.robot import N_JOINTS, RobotParams
from stridelab.core.state import RobotState


def _gains(robot: RobotParams, dt: float) -> tuple[np.ndarray, np.ndarray]:
    M = FloatingModel(robot).mass_matrix(RobotState.standing(robot))
    ieff = 1.0 / np.diag(np.linalg.inv(M))[6:]
    return np.minimum(2000.0, 0.5 * ieff / dt**2), np.minimum(50.0, 0.2 * ieff / dt)


def _standing(robot: RobotParams, ground: str, kp, kd) -> PyBulletPlant:
    p = PyBulletPlant(robot, PlantSettings(ground=GroundModel(ground)))
    p.reset(RobotState.standing(robot))
    for _ in range(500):
        s = p.state()
        p.step(-kp * s.q - kd * s.dq)
    return p


def cases():
    robot = RobotParams()
    kp, kd = _gains(robot, PlantSettings().dt)
    rigid = _standing(robot, "rigid", kp, kd)
    soft = _standing(robot, "soft", kp, kd)

    def step(p: PyBulletPlant):
        def fn():
            s = p.state()
            p.step(-kp * s.q - kd * s.dq)

        return fn

    def contacts():
        # foot_contacts() caches its answer and the contact query until the next step
        rigid._contacts = rigid._by_link = None
        rigid.foot_contacts()

    def body_contacts():
        rigid._by_link = None  # the query it shares with foot_contacts(), cached per step
        rigid.body_contacts()

    def contacts_and_points():
        contacts()
        return [c.points for c in rigid.foot_contacts().values()]  # built on first reading

    snap = rigid.snapshot()

    def snapshot_restore():
        rigid.restore(snap)
        rigid.snapshot()

    air = PyBulletPlant(robot, PlantSettings())
    air.reset(RobotState.standing(robot, base_pos=(0.0, 0.0, 1e3)))
    zero = np.zeros(N_JOINTS)

    yield "pybullet: step, standing robot, rigid ground (incl. PD)", step(rigid), 500
    yield "pybullet: step, standing robot, soft ground (incl. PD)", step(soft), 500
    yield "pybullet: step, robot in the air, zero torques", lambda: air.step(zero), 500
    yield "pybullet: foot_contacts(), standing robot", contacts, 500
    yield "pybullet: foot_contacts() + .points, standing robot", contacts_and_points, 500
    yield "pybullet: body_contacts(), standing robot", body_contacts, 500
    yield "pybullet: reset(state)", lambda: air.reset(air.state()), 200
    yield "pybullet: restore(snapshot) + snapshot()", snapshot_restore, 100
    yield "pybullet: mass_matrix() (20x20, world coords)", rigid.mass_matrix, 200
    yield "pybullet: bias_forces()", rigid.bias_forces, 200
