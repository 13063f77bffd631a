"""Cross-engine properties on every backend (hypothesis), and a deliberately wrong backend
that the properties catch."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings

from stridelab.core.errors import CapabilityMissing
from stridelab.core.plant import PlantSettings
from stridelab.core.registry import host, make_plant
from stridelab.core.robot import Body, RobotParams
from stridelab.testing.properties import KNOWN_DIFFERENCES, PROPERTIES, run_property

BACKENDS = ("pybullet", "dart", "pinocchio")
ROBOT = RobotParams()

@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", sorted(PROPERTIES))
def test_property(name, backend):
    prop = PROPERTIES[name]
    cls = host().backend(backend)
    if prop.capability and prop.capability not in cls.capabilities:
        pytest.skip(f"{backend} does not declare {prop.capability}")
    known = KNOWN_DIFFERENCES.get(name, {}).get(backend)

    def make(**kw):
        return make_plant(backend, ROBOT, PlantSettings(**kw))

    worst = []

    # derandomized and without shrinking: every example costs a simulation, and a failing
    # one is reported with the measured figure and its detail, which is what one debugs
    @settings(max_examples=prop.max_examples, deadline=None, derandomize=True,
              phases=[Phase.explicit, Phase.generate], database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
    @given(prop.strategy(ROBOT))
    def check(example):
        m = prop.check(make, example)
        worst.append(m.discrepancy)
        if known is None:
            assert m.passed, f"{name} on {backend}: {m.discrepancy:.3e} > {m.tolerance:.1e} " \
                             f"({prop.reason}): {m.detail}"

    check()
    if known is not None:
        bound, why = known
        measured = float(np.max(worst))
        print(f"{name} on {backend}: measured {measured:.3g} (known difference: {why})")
        assert measured <= bound, f"{name} on {backend}: {measured:.3g} > {bound} ({why})"


def _perturbed(robot: RobotParams) -> RobotParams:
    t = robot.thigh
    return dataclasses.replace(robot, thigh=Body(t.mass * 1.05, t.com, t.inertia))


def _wrong_mass_factory():
    """A Pinocchio plant whose engine carries a 5 % heavier thigh than the robot it claims."""
    cls = host().backend("pinocchio")

    class WrongMass(cls):
        name = "wrong-mass"

        def __init__(self, robot, settings, **options):
            super().__init__(_perturbed(robot), settings, **options)
            self.robot = robot

    return lambda **kw: WrongMass(ROBOT, PlantSettings(**kw))


def _swapped_joints_factory():
    """A Pinocchio plant that exchanges the right knee and right hip pitch channels."""
    cls = host().backend("pinocchio")
    swap = np.arange(14)
    swap[[2, 3]] = [3, 2]

    class Swapped(cls):
        name = "swapped-joints"

        def reset(self, state):
            super().reset(state.replace(q=state.q[swap], dq=state.dq[swap]))

        def state(self):
            s = super().state()
            return s.replace(q=s.q[swap], dq=s.dq[swap])

        def step(self, torques):
            super().step(np.asarray(torques)[swap])

    return lambda **kw: Swapped(ROBOT, PlantSettings(**kw))


@pytest.mark.parametrize("factory", [_wrong_mass_factory, _swapped_joints_factory],
                         ids=["mass+5%", "swapped-joints"])
def test_wrong_backend_is_caught(factory):
    make = factory()
    caught = []
    for name in ("one_step", "mass_matrix"):
        try:
            rep = run_property(PROPERTIES[name], "fixture", examples=5, seed=1, make=make)
        except CapabilityMissing:
            continue
        caught.append((name, rep.passed, rep.worst))
    assert any(not passed for _, passed, _ in caught), caught
