"""What the walking controllers need of a reference path, and the impact correction (eq. 26–27)."""

from __future__ import annotations

import abc
from typing import Protocol

import numpy as np

from ..core.controller import Controller, StepEvent
from ..core.errors import InvalidParameter
from ..core.state import RobotState


class ReferencePath(Protocol):
    """A joint path h_d(θ) and a ZMP path ZMP_d(θ) (§3), as
    `controllers.reference_gait.ReferenceGait` gives."""

    theta_i: float
    theta_f: float

    def h(self, theta: float) -> np.ndarray: ...

    def dh(self, theta: float) -> np.ndarray: ...

    def ddh(self, theta: float) -> np.ndarray: ...

    def zmp(self, theta: float) -> np.ndarray: ...


class Correction:
    """The 4th-order polynomial correction of eq. (26)–(27), for a vector of outputs.

    With x = (θ - θ0)/(θm - θ0): p = (1 - x)³ (y0 + (L y0' + 3 y0) x), L = θm - θ0, which
    meets p(θ0) = y0, p'(θ0) = y0' and vanishes with its first and second derivatives at
    θm = (θ_i + θ_f)/2 (continuity of position, velocity and acceleration, footnote 1); zero
    for θ >= θm. ``y0`` is the output error just after the impact and ``y0'`` its derivative
    with respect to θ (ẏ / θ̇).
    """

    def __init__(self, theta0: float, theta_m: float, y0: np.ndarray, dy0: np.ndarray) -> None:
        self.theta0 = float(theta0)
        self.theta_m = float(theta_m)
        self.y0 = np.asarray(y0, float)
        self.dy0 = np.asarray(dy0, float)
        self.active = self.theta_m > self.theta0
        # the coefficients, fixed for the step (the law evaluates this every tick)
        self._L = self.theta_m - self.theta0
        #: b = L y0' + 3 y0 of p = (1 - x)³ (y0 + b x) (the compiled law evaluates p itself)
        self.coefficient_b = self._L * self.dy0 + 3.0 * self.y0
        z = np.zeros(self.y0.shape)
        z.setflags(write=False)
        self._zeros = (z, z, z)

    @classmethod
    def zero(cls, n: int) -> Correction:
        return cls(0.0, 0.0, np.zeros(n), np.zeros(n))

    def __call__(self, theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, dp/dθ, d²p/dθ²) at θ (read-only zeros once θ >= θm)."""
        if not self.active or theta >= self.theta_m:
            return self._zeros
        L = self._L
        w = 1.0 - (theta - self.theta0) / L
        x = 1.0 - w
        b = self.coefficient_b
        ab = self.y0 + b * x  # a + b x
        w2 = w * w
        return (
            (w2 * w) * ab,
            (-3.0 * w2 / L) * ab + (w2 * w / L) * b,
            (6.0 * w / (L * L)) * ab + (-6.0 * w2 / (L * L)) * b,
        )


class SteeringCorrection:
    """The event-based term u_s of eq. (44)–(45) for a vector of outputs: a cubic in θ, zero
    for θ <= θ_s, reaching β at θ_f.

    Eq. (45) fixes two of its four coefficients (u_s = 0 at θ_s — it is identically zero
    before — and u_s(θ_f) = β). We take the other two as u_s'(θ_s) = u_s''(θ_s) = 0, which
    gives u_s = β s³ with s = (θ − θ_s)/(θ_f − θ_s): the law works at the acceleration level
    (ü_d enters q̈ directly), so C² continuity at θ_s is what keeps the torques continuous
    when the correction switches on mid-swing. Its slope at θ_f is then 3β/(θ_f − θ_s); the
    impact correction u_c of the next step absorbs whatever u_s leaves at the landing. Past
    θ_f (a late landing) the polynomial goes on.
    """

    def __init__(self, theta_s: float, theta_f: float, beta: np.ndarray) -> None:
        self.theta_s = float(theta_s)
        self.theta_f = float(theta_f)
        self.beta = np.asarray(beta, float).copy()
        if not self.theta_f > self.theta_s:
            raise InvalidParameter("theta_s", theta_s, f"must be below theta_f = {theta_f}")
        self.active = bool(np.any(self.beta != 0.0))
        self._L = self.theta_f - self.theta_s

    @classmethod
    def zero(cls, n: int) -> SteeringCorrection:
        return cls(0.0, 1.0, np.zeros(n))

    def __call__(self, theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u_s, du_s/dθ, d²u_s/dθ²) at θ."""
        b = self.beta
        if not self.active or theta <= self.theta_s:
            z = np.zeros(b.shape)
            return z, z, z
        L = self._L
        s = (theta - self.theta_s) / L
        return b * s**3, b * (3.0 * s * s / L), b * (6.0 * s / (L * L))


def zmp_world(coords, zmp_sole: np.ndarray) -> np.ndarray:
    """A ZMP given in the stance-sole frame (x forward, y left) as a world point; ``coords``
    are the `StanceCoordinates` the controller used (mirror image for left stance)."""
    return sole_point_world(coords.sole_pose, coords.side, zmp_sole)


def sole_point_world(sole_pose, side, zmp_sole: np.ndarray) -> np.ndarray:
    """`zmp_world` from the stance sole's pose alone (`StanceChain.sole_pose`: the mirror
    image's for left stance) and the stance side: the per-tick form of what
    `core.trajectory.stance_sole_points` derives for a whole run (its test's reference)."""
    p = sole_pose.rotation @ np.array([zmp_sole[0], zmp_sole[1], 0.0]) + sole_pose.translation
    if side == "left":
        p[1] = -p[1]
    return p


#: How a path controller fixes its per-step corrections around an impact (see `PathController`).
TRANSITIONS = ("rest", "paper")


class PathController(Controller):
    """A walking law on a reference path: at the start of the run and after every touchdown
    it reads the stance coordinates (its own ``chain``) and recomputes the per-step
    corrections in `_start_step` (eq. 26-27 for `wang2012`).

    The paper's impact is instantaneous, so the corrections start from the post-impact
    state. An engine's impact takes a tick or two, and the tick the loop reports the
    touchdown (the landing sole carries load) can be *before* the impulse that stops it:
    measured on the Pinocchio backend at dt = 1 ms, 2 of 19 touchdowns carried 213-364 N
    on that tick and the 2861-4050 N impulse came on the next, with θ̇ read as -1.09 and
    2.32 rad/s (0.97 on the gait) — corrections fitted to that state asked for a 306 N m
    ground yaw moment and the stance sole slipped. With ``transition="rest"`` (default)
    the corrections are recomputed on every tick after a touchdown until the new stance
    sole is at rest (its corners slower than ``rest_speed``, m/s) or ``rest_window`` (s)
    has passed; ``"paper"`` fixes them on the touchdown tick.
    """

    walks = True

    def __init__(
        self, robot, transition: str = "rest", rest_speed: float = 0.02, rest_window: float = 0.01
    ) -> None:
        super().__init__(robot)
        if transition not in TRANSITIONS:
            raise InvalidParameter("transition", transition, f"valid: {', '.join(TRANSITIONS)}")
        if not rest_speed > 0 or not rest_window >= 0:
            raise InvalidParameter(
                "rest_speed/rest_window",
                (rest_speed, rest_window),
                "rest_speed must be positive, rest_window >= 0 (s)",
            )
        self.transition = transition
        self.rest_speed = float(rest_speed)
        self.rest_window = float(rest_window)
        self._landing_since: float | None = None
        #: half-diagonal of the sole: corner speed <= |v| + |ω| r
        self._sole_radius = float(np.hypot(0.5 * robot.foot_length, 0.5 * robot.foot_width))

    def reset(self, state: RobotState, stance) -> None:
        super().reset(state, stance)
        self._landing_since = None
        c = self.chain.coordinates(state, stance)
        self._start_step(c.q, self._fit_velocity(c))

    def on_touchdown(self, event: StepEvent) -> None:
        super().on_touchdown(event)
        c = self.chain.coordinates(event.state, self.stance)
        self._start_step(c.q, self._fit_velocity(c))
        self._landing_since = event.time if self.transition == "rest" else None

    def _follow_landing(self, state: RobotState, t: float) -> None:
        """While the new stance sole is still moving after a touchdown, refit the corrections
        to the current state (call at the start of ``torques``)."""
        if self._landing_since is None:
            return
        if t - self._landing_since > self.rest_window + 1e-12:
            self._landing_since = None
            return
        c = self.chain.coordinates(state, self.stance)
        v = c.sole_twist
        speed = float(np.linalg.norm(v[:3]) + np.linalg.norm(v[3:]) * self._sole_radius)
        if speed > self.rest_speed:
            self._start_step(c.q, self._fit_velocity(c))
        else:
            if t > self._landing_since:  # at rest after the impact: these corrections stay
                self._start_step(c.q, self._fit_velocity(c))
            self._landing_since = None

    def _fit_velocity(self, c) -> np.ndarray:
        """The joint rates the per-step corrections are fitted to, from the stance coordinates
        ``c``: the measured ones (a law that projects them onto its fixed-sole model overrides
        this, `controllers.wang2012.Wang2012Controller`)."""
        return c.dq

    @abc.abstractmethod
    def _start_step(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Per-step corrections from the paper coordinates just after the impact."""
