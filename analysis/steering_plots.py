"""Figures of a steering run, after the paper's Figs. 18, 20–22, 24–26 (PNG, matplotlib Agg)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..core.heading import feet, mean_angle
from ..core.models import FloatingModel
from ..core.robot import RobotParams
from ..core.trajectory import Trajectory
from ._figures import pyplot, save


def plot_feet(metrics: dict[str, Any], path: Path, title: str = "") -> Path:
    """Figs. 18, 20, 21, 24, 26: the feet at each impact and their midpoints."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    f = metrics["feet"]
    left = np.array([e["left"] for e in f])
    right = np.array([e["right"] for e in f])
    mids = np.array(metrics["midpoints"])
    ax.plot(left[:, 0], left[:, 1], "b+", label="left foot")
    ax.plot(right[:, 0], right[:, 1], "gx", label="right foot")
    ax.plot(mids[:, 0], mids[:, 1], "r.-", lw=0.6, label="midpoint")
    ax.plot(mids[:1, 0], mids[:1, 1], "ko", mfc="none", label="start")
    for key, style in (("goal", "k*"), ("waypoints", "k*")):
        if key in metrics:
            g = np.atleast_2d(metrics[key])
            ax.plot(g[:, 0], g[:, 1], style, ms=10, label=key)
    if "door_y" in metrics:
        ax.axhline(metrics["door_y"], color="k", ls="--", lw=0.7, label="door y_d")
    ax.set_xlabel("x_s (m)")
    ax.set_ylabel("y_s (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7)
    ax.set_title(title or "feet at impacts")
    return save(fig, path, 130)


def plot_heading(tr: Trajectory, robot: RobotParams, path: Path, every: int = 10) -> Path:
    """Figs. 22, 25: the feet's directions q_l, q_r and the heading q0 over time (degrees),
    from the recorded states (every ``every``-th tick)."""
    plt = pyplot()
    model = FloatingModel(robot)
    idx = np.arange(0, len(tr), every)
    ql, qr = np.empty(len(idx)), np.empty(len(idx))
    for n, i in enumerate(idx):
        f = feet(model, tr.state(int(i)))
        ql[n], qr[n] = f["left"][1], f["right"][1]
    ql, qr = np.unwrap(ql), np.unwrap(qr)
    q0 = np.array([mean_angle(a, b) for a, b in zip(ql, qr, strict=True)])
    q0 = np.unwrap(q0)
    t = tr.time[idx]
    fig, ax = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    for a, v, lab in zip(ax, (ql, qr, q0), ("q_l", "q_r", "q0"), strict=True):
        a.plot(t, np.degrees(v), lw=0.9)
        a.set_ylabel(f"{lab} (deg)")
    ax[-1].set_xlabel("time (s)")
    return save(fig, path, 130)


def plot_steer(result, out_dir, robot: RobotParams, title: str = "") -> list[Path]:
    """Both figures of a `analysis.steering.SteerResult` into ``out_dir``."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    tr = result.walk.sim.trajectory
    return [
        plot_feet(result.metrics, d / "steer_feet.png", title),
        plot_heading(tr, robot, d / "steer_heading.png"),
    ]
