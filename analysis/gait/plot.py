"""PNG figures of a reference gait (matplotlib, Agg): joint paths h_d(θ), ZMP in the sole,
a stick figure of the step, joint torques and swing-sole corner heights."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from ...controllers.reference_gait import ReferenceGait
from ...core.errors import InvalidInput
from .._figures import pyplot, save

#: the paper's coordinates, named (right stance)
Q_NAMES = (
    "q1 stance ankle yaw",
    "q2 stance ankle roll",
    "q3 stance ankle pitch",
    "q4 stance knee",
    "q5 stance hip pitch",
    "q6 stance hip roll",
    "q7 stance hip yaw",
    "q8 swing hip yaw",
    "q9 swing hip roll",
    "q10 swing hip pitch",
    "q11 swing knee",
    "q12 swing ankle pitch",
    "q13 swing ankle roll",
    "q14 swing ankle yaw",
)

_STICK = (
    "stance_right_ankle_pitch",
    "stance_right_knee",
    "stance_right_hip_pitch",
    "swing_left_hip_pitch",
    "swing_left_knee",
    "swing_left_ankle_pitch",
)


def plot_all(gait: ReferenceGait, out_dir: str | Path) -> list[Path]:
    """Write every figure into ``out_dir`` (created if needed); returns the paths."""
    d = Path(out_dir)
    if d.exists() and not d.is_dir():
        raise InvalidInput(f"plot directory {d} exists and is not a directory")
    d.mkdir(parents=True, exist_ok=True)
    return [
        joint_paths(gait, d / "joint_paths.png"),
        zmp(gait, d / "zmp.png"),
        stick_figure(gait, d / "stick_figure.png"),
        torques(gait, d / "torques.png"),
        swing_foot(gait, d / "swing_foot.png"),
    ]


def joint_paths(gait: ReferenceGait, path: Path) -> Path:
    plt = pyplot()
    span = gait.theta_f - gait.theta_i
    th = np.linspace(gait.theta_i, gait.theta_f, 401)
    ext = np.linspace(gait.theta_f, gait.theta_f + 0.1 * span, 41)
    q, ext_q = gait.h(th), gait.h(ext)
    fig, axs = plt.subplots(2, 7, figsize=(20, 6), sharex=True)
    for j, ax in enumerate(axs.T.ravel()):
        ax.plot(th, q[:, j], "C0")
        ax.plot(ext, ext_q[:, j], "C0--", lw=0.8)
        ax.set_title(Q_NAMES[j], fontsize=9)
        ax.grid(alpha=0.3)
        ax.axvline(gait.theta_f, color="k", lw=0.5)
        if gait.direction < 0 and not ax.xaxis_inverted():
            ax.invert_xaxis()  # the step reads left to right
    for ax in axs[-1]:
        ax.set_xlabel("θ (rad)")
    for ax in axs[:, 0]:
        ax.set_ylabel("rad")
    fig.suptitle(
        f"h_d(θ), θ from {gait.theta_i:.3f} to {gait.theta_f:.3f} rad "
        "(dashed: quadratic continuation past θ_f)"
    )
    return save(fig, path, 100)


def zmp(gait: ReferenceGait, path: Path) -> Path:
    plt = pyplot()
    r = gait.robot
    a, b = r.foot_length / 2, r.foot_width / 2
    m = float(gait.params.get("zmp_margin", 0.0))
    th = np.linspace(gait.theta_i, gait.theta_f, 401)
    z = gait.zmp(th)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot([-a, a, a, -a, -a], [-b, -b, b, b, -b], "k", label="sole")
    ax.plot(
        [-a + m, a - m, a - m, -a + m, -a + m],
        [-b + m, -b + m, b - m, b - m, -b + m],
        "k:",
        label=f"margin {m * 100:.0f} cm",
    )
    sc = ax.scatter(z[:, 0], z[:, 1], c=np.linspace(0, 1, len(th)), s=4, cmap="viridis")
    ax.plot(*z[0], "go", label="start")
    ax.plot(*z[-1], "rs", label="end")
    cop = gait.impact.cop
    ax.plot(*cop, "m*", ms=10, label="impact impulse CoP (landing sole)")
    fig.colorbar(sc, ax=ax, label="s = t/T")
    ax.set_aspect("equal")
    ax.set_xlabel("x forward (m)")
    ax.set_ylabel("y left (m)")
    ax.set_title("ZMP_d in the stance sole")
    ax.legend(fontsize=7, loc="upper left")
    return save(fig, path, 100)


def _points(gait: ReferenceGait, q: np.ndarray) -> np.ndarray:
    ch = gait.chain
    m, d = ch.model, ch.model.createData()
    pin.framesForwardKinematics(m, d, ch.pin_configuration(q))
    pts = [np.zeros(3)]
    for name in _STICK[:3]:
        pts.append(d.oMi[m.getJointId(name)].translation.copy())
    pts.append(d.oMf[ch.torso_frame].translation.copy())
    for name in _STICK[3:]:
        pts.append(d.oMi[m.getJointId(name)].translation.copy())
    pts.append(d.oMf[ch.swing_sole_frame].translation.copy())
    return np.array(pts)


def stick_figure(gait: ReferenceGait, path: Path) -> Path:
    plt = pyplot()
    s = np.linspace(0.0, 1.0, 9)
    Q = gait.state_at_s(s)[0]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 6), gridspec_kw={"width_ratios": [2, 1]})
    cmap = plt.get_cmap("viridis")
    for k, q in enumerate(Q):
        P = _points(gait, q)
        c = cmap(k / (len(s) - 1))
        top = P[4] + np.array([0.0, 0.0, 0.4])  # torso: pelvis centre up along z (visual)
        for ax, (i, j) in ((ax1, (0, 2)), (ax2, (1, 2))):
            ax.plot(P[:5, i], P[:5, j], "-o", color=c, ms=2, lw=1.5)
            ax.plot(P[4:, i], P[4:, j], "--o", color=c, ms=2, lw=1.0)
            ax.plot([P[4, i], top[i]], [P[4, j], top[j]], "-", color=c, lw=3, alpha=0.5)
    for ax, lab in ((ax1, "x forward (m)"), (ax2, "y left (m)")):
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xlabel(lab)
        ax.set_ylabel("z (m)")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    ax1.set_title("side view (solid: stance leg, dashed: swing leg; torso drawn upright)")
    ax2.set_title("front view")
    fig.suptitle(
        f"one step: {gait.step_length:.2f} m in {gait.duration:.2f} s, s = 0 (purple) to 1 (yellow)"
    )
    return save(fig, path, 100)


def torques(gait: ReferenceGait, path: Path) -> Path:
    plt = pyplot()
    s = np.linspace(0.0, 1.0, 301)
    Q, dQ, ddQ = gait.state_at_s(s)
    G = np.array([gait.chain.rnea(Q[k], dQ[k], ddQ[k])[0] for k in range(len(s))])
    fig, axs = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for j in range(7):
        axs[0].plot(s * gait.duration, G[:, j], label=Q_NAMES[j])
        axs[1].plot(s * gait.duration, G[:, 7 + j], label=Q_NAMES[7 + j])
    for ax in axs:
        ax.set_ylabel("Γ (N m)")
        ax.legend(fontsize=7, ncol=4)
        ax.grid(alpha=0.3)
    axs[1].set_xlabel("t (s)")
    axs[0].set_title("joint torques along the step (stance leg, then swing leg)")
    return save(fig, path, 100)


def swing_foot(gait: ReferenceGait, path: Path) -> Path:
    plt = pyplot()
    s = np.linspace(0.0, 1.0, 301)
    Q = gait.state_at_s(s)[0]
    ch = gait.chain
    r = gait.robot
    a, b = r.foot_length / 2, r.foot_width / 2
    local = np.array([[a, b, 0.0], [a, -b, 0.0], [-a, -b, 0.0], [-a, b, 0.0]])
    z = np.empty((len(s), 4))
    for k, q in enumerate(Q):
        M = ch.swing_sole_pose(q)
        z[k] = (M.translation + local @ M.rotation.T)[:, 2]
    fig, ax = plt.subplots(figsize=(8, 4))
    for c in range(4):
        ax.plot(s * gait.duration, z[:, c] * 100, label=f"P{c + 1}")
    cl = float(gait.params.get("clearance", 0.0))
    ax.axhline(cl * 100, color="k", ls=":", label="clearance (mid-step)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("height (cm)")
    ax.set_title("swing-sole corners P1 front-left .. P4 rear-left")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return save(fig, path, 100)
