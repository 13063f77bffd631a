"""What the walking controllers need of a reference path, and the impact correction (eq. 26–27)."""

from __future__ import annotations

import abc
from typing import Protocol

import numpy as np

from ..core.controller import Controller, StepEvent
from ..core.state import RobotState


class ReferencePath(Protocol):
    """A joint path h_d(θ) and a ZMP path ZMP_d(θ) (§3), as `analysis.ReferenceGait` gives."""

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

    @classmethod
    def zero(cls, n: int) -> Correction:
        return cls(0.0, 0.0, np.zeros(n), np.zeros(n))

    def __call__(self, theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p, dp/dθ, d²p/dθ²) at θ."""
        n = self.y0.shape
        if not self.active or theta >= self.theta_m:
            z = np.zeros(n)
            return z, z, z
        L = self.theta_m - self.theta0
        x = (theta - self.theta0) / L
        a = self.y0
        b = L * self.dy0 + 3.0 * self.y0
        w = 1.0 - x
        p = w**3 * (a + b * x)
        dp = (-3.0 * w**2 * (a + b * x) + w**3 * b) / L
        ddp = (6.0 * w * (a + b * x) - 6.0 * w**2 * b) / (L * L)
        return p, dp, ddp


def zmp_world(coords, zmp_sole: np.ndarray) -> np.ndarray:
    """A ZMP given in the stance-sole frame (x forward, y left) as a world point; ``coords``
    are the `StanceCoordinates` the controller used (mirror image for left stance)."""
    M = coords.sole_pose
    p = M.rotation @ np.array([zmp_sole[0], zmp_sole[1], 0.0]) + M.translation
    if coords.side == "left":
        p[1] = -p[1]
    return p


class PathController(Controller):
    """A walking law on a reference path: at the start of the run and at every touchdown it
    reads the stance coordinates (its own ``chain``) and recomputes the per-step corrections
    in `_start_step`."""

    walks = True

    def reset(self, state: RobotState, stance) -> None:
        super().reset(state, stance)
        c = self.chain.coordinates(state, stance)
        self._start_step(c.q, c.dq)

    def on_touchdown(self, event: StepEvent) -> None:
        super().on_touchdown(event)
        c = self.chain.coordinates(event.state, self.stance)
        self._start_step(c.q, c.dq)

    @abc.abstractmethod
    def _start_step(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Per-step corrections from the paper coordinates just after the impact."""
