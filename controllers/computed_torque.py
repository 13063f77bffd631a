"""`computed-torque`: the classical law of eq. (38) on the same reference path.

q̈ = q̈_d − Kd (q̇ − q̇_d) − Kp (q − q_d) with q_d = h_d(θ) + q_c(θ), where q_c is the same
impact correction as §4.4 (eq. 26–27, on all 14 joints), q̇_d = (h' + q_c') θ̇ and
q̈_d = (h'' + q_c'') θ̇² + (h' + q_c') θ̈. Since θ̈ = q̈3 + q̈4/2 is itself an unknown, the law is
solved as (I − (h' + q_c') cᵀ) q̈ = rhs. Torques by the stance-chain inverse dynamics (eq. 1).
"""

from __future__ import annotations

import numpy as np

from ..core.controller import Controller, StepEvent
from ..core.errors import InvalidParameter, SimulationFailed
from ..core.hookspecs import hookimpl
from ..core.plant import FootContacts
from ..core.robot import RobotParams
from ..core.stance import THETA_WEIGHTS, StanceChain, theta
from ..core.state import RobotState
from .reference import Correction, ReferencePath, zmp_world


class ComputedTorqueController(Controller):
    """Eq. (38). ``kp = 400 1/s²`` and ``kd = 40 1/s`` put both poles of each joint's error
    at −20 rad/s, the same bandwidth as `wang2012`'s default ε = 0.05 s, so the comparison
    of §6 is between control structures, not gains."""

    name = "computed-torque"
    walks = True

    def __init__(self, robot: RobotParams, reference: ReferencePath | None = None,
                 kp: float = 400.0, kd: float = 40.0, correct_impacts: bool = True) -> None:
        super().__init__(robot)
        if not (kp > 0 and kd > 0):
            raise InvalidParameter("kp/kd", (kp, kd), "gains must be positive")
        if reference is None:
            from ..analysis.reference_gait import ReferenceGait

            reference = ReferenceGait.load()
        self.ref = reference
        self.kp, self.kd = kp, kd
        self.correct_impacts = correct_impacts
        self.chain = StanceChain(robot)
        self.theta_m = 0.5 * (reference.theta_i + reference.theta_f)
        self.q_c = Correction.zero(14)
        self._last: dict[str, np.ndarray] = {}

    def reset(self, state: RobotState, stance) -> None:
        super().reset(state, stance)
        c = self.chain.coordinates(state, stance)
        self._start_step(c.q, c.dq)

    def on_touchdown(self, event: StepEvent) -> None:
        super().on_touchdown(event)
        c = self.chain.coordinates(event.state, self.stance)
        self._start_step(c.q, c.dq)

    def _start_step(self, q, dq) -> None:
        th, dth = theta(q), float(THETA_WEIGHTS @ dq)
        self.q_c = Correction.zero(14)
        if self.correct_impacts and dth > 1e-6:
            e = q - self.ref.h(th)
            de = dq - self.ref.dh(th) * dth
            self.q_c = Correction(th, self.theta_m, e, de / dth)

    def accelerations(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        th, dth = theta(q), float(THETA_WEIGHTS @ dq)
        qc, dqc, ddqc = self.q_c(th)
        h = self.ref.h(th) + qc
        dh = self.ref.dh(th) + dqc
        ddh = self.ref.ddh(th) + ddqc
        rhs = ddh * dth * dth - self.kd * (dq - dh * dth) - self.kp * (q - h)
        A = np.eye(14) - np.outer(dh, THETA_WEIGHTS)
        try:
            return np.linalg.solve(A, rhs)
        except np.linalg.LinAlgError as e:
            raise SimulationFailed(f"computed-torque: singular at θ={th}: {e}") from None

    def torques(self, state: RobotState, contacts: FootContacts, t: float) -> np.ndarray:
        c = self.chain.coordinates(state, self.stance)
        ddq = self.accelerations(c.q, c.dq)
        tau, wrench = self.chain.rnea(c.q, c.dq, ddq)
        th = theta(c.q)
        zd = self.ref.zmp(th)
        self._last = {"zmp_d": zd, "zmp_d_world": zmp_world(c, zd), "theta": np.array([th]),
                      "q2_error": np.array([c.q[1] - self.ref.h(th)[1]]),
                      "model_wrench": wrench}
        return self.chain.paper_torques_to_canonical(tau, self.stance)

    def diagnostics(self) -> dict[str, np.ndarray]:
        return self._last


@hookimpl
def stridelab_register_controllers(register) -> None:
    register("computed-torque", ComputedTorqueController)


__all__ = ["ComputedTorqueController"]
