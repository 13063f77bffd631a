"""The report's experiments: one JSON point each, evaluated by `evaluate` (a sweep function,
`analysis.sweep`), which runs it on an engine for real and keeps what the claims need.

Kinds:

- ``walk``: `analysis.runspec.run` of a walk (backend, controller, perturbation, ground, M1,
  steps). Kept: the walk's metrics, the ZMP − ZMP_d trace and the sole corners every
  `KEEP_EVERY` ticks, a trajectory decimated the same way (``runs/<id>.npz``, for
  `stridelab view`) and its viewer export (``runs/<id>.html``).
- ``poincare``: the ideal restricted Poincaré map's A_z at one M1
  (`analysis.poincare.linearize_point`).
- ``steer``: a §7 steering task (`analysis.steering.steer`), metrics, trajectory and export.
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path
from typing import Any

import numpy as np

#: bump when what an experiment records changes (the sweep key holds it)
EXPERIMENT_VERSION = 1
#: ticks between kept samples of a trajectory: 10 ms at the engines' 0.25–0.5 ms walk dt,
#: 2.5 times finer than the viewer's 25 frames per second
KEEP_EVERY_S = 0.01


#: files of the report and the viewer that do not decide a result: the page and the figures
#: are redrawn from the records on every run, and the command lines and the browser harness
#: run no experiment
_NOT_RESULTS = {"report/html.py", "report/cli.py", "viewer/cli.py", "viewer/browser.py"}


def source_digest() -> str:
    """SHA-256 of every source file that decides a result (the package's Python and Cython
    sources and its data files, the experiments and the viewer's export included): a report
    reuses a result only when none of them changed."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for sub in ("core", "backends", "controllers", "analysis", "report", "viewer"):
        for p in sorted((root / sub).rglob("*")):
            rel = p.relative_to(root).as_posix()
            if rel in _NOT_RESULTS:
                continue
            if p.suffix in (".py", ".pyx", ".json", ".toml") and "__pycache__" not in p.parts:
                h.update(str(p.relative_to(root)).encode())
                h.update(p.read_bytes())
    return h.hexdigest()


def _decimate(tr, every: int):
    idx = np.arange(0, len(tr), every)
    if idx[-1] != len(tr) - 1:
        idx = np.append(idx, len(tr) - 1)
    return tr.take(idx)


def _keep_run(tr, run_dir: str | None, rid: str) -> dict[str, Any]:
    """Save the decimated trajectory and its viewer export; the traces the claims plot."""
    dt = float(tr.time[1] - tr.time[0]) if len(tr) > 1 else 1e-3
    every = max(1, int(round(KEEP_EVERY_S / dt)))
    small = _decimate(tr, every)
    out: dict[str, Any] = {}
    zd = small.extras.get("zmp_d_world")
    if zd is not None and zd.shape[1:] == (3,):
        err = np.linalg.norm((small.zmp - zd)[:, :2], axis=1)
        out["zmp_error_trace"] = {
            "t": small.time.tolist(),
            "e": [None if not np.isfinite(v) else float(v) for v in err],
        }
    st = small.stance.astype(int)
    corners = small.sole_corners[np.arange(len(small)), st, :, 2]  # (n, 4) stance corners z
    out["stance_corners_trace"] = {"t": small.time.tolist(), "z": corners.tolist()}
    fz = small.wrenches[:, :, 2].sum(axis=1)
    out["normal_force_trace"] = {"t": small.time.tolist(), "fz": fz.tolist()}
    if run_dir is not None:
        d = Path(run_dir)
        d.mkdir(parents=True, exist_ok=True)
        npz = small.save(d / f"{rid}.npz")
        out["npz"] = npz.name
        try:
            from ..viewer.app import export_html

            export_html([npz], d / f"{rid}.html")
            out["html"] = f"{rid}.html"
        except Exception as e:  # noqa: BLE001 - a run without its export is still a result
            out["html_error"] = f"{type(e).__name__}: {e}"
    return out


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, complex):
        return [o.real, o.imag]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, float) and not np.isfinite(o):
        return None
    return o


_WALK_KEYS = (
    "steps_completed",
    "fell",
    "reason",
    "detail",
    "fall_time",
    "sim_time",
    "max_zmp_error_settled",
    "zmp_settled_within_5mm",
    "max_stance_corner_height",
    "q2_error_at_sections",
    "mean_speed",
    "dt",
    "sink",
    "lateral_offset",
    "impact_heading_deg",
    "midpoints",
)


def evaluate(point: dict) -> dict:
    """Run one experiment (module docstring)."""
    t0 = time.process_time()
    kind = point["kind"]
    if kind == "poincare":
        from ..analysis.poincare import linearize_point

        res = linearize_point({"m1": point["m1"], "gait": None})
        res.pop("A", None)
    elif kind == "walk":
        from ..analysis.runspec import RunSpec, run

        spec = RunSpec(
            backend=point["backend"],
            controller=point["controller"],
            params={"m1": point.get("m1", "default")},
            steps=point["steps"],
            perturb=point.get("perturb") or {},
            ground=point.get("ground", "rigid"),
            ground_params=point.get("ground_params") or {},
        )
        w = run(spec)
        res = {k: w.metrics.get(k) for k in _WALK_KEYS}
        tr = w.sim.trajectory
        res["min_normal_force_single_support"] = _min_single_support_force(tr)
        res.update(_keep_run(tr, point.get("dir"), point["id"]))
    elif kind == "steer":
        from ..analysis.steering import default_design, steer
        from ..analysis.walking import parse_perturbation
        from ..controllers import steering as st

        task = point["task"]
        a = point.get("args", {})
        if task == "goal":
            t = st.GoalTask(a["x"], a["y"], a.get("radius", 0.2))
        elif task == "door":
            t = st.DoorTask(a["y"], a.get("k1", 0.8))
        else:
            t = st.DirectionTask(a["heading"])
        r = steer(
            t,
            point["backend"],
            point["steps"],
            design_=default_design(progress=None),
            perturb=parse_perturbation(point.get("perturb")),
        )
        m = dict(r.metrics)
        m.pop("feet", None)
        res = m
        res.update(_keep_run(r.walk.sim.trajectory, point.get("dir"), point["id"]))
    else:
        raise ValueError(f"unknown experiment kind {kind!r}")
    res["cpu_time"] = time.process_time() - t0
    return _jsonable(res)


def _min_single_support_force(tr) -> float | None:
    """The least total normal force over the ticks where one sole alone is loaded (N)."""
    single = tr.in_contact.sum(axis=1) == 1
    if not single.any():
        return None
    return float(tr.wrenches[single][:, :, 2].sum(axis=1).min())
