"""The figures of a reference gait, re-evaluated on a dense grid from its polynomials.

Independent of the optimiser's transcription (`gait/problem.py`): the dynamics come from
`StanceChain.rnea`, the impact from `core.impact.impact_map` on the floating state (via
`ReferenceGait.impact`), the swing-sole corners from `FloatingModel.sole_corners` of the
floating state. ``checks`` compares each figure with the thresholds of the design parameters
(`GaitParams`), not with the optimiser's tightened margins.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ...controllers.reference_gait import ReferenceGait
from ...core.stance import E_MATRIX, PAPER_FROM_CANONICAL, THETA_WEIGHTS, StanceCoordinates
from .params import GaitParams

#: default density of the re-check: 1201 points, 0.6 ms apart for a 0.75 s step
DENSE = 1201


def _simpson(y: np.ndarray, h: float) -> float:
    n = y.size - 1
    if n % 2:
        raise ValueError("Simpson needs an even number of intervals")
    return float(h / 3.0 * (y[0] + y[-1] + 4 * y[1:-1:2].sum() + 2 * y[2:-1:2].sum()))


def evaluate(gait: ReferenceGait, n: int = DENSE) -> dict:
    """Metrics (SI units) and pass/fail ``checks`` of ``gait`` on ``n`` samples of the step."""
    p = GaitParams.from_dict(gait.params)
    ch = gait.chain
    fm = ch.floating
    r = gait.robot
    T = gait.duration
    s = np.linspace(0.0, 1.0, n)
    Q, dQ, ddQ = gait.state_at_s(s)
    G = np.empty((n, 14))
    W = np.empty((n, 6))
    corners = np.empty((n, 4, 3))
    stance_corners = None
    tilt = np.empty((n, 3))
    swing_tilt = np.empty((n, 2))
    for k in range(n):
        G[k], W[k] = ch.rnea(Q[k], dQ[k], ddQ[k])
        st = ch.to_state(StanceCoordinates("right", Q[k], dQ[k], pin.SE3.Identity(), np.zeros(6)))
        corners[k] = fm.sole_corners(st, "left")
        Rw = fm.data.oMf[fm.sole_frame["left"]].rotation  # sole_corners ran the kinematics
        swing_tilt[k] = (np.arctan2(Rw[2, 1], Rw[2, 2]), np.arcsin(np.clip(-Rw[2, 0], -1, 1)))
        if stance_corners is None:
            stance_corners = fm.sole_corners(st, "right")
        R = st.rotation
        tilt[k] = (
            np.arctan2(R[2, 1], R[2, 2]),
            np.arcsin(np.clip(-R[2, 0], -1, 1)),
            np.arctan2(R[1, 0], R[0, 0]),
        )
    fz = W[:, 2]
    a, b = r.foot_length / 2, r.foot_width / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        zx, zy = -W[:, 4] / fz, W[:, 3] / fz
        ft = np.hypot(W[:, 0], W[:, 1]) / (p.mu * fz)
    zmp_margin = float(np.min(np.minimum(a - np.abs(zx), b - np.abs(zy))))
    # swing sole: corner heights and landing pose
    low = corners[:, :, 2].min(axis=1)
    mid = (s >= 0.2) & (s <= 0.8)
    inner = (s > 0) & (s < 1)
    gap = corners[:, :, 1].min(axis=1) - stance_corners[:, 1].max()
    imp = gait.impact
    q_i, dq_i = gait.initial_state()
    q_f, dq_f = gait.final_state()
    period = max(
        float(np.abs(q_i - E_MATRIX @ q_f).max()),
        float(np.abs(dq_i - imp.post[1]).max()),
        float(np.abs(q_i - imp.post[0]).max()),
    )
    Ms = ch.swing_sole_pose(q_f)
    land = np.concatenate(
        [Ms.translation - [p.step_length, p.step_width, 0.0], pin.log3(Ms.rotation)]
    )
    th_rate = gait.direction * (dQ @ THETA_WEIGHTS)
    lo, hi = r.joint_limits()
    lo, hi = lo[PAPER_FROM_CANONICAL], hi[PAPER_FROM_CANONICAL]
    lim_margin = float(np.min(np.minimum(Q - lo, hi - Q)))
    tau2 = np.einsum("ij,ij->i", G, G)
    cost = _simpson(tau2, T / (n - 1)) / p.step_length
    smooth = p.smoothing * _simpson(np.einsum("ij,ij->i", ddQ, ddQ), T / (n - 1)) / p.step_length
    lam = imp.impulse
    imp_ratio = imp.friction_ratio / p.mu
    cop_margin = float(min(a - abs(imp.cop[0]), b - abs(imp.cop[1])))
    # energy lost in the impact (kinetic energy of the floating robot before and after)
    pre = ch.to_state(StanceCoordinates("right", q_f, dq_f, pin.SE3.Identity(), np.zeros(6)))
    post = ch.to_state(
        StanceCoordinates("left", imp.post[0], imp.post[1], pin.SE3.Identity(), np.zeros(6))
    )

    def kinetic(stt):
        x = stt.generalized_velocity()
        return 0.5 * float(x @ fm.mass_matrix(stt) @ x)

    e_pre, e_post = kinetic(pre), kinetic(post)
    com_pre = _com_velocity(fm, pre)
    peak = int(np.argmax(np.abs(G).max(axis=0)))
    m = {
        "step_length": float(Ms.translation[0]),
        "step_width": float(Ms.translation[1]),
        "duration": T,
        "speed": float(Ms.translation[0]) / T,
        "theta_i": gait.theta_i,
        "theta_f": gait.theta_f,
        "theta_direction": "increasing" if gait.direction > 0 else "decreasing",
        "cost": cost,
        "smoothing_term": smooth,
        "objective": cost + smooth,
        "zmp_margin": zmp_margin,
        "zmp_x_range": [float(zx.min()), float(zx.max())],
        "zmp_y_range": [float(zy.min()), float(zy.max())],
        "normal_force_min": float(fz.min()),
        "normal_force_max": float(fz.max()),
        "stance_friction_ratio": float(np.max(ft)),
        "impulse_friction_ratio": float(imp_ratio),
        "friction_ratio": float(max(np.max(ft), imp_ratio)),
        "stance_yaw_moment_max": float(np.abs(W[:, 5]).max()),
        "swing_clearance": float(low[mid].min()),
        "swing_min_height": float(low[inner].min()),
        "swing_apex": float(corners[:, :, 2].mean(axis=1).max()),
        "feet_gap_min": float(gap[inner].min()),
        "landing_pose_error": float(np.abs(land).max()),
        "periodicity_residual": period,
        "released": bool(imp.released),
        "release_speed_min": float(imp.old_corner_vz.min()),
        "impulse": [float(v) for v in lam],
        "impulse_normal": float(lam[2]),
        "impulse_cop": [float(v) for v in imp.cop],
        "impulse_cop_margin": cop_margin,
        "impact_energy_loss": e_pre - e_post,
        "impact_energy_ratio": (e_pre - e_post) / e_pre if e_pre > 0 else 0.0,
        "impact_speed_loss": float(np.linalg.norm(com_pre - _com_velocity(fm, post))),
        "theta_monotonic": bool(th_rate.min() > 0),
        "theta_rate_min": float(th_rate.min()),
        # the steepest reference: |∂h_d/∂θ| = |q̇_j| / |θ̇| over joints and samples
        "phase_slope_max": float((np.abs(dQ) / np.abs(th_rate)[:, None]).max()),
        "torque_peak": float(np.abs(G).max()),
        "torque_peak_joint": f"q{peak + 1}",
        "torque_rms": float(np.sqrt(tau2.mean() / 14)),
        "joint_speed_peak": float(np.abs(dQ).max()),
        "joint_limit_margin": lim_margin,
        "torso_tilt_max": float(np.abs(tilt[:, :2]).max()),
        "torso_yaw_max": float(np.abs(tilt[:, 2]).max()),
        "knee_min": float(min(Q[:, 3].min(), Q[:, 10].min())),
        "leg_yaw_max": float(np.abs(Q[:, [0, 6, 7, 13]]).max()),
        "swing_tilt_max": float(np.abs(swing_tilt).max()),
        "samples_checked": n,
    }
    tol = 1e-9
    m["checks"] = {
        "periodic": period < 1e-8,
        "zmp_margin": zmp_margin >= p.zmp_margin - tol,
        "normal_force": bool(fz.min() > 0),
        "friction": m["friction_ratio"] <= p.friction_use + tol,
        "released": bool(imp.released),
        "impulse_inside_sole": bool(cop_margin >= p.impulse_margin - tol and lam[2] > 0),
        "swing_clearance": m["swing_clearance"] >= p.clearance - tol,
        "swing_above_ground": m["swing_min_height"] > 0,
        "landing_pose": m["landing_pose_error"] < 1e-6,
        "feet_apart": m["feet_gap_min"] >= p.feet_gap - tol,
        "joint_limits": lim_margin >= p.joint_margin - tol,
        "torque_limit": m["torque_peak"] <= r.limits.effort,
        "joint_speed_limit": m["joint_speed_peak"] <= r.limits.velocity,
        "theta_monotonic": m["theta_monotonic"] and m["theta_rate_min"] >= p.theta_rate_min - tol,
        # gait files designed before the bound existed carry no phase_slope_max: unbounded
        "phase_slope": m["phase_slope_max"] <= gait.params.get("phase_slope_max", np.inf) + 1e-6,
        "torso_upright": m["torso_tilt_max"] <= p.torso_tilt_max + tol
        and m["torso_yaw_max"] <= p.torso_yaw_max + tol,
        "knee_bent": m["knee_min"] >= p.knee_min - tol,
        "leg_yaw": m["leg_yaw_max"] <= p.leg_yaw_max + tol,
        "swing_sole_tilt": m["swing_tilt_max"] <= p.swing_tilt_max + tol,
        "swing_height": float(corners[:, :, 2].max()) <= p.swing_height_max + tol,
    }
    m["feasible"] = all(m["checks"].values())
    return m


def _com_velocity(fm, state) -> np.ndarray:
    q, v = fm.to_pinocchio(state)
    pin.centerOfMass(fm.model, fm.data, q, v)
    return fm.data.vcom[0].copy()
