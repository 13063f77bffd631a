"""The plugin manager and the registries of backends, controllers and ground models."""

from __future__ import annotations

import contextlib
import importlib
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pluggy

from . import hookspecs
from .errors import InvalidInput, PluginLoadError, UnknownName, reject_unknown_fields

#: Built-in plugins, registered exactly like third-party ones.
BUILTIN_PLUGINS: tuple[str, ...] = (
    "stridelab.backends.pybullet",
    "stridelab.backends.dart",
    "stridelab.backends.pinocchio",
    "stridelab.controllers.stand",
    "stridelab.controllers.wang2012",
    "stridelab.controllers.steering",
    "stridelab.controllers.computed_torque",
    "stridelab.core.grounds",
)


@dataclass
class Registry:
    """Names -> factories for one kind of thing."""

    kind: str
    items: dict[str, Any] = field(default_factory=dict)
    origin: dict[str, str] = field(default_factory=dict)

    def add(self, name: str, obj: Any, origin: str) -> None:
        if not isinstance(name, str) or not name:
            raise PluginLoadError(f"{origin}: {self.kind} name must be a non-empty string")
        if name in self.items and self.origin[name] != origin:
            raise PluginLoadError(
                f"{origin}: {self.kind} {name!r} already registered by {self.origin[name]}"
            )
        self.items[name] = obj
        self.origin[name] = origin

    def get(self, name: str) -> Any:
        try:
            return self.items[name]
        except KeyError:
            raise UnknownName(self.kind, name, self.items) from None

    def names(self) -> list[str]:
        return sorted(self.items)


class PluginHost:
    """Holds the pluggy `PluginManager` and collects what plugins register.

    Loading is lazy and happens once; `refresh()` re-collects after registering a plugin.
    A plugin that fails to import or to register is recorded in `failures` by name and the
    others still load.
    """

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self.failures: dict[str, str] = {}
        self._loaded = False
        self.backends = Registry("backend")
        self.controllers = Registry("controller")
        self.grounds = Registry("ground")
        #: (check, backend) -> (bound, reason, plugin): `stridelab_register_known_differences`
        self.known: dict[tuple[str, str], tuple[float, str, str]] = {}

    def _load(self) -> None:
        if self._loaded:
            return
        self._loaded = True
        for modname in BUILTIN_PLUGINS:
            try:
                with _quiet_stdout():
                    mod = importlib.import_module(modname)
            except KeyboardInterrupt:
                raise
            except BaseException as e:  # noqa: BLE001 - reported by name, others still load
                self.failures[modname] = f"{type(e).__name__}: {e}"
                continue
            if not self.pm.is_registered(mod):
                self.pm.register(mod, name=modname)
        self._load_entrypoints()
        self._collect()

    def _load_entrypoints(self) -> None:
        from importlib.metadata import entry_points

        for ep in entry_points(group=hookspecs.PROJECT):
            if self.pm.get_plugin(ep.name) is not None or self.pm.is_blocked(ep.name):
                continue
            try:
                # a third-party plugin's prints would corrupt --json output: silenced too
                with _quiet_stdout():
                    plugin = ep.load()
                self.pm.register(plugin, name=ep.name)
            except KeyboardInterrupt:
                raise
            except BaseException as e:  # noqa: BLE001 - SystemExit too: named, others load
                self.failures[ep.name] = f"{type(e).__name__}: {e}"

    def _collect(self) -> None:
        for reg in (self.backends, self.controllers, self.grounds):
            reg.items.clear()
            reg.origin.clear()
        self.known.clear()
        hooks = (
            ("stridelab_register_backends", self.backends),
            ("stridelab_register_controllers", self.controllers),
            ("stridelab_register_grounds", self.grounds),
        )
        for name, plugin in self.pm.list_name_plugin():
            for hook, reg in hooks:
                impl = getattr(plugin, hook, None)
                if impl is None:
                    continue

                def register(n: str, obj: Any, _reg: Registry = reg, _o: str = name) -> None:
                    _reg.add(n, obj, _o)

                try:
                    impl(register=register)
                except Exception as e:  # noqa: BLE001
                    self.failures[name] = f"{type(e).__name__}: {e}"
            impl = getattr(plugin, "stridelab_register_known_differences", None)
            if impl is not None:

                def known(
                    check: str, backend: str, bound: float, reason: str, _o: str = name
                ) -> None:
                    b = float(bound)
                    if not b >= 0 or not str(reason).strip():
                        raise InvalidInput(
                            f"known difference {check!r} on {backend!r}: the "
                            f"bound must be >= 0 and the reason given"
                        )
                    self.known[(check, backend)] = (b, str(reason), _o)

                try:
                    impl(register=known)
                except Exception as e:  # noqa: BLE001
                    self.failures[name] = f"{type(e).__name__}: {e}"

    def register(self, plugin: object, name: str | None = None) -> str:
        """Register a plugin object at run time (tests, notebooks); returns its name."""
        self._load()
        n = self.pm.register(plugin, name=name)
        self._collect()
        return n

    def unregister(self, name: str) -> None:
        self._load()
        self.pm.unregister(name=name)
        self.failures.pop(name, None)
        self._collect()

    def refresh(self) -> None:
        self._load()
        self._collect()

    def backend(self, name: str) -> type:
        self._load()
        return self._get(self.backends, name)

    def controller(self, name: str) -> Callable:
        self._load()
        return self._get(self.controllers, name)

    def ground(self, name: str) -> Callable:
        self._load()
        return self._get(self.grounds, name)

    def _get(self, reg: Registry, name: str) -> Any:
        if name not in reg.items:
            for modname, err in self.failures.items():
                if modname.rsplit(".", 1)[-1] == name or modname == name:
                    raise PluginLoadError(f"{reg.kind} {name!r} failed to load: {err}")
        return reg.get(name)

    def known_difference(self, check: str, backend: str) -> tuple[float, str] | None:
        """(bound, reason) of a declared engine difference, or None."""
        self._load()
        k = self.known.get((check, backend))
        return None if k is None else (k[0], k[1])

    def names(self, kind: str) -> list[str]:
        self._load()
        regs = {"backend": self.backends, "controller": self.controllers, "ground": self.grounds}
        if kind not in regs:
            raise InvalidInput(f"unknown registry {kind!r}; valid: {', '.join(regs)}")
        return regs[kind].names()


@contextlib.contextmanager
def _quiet_stdout():
    """Engines print banners from C at import (pybullet writes its build time on stderr);
    drop what file descriptors 1 and 2 receive meanwhile so that ``--json`` output stays one
    object and errors stay one line. Import errors are Python exceptions, kept by the host."""
    fds = []
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, OSError, ValueError):  # no real file
            stream.flush()
            fds.append(stream.fileno())
    saved = [os.dup(fd) for fd in fds]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in fds:
            os.dup2(null, fd)
        yield
    finally:
        for fd, sv in zip(fds, saved, strict=True):
            os.dup2(sv, fd)
            os.close(sv)
        os.close(null)


_HOST: PluginHost | None = None


def host() -> PluginHost:
    """The process-wide plugin host."""
    global _HOST
    if _HOST is None:
        _HOST = PluginHost()
    return _HOST


def make_plant(backend: str, robot=None, settings=None, **options: Any):
    """Build a plant by backend name. ``settings`` is a `PlantSettings` or a dict of its
    fields; ``options`` are the engine's own knobs."""
    from .plant import PlantSettings
    from .robot import RobotParams

    cls = host().backend(backend)
    robot = RobotParams() if robot is None else robot
    if settings is None:
        settings = PlantSettings()
    elif isinstance(settings, dict):
        settings = _settings_from_dict(settings)
    return cls(robot, settings, **options)


def _settings_from_dict(d: dict) -> Any:
    from .plant import GroundModel, PlantSettings

    reject_unknown_fields(PlantSettings, d, "plant setting")
    d = dict(d)
    g = d.get("ground")
    if isinstance(g, str):
        d["ground"] = make_ground(g)
    elif isinstance(g, dict):
        d["ground"] = GroundModel(**g)
    return PlantSettings(**d)


def make_ground(name: str, **params: Any):
    return host().ground(name)(**params)


def make_controller(name: str, robot=None, **params: Any):
    from .robot import RobotParams

    factory = host().controller(name)
    declared = getattr(factory, "default_params", None)
    if declared is not None:
        bad = sorted(set(params) - set(declared))
        if bad:
            raise InvalidInput(
                f"unknown parameter(s) {', '.join(bad)} for controller "
                f"{name!r}; valid: {', '.join(sorted(declared)) or '(none)'}"
            )
    return factory(RobotParams() if robot is None else robot, **params)


def available_backends() -> list[str]:
    return host().names("backend")
