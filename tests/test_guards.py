"""The loop's guards as pieces (core/guards.py) and run faults as failed runs: a caller's own
guard ends a run, a controller that raises or returns the wrong shape ends it as "error" with
the trajectory so far and the last good state, identically on every engine, and Ctrl-C
keeps what was computed."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import stridelab as sl
from stridelab.core.guards import Ending, Touchdown
from stridelab.core.plant import ContactPoint, FootContact
from stridelab.core.simulation import END_REASONS, RunInterrupted, simulate

ROBOT = sl.RobotParams()


def _run(backend, ctrl, duration=0.05, **kw):
    plant = sl.make_plant(backend, ROBOT, sl.PlantSettings(dt=1e-3))
    try:
        return simulate(plant, ctrl, sl.RobotState.standing(ROBOT), "right", duration, **kw)
    finally:
        plant.close()


class _Faulty:
    """The stand controller, which after ``n`` ticks raises, or returns 13 torques, or NaN."""

    def __init__(self, kind: str, n: int = 10) -> None:
        self._inner = sl.make_controller("stand", ROBOT)
        self.kind, self.n, self.k = kind, n, 0

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def torques(self, state, contacts, t):
        self.k += 1
        tau = self._inner.torques(state, contacts, t)
        if self.k <= self.n:
            return tau
        if self.kind == "raise":
            raise ZeroDivisionError("a bug in the law")
        if self.kind == "short":
            return tau[:13]
        return np.full(14, np.nan)


EXPECTED = {
    "raise": ("error", "controller raised ZeroDivisionError: a bug in the law"),
    "short": (
        "error",
        "controller returned torques of shape (13,), expected (14,) in canonical joint order",
    ),
    "nan": ("diverged", "controller returned non-finite torques"),
}


@pytest.mark.parametrize("kind", sorted(EXPECTED))
@pytest.mark.parametrize("backend", ["pinocchio", "pybullet", "dart"])
def test_a_controller_fault_is_the_same_failed_run_on_every_engine(backend, kind):
    res = _run(backend, _Faulty(kind, n=10))
    assert (res.reason, res.detail) == EXPECTED[kind]
    assert not res.fell
    # the ten good ticks are kept, the faulty one is not recorded
    assert len(res.trajectory) == 10
    assert res.trajectory.events[-1]["reason"] == EXPECTED[kind][0]
    # the end state is the last good one: finite, the robot still standing
    assert np.all(np.isfinite(res.end_state.as_vector()))
    assert res.end_state.base_pos[2] > 0.5 * ROBOT.leg_length


class _PastTime:
    def __init__(self, t_end):
        self.t_end = t_end
        self.seen = 0

    def check(self, tick):
        self.seen += 1
        if tick.t >= self.t_end:
            return Ending("done", f"past t = {self.t_end} s")
        return None


def test_a_callers_guard_ends_the_run_with_its_reason():
    g = _PastTime(0.0195)
    res = _run("pinocchio", sl.make_controller("stand", ROBOT), duration=0.1, guards=[g])
    assert (res.reason, res.detail) == ("done", "past t = 0.0195 s")
    # the guard sees every tick up to and including the one it ends: t = 0, 1 ms, ..., 20 ms
    # (time is a sum of 1 ms steps, so 20 ticks may land a rounding short of 0.0195 + 0.5 ms)
    assert g.seen == len(res.trajectory) + 1 == 21
    assert "done" in END_REASONS


class _Interrupt:
    def __init__(self, n):
        self._inner = sl.make_controller("stand", ROBOT)
        self.n, self.k = n, 0

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def torques(self, state, contacts, t):
        self.k += 1
        if self.k > self.n:
            raise KeyboardInterrupt
        return self._inner.torques(state, contacts, t)


def test_ctrl_c_raises_a_keyboard_interrupt_that_keeps_the_run_so_far():
    with pytest.raises(KeyboardInterrupt) as info:
        _run("pinocchio", _Interrupt(15), duration=0.1)
    assert isinstance(info.value, RunInterrupted)
    res = info.value.result
    assert res.reason == "interrupted" and len(res.trajectory) == 15
    assert res.trajectory.events[-1]["reason"] == "interrupted"


def _foot(side: str, fz: float, n_points: int) -> FootContact:
    pts = tuple(
        ContactPoint(np.zeros(3), np.array([0, 0, 1.0]), np.array([0, 0, fz / n_points]))
        for _ in range(n_points)
    )
    return FootContact(side, fz > 0, np.array([0.0, 0.0, fz, 0, 0, 0]), np.zeros(3), pts)


@settings(max_examples=200, deadline=None)
@given(air=st.integers(0, 120), wait=st.integers(0, 60), points=st.integers(1, 4))
def test_touchdown_fires_once_after_lift_off_and_a_flat_or_long_enough_landing(air, wait, points):
    # 1 ms ticks: ``air`` ticks unloaded, then loaded with ``points`` contact points for
    # ``wait`` ticks. The foot left the ground at tick 0; a landing counts once min_air has
    # passed since then (tick 50) and the sole is flat (≥ 3 points) or has been loaded for
    # max_wait since it counted (30 more ticks); it fires once.
    from stridelab.core.guards import Tick

    g = Touchdown(force=14.0, min_air=0.05, min_points=3, max_wait=0.03)
    state = sl.RobotState.standing(ROBOT)
    fired = []
    for k in range(air + wait):
        fz = 0.0 if k < air else 300.0
        contacts = {
            "right": _foot("right", 700.0, 4),
            "left": _foot("left", fz, points if fz else 0),
        }
        hit = g.check(Tick(k * 1e-3, state, state.as_vector(), contacts, "right", 0, True))
        if hit is not None:
            fired.append((k, hit))
    # the same comparisons in the same floats (t = k * 1e-3): 0.088 - 0.058 < 0.03 in binary
    k0 = next(k for k in range(air, 10**4) if k * 1e-3 - 0.0 >= 0.05)
    expect = (
        k0 if points >= 3 else next(k for k in range(k0, 10**4) if k * 1e-3 - k0 * 1e-3 >= 0.03)
    )
    if air == 0 or expect >= air + wait:
        assert fired == []
        return
    assert len(fired) == 1
    k, hit = fired[0]
    assert k == expect and hit.new_stance == "left" and hit.points == points
    assert hit.flat == (points >= 3)
    assert hit.wait == expect * 1e-3 - k0 * 1e-3
