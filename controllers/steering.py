"""`wang2012-steer`: the event-based steering law of §7.2–7.4 on top of `wang2012`.

At each Poincaré section (the first tick of a step with θ >= θ* = 0.4 θ_i + 0.6 θ_f) the
law measures the extended state x_e = [q2, q̇2, θ̇, q0] (q0 from the feet's directions,
eq. 39), asks its task for the wanted direction C_k (eq. 49, 53, 54), and sets

    β_k = −K [x − x*;  sat(q0 − C_k)]                                   (eq. 47, 51, 52)

for the rest of the step through u_s (eq. 44–45, `controllers.reference.SteeringCorrection`).
Everything is in the stance chain's coordinates: for left stance they are the mirror image
(the paper's E), so there the heading error enters with its sign flipped and β acts on the
mirrored outputs — "the corresponding states of the other leg" of §7.3. K (10 × 4) comes from
the DLQR design of `analysis.steering` (on the ideal model); it is a parameter here so that a
gain designed elsewhere (an engine's measured map) can be used the same way.
"""

from __future__ import annotations

import abc
import math
from typing import Any

import numpy as np

from ..core.controller import StepEvent
from ..core.errors import InvalidParameter
from ..core.heading import feet, heading, mean_angle, wrap, yaw_of
from ..core.hookspecs import hookimpl
from ..core.plant import FootContacts
from ..core.robot import RobotParams
from ..core.stance import THETA_WEIGHTS
from ..core.state import RobotState
from .wang2012 import Wang2012Controller

# ---------------------------------------------------------------------------- tasks


class SteeringTask(abc.ABC):
    """What the robot should steer for: the direction C_k (rad) wanted at step k."""

    name = "abstract"

    @abc.abstractmethod
    def command(self, midpoint: np.ndarray, q0: float) -> float:
        """C_k from the feet's midpoint at the last impact (world x, y) and the heading q0."""

    def on_impact(self, midpoints: list[np.ndarray]) -> str | None:
        """After an impact (``midpoints``: the feet's midpoint at every impact so far, the
        start included): a sentence if the task is done and the run should end, else None."""
        return None

    def report(self, midpoints: np.ndarray) -> dict[str, Any]:
        """Task figures from the midpoints at the impacts (shape (n, 2))."""
        return {}


class DirectionTask(SteeringTask):
    """Walk in a fixed direction: C_k = q0_d (eq. 49)."""

    name = "direction"

    def __init__(self, heading_deg: float = 0.0) -> None:
        self.heading = math.radians(_finite("heading", heading_deg))

    def command(self, midpoint, q0) -> float:
        return self.heading

    def report(self, midpoints) -> dict[str, Any]:
        # lateral offset of the last midpoint from the line through the start along q0_d
        d = np.array([math.cos(self.heading), math.sin(self.heading)])
        r = midpoints[-1] - midpoints[0]
        return {"lateral_error": float(d[0] * r[1] - d[1] * r[0])}


class DoorTask(SteeringTask):
    """Pass a door at y = y_d facing +x: C_k = k1 (y_d − y_k) (eq. 53), y_k the y of the feet's
    midpoint at the last impact; ``k1`` in rad per metre (the paper: 0.8, y_d = −0.5)."""

    name = "door"

    def __init__(self, y: float = -0.5, k1: float = 0.8) -> None:
        self.y = _finite("y", y)
        self.k1 = _finite("k1", k1)
        if not self.k1 > 0:
            raise InvalidParameter("k1", k1, "must be positive (rad/m; the paper: 0 < k1 < 1)")

    def command(self, midpoint, q0) -> float:
        return self.k1 * (self.y - float(midpoint[1]))

    def report(self, midpoints) -> dict[str, Any]:
        return {"lateral_error": float(midpoints[-1][1] - self.y), "door_y": self.y}


class GoalTask(SteeringTask):
    """Reach a point: C_k = q_g, the direction from the feet's midpoint to the goal (eq. 54,
    with atan2 for its two cases).

    Reached: the run ends at the first impact after which the goal is behind the robot (its
    projection on the last step's direction of travel, from the new midpoint, is <= 0) or
    within ``radius`` of the midpoint; ``goal_distance`` is then the closest the path of
    midpoints (the segments between consecutive impacts) came to the goal. Midpoints are one
    step (0.45 m) apart, so the distance of the midpoints themselves would miss a goal the
    robot walks right over."""

    name = "goal"

    def __init__(self, x: float = 6.0, y: float = 1.0, radius: float = 0.2) -> None:
        self.goal = np.array([_finite("x", x), _finite("y", y)])
        self.radius = _finite("radius", radius)
        if not self.radius > 0:
            raise InvalidParameter("radius", radius, "must be positive (m)")

    def command(self, midpoint, q0) -> float:
        d = self.goal - midpoint
        return math.atan2(d[1], d[0])

    def on_impact(self, midpoints) -> str | None:
        if len(midpoints) < 2:
            return None
        a, b = midpoints[-2], midpoints[-1]
        if np.linalg.norm(self.goal - b) <= self.radius or float((self.goal - b) @ (b - a)) <= 0:
            return (
                f"goal ({self.goal[0]:g}, {self.goal[1]:g}) reached: "
                f"{_polyline_distance(self.goal, np.array(midpoints)):.3f} m"
            )
        return None

    def report(self, midpoints) -> dict[str, Any]:
        return {
            "goal": self.goal.tolist(),
            "goal_distance": _polyline_distance(self.goal, midpoints),
            "final_distance": float(np.linalg.norm(self.goal - midpoints[-1])),
        }


class PathTask(SteeringTask):
    """Follow waypoints (beyond the paper): a `GoalTask` for each in turn, the next one taken
    once the current one is passed (the same rule); ``cross_track_error`` is each midpoint's
    distance from the polyline start -> waypoints."""

    name = "path"

    def __init__(self, waypoints, radius: float = 0.2) -> None:
        w = np.asarray(waypoints, float)
        if w.ndim != 2 or w.shape[1] != 2 or len(w) < 1 or not np.all(np.isfinite(w)):
            raise InvalidParameter("waypoints", waypoints, "needs a list of finite (x, y) pairs")
        self.waypoints = w
        self.radius = float(radius)
        self.current = 0
        self._goal = GoalTask(*w[0], radius=radius)
        self._passed_at: list[int] = []

    def command(self, midpoint, q0) -> float:
        return self._goal.command(midpoint, q0)

    def on_impact(self, midpoints) -> str | None:
        if self._goal.on_impact(midpoints) is None:
            return None
        self._passed_at.append(len(midpoints) - 1)
        self.current += 1
        if self.current >= len(self.waypoints):
            return f"all {len(self.waypoints)} waypoints passed"
        self._goal = GoalTask(*self.waypoints[self.current], radius=self.radius)
        return None

    def report(self, midpoints) -> dict[str, Any]:
        path = np.vstack([midpoints[:1], self.waypoints])
        xt = [_polyline_distance(p, path) for p in midpoints]
        # each waypoint's distance from the midpoints' path
        wd = [_polyline_distance(w, midpoints) for w in self.waypoints]
        return {
            "cross_track_error": xt,
            "max_cross_track_error": float(max(xt)),
            "waypoint_distance": wd,
            "waypoints_passed": int(self.current),
            "waypoints": self.waypoints.tolist(),
        }


TASKS = {t.name: t for t in (DirectionTask, DoorTask, GoalTask, PathTask)}


def _finite(name: str, v) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise InvalidParameter(name, v, "must be a number") from None
    if not math.isfinite(f):
        raise InvalidParameter(name, v, "must be finite")
    return f


def _polyline_distance(p: np.ndarray, pts: np.ndarray) -> float:
    """Distance from point ``p`` to the polyline through ``pts`` (n, 2)."""
    pts = np.asarray(pts, float)
    if len(pts) == 1:
        return float(np.linalg.norm(p - pts[0]))
    a, b = pts[:-1], pts[1:]
    ab = b - a
    L2 = np.einsum("ij,ij->i", ab, ab)
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))


# ---------------------------------------------------------------------------- the law


class SteeringController(Wang2012Controller):
    """`wang2012` with the event-based steering term (module docstring).

    ``gain``: K (10 × 4, the DLQR gain of `analysis.steering.SteeringDesign.gain`);
    ``task``: a `SteeringTask` (default: walk along +x, C = 0); ``qsat``: Q_sat of eq. (51)
    in degrees (9, the paper's); ``x_star``: the section fixed point [q2, q̇2, θ̇, q0] the error
    is taken from (default the reference gait's, `fixed_point`, as in the ideal map). The
    remaining keywords are `Wang2012Controller`'s.

    After a run, ``sections`` holds per section (time, step, x, q0, C, the saturated heading
    error, β) and ``impacts`` per impact (and the start) the feet's midpoint and q_l, q_r, q0.
    """

    name = "wang2012-steer"
    default_params = {
        **Wang2012Controller.default_params,
        "gain": None,
        "task": None,
        "qsat": 9.0,
        "x_star": None,
    }

    def __init__(
        self,
        robot: RobotParams,
        gain=None,
        task: SteeringTask | None = None,
        qsat: float = 9.0,
        x_star=None,
        **kw,
    ) -> None:
        super().__init__(robot, **kw)
        if gain is None:
            raise InvalidParameter(
                "gain",
                None,
                "needs the 10 x 4 DLQR gain K (analysis.steering.default_design().gain())",
            )
        K = np.asarray(gain, float)
        if K.shape != (10, 4) or not np.all(np.isfinite(K)):
            raise InvalidParameter("gain", K.shape, "needs a finite 10 x 4 matrix")
        self.K = K
        self.task = task or DirectionTask(0.0)
        if not isinstance(self.task, SteeringTask):
            raise InvalidParameter("task", task, f"needs a SteeringTask; valid: {', '.join(TASKS)}")
        q = _finite("qsat", qsat)
        if not q > 0:
            raise InvalidParameter("qsat", qsat, "must be positive (degrees)")
        self.qsat = math.radians(q)
        if x_star is None:
            x_star = self.fixed_point()
        self.x_star = np.asarray(x_star, float).reshape(4)
        self.sections: list[dict[str, Any]] = []
        self.impacts: list[dict[str, Any]] = []
        self._fired = False
        self._q0 = 0.0
        self._finished: str | None = None

    def fixed_point(self) -> np.ndarray:
        """x_e* = [q2*, q̇2*, θ̇*, q0*] of the reference gait at the section, in the stance
        chain's coordinates. q0* is not 0: at the section the swing foot is turned by ψ*
        (2.1° on the shipped gait) against the stance foot, which points along the walk, so
        q0 = ψ*/2 there (and −ψ*/2 in the world for left stance: the mirror)."""
        ref, th = self.ref, self.theta_section
        dq = np.asarray(ref.dq_of_time(ref.time_of_theta(th)), float)
        h = ref.h(th)
        psi = yaw_of(self.chain.swing_sole_pose(h).rotation)
        return np.array([h[1], dq[1], float(THETA_WEIGHTS @ dq), 0.5 * psi])

    @property
    def finished(self) -> str | None:
        """Why the task is done (the loop then ends the run), or None."""
        return self._finished

    def _impact(self, state: RobotState, t: float, step: int) -> None:
        f = feet(self.chain.floating, state)
        (pl, ql), (pr, qr) = f["left"], f["right"]
        q0, mid = mean_angle(ql, qr), 0.5 * (pl[:2] + pr[:2])
        self._q0 = self._q0 + wrap(q0 - self._q0) if self.impacts else q0
        self.impacts.append(
            {
                "time": t,
                "step": step,
                "midpoint": mid,
                "left": pl[:2],
                "right": pr[:2],
                "q_l": ql,
                "q_r": qr,
                "q0": self._q0,
            }
        )
        self._fired = False
        self._finished = self.task.on_impact([e["midpoint"] for e in self.impacts])

    def reset(self, state: RobotState, stance) -> None:
        super().reset(state, stance)
        self.sections, self.impacts, self._finished = [], [], None
        self._impact(state, 0.0, 0)

    def on_touchdown(self, event: StepEvent) -> None:
        super().on_touchdown(event)
        self._impact(event.state, event.time, event.step_index)

    def torques(self, state: RobotState, contacts: FootContacts, t: float) -> np.ndarray:
        if not self._fired:
            q, dq = self.chain.joint_coordinates(state, self.stance)
            if float(THETA_WEIGHTS @ q) >= self.theta_section:
                self._section(state, q, dq, t)
        return super().torques(state, contacts, t)

    def _section(self, state: RobotState, q, dq, t: float) -> None:
        """The event of §7.2: measure x_e, set β for the rest of the step (eq. 52)."""
        self._fired = True
        x = np.array([q[1], dq[1], float(THETA_WEIGHTS @ dq)])
        ql, qr, q0, _ = heading(self.chain.floating, state)
        self._q0 = self._q0 + wrap(q0 - self._q0)  # continuous through ±180°
        C = self.task.command(self.impacts[-1]["midpoint"], self._q0)
        sign = 1.0 if self.stance == "right" else -1.0  # the mirror image for left stance
        # δq0 = q0 − (q0* + C) (eq. 50), in the stance chain's coordinates
        dq0 = float(wrap(sign * (self._q0 - C) - self.x_star[3]))
        z = float(np.clip(dq0, -self.qsat, self.qsat))  # eq. (51)
        beta = -self.K @ np.concatenate([x - self.x_star[:3], [z]])
        self.set_steering(beta)
        self.sections.append(
            {
                "time": t,
                "step": len(self.impacts) - 1,
                "stance": self.stance,
                "x": x,
                "q_l": ql,
                "q_r": qr,
                "q0": self._q0,
                "C": C,
                # the direction the gait walks: q0 less its offset at the section
                "walking_heading": self._q0 - sign * self.x_star[3],
                "heading_error": sign * dq0,
                "saturated": z,
                "beta": beta,
            }
        )


@hookimpl
def stridelab_register_controllers(register) -> None:
    register("wang2012-steer", SteeringController)
