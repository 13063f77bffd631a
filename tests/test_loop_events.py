"""The loop's event stream: controllers (`on_event`) and observers hear every step start,
section crossing and touchdown, and how the run ended; listening changes nothing."""

from __future__ import annotations

import numpy as np

from stridelab.analysis.walking import initial_state, poincare_crossings
from stridelab.controllers.reference_gait import ReferenceGait
from stridelab.core.plant import PlantSettings
from stridelab.core.registry import make_controller, make_plant
from stridelab.core.robot import RobotParams
from stridelab.core.simulation import simulate
from stridelab.core.stance import StanceChain

ROBOT = RobotParams()
GAIT = ReferenceGait.load()


def _walk(observers=(), steps=2):
    chain = StanceChain(ROBOT)
    ctrl = make_controller("wang2012", ROBOT, reference=GAIT, m1="default")
    heard = []
    ctrl.on_event = heard.append  # the controller's own hook, per instance
    with make_plant("pinocchio", ROBOT, PlantSettings(dt=5e-4)) as plant:
        sim = simulate(
            plant,
            ctrl,
            initial_state(chain, GAIT, {"q2": 0.01}),
            "right",
            3.0,
            max_steps=steps,
            observers=observers,
        )
    return sim, heard, ctrl


def test_events_in_order_to_the_controller_and_the_observers():
    seen = []
    sim, heard, ctrl = _walk([seen.append])
    kinds = [e.kind for e in seen]
    assert kinds == [
        "step_started",
        "section_crossed",
        "touchdown",
        "step_started",
        "section_crossed",
        "touchdown",
        "step_started",
        "end",
    ]
    assert [e.kind for e in heard] == kinds  # the controller hears the same stream
    assert [e.step for e in seen if e.kind == "touchdown"] == [1, 2]
    assert seen[3].stance == "left"  # the legs were exchanged before step 1 started
    # the section event is the first tick at or past θ*: the interpolated crossing of the
    # recorded trajectory lies within that tick (dt = 0.5 ms)
    secs = poincare_crossings(sim.trajectory, StanceChain(ROBOT), ctrl.theta_section)
    for ev, sec in zip([e for e in seen if e.kind == "section_crossed"], secs, strict=True):
        assert ev.info["theta"] >= ctrl.theta_section
        assert 0.0 <= ev.time - sec["time"] <= 5e-4 + 1e-12
        assert abs(ev.info["x"][0] - sec["x"][0]) < 1e-4  # q2 moves ~0.1 rad/s
    recorded = [e["kind"] for e in sim.trajectory.events]
    assert recorded.count("section_crossed") == 2 and recorded[-1] == "end"


def test_listening_changes_nothing():
    a, _, _ = _walk(steps=1)
    b, _, _ = _walk([lambda e: None], steps=1)
    assert np.array_equal(a.trajectory.states, b.trajectory.states)
