"""Walking controllers: one `wang2012` tick and one `computed-torque` tick, each with and
without the diagnostics the loop records, and the real-time factor of a 2-step walk on each
backend.

A tick is what the simulation loop asks of the controller every time step:
``torques(state, contacts, t)`` (coordinates, the 14 rows, the solve, inverse dynamics), then
``diagnostics()`` (the desired ZMP in the sole frame, θ, the q2 error, the model's ground
wrench; the trajectory derives the desired ZMP in world after the run). Each call takes
the next of 64 states along a step of the reference gait (θ changes every tick as in a run,
so the gait's per-θ memo never answers); the left-stance cases take their mirror images.
Issue 14's targets: the `wang2012` tick (torques) within 50 µs, its diagnostics within
10 µs. The walk cases (``number=1``) time a whole ``walk(backend, "wang2012", 2)`` with the
backend's walk defaults and print its real-time factor (simulated / wall time); a backend
that is not installed is skipped with its error.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stridelab.analysis.walking import walk
from stridelab.controllers.computed_torque import ComputedTorqueController
from stridelab.controllers.reference_gait import ReferenceGait
from stridelab.controllers.wang2012 import Wang2012Controller
from stridelab.core.plant import FootContact
from stridelab.core.robot import RobotParams
from stridelab.core.stance import StanceChain, StanceCoordinates, mirror_state


def _step_states(chain: StanceChain, gait: ReferenceGait, n: int = 64):
    """States of the reference gait at n instants of the first 90 % of a step."""
    out = []
    for t in np.linspace(0.0, 0.9 * gait.duration, n):
        q, dq = gait.q_of_time(t), gait.dq_of_time(t)
        out.append(
            chain.to_state(
                StanceCoordinates(
                    "right",
                    np.asarray(q, float),
                    np.asarray(dq, float),
                    pin.SE3.Identity(),
                    np.zeros(6),
                )
            )
        )
    return out


def _cycling(ctrl, states, contacts, diagnostics: bool = False):
    it = [0]

    def tick():
        i = it[0] = (it[0] + 1) % len(states)
        ctrl.torques(states[i], contacts, 0.0)
        if diagnostics:
            ctrl.diagnostics()

    return tick


def _walk_case(backend: str):
    def run():
        r = walk(backend, "wang2012", 2)
        m = r.metrics
        print(
            f"    walk {backend}: {m['steps_completed']} steps, {m['reason']}, "
            f"real-time factor {m['realtime_factor']:.3f}"
        )

    return run


def cases():
    robot = RobotParams()
    gait = ReferenceGait.load()
    chain = StanceChain(robot)
    states = _step_states(chain, gait)
    contacts = {
        s: FootContact(s, s == "right", np.zeros(6), np.zeros(3)) for s in ("right", "left")
    }
    w = Wang2012Controller(robot, reference=gait, m1={1: 2.0})
    w.reset(states[0], "right")
    ct = ComputedTorqueController(robot, reference=gait)
    ct.reset(states[0], "right")
    yield "walk: wang2012 tick (torques, states along a step)", _cycling(w, states, contacts), 200
    yield (
        "walk: wang2012 tick + diagnostics",
        _cycling(w, states, contacts, diagnostics=True),
        200,
    )
    w.torques(states[1], contacts, 0.0)
    yield "walk: wang2012 diagnostics (after a tick)", w.diagnostics, 200
    left = [mirror_state(s) for s in states]
    wl = Wang2012Controller(robot, reference=gait, m1={1: 2.0})
    wl.reset(left[0], "left")
    yield (
        "walk: wang2012 tick + diagnostics, left stance",
        _cycling(wl, left, contacts, diagnostics=True),
        200,
    )
    yield (
        "walk: computed-torque tick (torques, states along a step)",
        _cycling(ct, states, contacts),
        200,
    )
    yield (
        "walk: computed-torque tick + diagnostics",
        _cycling(ct, states, contacts, diagnostics=True),
        200,
    )
    for b in ("pinocchio", "pybullet", "dart"):
        yield f"walk: wang2012 2 steps on {b} (prints real-time factor)", _walk_case(b), 1
