"""Figures of a walking run, after the paper's Figs. 6–12 (PNG, matplotlib Agg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from ..core.models import FloatingModel
from ..core.robot import SIDES, RobotParams
from ..core.trajectory import Trajectory
from ._figures import pyplot, save

plt = pyplot()


def _sole_frame_points(tr: Trajectory, pts_world: np.ndarray) -> np.ndarray:
    """World points (N, 3) into the stance sole frame at each tick (x forward, y left); all
    ticks at once, each number as the per-tick 3-vector operations give it (row norms,
    stacked matrix products)."""
    n = len(tr)
    c = tr.sole_corners[np.arange(n), tr.stance.astype(np.intp)]  # (N, 4, 3): P1 front-left,
    # P2 front-right, P3 rear-right, P4 rear-left
    centre = c.mean(axis=1)
    ex = c[:, 0] - c[:, 3]
    ex /= np.linalg.norm(ex, axis=1, keepdims=True)
    ey = c[:, 0] - c[:, 1]
    ey /= np.linalg.norm(ey, axis=1, keepdims=True)
    d = pts_world - centre
    return (d[:, None, :] @ np.stack([ex, ey], axis=2))[:, 0, :]


def plot_zmp(tr: Trajectory, path: Path, robot: RobotParams) -> Path:
    """Fig. 6 / 9 / 14: ZMP in the stance sole, measured against desired."""
    zmp = _sole_frame_points(tr, tr.zmp)
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    zd = tr.extras.get("zmp_d_world")
    if zd is not None:
        zd = _sole_frame_points(tr, zd)
    for k, lab in enumerate(("x", "y")):
        for st, name in enumerate(SIDES):
            m = tr.stance == st
            ax[k].plot(tr.time[m], zmp[m, k], ".", ms=1.5, label=f"{name} stance")
        if zd is not None:
            ax[k].plot(tr.time, zd[:, k], "k-", lw=0.8, label="desired")
        half = (robot.foot_length if k == 0 else robot.foot_width) / 2
        for b in (-half, half):
            ax[k].axhline(b, color="r", lw=0.6, ls="--")
        ax[k].set_ylabel(f"ZMP {lab} in sole (m)")
    ax[0].legend(fontsize=7, loc="upper right")
    ax[1].set_xlabel("time (s)")
    return save(fig, path, 120)


def plot_foot_heights(tr: Trajectory, path: Path) -> Path:
    """Fig. 7 / 8 / 15: heights of the sole corners P1..P4 of both feet."""
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for i, side in enumerate(SIDES):
        for k in range(4):
            ax[i].plot(tr.time, tr.sole_corners[:, i, k, 2], lw=0.8, label=f"P{k + 1}")
        ax[i].set_ylabel(f"height of {side} foot (m)")
    ax[0].legend(fontsize=7, ncol=4)
    ax[1].set_xlabel("time (s)")
    return save(fig, path, 120)


def plot_q2_error(tr: Trajectory, path: Path) -> Path:
    """Fig. 10 / 16: tracking error of q2 (degrees)."""
    e = tr.extras.get("q2_error")
    fig, ax = plt.subplots(figsize=(8, 3))
    if e is not None:
        ax.plot(tr.time, np.degrees(e[:, 0]), lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("Δq2 (degree)")
    return save(fig, path, 120)


def plot_ground_force(tr: Trajectory, path: Path) -> Path:
    """Fig. 13: normal ground reaction force on each foot."""
    fig, ax = plt.subplots(2, 1, figsize=(8, 4), sharex=True)
    for i, side in enumerate(SIDES):
        ax[i].plot(tr.time, tr.wrenches[:, i, 2], lw=0.8)
        ax[i].set_ylabel(f"GRF {side} (N)")
    ax[1].set_xlabel("time (s)")
    return save(fig, path, 120)


def plot_stick(
    tr: Trajectory, path: Path, robot: RobotParams, seconds: float = 2.0, every: float = 0.08
) -> Path:
    """Fig. 11 / 12: a 3D stick figure of the first steps."""
    fm = FloatingModel(robot)
    fig = plt.figure(figsize=(9, 5))
    ax = fig.add_subplot(projection="3d")
    chains = [["torso"] + [f"{s}_{j}" for j in ("hip_yaw", "knee", "ankle_pitch")] for s in SIDES]
    stride = max(1, int(round(every / max(tr.time[1] - tr.time[0], 1e-9)))) if len(tr) > 1 else 1
    for i in range(0, len(tr), stride):
        if tr.time[i] > seconds:
            break
        s = tr.state(i)
        q, v = fm.to_pinocchio(s)
        pin.forwardKinematics(fm.model, fm.data, q)
        for ch in chains:
            pts = [
                fm.data.oMi[1].translation
                if n == "torso"
                else fm.data.oMi[fm.model.getJointId(n)].translation
                for n in ch
            ]
            pts = np.array(pts)
            ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], "b-", lw=0.6)
        top = fm.data.oMi[1].act(np.array([0, 0, 0.4]))
        base = fm.data.oMi[1].translation
        ax.plot([base[0], top[0]], [base[1], top[1]], [base[2], top[2]], "k-", lw=0.8)
        for k in range(2):
            c = tr.sole_corners[i, k]
            c = np.vstack([c, c[:1]])
            ax.plot(c[:, 0], c[:, 1], c[:, 2], "g-", lw=0.5)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_box_aspect((2, 1, 1))
    return save(fig, path, 120)


def plot_walk(tr: Trajectory, outdir: str | Path, robot: RobotParams | None = None) -> list[Path]:
    """All figures of a walking run into ``outdir``; returns the files written."""
    if robot is None:
        robot = RobotParams.from_dict(tr.meta["robot"]) if "robot" in tr.meta else RobotParams()
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    return [
        plot_zmp(tr, out / "zmp.png", robot),
        plot_foot_heights(tr, out / "foot_heights.png"),
        plot_q2_error(tr, out / "q2_error.png"),
        plot_ground_force(tr, out / "ground_force.png"),
        plot_stick(tr, out / "stick_figure.png", robot),
    ]
