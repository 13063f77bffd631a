"""Plants that are not the controller's model (issue 20, item 3), as `RobotParams`
dictionaries for a run spec's ``robot`` (the controller keeps the nominal ``model``).

* `scaled_robot`: every body's mass and inertia times a factor (what ``--mass-error`` of
  `stridelab robustness` draws);
* `payload_robot`: a point mass fixed to the trunk at a position in the trunk frame (m),
  merged into the trunk body (its mass, centre of mass and, by the parallel-axis theorem,
  its diagonal inertia about the new centre; `core.robot.Body` has no products of inertia,
  which a payload off the trunk's axes would add: 3 kg at 0.1 m off two axes gives
  3e-2 kg m², against the trunk's own 0.1–0.2 kg m²);
* `com_offset_robot`: the trunk's centre of mass moved by a vector (m);
* `inertia_robot`: every body's inertia (not its mass) times a factor.

`study` runs the issue's model-error cases on the engines under the paper's law and under
the law with the measured mass ratio (`controllers.wang2012`'s ``mass_feedback``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..core.errors import InvalidInput
from ..core.robot import RobotParams


def _bodies(r: RobotParams):
    for f in dataclasses.fields(r):
        v = getattr(r, f.name)
        if dataclasses.is_dataclass(v) and hasattr(v, "mass") and hasattr(v, "inertia"):
            yield f.name, v


def scaled_robot(factor: float, robot: RobotParams | None = None) -> dict[str, Any]:
    """``robot`` (default: the nominal one) with every body's mass and inertia times
    ``factor``."""
    if not (np.isfinite(factor) and factor > 0):
        raise InvalidInput(f"mass factor must be a positive number, got {factor!r}")
    r = robot or RobotParams()
    ch = {
        n: dataclasses.replace(
            b, mass=b.mass * factor, inertia=tuple(float(x) * factor for x in b.inertia)
        )
        for n, b in _bodies(r)
    }
    return dataclasses.replace(r, **ch).to_dict()


def inertia_robot(factor: float, robot: RobotParams | None = None) -> dict[str, Any]:
    """Every body's rotational inertia times ``factor`` (masses and centres kept)."""
    if not (np.isfinite(factor) and factor > 0):
        raise InvalidInput(f"inertia factor must be a positive number, got {factor!r}")
    r = robot or RobotParams()
    ch = {
        n: dataclasses.replace(b, inertia=tuple(float(x) * factor for x in b.inertia))
        for n, b in _bodies(r)
    }
    return dataclasses.replace(r, **ch).to_dict()


def payload_robot(
    mass: float, position=(0.0, 0.0, 0.20), robot: RobotParams | None = None
) -> dict[str, Any]:
    """A point mass ``mass`` (kg) fixed to the trunk at ``position`` (m, trunk frame: x
    forward, y left, z up from the hip axis; the default is the trunk's own centre of mass,
    0.20 m above the hips) merged into the trunk body."""
    p = np.asarray(position, float)
    if not (np.isfinite(mass) and mass >= 0) or p.shape != (3,) or not np.all(np.isfinite(p)):
        raise InvalidInput(
            f"a payload needs a mass >= 0 (kg) and a position of 3 numbers (m), "
            f"got {mass!r}, {position!r}"
        )
    r = robot or RobotParams()
    t = r.torso
    c0 = np.asarray(t.com, float)
    m = t.mass + mass
    c = (t.mass * c0 + mass * p) / m
    # diagonal inertia about the new centre: the trunk's own, shifted, and the point mass's
    d0, d1 = c0 - c, p - c
    inertia = tuple(
        float(t.inertia[k] + t.mass * (d0 @ d0 - d0[k] ** 2) + mass * (d1 @ d1 - d1[k] ** 2))
        for k in range(3)
    )
    torso = dataclasses.replace(t, mass=float(m), com=tuple(float(x) for x in c), inertia=inertia)
    return dataclasses.replace(r, torso=torso).to_dict()


def com_offset_robot(offset, robot: RobotParams | None = None) -> dict[str, Any]:
    """The trunk's centre of mass moved by ``offset`` (m, trunk frame), its mass and inertia
    about its centre kept."""
    d = np.asarray(offset, float)
    if d.shape != (3,) or not np.all(np.isfinite(d)):
        raise InvalidInput(f"a centre-of-mass offset needs 3 numbers (m), got {offset!r}")
    r = robot or RobotParams()
    t = r.torso
    torso = dataclasses.replace(t, com=tuple(float(x) for x in np.asarray(t.com) + d))
    return dataclasses.replace(r, torso=torso).to_dict()


#: the issue's model-error cases: (label, plant robot)
def cases() -> list[tuple[str, dict[str, Any]]]:
    return [
        ("mass +10 %", scaled_robot(1.1)),
        ("mass −10 %", scaled_robot(0.9)),
        ("3 kg payload at the trunk's centre", payload_robot(3.0)),
    ]


#: the laws compared: the paper's, and the one this issue adds (the defaults of `ROBUST_LAW`)
def laws() -> list[tuple[str, dict[str, Any]]]:
    from ..controllers.wang2012 import ROBUST_LAW

    return [("paper", {}), ("robust", dict(ROBUST_LAW))]
