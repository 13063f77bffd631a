"""Monte Carlo robustness: how often does the law walk ``steps`` steps when the start, the
ground and the robot are not the nominal ones? One sweep (`analysis.sweep`) of run specs.

Per sample (seeded, the same on every engine): the initial error of (q2, q̇2, θ̇) drawn
uniformly in ±``scale`` times the paper's perturbation (0.01 rad, rad/s, each), and where
asked a ground friction drawn in ``friction`` = (lo, hi) and a plant whose every body is
heavier or lighter by a factor drawn in 1 ± ``mass_error`` than the controller's model
(the controller keeps the nominal robot). The fraction that walks all ``steps`` is reported
per engine with its 95 % Wilson interval.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ..core.errors import InvalidInput


@dataclasses.dataclass(frozen=True)
class RobustnessSettings:
    backends: tuple[str, ...] = ("pinocchio", "pybullet", "dart")
    samples: int = 20
    seed: int = 0
    steps: int = 20
    scale: float = 2.0
    friction: tuple[float, float] | None = None
    mass_error: float = 0.0
    controller: str = "wang2012"

    def __post_init__(self) -> None:
        if self.samples < 1 or self.steps < 1:
            raise InvalidInput(f"samples and steps must be >= 1, got {self.samples}, "
                               f"{self.steps}")
        if not (math.isfinite(self.scale) and self.scale >= 0):
            raise InvalidInput(f"scale must be a finite number >= 0, got {self.scale}")
        if self.friction is not None:
            lo, hi = self.friction
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise InvalidInput(f"friction needs 0 < lo <= hi, got {self.friction}")
        if not (math.isfinite(self.mass_error) and 0 <= self.mass_error < 1):
            raise InvalidInput(f"mass_error must be in [0, 1), got {self.mass_error}")


def _scaled_robot(factor: float) -> dict[str, Any]:
    """The default robot with every body's mass and inertia times ``factor``."""
    from ..core.robot import RobotParams

    r = RobotParams()
    changes = {}
    for f in dataclasses.fields(r):
        v = getattr(r, f.name)
        if dataclasses.is_dataclass(v) and hasattr(v, "mass") and hasattr(v, "inertia"):
            changes[f.name] = dataclasses.replace(
                v, mass=v.mass * factor,
                inertia=tuple(float(x) * factor for x in v.inertia))
    return dataclasses.replace(r, **changes).to_dict()


def samples(s: RobustnessSettings) -> list[dict[str, Any]]:
    """The sweep's points: one run spec (as data) per engine and sample."""
    from ..core.robot import RobotParams
    from .runspec import PAPER_PERTURBATION, RunSpec

    rng = np.random.default_rng(s.seed)
    draws = []
    for _ in range(s.samples):
        u = rng.uniform(-1.0, 1.0, 3) * s.scale
        d = {"perturb": {k: float(PAPER_PERTURBATION[k] * u[i])
                         for i, k in enumerate(("q2", "dq2", "dtheta"))}}
        d["friction"] = (float(rng.uniform(*s.friction)) if s.friction is not None else None)
        d["mass"] = (float(1.0 + rng.uniform(-s.mass_error, s.mass_error))
                     if s.mass_error > 0 else None)
        draws.append(d)
    nominal = RobotParams().to_dict()
    pts = []
    for b in s.backends:
        for i, d in enumerate(draws):
            spec = RunSpec(backend=b, controller=s.controller, steps=s.steps,
                           perturb=d["perturb"], friction=d["friction"],
                           robot=None if d["mass"] is None else _scaled_robot(d["mass"]),
                           model=None if d["mass"] is None else nominal)
            pts.append({"sample": i, "mass_factor": d["mass"], "spec": spec.to_dict()})
    return pts


def run_point(point: dict) -> dict:
    """One sample as a sweep point: walk its spec, return how far it got."""
    from .runspec import RunSpec, run

    r = run(RunSpec.from_dict(point["spec"]))
    m = r.metrics
    return {"steps_completed": m["steps_completed"], "reason": m["reason"],
            "detail": m["detail"], "walked": m["reason"] == "steps",
            "fall_time": m.get("fall_time")}


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a proportion k/n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def summarise(s: RobustnessSettings, records: list[dict]) -> dict[str, Any]:
    """Per engine: samples, walked, fraction and its interval, and the failures' reasons."""
    out: dict[str, Any] = {"settings": dataclasses.asdict(s), "engines": {}}
    for b in s.backends:
        recs = [r for r in records if r["point"]["spec"]["backend"] == b]
        ok = [r for r in recs if r.get("result", {}).get("walked")]
        errs = [r for r in recs if "error" in r]
        lo, hi = wilson(len(ok), len(recs))
        out["engines"][b] = {
            "samples": len(recs), "walked": len(ok), "fraction": len(ok) / max(len(recs), 1),
            "ci95": [lo, hi], "errors": len(errs),
            "failures": [{"sample": r["point"]["sample"],
                          "steps": r.get("result", {}).get("steps_completed"),
                          "why": r.get("error") or r["result"]["detail"]}
                         for r in recs if r not in ok],
        }
    return out


def plot(summary: dict[str, Any], path) -> Any:
    from ._figures import pyplot, save

    plt = pyplot()
    eng = summary["engines"]
    names = list(eng)
    f = [eng[b]["fraction"] for b in names]
    lo = [eng[b]["fraction"] - eng[b]["ci95"][0] for b in names]
    hi = [eng[b]["ci95"][1] - eng[b]["fraction"] for b in names]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.bar(names, f, yerr=[lo, hi], capsize=6, color="#5b8db8")
    ax.set_ylim(0, 1.05)
    st = summary["settings"]
    ax.set_ylabel(f"fraction walking {st['steps']} steps")
    ax.set_title(f"{st['samples']} samples, ±{st['scale']:g}× the paper's perturbation"
                 + (f", friction {st['friction']}" if st["friction"] else "")
                 + (f", mass ±{100 * st['mass_error']:g} %" if st["mass_error"] else ""),
                 fontsize=9)
    return save(fig, path, 130)
