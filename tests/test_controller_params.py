"""Declared controller parameters: `Controller.default_params` is checked by `make_controller`
(like a backend's options), so ``--param KEY=VALUE`` works for any controller, a plugin's too."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from stridelab.cli import main
from stridelab.controllers.wang2012 import Wang2012Controller
from stridelab.core.errors import InvalidInput
from stridelab.core.hookspecs import hookimpl
from stridelab.core.registry import host, make_controller


def test_unknown_parameter_names_the_valid_ones():
    with pytest.raises(
        InvalidInput,
        match=r"unknown parameter\(s\) epsilon for controller "
        r"'wang2012'; valid: .*eps, eps_yaw",
    ):
        make_controller("wang2012", epsilon=0.1)
    with pytest.raises(InvalidInput, match="valid: load_threshold, omega"):
        make_controller("stand", kp=3)


def test_eps_and_eps_yaw_are_wang2012_parameters():
    c = make_controller("wang2012", eps=0.05, eps_yaw=0)
    assert c.gains.eps == 0.05 and c.gains.eps_yaw is None  # 0: the paper's single ε
    d = make_controller("wang2012")
    assert d.gains.eps == 0.03 and d.gains.eps_yaw == 0.2  # Wang2012Gains() as before


def test_every_builtin_declares_what_its_constructor_takes():
    import inspect

    for name in ("stand", "wang2012", "wang2012-steer", "computed-torque"):
        cls = host().controller(name)
        sig = inspect.signature(cls.__init__)
        takes = {p for p in sig.parameters if p not in ("self", "robot", "kw")}
        if name == "wang2012-steer":  # its own, then wang2012's through **kw
            takes |= set(inspect.signature(Wang2012Controller.__init__).parameters) - {
                "self",
                "robot",
            }
        assert set(cls.default_params) == takes, name


class SlowWang(Wang2012Controller):
    """A plugin's law: wang2012 with its time scale stretched by ``slow``."""

    name = "slow-wang"
    default_params = {**Wang2012Controller.default_params, "slow": 1.0}

    def __init__(self, robot, slow: float = 1.0, **kw) -> None:
        kw["eps"] = 0.03 * float(slow)
        super().__init__(robot, **kw)
        self.slow = float(slow)


class _Plugin:
    @hookimpl
    def stridelab_register_controllers(self, register):
        register("slow-wang", SlowWang)


@pytest.fixture
def slow_wang():
    name = host().register(_Plugin(), name="test-slow-wang")
    try:
        yield
    finally:
        host().unregister(name)


def test_a_plugin_controller_with_declared_parameters_walks_through_the_cli(slow_wang):
    """The plugin's own parameter reaches it through ``--param`` and it walks a step on the
    reference engine; a parameter it does not declare is bad input (exit 2, one line)."""
    r = CliRunner().invoke(
        main, ["walk", "--controller", "slow-wang", "--param", "slow=1.2", "--steps", "1", "--json"]
    )
    assert r.exit_code == 0, r.output
    m = json.loads(r.output.strip().splitlines()[-1])
    assert m["steps_completed"] == 1 and m["reason"] == "steps"
    assert m["params"] == {"slow": 1.2}
    bad = CliRunner().invoke(
        main, ["walk", "--controller", "slow-wang", "--param", "fast=2", "--steps", "1"]
    )
    assert bad.exit_code == 2
    assert "unknown parameter(s) fast for controller 'slow-wang'" in bad.output


def test_a_controller_that_does_not_walk_says_so():
    r = CliRunner().invoke(main, ["walk", "--controller", "stand", "--steps", "1"])
    assert r.exit_code == 2
    assert "controller 'stand' does not walk" in r.output
    assert "wang2012" in r.output
