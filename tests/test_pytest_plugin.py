"""The pytest plugin: a user's test asking for `plant` runs on every selected backend."""

from __future__ import annotations

README_EXAMPLE = """
import stridelab as sl

def test_weight_is_carried(plant):
    plant.reset(sl.RobotState.standing(plant.robot))
    hold = sl.make_controller("stand", plant.robot)
    hold.reset(plant.state(), "right")
    for _ in range(300):
        plant.step(hold.torques(plant.state(), plant.foot_contacts(), plant.time))
    fz = sum(c.force[2] for c in plant.foot_contacts().values())
    weight = plant.robot.total_mass * 9.81
    assert abs(fz - weight) < 0.01 * weight
"""


def test_readme_example_runs_on_every_backend(pytester):
    pytester.makepyfile(README_EXAMPLE)
    r = pytester.runpytest_subprocess("-q", "-p", "no:cacheprovider")
    r.assert_outcomes(passed=3)
    r.stdout.fnmatch_lines(["*3 passed*"])


def test_backend_option_and_capability_marker(pytester):
    pytester.makepyfile("""
import pytest

@pytest.mark.stridelab_requires("soft_contact")
def test_soft(plant):
    assert "soft_contact" in plant.capabilities

def test_any(plant_factory):
    p = plant_factory(dt=5e-4)
    assert p.dt == 5e-4
""")
    r = pytester.runpytest_subprocess("-q", "--stridelab-backends=dart,pinocchio")
    # dart lacks soft_contact: skipped by capability, not by name
    r.assert_outcomes(passed=3, skipped=1)


def test_unknown_backend_is_a_usage_error(pytester):
    pytester.makepyfile("def test_x(plant):\n    pass\n")
    r = pytester.runpytest_subprocess("--stridelab-backends=nope")
    assert r.ret != 0
    r.stderr.fnmatch_lines(["*unknown backend 'nope'; valid: dart, pinocchio, pybullet*"])


PLUGIN_ENGINE_CONFTEST = '''
from stridelab import hookimpl
from stridelab.core.registry import host

_base = host().backend("pinocchio")


class MyEngine(_base):
    """A fourth engine, outside stridelab: the reference engine under another name."""

    name = "myengine"


class _Plugin:
    @hookimpl
    def stridelab_register_backends(self, register):
        register("myengine", MyEngine)


host().register(_Plugin(), name="myengine-plugin")
'''


def test_a_plugin_engine_gets_the_whole_suite(pytester):
    """`--stridelab-backends=myengine` runs stridelab's whole suite (`testing.suite`) on an
    engine registered by a plugin outside stridelab: every conformance check on both grounds
    and every cross-engine property."""
    pytester.makeconftest(PLUGIN_ENGINE_CONFTEST)
    pytester.makepyfile(test_suite="from stridelab.testing.suite import *  # noqa\n")
    r = pytester.runpytest_subprocess(
        "-q", "-rs", "-p", "no:cacheprovider", "--stridelab-backends=myengine"
    )
    outcomes = r.parseoutcomes()
    assert outcomes.get("failed", 0) == 0, r.stdout.str()[-3000:]
    from stridelab.testing.conformance import CHECKS
    from stridelab.testing.properties import PROPERTIES

    # every check on both grounds (the engine declares soft_contact), every property; a
    # check needing a capability the engine lacks is skipped by capability, never by name
    ran = outcomes.get("passed", 0) + outcomes.get("skipped", 0)
    assert ran == 2 * len(CHECKS) + len(PROPERTIES), outcomes
    assert outcomes.get("passed", 0) >= 2 * (len(CHECKS) - 1) + len(PROPERTIES), outcomes
