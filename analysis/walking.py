"""Walking runs: the initial state of §6.2 (perturbed, double support), the run, its figures."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from ..core.errors import InvalidInput, SimulationFailed
from ..core.plant import PlantSettings
from ..core.registry import make_controller, make_ground, make_plant
from ..core.robot import MIRROR_SIGN, N_JOINTS, SIDES, RobotParams
from ..core.simulation import LoopSettings, SimulationResult, simulate
from ..core.stance import (
    PAPER_FROM_CANONICAL,
    THETA_WEIGHTS,
    StanceChain,
    StanceCoordinates,
    theta,
)
from ..core.state import RobotState

#: ``max_zmp_error_settled`` leaves out this long (s) after the start and each touchdown: the
#: engines' impacts last 1-3 ticks (measured), during which the ZMP is set by the impulse.
ZMP_SETTLE_TIME = 0.005

#: Perturbation keys of `--perturb`: the paper coordinates q1..q14 and their rates, and θ̇
#: (§6.2 perturbs q2, q̇2 and θ̇). Not q8..q13: the swing leg is placed so that the robot
#: starts in double support (`initial_state`), which fixes them.
PERTURB_KEYS = (
    tuple(f"q{i}" for i in (1, 2, 3, 4, 5, 6, 7, 14))
    + tuple(f"dq{i}" for i in range(1, 15))
    + ("dtheta",)
)


def parse_perturbation(text: str | None) -> dict[str, float]:
    """``"q2=0.01,dq2=0.01,dtheta=0.01"`` -> dict; ``"paper"`` is that exact perturbation."""
    if not text:
        return {}
    if text == "paper":
        return {"q2": 0.01, "dq2": 0.01, "dtheta": 0.01}
    out = {}
    for item in text.split(","):
        if "=" not in item:
            raise InvalidInput(
                f"perturbation {item!r} needs KEY=VALUE; keys: {', '.join(PERTURB_KEYS)}"
            )
        k, v = (x.strip() for x in item.split("=", 1))
        if k not in PERTURB_KEYS:
            raise InvalidInput(f"unknown perturbation {k!r}; valid: {', '.join(PERTURB_KEYS)}")
        try:
            out[k] = float(v)
        except ValueError:
            raise InvalidInput(f"perturbation {k}={v!r} is not a number") from None
        if not np.isfinite(out[k]):
            raise InvalidInput(f"perturbation {k}={v!r} must be finite (rad, rad/s)")
    return out


def initial_state(
    chain: StanceChain,
    gait,
    perturb: dict[str, float] | None = None,
    tol: float = 1e-12,
    sink: float = 0.0,
    swing_lift: float = 0.0,
) -> RobotState:
    """The gait's post-impact state in right stance with the stance sole at the origin,
    perturbed as in §6.2: δq2, δq̇2 and δθ̇ (through q̇3: θ̇ = −q̇3 − q̇4/2 on our axes, so
    q̇3 changes by −δθ̇ and θ̇ by +δθ̇); the swing-leg joints q8..q13 are
    then adjusted (Newton on the 6D swing-sole pose) so the robot starts in double support
    with the swing sole exactly where the unperturbed gait has it."""
    q, dq = (np.array(x, float) for x in gait.initial_state())
    p = perturb or {}
    m, d = chain.model, chain.model.createData()
    fid = chain.swing_sole_frame
    pin.framesForwardKinematics(m, d, chain.pin_configuration(q))
    target = d.oMf[fid].copy()
    # ``swing_lift``: the swing sole this much higher than the gait has it, so that after
    # ``sink`` it starts on the surface of a soft ground, unloaded as in the gait
    target.translation = target.translation + np.array([0.0, 0.0, swing_lift])
    for k, v in p.items():
        if k == "dtheta":
            continue
        i = int(k.lstrip("dq")) - 1
        (dq if k.startswith("d") else q)[i] += v
    dq[2] += p.get("dtheta", 0.0) / THETA_WEIGHTS[2]
    cols = np.arange(7, 13)  # q8..q13
    for _ in range(50):
        qp = chain.pin_configuration(q)
        pin.framesForwardKinematics(m, d, qp)
        err = pin.log6(target.actInv(d.oMf[fid])).vector
        if np.max(np.abs(err)) < tol:
            break
        pin.computeJointJacobians(m, d, qp)
        J = pin.getFrameJacobian(m, d, fid, pin.LOCAL)[:, 6 + cols]
        q[cols] -= np.linalg.solve(J, err)
    else:
        raise SimulationFailed(f"could not place the swing sole for perturbation {p}")
    c = StanceCoordinates("right", q, dq, pin.SE3.Identity(), np.zeros(6))
    s = chain.to_state(c)
    # lower the robot into the ground by ``sink`` so that every engine has the stance sole in
    # contact on the first tick: PyBullet and DART detect contact only once shapes overlap,
    # and a first tick in the air with torques computed for a fixed sole spins the foot
    return s.replace(base_pos=s.base_pos - np.array([0.0, 0.0, sink]))


@dataclass
class WalkResult:
    """A walking run and its figures (see `metrics`)."""

    sim: SimulationResult
    metrics: dict[str, Any] = field(default_factory=dict)
    #: the controller as the run left it (a steering law keeps its per-section log there)
    controller: Any = None


def walk_settings(
    backend: str,
    dt: float | None = None,
    sink: float | None = None,
    options: dict[str, Any] | None = None,
) -> tuple[float, float, dict[str, Any]]:
    """(dt, sink, options) for walking on ``backend``: what is given, else the backend's
    ``walk_defaults`` (`core.plant.Plant.walk_defaults`), else 1 ms, no sink, no options."""
    from ..core.registry import host

    d = getattr(host().backend(backend), "walk_defaults", {}) or {}
    dt = float(d.get("dt", 1e-3) if dt is None else dt)
    sink = float(d.get("sink", 0.0) if sink is None else sink)
    if not dt > 0:
        raise InvalidInput(f"dt must be positive (s), got {dt}")
    if not sink >= 0:
        raise InvalidInput(f"sink must be >= 0 (m), got {sink}")
    return dt, sink, {**d.get("options", {}), **(options or {})}


def walk(
    backend: str = "pinocchio",
    controller: str = "wang2012",
    steps: int | None = 20,
    ground="rigid",
    m1="default",
    perturb: dict[str, float] | None = None,
    dt: float | None = None,
    robot: RobotParams | None = None,
    gait=None,
    options: dict[str, Any] | None = None,
    controller_params: dict[str, Any] | None = None,
    progress=None,
    sink: float | None = None,
    loop: LoopSettings | None = None,
    model: RobotParams | None = None,
    friction: float | None = None,
    pushes=(),
    duration: float | None = None,
    meta: dict[str, Any] | None = None,
) -> WalkResult:
    """Walk ``steps`` steps from the gait's initial state on ``backend``. ``m1``: "default"
    is `controllers.wang2012.WALKING_M1` (what ``stridelab walk`` uses), None is M1 = 0;
    the controller's gains default to `Wang2012Gains()`, also the CLI's. ``dt``, ``sink``
    (see `initial_state`) and ``options`` default to the backend's `walk_settings`; the
    ones used are in ``metrics["dt"]``, ``["sink"]``, ``["options"]``. ``ground`` is a
    registered ground's name or a `GroundModel`; on a soft one the run starts from the
    ground's static sink with the swing sole on the surface (unless ``sink`` is given;
    the measured reason is in the source), and the loop counts a landing once all 4 sole
    corners touch (`LoopSettings.touchdown_min_points_soft`).

    The robot that is not its model: ``robot`` is the plant's, ``model`` (default: the same)
    the controller's; ``friction`` the ground's Coulomb coefficient (default 0.7);
    ``pushes`` external wrenches (`core.plant.Push`, needs ``external_wrench``).
    ``duration`` (s) bounds the run (default: 1.6 gait steps per step, plus 0.5 s);
    ``steps=None`` runs for the whole ``duration``. `analysis.runspec.run` builds all of
    this from one `RunSpec`."""
    from ..controllers.reference_gait import ReferenceGait

    if steps is None and duration is None:
        raise InvalidInput("a walk needs steps or a duration")
    if steps is not None and steps < 1:
        raise InvalidInput(f"steps must be >= 1, got {steps}")
    gm = make_ground(ground) if isinstance(ground, str) else ground  # a name or a GroundModel
    robot = robot or RobotParams()
    swing_lift = 0.0
    if gm.kind == "soft":
        # start where the gait starts: the whole weight on the stance sole, sunk to its
        # static depth m g / (4 k) on its 4 corners, and the swing sole on the surface,
        # unloaded (from the backend's rigid-ground sink, both soles would be pressed in
        # and the swing sole would push the robot over: measured falls within 6 ms)
        if sink is None:
            sink = robot.total_mass * PlantSettings().gravity / (4.0 * gm.stiffness)
        swing_lift = sink
    dt, sink, options = walk_settings(backend, dt, sink, options)
    gait = gait or ReferenceGait.load()
    params = dict(controller_params or {})
    from ..core.registry import host as _host

    declared = getattr(_host().controller(controller), "default_params", None)
    if declared is None or "reference" in declared:
        params["reference"] = gait
    from ..controllers.wang2012 import Wang2012Controller, parse_m1
    from ..core.registry import host

    cls = host().controller(controller)
    if not getattr(cls, "walks", False):
        walking = [
            n for n in host().names("controller") if getattr(host().controller(n), "walks", False)
        ]
        raise InvalidInput(
            f"controller {controller!r} does not walk (it never exchanges the "
            f"legs: its `walks` is False); walking controllers: "
            f"{', '.join(walking)}"
        )
    if isinstance(cls, type) and issubclass(cls, Wang2012Controller):  # the laws with an M1
        m1 = parse_m1(m1).tolist()  # "default" is WALKING_M1, None is M1 = 0
        params["m1"] = m1
    elif isinstance(m1, str) and m1 == "default":
        m1 = None
    elif m1 is not None and (isinstance(m1, str) or np.any(np.asarray(m1, float) != 0)):
        raise InvalidInput(
            f"--m1 applies to wang2012 and its steering law only, not {controller!r}"
        )
    ctrl = make_controller(controller, model or robot, **params)
    chain = StanceChain(robot)
    s0 = initial_state(chain, gait, perturb, sink=sink, swing_lift=swing_lift)
    extra = {} if friction is None else {"friction": float(friction)}
    settings = PlantSettings(dt=dt, ground=gm, **extra)
    with make_plant(backend, robot, settings, **options) as plant:
        for q in pushes:
            plant.push(q.body, q.force, q.torque, q.start, q.duration)
        if duration is None:
            duration = steps * gait.duration * 1.6 + 0.5
        sim = simulate(
            plant,
            ctrl,
            s0,
            "right",
            duration,
            max_steps=steps,
            settings=loop or LoopSettings(),
            progress=progress,
            meta={
                "perturbation": perturb or {},
                "m1": m1,
                "gait": gait.params,
                "sink": sink,
                "model": None if model is None else model.to_dict(),
                "pushes": [dataclasses.asdict(q) for q in pushes],
                **(meta or {}),
            },
        )
    metrics = walk_metrics(sim, chain, gait)
    metrics.update({"dt": dt, "sink": sink, "options": options})
    return WalkResult(sim, metrics, ctrl)


def walk_metrics(sim: SimulationResult, chain: StanceChain, gait) -> dict[str, Any]:
    """The figures of issue 8's ``--json``."""
    tr = sim.trajectory
    n = len(tr)
    out: dict[str, Any] = {
        "steps_completed": sim.steps_completed,
        "fell": sim.fell,
        "reason": sim.reason,
        "detail": sim.detail,
        "fall_time": sim.sim_time if sim.reason in ("fell", "diverged", "error") else None,
        "sim_time": sim.sim_time,
        "wall_time": sim.wall_time,
        "realtime_factor": sim.realtime_factor,
    }
    if sim.reason in ("fell", "diverged", "error"):
        out["fall_state"] = sim.summary()["end_state"]
    # the actuators: ticks on which a commanded torque was beyond the plant's limit
    out["saturation"] = tr.saturation()
    if n == 0:
        return out
    st = tr.stance.astype(int)
    idx = np.arange(n)
    stance_contact = tr.in_contact[idx, st]
    swing_contact = tr.in_contact[idx, 1 - st]
    ss = stance_contact & ~swing_contact
    zd = tr.extras.get("zmp_d_world")
    if zd is not None and ss.any():
        err = np.linalg.norm((tr.zmp[:, :2] - zd[:, :2])[ss], axis=1)
        out["max_zmp_error"] = float(np.nanmax(err))
        out["mean_zmp_error"] = float(np.nanmean(err))
        # the same without the ticks of the impacts (start and each touchdown +
        # ZMP_SETTLE_TIME): there the ground impulse is the engine's, not a force the law sets
        starts = np.array([0.0] + [e["time"] for e in tr.events if e["kind"] == "touchdown"])
        k = np.searchsorted(starts, tr.time, side="right") - 1
        settled = ss & (tr.time - starts[np.maximum(k, 0)] >= ZMP_SETTLE_TIME - 1e-12)
        if settled.any():
            e2 = np.linalg.norm((tr.zmp[:, :2] - zd[:, :2])[settled], axis=1)
            out["max_zmp_error_settled"] = float(np.nanmax(e2))
            out["zmp_settle_time"] = ZMP_SETTLE_TIME
            # share of those ticks within issue 8's 5 mm (a tick without a ZMP counts as out)
            out["zmp_settled_within_5mm"] = float(np.mean(e2 <= 5e-3))
            # ticks where the ground carries less than half the weight in single support: an
            # engine dropping resting contacts for a tick (DART), not a motion of the robot
            fz = tr.wrenches[:, :, 2].sum(axis=1)
            weight = chain.mass * float(tr.meta.get("settings", {}).get("gravity", 9.81))
            loaded = settled & (fz >= 0.5 * weight)
            out["unloaded_tick_fraction"] = float(1.0 - loaded.sum() / settled.sum())
            if loaded.any():
                e3 = np.linalg.norm((tr.zmp[:, :2] - zd[:, :2])[loaded], axis=1)
                out["max_zmp_error_loaded"] = float(np.nanmax(e3))
    if ss.any():
        heights = tr.sole_corners[idx, st, :, 2][ss]
        out["max_stance_corner_height"] = float(heights.max())
        out["min_stance_corner_height"] = float(heights.min())
        out["single_support_fraction"] = float(ss.mean())
    # Poincaré section θ* = 0.4 θ_i + 0.6 θ_f, once per step
    th_star = 0.4 * gait.theta_i + 0.6 * gait.theta_f
    sections = poincare_crossings(tr, chain, th_star)
    dq_star = gait.dq_of_time(gait.time_of_theta(th_star))
    x_star = np.array([gait.h(th_star)[1], dq_star[1], float(THETA_WEIGHTS @ dq_star)])
    out["theta_section"] = th_star
    out["section_fixed_point"] = x_star.tolist()
    out["sections"] = [
        {
            "step": s["step"],
            "time": s["time"],
            "x": s["x"].tolist(),
            "q2_error": float(s["x"][0] - x_star[0]),
            "dq2_error": float(s["x"][1] - x_star[1]),
            "dtheta_error": float(s["x"][2] - x_star[2]),
        }
        for s in sections
    ]
    out["q2_error_at_sections"] = [s["q2_error"] for s in out["sections"]]
    td = [e for e in tr.events if e["kind"] == "touchdown"]
    if len(td) >= 2:
        i0 = int(np.searchsorted(tr.time, td[0]["time"]))
        i1 = int(np.searchsorted(tr.time, td[-1]["time"])) - 1
        p0, p1 = tr.states[i0, :2], tr.states[max(i1, i0), :2]
        dtime = tr.time[max(i1, i0)] - tr.time[i0]
        out["mean_speed"] = float(np.linalg.norm(p1 - p0) / dtime) if dtime > 0 else None
    else:
        out["mean_speed"] = None
    out["gait_speed"] = gait.speed
    out.update(impact_headings(tr, chain.floating))
    return out


def impact_headings(tr, model) -> dict[str, Any]:
    """The feet at the start and at each touchdown (§7.1, Fig. 18): per impact the sole
    centres and directions q_l, q_r (degrees), the midpoints, and the heading q0 (eq. 39,
    degrees, continuous through ±180°); ``lateral_offset`` is the last midpoint's y less
    the first's."""
    from ..core.heading import feet, mean_angle

    times = [0.0] + [e["time"] for e in tr.events if e["kind"] == "touchdown"]
    rows, q0 = [], []
    for t in times:
        i = min(int(np.searchsorted(tr.time, t - 1e-12)), len(tr) - 1)
        f = feet(model, tr.state(i))
        (pl, ql), (pr, qr) = f["left"], f["right"]
        a = mean_angle(ql, qr)
        q0.append(a if not q0 else q0[-1] + float(np.angle(np.exp(1j * (a - q0[-1])))))
        rows.append(
            {
                "time": float(tr.time[i]),
                "left": pl[:2].tolist(),
                "right": pr[:2].tolist(),
                "q_l_deg": float(np.degrees(ql)),
                "q_r_deg": float(np.degrees(qr)),
            }
        )
    mids = [(0.5 * (np.array(r["left"]) + np.array(r["right"]))).tolist() for r in rows]
    return {
        "feet": rows,
        "midpoints": mids,
        "impact_heading_deg": [float(np.degrees(v)) for v in q0],
        "lateral_offset": float(mids[-1][1] - mids[0][1]),
    }


def poincare_crossings(tr, chain: StanceChain, th_star: float) -> list[dict[str, Any]]:
    """Per step, the reduced state x = [q2, q̇2, θ̇] where θ first crosses θ* upwards
    (linear interpolation between the two ticks around the crossing). Only joint
    coordinates are needed (`StanceChain.joint_coordinates`, no kinematics): θ of every
    tick in both stance sides at once, then the interpolation at each step's first
    crossing."""
    if len(tr) < 2:
        return []
    # θ of every tick in right-stance coordinates and in left-stance ones (the mirror image)
    joints = tr.states[:, 13 : 13 + N_JOINTS]
    mirrored = np.concatenate([joints[:, 7:], joints[:, :7]], axis=1) * MIRROR_SIGN
    th = (
        np.stack([joints[:, PAPER_FROM_CANONICAL], mirrored[:, PAPER_FROM_CANONICAL]])
        @ THETA_WEIGHTS
    )
    # the pair of ticks (i - 1, i) in the coordinates of tick i's stance side
    side = np.asarray(tr.stance[1:], np.intp)
    ta, tb = th[side, np.arange(len(tr) - 1)], th[side, np.arange(1, len(tr))]
    step = np.asarray(tr.step_index, int)
    cand = np.flatnonzero((step[1:] == step[:-1]) & (ta < th_star) & (th_star <= tb)) + 1
    out = []
    seen = set()
    for i in cand:
        i = int(i)
        s = int(step[i])
        if s in seen:
            continue
        side_i = SIDES[int(tr.stance[i])]
        qa, dqa = chain.joint_coordinates(tr.state(i - 1), side_i)
        qb, dqb = chain.joint_coordinates(tr.state(i), side_i)
        ta_i, tb_i = theta(qa), theta(qb)
        w = (th_star - ta_i) / (tb_i - ta_i)
        q = (1 - w) * qa + w * qb
        dq = (1 - w) * dqa + w * dqb
        x = np.array([q[1], dq[1], float(THETA_WEIGHTS @ dq)])
        out.append({"step": s, "time": float((1 - w) * tr.time[i - 1] + w * tr.time[i]), "x": x})
        seen.add(s)
    return out
