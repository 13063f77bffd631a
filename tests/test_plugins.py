"""Plugins: built-ins register like third-party plugins; an entry-point plugin from outside
the package is found by name; one that fails to import is reported and the others load."""

from __future__ import annotations

import sys
import textwrap

import numpy as np
import pytest

from stridelab.core.errors import PluginLoadError, UnknownName
from stridelab.core.hookspecs import hookimpl
from stridelab.core.registry import PluginHost, host, make_controller
from stridelab.core.robot import RobotParams
from stridelab.core.state import RobotState


def test_builtins_are_plugins():
    h = PluginHost()
    assert "stand" in h.names("controller")
    assert {"rigid", "soft"} <= set(h.names("ground"))
    assert {"pybullet", "dart", "pinocchio"} <= set(h.names("backend")), h.failures


def test_unknown_name_lists_valid_options():
    with pytest.raises(UnknownName, match=r"unknown controller 'nope'; valid: .*stand"):
        make_controller("nope")


def test_runtime_registered_plugin_is_used_by_name():
    from stridelab.controllers.stand import StandController

    class Crouch:
        @hookimpl
        def stridelab_register_controllers(self, register):
            register("crouch", lambda robot, **kw: StandController(robot, omega=10.0, **kw))

    name = host().register(Crouch(), name="test-crouch")
    try:
        c = make_controller("crouch")
        s = RobotState.standing(RobotParams())
        c.reset(s, "right")
        tau = c.torques(s, {}, 0.0)
        assert tau.shape == (14,) and c.omega == 10.0
    finally:
        host().unregister(name)
    with pytest.raises(UnknownName):
        make_controller("crouch")


@pytest.fixture
def outside_packages(tmp_path, monkeypatch):
    """Two installed distributions outside stridelab: one good plugin, one that fails."""
    site = tmp_path / "site"
    (site / "goodplug").mkdir(parents=True)
    (site / "goodplug" / "__init__.py").write_text(
        textwrap.dedent("""
        import numpy as np
        from stridelab import hookimpl
        from stridelab.core.controller import Controller

        class Zero(Controller):
            name = "zero"
            def torques(self, state, contacts, t):
                return np.zeros(14)

        @hookimpl
        def stridelab_register_controllers(register):
            register("zero", Zero)
    """)
    )
    for dist, mod in (("goodplug", "goodplug"), ("badplug", "badplug_missing_module")):
        info = site / f"{dist}-1.0.dist-info"
        info.mkdir()
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.0\n")
        (info / "entry_points.txt").write_text(f"[stridelab]\n{dist} = {mod}\n")
    monkeypatch.syspath_prepend(str(site))
    yield
    sys.modules.pop("goodplug", None)


def test_entry_point_plugins_load_and_failures_are_named(outside_packages):
    h = PluginHost()
    assert "zero" in h.names("controller")
    assert "badplug" in h.failures and "badplug_missing_module" in h.failures["badplug"]
    # the others still load: built-ins and the good plugin
    assert "stand" in h.names("controller")
    ctrl = h.controller("zero")(RobotParams())
    assert np.array_equal(ctrl.torques(None, {}, 0.0), np.zeros(14))
    with pytest.raises(PluginLoadError, match="badplug"):
        h.controller("badplug")
