"""`stridelab report`: the paper's experiments on every chosen engine, as one HTML page.

`plan` lists the experiments (points for `report.experiments.evaluate`), `run_report` runs
the missing ones as one sweep (`analysis.sweep.run_sweep`: on local worker processes, each
record appended to ``<out>/results.jsonl`` as it finishes; a rerun with no source file
changed reuses them all), then `CLAIMS` turns the records into rows (the paper's figure, what
it reports, each engine's measured figure and a verdict computed from it) and
`report.html.write_page` writes ``<out>/index.html`` with the figures and the runs' viewer
exports linked."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.errors import InvalidInput
from .experiments import EXPERIMENT_VERSION, evaluate, source_digest

IDEAL = "ideal"
#: the paper's M1(6,1) = 5 (§6.1), M1 = 0, and the default (controllers.wang2012.WALKING_M1)
PAPER_M1 = {"6": 5.0}
ZERO_M1 = [0.0] * 10
#: Fig. 5's scan of M1(6,1) in the full report (the README's: −2 to 10, 13 points)
FIG5_SCAN = [-2.0 + i for i in range(13)]


@dataclass(frozen=True)
class Plan:
    backends: tuple[str, ...]
    quick: bool
    points: list[dict]

    def point(self, rid: str) -> dict | None:
        return next((p for p in self.points if p["id"] == rid), None)


def _capable(backend: str, cap: str) -> bool:
    from ..core.registry import host

    return cap in host().backend(backend).capabilities


def plan(backends: tuple[str, ...], quick: bool, run_dir: str) -> Plan:
    """The experiments. ``quick``: 10 steps per walk instead of 20, the ideal map at the
    three M1 of the claims instead of Fig. 5's 13-point scan, one steering task (a goal)
    on the first engine instead of three tasks on every engine."""
    steps = 10 if quick else 20
    pts: list[dict] = []

    def walk(
        rid,
        backend,
        controller="wang2012",
        *,
        perturb="paper",
        m1="default",
        n=steps,
        ground="rigid",
    ):
        pts.append(
            {
                "kind": "walk",
                "id": rid,
                "backend": backend,
                "controller": controller,
                "perturb": perturb,
                "m1": m1,
                "steps": n,
                "ground": ground,
                "dir": run_dir,
            }
        )

    for m1 in (ZERO_M1, PAPER_M1, "default"):
        pts.append({"kind": "poincare", "id": f"ideal_{_m1_tag(m1)}", "m1": _m1_vector(m1)})
    if not quick:
        for v in FIG5_SCAN:
            m1 = [0.0] * 10
            m1[5] = v
            pts.append({"kind": "poincare", "id": f"ideal_fig5_{v:+g}", "m1": m1})
    for b in backends:
        walk(f"{b}_wang2012_perturbed", b)
        walk(f"{b}_computed_torque_perturbed", b, "computed-torque")
        walk(f"{b}_m1_zero", b, m1=ZERO_M1, n=6)
        walk(f"{b}_m1_paper", b, m1=PAPER_M1, n=6)
        if _capable(b, "soft_contact"):
            walk(f"{b}_soft_wang2012_perturbed", b, ground="soft")
            walk(f"{b}_soft_computed_torque_perturbed", b, "computed-torque", ground="soft")
    steer_backends = backends[:1] if quick else backends
    for b in steer_backends:
        pts.append(
            {
                "kind": "steer",
                "id": f"{b}_steer_goal",
                "backend": b,
                "task": "goal",
                "args": {"x": 6.0, "y": 1.0, "radius": 0.2},
                "steps": 30,
                "perturb": "paper",
                "dir": run_dir,
            }
        )
        if not quick:
            pts.append(
                {
                    "kind": "steer",
                    "id": f"{b}_steer_turn",
                    "backend": b,
                    "task": "direction",
                    "args": {"heading": 180.0},
                    "steps": 50,
                    "perturb": "paper",
                    "dir": run_dir,
                }
            )
            pts.append(
                {
                    "kind": "steer",
                    "id": f"{b}_steer_door",
                    "backend": b,
                    "task": "door",
                    "args": {"y": -0.5, "k1": 0.8},
                    "steps": 40,
                    "perturb": "paper",
                    "dir": run_dir,
                }
            )
    return Plan(tuple(backends), quick, pts)


def _m1_vector(m1) -> list[float]:
    from ..controllers.wang2012 import parse_m1

    return [float(v) for v in parse_m1(m1)]


def _m1_tag(m1) -> str:
    if m1 == "default":
        return "default"
    if m1 == ZERO_M1:
        return "zero"
    return "paper"


def check_backends(names: tuple[str, ...]) -> tuple[str, ...]:
    from ..core.registry import host

    valid = host().names("backend")
    if not names:
        raise InvalidInput(f"--backends is empty; valid: {', '.join(valid)}")
    bad = [n for n in names if n not in valid]
    if bad:
        raise InvalidInput(f"unknown backend(s) {', '.join(bad)}; valid: {', '.join(valid)}")
    if len(set(names)) != len(names):
        raise InvalidInput(f"--backends names an engine twice: {','.join(names)}")
    return names


def run_report(
    backends: tuple[str, ...],
    out: str | Path,
    quick: bool = False,
    jobs: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Run the missing experiments and write ``out/index.html``; returns a summary."""
    from ..analysis.sweep import run_sweep

    backends = check_backends(tuple(backends))
    out = Path(out)
    try:
        (out / "runs").mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InvalidInput(f"cannot create {out}: {e.strerror or e}") from None
    t0 = time.perf_counter()
    p = plan(backends, quick, str((out / "runs").resolve()))
    key = {"report": EXPERIMENT_VERSION, "sources": source_digest()}
    results = out / "results.jsonl"
    before = _count_reusable(results, key, p)
    records = run_sweep(
        evaluate,
        p.points,
        out=results,
        key=key,
        jobs=jobs,
        scheduler=scheduler,
        progress=progress,
        label="report",
    )
    by_id = {r["point"]["id"]: r for r in records}
    from .html import write_page

    wall = time.perf_counter() - t0
    summary = {
        "backends": list(backends),
        "quick": quick,
        "experiments": len(p.points),
        "reused": before,
        "run": len(p.points) - before,
        "wall_time": wall,
        "cpu_time": sum((r.get("result") or {}).get("cpu_time", 0.0) for r in records),
        "errors": {i: r["error"] for i, r in by_id.items() if "error" in r},
    }
    page = write_page(out, p, by_id, summary)
    summary["index"] = str(page)
    return summary


def _count_reusable(path: Path, key, p: Plan) -> int:
    from ..analysis.sweep import canonical, key_hash, read_records

    if not path.exists():
        return 0
    k = key_hash(key)
    have = {canonical(r["point"]) for r in read_records(path) if r["key"] == k}
    return sum(canonical(pt) in have for pt in p.points)
