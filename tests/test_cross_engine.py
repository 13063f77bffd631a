"""Cross-engine properties on every backend (hypothesis), and a deliberately wrong backend
that the properties catch."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from stridelab.core.errors import CapabilityMissing
from stridelab.core.plant import PlantSettings
from stridelab.core.registry import host
from stridelab.core.robot import Body, RobotParams
from stridelab.testing.properties import PROPERTIES, known_difference, run_property
from stridelab.testing.suite import test_property  # noqa: F401 - collected here

ROBOT = RobotParams()


def test_the_builtin_engines_declare_their_known_differences():
    """Known differences come from the engines' plugins (the hook), with bound and reason."""
    assert known_difference("impact", "pybullet")[0] == 80.0
    assert known_difference("slide", "dart")[0] == 8.0
    assert known_difference("impact", "pinocchio") is None


def test_a_plugin_declares_a_known_difference():
    """A plugin's declaration reaches the suite's verdict (a `Report` of that check on that
    backend reads ``known`` under the bound and ``FAIL`` past it), and leaves with it."""
    from stridelab.core.hookspecs import hookimpl
    from stridelab.testing.properties import Report

    class Plug:
        @hookimpl
        def stridelab_register_known_differences(self, register):
            register("standing_cop", "myengine", 0.01, "a test engine's CoP estimate")

    name = host().register(Plug(), name="test-known")
    try:
        assert known_difference("standing_cop", "myengine") == (
            0.01,
            "a test engine's CoP estimate",
        )
        assert Report("standing_cop", "myengine", worst=0.005, passed=False).verdict == "known"
        assert Report("standing_cop", "myengine", worst=0.02).verdict == "FAIL"
    finally:
        host().unregister(name)
    assert known_difference("standing_cop", "myengine") is None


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


@pytest.mark.parametrize(
    "factory", [_wrong_mass_factory, _swapped_joints_factory], ids=["mass+5%", "swapped-joints"]
)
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
