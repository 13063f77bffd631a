"""Hook specifications of stridelab's plugins (pluggy project ``stridelab``).

A plugin is a module or object with functions marked ``@stridelab.hookimpl``; a third-party
package exposes it through the entry-point group ``stridelab``::

    [project.entry-points.stridelab]
    myengine = "myengine.plugin"

Each hook receives a ``register`` callback and calls it once per thing it provides.
"""

from __future__ import annotations

from collections.abc import Callable

import pluggy

PROJECT = "stridelab"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def stridelab_register_backends(register: Callable[[str, type], None]) -> None:
    """Register `Plant` subclasses: ``register(name, cls)``; ``cls(robot, settings, **opts)``."""


@hookspec
def stridelab_register_controllers(register: Callable[[str, Callable], None]) -> None:
    """Register controller factories: ``register(name, factory)``;
    ``factory(robot, **params)`` returns a `Controller`."""


@hookspec
def stridelab_register_known_differences(
    register: Callable[[str, str, float, str], None],
) -> None:
    """Declare measured engine differences: ``register(check, backend, bound, reason)``.

    ``check`` is a cross-engine property (`stridelab.testing.properties.PROPERTIES`) on which
    ``backend`` departs from the reference by design (a modelling choice, not a bug);
    ``bound`` is the largest discrepancy measured, ``reason`` says why. The suite then
    measures that check, reports it as ``known`` and fails only if it grows past ``bound``."""


@hookspec
def stridelab_register_grounds(register: Callable[[str, Callable], None]) -> None:
    """Register ground models: ``register(name, factory)``; ``factory(**params)`` returns a
    `GroundModel`."""
