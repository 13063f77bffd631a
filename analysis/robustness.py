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
import json
import math
from pathlib import Path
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
            raise InvalidInput(f"samples and steps must be >= 1, got {self.samples}, {self.steps}")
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
                v, mass=v.mass * factor, inertia=tuple(float(x) * factor for x in v.inertia)
            )
    return dataclasses.replace(r, **changes).to_dict()


def samples(s: RobustnessSettings) -> list[dict[str, Any]]:
    """The sweep's points: one run spec (as data) per engine and sample."""
    from ..core.robot import RobotParams
    from .runspec import PAPER_PERTURBATION, RunSpec

    rng = np.random.default_rng(s.seed)
    draws = []
    for _ in range(s.samples):
        u = rng.uniform(-1.0, 1.0, 3) * s.scale
        d = {
            "perturb": {
                k: float(PAPER_PERTURBATION[k] * u[i])
                for i, k in enumerate(("q2", "dq2", "dtheta"))
            }
        }
        d["friction"] = float(rng.uniform(*s.friction)) if s.friction is not None else None
        d["mass"] = (
            float(1.0 + rng.uniform(-s.mass_error, s.mass_error)) if s.mass_error > 0 else None
        )
        draws.append(d)
    nominal = RobotParams().to_dict()
    pts = []
    for b in s.backends:
        for i, d in enumerate(draws):
            spec = RunSpec(
                backend=b,
                controller=s.controller,
                steps=s.steps,
                perturb=d["perturb"],
                friction=d["friction"],
                robot=None if d["mass"] is None else _scaled_robot(d["mass"]),
                model=None if d["mass"] is None else nominal,
            )
            pts.append({"sample": i, "mass_factor": d["mass"], "spec": spec.to_dict()})
    return pts


def run_point(point: dict) -> dict:
    """One sample as a sweep point: walk its spec, return how far it got and what it asked of
    the actuators (ticks saturated, the largest |commanded| / limit)."""
    from .runspec import RunSpec, run

    r = run(RunSpec.from_dict(point["spec"]))
    m = r.metrics
    sat = m.get("saturation") or r.sim.trajectory.saturation()
    return {
        "steps_completed": m["steps_completed"],
        "reason": m["reason"],
        "detail": m["detail"],
        "walked": m["reason"] == "steps",
        "fall_time": m.get("fall_time"),
        "saturated_ticks": sat["ticks"],
        "max_torque_over_limit": sat["max_torque_over_limit"],
    }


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
            "samples": len(recs),
            "walked": len(ok),
            "fraction": len(ok) / max(len(recs), 1),
            "ci95": [lo, hi],
            "errors": len(errs),
            "failures": [
                {
                    "sample": r["point"]["sample"],
                    "steps": r.get("result", {}).get("steps_completed"),
                    "why": r.get("error") or r["result"]["detail"],
                    # None in records written before the study recorded saturation
                    "saturated_ticks": r.get("result", {}).get("saturated_ticks"),
                }
                for r in recs
                if r not in ok
            ],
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
    ax.set_title(
        f"{st['samples']} samples, ±{st['scale']:g}× the paper's perturbation"
        + (f", friction {st['friction']}" if st["friction"] else "")
        + (f", mass ±{100 * st['mass_error']:g} %" if st["mass_error"] else ""),
        fontsize=9,
    )
    return save(fig, path, 130)


# ---------------------------------------------------------------------------- the case table
#: start of the second step of the shipped gait from its own start (s: the first touchdown
#: comes at 0.752 s on every engine) and the gait's step duration; pushes are placed by the
#: phase of that step, on the left stance leg
_STEP2_START, _STEP_T = 0.752, 0.75


def _push(fx: float, fy: float, phase: float) -> dict[str, Any]:
    return {
        "body": "torso",
        "force": [float(fx), float(fy), 0.0],
        "start": round(_STEP2_START + phase * _STEP_T, 4),
        "duration": 0.1,
    }


def case_table() -> list[tuple[str, str, dict[str, Any]]]:
    """The robustness table's cases: (group, label, run-spec fields; ``params`` there are
    added to the law's). Every case walks from the gait's own start unless it says."""
    from . import model_error as me

    push = "push on the trunk, 0.1 s"
    return [
        ("nominal", "the gait's own start", {}),
        ("model", "mass +10 %", {"robot": me.scaled_robot(1.1)}),
        ("model", "mass −10 %", {"robot": me.scaled_robot(0.9)}),
        ("model", "3 kg payload at the trunk's centre of mass", {"robot": me.payload_robot(3.0)}),
        (
            "model",
            "3 kg payload on top of the trunk (0.40 m)",
            {"robot": me.payload_robot(3.0, (0.0, 0.0, 0.40))},
        ),
        ("model", "3 kg payload 7.5 cm forward", {"robot": me.payload_robot(3.0, (0.075, 0, 0.2))}),
        ("model", "trunk CoM 2 cm forward", {"robot": me.com_offset_robot((0.02, 0.0, 0.0))}),
        ("model", "trunk CoM 2 cm sideways", {"robot": me.com_offset_robot((0.0, 0.02, 0.0))}),
        ("model", "inertias +30 %", {"robot": me.inertia_robot(1.3)}),
        ("model", "inertias −30 %", {"robot": me.inertia_robot(0.7)}),
        ("ground", "friction μ 0.4", {"friction": 0.4}),
        ("ground", "friction μ 0.3", {"friction": 0.3}),
        ("ground", "friction μ 0.25", {"friction": 0.25}),
        ("start", "§6.2 perturbation", {"perturb": "paper"}),
        ("start", "θ̇ − 0.05 rad/s", {"perturb": {"dtheta": -0.05}}),
        ("start", "q1 + 0.02 rad (stance ankle yaw)", {"perturb": {"q1": 0.02}}),
        ("push", f"lateral 20 N at 40 % of step 2, {push}", {"pushes": [_push(0, 20, 0.4)]}),
        ("push", f"lateral 50 N at 10 % of step 2, {push}", {"pushes": [_push(0, 50, 0.1)]}),
        ("push", f"lateral 50 N at 40 % of step 2, {push}", {"pushes": [_push(0, 50, 0.4)]}),
        ("push", f"lateral 50 N at 70 % of step 2, {push}", {"pushes": [_push(0, 50, 0.7)]}),
        ("push", f"lateral 100 N at 40 % of step 2, {push}", {"pushes": [_push(0, 100, 0.4)]}),
        ("push", f"forward 50 N at 40 % of step 2, {push}", {"pushes": [_push(50, 0, 0.4)]}),
        ("push", f"backward 50 N at 40 % of step 2, {push}", {"pushes": [_push(-50, 0, 0.4)]}),
        ("sensor", "joint angles ±1 mrad (uniform, every tick)", {"params": {"joint_noise": 1e-3}}),
        (
            "sensor",
            "joint angles ±3 mrad, rates ±0.03 rad/s",
            {"params": {"joint_noise": 3e-3, "rate_noise": 0.03}},
        ),
    ]


def table_laws() -> dict[str, dict[str, Any]]:
    """The laws the table compares: the paper's and `controllers.wang2012.ROBUST_LAW`."""
    from ..controllers.wang2012 import ROBUST_LAW

    return {"paper": {}, "robust": dict(ROBUST_LAW)}


#: the cases of the issue's own table (`case_table` labels); the table runs them first
ISSUE_CASES = (
    "the gait's own start",
    "mass +10 %",
    "mass −10 %",
    "3 kg payload at the trunk's centre of mass",
    "friction μ 0.4",
    "θ̇ − 0.05 rad/s",
    "q1 + 0.02 rad (stance ankle yaw)",
    "lateral 20 N at 40 % of step 2, push on the trunk, 0.1 s",
    "lateral 50 N at 40 % of step 2, push on the trunk, 0.1 s",
    "lateral 100 N at 40 % of step 2, push on the trunk, 0.1 s",
    "forward 50 N at 40 % of step 2, push on the trunk, 0.1 s",
    "joint angles ±1 mrad (uniform, every tick)",
)


def table_points(
    backends=("pinocchio", "pybullet", "dart"), laws=("robust", "paper"), steps: int = 20
) -> list[dict[str, Any]]:
    """One sweep point per case, law and engine, law by law (the first law's issue cases,
    then its other cases, then the next law's), so that a study cut short has the issue's
    table for the first law."""
    from ..core.robot import RobotParams
    from .runspec import RunSpec

    known = table_laws()
    nominal = RobotParams().to_dict()
    for law in laws:
        if law not in known:
            raise InvalidInput(f"unknown law {law!r}; valid: {', '.join(known)}")
    pts = []
    table = list(enumerate(case_table()))
    order = [
        (law, c)
        for law in laws
        for first in (True, False)
        for c in table
        if (c[1][1] in ISSUE_CASES) == first
    ]
    for law, (i, (group, label, fields)) in order:
        for b in backends:
            f = dict(fields)
            if "robot" in f:  # the plant differs; the controller keeps the nominal model
                f["model"] = nominal
            params = {**known[law], **f.pop("params", {})}
            spec = RunSpec(backend=b, steps=steps, params=params, **f)
            pts.append(
                {"case": i, "group": group, "label": label, "law": law, "spec": spec.to_dict()}
            )
    return pts


def run_table_point(point: dict) -> dict:
    """One case as a sweep point: how far it walked, where it failed, what it asked of the
    actuators (saturated ticks and the largest |commanded| / limit) and how fast it went."""
    from .runspec import RunSpec, run

    r = run(RunSpec.from_dict(point["spec"]))
    m = r.metrics
    tr = r.sim.trajectory
    sat = m.get("saturation") or tr.saturation()
    out = {
        "steps_completed": m["steps_completed"],
        "reason": m["reason"],
        "detail": m["detail"],
        "walked": m["reason"] == "steps",
        "fall_time": m.get("fall_time"),
        "mean_speed": m.get("mean_speed"),
        "saturated_ticks": sat["ticks"],
        "saturated_joints": sat["per_joint"],
        "max_torque_over_limit": sat["max_torque_over_limit"],
        "max_torque": float(np.abs(tr.torques).max()) if len(tr) else None,
        "ticks": len(tr),
    }
    secs = m.get("sections") or []
    if secs:
        out["last_dtheta_error"] = secs[-1]["dtheta_error"]
        out["max_abs_q2_error"] = max(abs(s["q2_error"]) for s in secs)
    if "fall_state" in m:
        fs = m["fall_state"]
        out["fall_state"] = {k: fs[k] for k in ("base_pos",) if k in fs}
    return out


def table_key() -> dict[str, Any]:
    """What a stored table record was made for (records of another key are recomputed)."""
    import hashlib

    from ..controllers.reference_gait import default_path

    return {
        "study": "robustness-table",
        "version": TABLE_VERSION,
        "gait_sha256": hashlib.sha256(default_path().read_bytes()).hexdigest(),
    }


#: bumped when the cases, the laws or what a record holds change
TABLE_VERSION = 1


def table_records(path) -> list[dict]:
    """The records of the current `table_key` in a results file (a study still running or
    cut short: the table then says "not run" for the rest)."""
    from .sweep import key_hash, read_records

    k = key_hash(table_key())
    want = {json.dumps(p, sort_keys=True) for p in table_points()}
    out = {}
    for r in read_records(Path(path)):
        c = json.dumps(r["point"], sort_keys=True)
        if r["key"] == k and c in want:
            out[c] = r
    return list(out.values())


def summarise_table(records: list[dict]) -> dict[str, Any]:
    """Per case and law, per engine: the outcome; per law and engine: the fraction that walks
    (with its 95 % Wilson interval), and the runs that asked more than a limit."""
    rows: dict[int, dict[str, Any]] = {}
    frac: dict[str, dict[str, list[int]]] = {}
    for r in records:
        p = r["point"]
        b, law = p["spec"]["backend"], p["law"]
        row = rows.setdefault(p["case"], {"group": p["group"], "label": p["label"], "runs": {}})
        res = r.get("result") or {
            "walked": False,
            "reason": "error",
            "detail": r.get("error"),
            "steps_completed": None,
            "saturated_ticks": None,
        }
        row["runs"].setdefault(law, {})[b] = res
        f = frac.setdefault(law, {}).setdefault(b, [0, 0])
        f[0] += bool(res.get("walked"))
        f[1] += 1
    fractions = {
        law: {b: {"walked": k, "runs": n, "ci95": list(wilson(k, n))} for b, (k, n) in d.items()}
        for law, d in frac.items()
    }
    return {"rows": [rows[i] for i in sorted(rows)], "fractions": fractions}


def _cell(res: dict | None, steps: int) -> str:
    if res is None:
        return "not run"
    if res.get("reason") == "error":
        return f"error: {res.get('detail')}"
    sat = res.get("saturated_ticks")
    s = "" if not sat else f", {sat} sat."
    if res.get("walked"):
        v = res.get("mean_speed")
        return f"{steps}" + (f" ({v:.2f} m/s)" if v else "") + s
    why = res.get("detail") or res.get("reason")
    short = (
        "rotated"
        if "rotated" in why
        else "diverged"
        if "not finite" in why
        else "body contact"
        if "non-sole" in why
        else res.get("reason")
    )
    return f"{res['reason']} after {res['steps_completed']} ({short}){s}"


def table_markdown(summary: dict[str, Any], steps: int = 20) -> str:
    """The README table: a row per case, a column per law and engine."""
    laws = list(summary["fractions"])
    engines = sorted(
        {b for d in summary["fractions"].values() for b in d},
        key=["pinocchio", "pybullet", "dart"].index,
    )
    head = "| case | " + " | ".join(f"{law}: {b}" for law in laws for b in engines) + " |"
    lines = [head, "|" + "---|" * (1 + len(laws) * len(engines))]
    for row in summary["rows"]:
        cells = [_cell(row["runs"].get(law, {}).get(b), steps) for law in laws for b in engines]
        lines.append(f"| {row['label']} | " + " | ".join(cells) + " |")
    cells = []
    for law in laws:
        for b in engines:
            f = summary["fractions"][law].get(b)
            cells.append("" if f is None else f"**{f['walked']} / {f['runs']}**")
    lines.append("| walks all steps | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _table_command():
    import json

    import click

    @click.command("robustness-table")
    @click.option("--backends", "backends_", default="pinocchio,pybullet,dart", show_default=True)
    @click.option(
        "--laws",
        default="robust,paper",
        show_default=True,
        help="paper (the paper's law) and/or robust (wang2012.ROBUST_LAW)",
    )
    @click.option("--steps", type=int, default=20, show_default=True)
    @click.option("--jobs", type=int, default=None, help="local workers [default: every core]")
    @click.option("--scheduler", default=None, help="address of an existing Dask scheduler")
    @click.option(
        "--out",
        type=click.Path(dir_okay=False),
        default=None,
        help="results file (JSON lines, written as each run ends; resumes)",
    )
    @click.option(
        "--markdown",
        type=click.Path(dir_okay=False),
        default=None,
        help="write the table (Markdown) here",
    )
    @click.option("--json", "as_json", is_flag=True, help="print one JSON object")
    def robustness_table(backends_, laws, steps, jobs, scheduler, out, markdown, as_json) -> None:
        """The robustness table: every case (model error, payload, CoM, inertia, friction,
        starts, pushes by magnitude and phase, sensor noise) on every engine under the
        paper's law and the robust one, torque limits enforced, saturation counted."""
        from ..core.registry import available_backends
        from .sweep import progress_bar, run_sweep

        chosen = tuple(b.strip() for b in backends_.split(",") if b.strip())
        for b in chosen:
            if b not in available_backends():
                raise InvalidInput(
                    f"unknown backend {b!r}; valid: {', '.join(available_backends())}"
                )
        if steps < 1:
            raise InvalidInput(f"--steps must be >= 1, got {steps}")
        pts = table_points(chosen, tuple(x.strip() for x in laws.split(",") if x.strip()), steps)
        if markdown:
            from .records import check_writable

            check_writable(Path(markdown))  # refused in one line before any run
        bar, stop = (
            progress_bar("robustness-table", len(pts)) if not as_json else (None, lambda: None)
        )
        try:
            recs = run_sweep(
                run_table_point,
                pts,
                out=out,
                key=table_key(),
                jobs=jobs,
                scheduler=scheduler,
                progress=bar,
                label="robustness-table",
            )
        finally:
            stop()
        summary = summarise_table(recs)
        md = table_markdown(summary, steps)
        if markdown:
            Path(markdown).write_text(md + "\n")
        click.echo(json.dumps(summary) if as_json else md)

    return robustness_table


#: click commands of this module (`stridelab robustness-table` once cli.py attaches them)
commands = [_table_command()]
