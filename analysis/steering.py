"""Steering (§7): the extended Poincaré map with the heading q0, its linearisation A_e and
F = ∂P/∂β on the ideal model, the DLQR gain K, and steering runs on any engine.

**The extended map** (§7.1). On the ideal model (`analysis.poincare.RestrictedPoincareMap`)
each step is computed in the stance sole's frame, so the heading only adds up the feet's
yaws: with ψ(q) the direction of the swing sole in the stance-sole frame, a right-stance step
from the section (x_k, q0_k) to the next section changes the heading by

    Δ(x_k, β_k) = ψ(q⁻) − ψ(q_k)/2 − ψ(q_{k+1})/2,   q0_{k+1} = q0_k + Δ,

(q⁻ just before the impact; at the next section the new swing foot is the old stance foot,
whose yaw relative to the new stance sole is −ψ(q⁻)... read through the mirror: the next step's
coordinates are the mirror image, so its ψ enters with a minus sign). Nothing in it depends
on q0: the model is invariant under rotations about z, so A_e = [[A_z, 0], [∂Δ/∂x, 1]] (eq. 42)
holds by construction on the ideal model; `tests/test_steering.py` checks the invariance on
an engine, where it is not built in.

**The map the law lives on.** The steering law of `controllers.steering` works in the stance
chain's coordinates, which are the mirror image for left stance (the paper's E): there the
heading error is −δq0. In those coordinates the heading error of the next step is
z_{k+1} = −z_k − Δ(x_k, β_k): one and the same map every step, with
A_m = D A_e and F_m = D F, D = diag(1, 1, 1, −1). Its heading eigenvalue is −1, not 1 — the
same marginal stability seen in a frame that flips every step. The DLQR gain is designed on
that map (it is the one β is fed back on); the closed-loop eigenvalues reported are those of
A_m − F_m K, which decide whether the steered walk converges. For comparison with the paper's
eq. (48) the design is also done on (A_e, F) as printed (`paper_form`), with what that gain
would give in the mirrored loop.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import solve_discrete_are

from ..controllers.wang2012 import Wang2012Gains, parse_m1
from ..core.errors import InvalidInput, SimulationFailed
from ..core.heading import yaw_of
from ..core.robot import RobotParams
from .poincare import RestrictedPoincareMap

#: Score/version of the stored designs: bump when the map or the differences change.
DESIGN_VERSION = 1
#: the design shipped for the shipped gait, default M1 and default gains
DESIGN_PATH = Path(__file__).parent / "data" / "steering_design.json"
D_MIRROR = np.diag([1.0, 1.0, 1.0, -1.0])
#: eq. (48): the paper's closed-loop eigenvalues, r = 5, for its robot and gait
PAPER_CLOSED_LOOP = (-0.3154, 0.1214, -0.0016, 0.0074)


class ExtendedPoincareMap:
    """x_e = [q2, q̇2, θ̇, q0] -> the next section's x_e, over one right-stance step of the
    ideal model, world heading (module docstring); ``beta`` is β over the step."""

    def __init__(
        self,
        gait,
        m1="default",
        robot: RobotParams | None = None,
        gains: Wang2012Gains | None = None,
    ) -> None:
        self.pmap = RestrictedPoincareMap(gait, m1=parse_m1(m1), robot=robot, gains=gains)
        self.chain = self.pmap.chain
        # q0* = ψ*/2: at the section the swing foot is turned against the stance foot, which
        # points along the walk (`controllers.steering.SteeringController.fixed_point`)
        th = self.pmap.theta_star
        self.x_star = np.concatenate([self.pmap.x_star, [0.5 * self.swing_yaw(gait.h(th))]])

    def swing_yaw(self, q: np.ndarray) -> float:
        """ψ(q): direction of the swing sole in the stance-sole frame (rad)."""
        return yaw_of(self.chain.swing_sole_pose(q).rotation)

    def __call__(self, xe, beta=None) -> np.ndarray:
        xe = np.asarray(xe, float)
        x1, (q, _), (qm, _), _, (q1, _) = self.pmap.step_with_impact(xe[:3], beta)
        d = self.swing_yaw(qm) - 0.5 * self.swing_yaw(q) - 0.5 * self.swing_yaw(q1)
        return np.concatenate([x1, [xe[3] + d]])


def _gait_digest(gait) -> str:
    return hashlib.sha256(json.dumps(gait.to_dict(), sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True)
class SteeringDesign:
    """A_e (4 × 4) and F (4 × 10) of the extended map at the fixed point (world heading, one
    right-stance step), and what the design needs to be reproduced."""

    A_e: np.ndarray
    F: np.ndarray
    x_star: np.ndarray
    meta: dict[str, Any]

    @property
    def A_m(self) -> np.ndarray:
        """The map in the stance chain's (mirrored) coordinates: D A_e."""
        return D_MIRROR @ self.A_e

    @property
    def F_m(self) -> np.ndarray:
        return D_MIRROR @ self.F

    @staticmethod
    def _dlqr(A, B, r: float) -> np.ndarray:
        if not (math.isfinite(r) and r > 0):
            raise InvalidInput(f"r must be a positive number (the weight of δβ'δβ), got {r}")
        Q, R = np.eye(A.shape[0]), r * np.eye(B.shape[1])
        P = solve_discrete_are(A, B, Q, R)
        return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)

    def gain(self, r: float = 5.0) -> np.ndarray:
        """K (10 × 4) minimising Σ δx'δx + r δβ'δβ on the mirrored map (A_m, F_m)."""
        return self._dlqr(self.A_m, self.F_m, r)

    def closed_loop_eigenvalues(self, r: float = 5.0) -> np.ndarray:
        """Eigenvalues of A_m − F_m K: all inside the unit circle iff the steered walk
        converges to the wanted direction."""
        return np.linalg.eigvals(self.A_m - self.F_m @ self.gain(r))

    def paper_form(self, r: float = 5.0) -> dict[str, Any]:
        """The design of eq. (46)–(48) done on (A_e, F) as the paper writes them: K_p, the
        eigenvalues of A_e − F K_p (what eq. 48 reports), and those of D (A_e − F K_p), the
        loop that K_p would actually close when applied through the mirror."""
        Kp = self._dlqr(self.A_e, self.F, r)
        return {
            "K": Kp,
            "eigenvalues": np.linalg.eigvals(self.A_e - self.F @ Kp),
            "mirrored_loop_eigenvalues": np.linalg.eigvals(D_MIRROR @ (self.A_e - self.F @ Kp)),
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": DESIGN_VERSION,
            "A_e": self.A_e.tolist(),
            "F": self.F.tolist(),
            "x_star": self.x_star.tolist(),
            "meta": self.meta,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SteeringDesign:
        return cls(np.array(d["A_e"]), np.array(d["F"]), np.array(d["x_star"]), d["meta"])

    def save(self, path) -> Path:
        p = Path(path)
        p.write_text(json.dumps(self.to_dict(), indent=1) + "\n")
        return p


def _gait_of(d: dict | None):
    from ..controllers.reference_gait import ReferenceGait

    return ReferenceGait.load() if d is None else ReferenceGait.from_dict(d)


def evaluate_point(point: dict) -> dict:
    """One evaluation of the extended map, as a sweep point (`analysis.sweep`): ``xe``,
    ``beta`` (or None), ``m1``, ``gains`` (a `Wang2012Gains` as a dict) and ``gait`` (None:
    the shipped one, else its `to_dict`). Returns ``{"next": x_e at the next section}``."""
    gains = Wang2012Gains(**point["gains"]) if point.get("gains") else None
    m = ExtendedPoincareMap(_gait_of(point.get("gait")), m1=point["m1"], gains=gains)
    beta = None if point.get("beta") is None else np.asarray(point["beta"], float)
    return {"next": m(np.asarray(point["xe"], float), beta).tolist()}


def design_key(
    gait, m1, gains: Wang2012Gains | None, delta_x: float, delta_beta: float
) -> dict[str, Any]:
    """What decides a design: stored designs are reused only when all of it matches."""
    return {
        "version": DESIGN_VERSION,
        "gait_sha256": _gait_digest(gait),
        "m1": parse_m1(m1).tolist(),
        "gains": asdict(gains or Wang2012Gains()),
        "delta_x": delta_x,
        "delta_beta": delta_beta,
    }


def design(
    gait=None,
    m1="default",
    gains: Wang2012Gains | None = None,
    delta_x: float = 1e-4,
    delta_beta: float = 1e-3,
    jobs: int | None = None,
    progress=None,
    scheduler: str | None = None,
) -> SteeringDesign:
    """A_e and F by central differences on the ideal extended map at x_e* (steps
    ``delta_x`` on x, rad and rad/s; ``delta_beta`` on each β entry, rad): 6 + 20 map
    evaluations, a sweep (`analysis.sweep.run_sweep`) on ``jobs`` local workers (default:
    every core; 1: in this process) or the Dask ``scheduler`` given."""
    from ..controllers.reference_gait import ReferenceGait
    from .sweep import run_sweep

    shipped = gait is None
    gait = gait or ReferenceGait.load()
    m = ExtendedPoincareMap(gait, m1=m1, gains=gains)
    xs = m.x_star
    points: list[tuple[np.ndarray, np.ndarray | None]] = []
    for k in range(3):
        e = np.zeros(4)
        e[k] = delta_x
        points += [(xs + e, None), (xs - e, None)]
    for j in range(10):
        b = np.zeros(10)
        b[j] = delta_beta
        points += [(xs, b), (xs, -b)]
    common = {
        "m1": parse_m1(m1).tolist(),
        "gains": asdict(gains) if gains else None,
        "gait": None if shipped else gait.to_dict(),
    }
    recs = run_sweep(
        evaluate_point,
        [
            {"xe": p.tolist(), "beta": None if b is None else b.tolist(), **common}
            for p, b in points
        ],
        jobs=jobs,
        scheduler=scheduler,
        progress=progress,
        label="steering design",
    )
    bad = [r for r in recs if "error" in r]
    if bad:
        raise SimulationFailed(
            f"the extended map failed at {len(bad)} of {len(recs)} points: {bad[0]['error']}"
        )
    out = [np.asarray(r["result"]["next"], float) for r in recs]
    A = np.zeros((4, 4))
    for k in range(3):
        A[:, k] = (out[2 * k] - out[2 * k + 1]) / (2 * delta_x)
    # the q0 column: the ideal map is written in the stance-sole frame, so a rotation of the
    # whole robot about z changes nothing but q0 itself (eq. 42)
    A[3, 3] = 1.0
    F = np.zeros((4, 10))
    for j in range(10):
        F[:, j] = (out[6 + 2 * j] - out[7 + 2 * j]) / (2 * delta_beta)
    return SteeringDesign(A, F, xs, design_key(gait, m1, gains, delta_x, delta_beta))


def default_design(
    gait=None,
    m1="default",
    gains: Wang2012Gains | None = None,
    cache: str | Path | None = None,
    jobs: int | None = None,
    progress=None,
) -> SteeringDesign:
    """The stored design if it was made for this gait, M1 and gains (the shipped one is for
    the shipped gait, `WALKING_M1` and `Wang2012Gains()`), else a new one, stored in
    ``cache`` when given."""
    from ..controllers.reference_gait import ReferenceGait

    gait = gait or ReferenceGait.load()
    key = design_key(gait, m1, gains, 1e-4, 1e-3)
    for p in [Path(cache)] if cache else [DESIGN_PATH]:
        if p.is_file():
            try:
                d = SteeringDesign.from_dict(json.loads(p.read_text()))
            except (ValueError, KeyError):
                continue
            if d.meta == key:
                return d
    d = design(gait, m1, gains, jobs=jobs, progress=progress)
    if cache:
        d.save(cache)
    return d


@dataclass
class SteerResult:
    """A steering run: the walk (`analysis.walking.WalkResult`) and its steering figures."""

    walk: Any
    metrics: dict[str, Any]


def steer(
    task,
    backend: str = "pinocchio",
    steps: int = 40,
    r: float = 5.0,
    qsat: float = 9.0,
    m1="default",
    perturb: dict[str, float] | None = None,
    design_: SteeringDesign | None = None,
    progress=None,
    **walk_kw,
) -> SteerResult:
    """Walk ``steps`` steps under `wang2012-steer` with ``task`` (a
    `controllers.steering.SteeringTask`) on ``backend``, K = DLQR(r) of the ideal design
    (``design_``, default `default_design` for ``m1``); the other keywords go to
    `analysis.walking.walk` (dt, sink, options, ground, robot, gait, ...)."""
    from .walking import walk

    d = design_ or default_design(m1=m1, gains=walk_kw.get("controller_params", {}).get("gains"))
    K = d.gain(r)
    params = {
        **walk_kw.pop("controller_params", {}),
        "gain": K,
        "task": task,
        "qsat": qsat,
        "x_star": d.x_star,
    }
    w = walk(
        backend,
        "wang2012-steer",
        steps,
        m1=m1,
        perturb=perturb,
        controller_params=params,
        progress=progress,
        **walk_kw,
    )
    ctrl = w.controller
    imp, sec = ctrl.impacts, ctrl.sections
    mids = np.array([e["midpoint"] for e in imp])
    deg = np.degrees
    m: dict[str, Any] = {
        "task": task.name,
        "steps_completed": w.metrics["steps_completed"],
        "fell": w.metrics["fell"],
        "reason": w.metrics["reason"],
        "detail": w.metrics["detail"],
        "r": r,
        "qsat_deg": qsat,
        "closed_loop_eigenvalues": [complex(v) for v in d.closed_loop_eigenvalues(r)],
        "heading_deg": [float(deg(s["walking_heading"])) for s in sec],
        "q0_deg": [float(deg(s["q0"])) for s in sec],
        "command_deg": [float(deg(s["C"])) for s in sec],
        "midpoints": mids.tolist(),
        "feet": [
            {
                "left": e["left"].tolist(),
                "right": e["right"].tolist(),
                "time": e["time"],
                "q_l_deg": float(deg(e["q_l"])),
                "q_r_deg": float(deg(e["q_r"])),
            }
            for e in imp
        ],
        "final_heading_deg": float(deg(sec[-1]["walking_heading"])) if sec else None,
        "final_command_deg": float(deg(sec[-1]["C"])) if sec else None,
        "max_abs_beta": float(max((np.abs(s["beta"]).max() for s in sec), default=0.0)),
    }
    if sec:
        m["final_heading_error_deg"] = float(
            deg(wrap_angle(sec[-1]["walking_heading"] - sec[-1]["C"]))
        )
    m.update(task.report(mids))
    m["walk"] = {
        k: v
        for k, v in w.metrics.items()
        if k
        in (
            "max_zmp_error_settled",
            "max_stance_corner_height",
            "mean_speed",
            "sim_time",
            "wall_time",
            "realtime_factor",
            "dt",
            "sink",
            "options",
        )
    }
    return SteerResult(w, m)


def wrap_angle(a: float) -> float:
    from ..core.heading import wrap

    return float(wrap(a))
