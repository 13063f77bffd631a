"""Walking controllers: one `wang2012` tick and one `computed-torque` tick at a mid-step state
of the reference gait, and the real-time factor of a 2-step walk on each backend.

A tick is what the simulation loop asks of the controller every millisecond:
``torques(state, contacts, t)`` (coordinates, the 14 rows, the solve, inverse dynamics).
Issue 8's target for the `wang2012` tick is a median under 150 µs. The walk cases
(``number=1``) time a whole ``walk(backend, "wang2012", 2)`` and print its real-time factor
(simulated / wall time); a backend that is not installed is skipped with its error.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stridelab.analysis.reference_gait import ReferenceGait
from stridelab.analysis.walking import walk
from stridelab.controllers.computed_torque import ComputedTorqueController
from stridelab.controllers.wang2012 import Wang2012Controller
from stridelab.core.plant import FootContact
from stridelab.core.robot import RobotParams
from stridelab.core.stance import StanceChain, StanceCoordinates


def _mid_step_state(chain: StanceChain, gait: ReferenceGait):
    t = 0.3 * gait.duration
    q = gait.h(float(gait.theta_i + 0.3 * (gait.theta_f - gait.theta_i)))
    dq = gait.dq_of_time(t)
    return chain.to_state(StanceCoordinates("right", q, dq, pin.SE3.Identity(), np.zeros(6)))


def _walk_case(backend: str):
    def run():
        r = walk(backend, "wang2012", 2)
        m = r.metrics
        print(f"    walk {backend}: {m['steps_completed']} steps, {m['reason']}, "
              f"real-time factor {m['realtime_factor']:.3f}")
    return run


def cases():
    robot = RobotParams()
    gait = ReferenceGait.load()
    chain = StanceChain(robot)
    state = _mid_step_state(chain, gait)
    contacts = {s: FootContact(s, s == "right", np.zeros(6), np.zeros(3)) for s in
                ("right", "left")}
    w = Wang2012Controller(robot, reference=gait, m1={6: 5.0})
    w.reset(state, "right")
    ct = ComputedTorqueController(robot, reference=gait)
    ct.reset(state, "right")
    yield "walk: wang2012 tick (torques, mid-step)", lambda: w.torques(state, contacts, 0.0), 200
    yield "walk: computed-torque tick (torques, mid-step)", \
        lambda: ct.torques(state, contacts, 0.0), 200
    for b in ("pinocchio", "pybullet", "dart"):
        yield f"walk: wang2012 2 steps on {b} (prints real-time factor)", _walk_case(b), 1
