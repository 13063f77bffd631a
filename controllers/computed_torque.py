"""`computed-torque`: the classical law of eq. (38) on the same reference path.

q̈ = q̈_d − Kd (q̇ − q̇_d) − Kp (q − q_d) with q_d = h_d(θ) + q_c(θ), where q_c is the same
impact correction as §4.4 (eq. 26–27, on all 14 joints), q̇_d = (h' + q_c') θ̇ and
q̈_d = (h'' + q_c'') θ̇² + (h' + q_c') θ̈_d. Since θ is measured, the θ component of the law is
an identity (cᵀ h' ≡ 1): solving (I − (h' + q_c') cᵀ) q̈ = rhs, as a first version did, is
singular. θ̈_d is the reference gait's θ̈ at the current θ with velocity damping (see
`ComputedTorqueController.accelerations`). Torques by the stance-chain inverse dynamics (eq. 1).
"""

from __future__ import annotations

import numpy as np

from ..core.errors import InvalidParameter
from ..core.hookspecs import hookimpl
from ..core.plant import FootContacts
from ..core.robot import RobotParams
from ..core.stance import THETA_WEIGHTS, StanceChain, theta
from ..core.state import RobotState
from .reference import Correction, PathController, ReferencePath


class ComputedTorqueController(PathController):
    """Eq. (38). ``kp = 1/ε²`` and ``kd = 2/ε`` with ε = 0.03 s (1111 1/s², 66.7 1/s) put
    both poles of each joint's error at −33 rad/s, the bandwidth of `wang2012`'s default
    joint rows (`Wang2012Gains`), so the comparison of §6 is between control structures,
    not gains. ``transition``, ``rest_speed``, ``rest_window``: as for `wang2012`
    (`PathController`)."""

    name = "computed-torque"
    walks = True

    default_params = {
        "reference": None,
        "kp": 1.0 / 0.03**2,
        "kd": 2.0 / 0.03,
        "correct_impacts": True,
        "transition": "rest",
        "rest_speed": 0.02,
        "rest_window": 0.01,
    }

    def __init__(
        self,
        robot: RobotParams,
        reference: ReferencePath | None = None,
        kp: float = 1.0 / 0.03**2,
        kd: float = 2.0 / 0.03,
        correct_impacts: bool = True,
        transition: str = "rest",
        rest_speed: float = 0.02,
        rest_window: float = 0.01,
    ) -> None:
        super().__init__(robot, transition, rest_speed, rest_window)
        if not (kp > 0 and kd > 0):
            raise InvalidParameter("kp/kd", (kp, kd), "gains must be positive")
        if reference is None:
            from .reference_gait import ReferenceGait

            reference = ReferenceGait.load()
        self.ref = reference
        self.kp, self.kd = kp, kd
        self.correct_impacts = correct_impacts
        self.chain = StanceChain(robot)
        self.theta_m = 0.5 * (reference.theta_i + reference.theta_f)
        self.q_c = Correction.zero(14)
        self._theta_law = all(
            hasattr(reference, n) for n in ("time_of_theta", "dtheta_of_time", "ddq_of_time")
        )
        self._tick: tuple | None = None

    def _start_step(self, q, dq) -> None:
        th, dth = theta(q), float(THETA_WEIGHTS @ dq)
        self.q_c = Correction.zero(14)
        if self.correct_impacts and dth > 1e-6:
            e = q - self.ref.h(th)
            de = dq - self.ref.dh(th) * dth
            self.q_c = Correction(th, self.theta_m, e, de / dth)

    def accelerations(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """q̈ of eq. (38) with q_d = h_d(θ) + q_c(θ).

        θ is measured, so cᵀ(q − q_d) ≡ 0 and cᵀ h_d' ≡ 1: the θ component of eq. (38) is an
        identity and (I − h_d' cᵀ) q̈ = rhs is singular (its null vector is h_d'). The missing
        equation is the classical one for the path parameter itself: θ̈ tracks the reference
        gait's θ̈ at this θ with the same damping, θ̈_d = θ̈_ref(θ) − Kd (θ̇ − θ̇_ref(θ))
        (a reference without a time law gives θ̈_d = 0). Then q̈ is explicit."""
        th, dth = theta(q), float(THETA_WEIGHTS @ dq)
        qc, dqc, ddqc = self.q_c(th)
        h = self.ref.h(th) + qc
        dh = self.ref.dh(th) + dqc
        ddh = self.ref.ddh(th) + ddqc
        ddth_d = 0.0
        if self._theta_law:
            tn = self.ref.time_of_theta(th)
            ddth_d = float(THETA_WEIGHTS @ self.ref.ddq_of_time(tn)) - self.kd * (
                dth - self.ref.dtheta_of_time(tn)
            )
        return ddh * (dth * dth) + dh * ddth_d - self.kd * (dq - dh * dth) - self.kp * (q - h)

    def reset(self, state: RobotState, stance) -> None:
        super().reset(state, stance)
        self._tick = None

    def torques(self, state: RobotState, contacts: FootContacts, t: float) -> np.ndarray:
        self._follow_landing(state, t)
        q, dq = self.chain.joint_coordinates(state, self.stance)
        ddq = self.accelerations(q, dq)
        tau, wrench = self.chain.rnea(q, dq, ddq)
        self._tick = (state, q, wrench)
        return self.chain.paper_torques_to_canonical(tau, self.stance)

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Desired ZMP (stance-sole frame; the run's trajectory derives ``zmp_d_world`` from
        it, `core.trajectory.Recorder.freeze`), θ, q2 error, the model's ground wrench."""
        if self._tick is None:
            return {}
        state, q, wrench = self._tick
        th = theta(q)
        zd = self.ref.zmp(th)
        return {
            "zmp_d": zd,
            "theta": np.array([th]),
            "q2_error": np.array([q[1] - self.ref.h(th)[1]]),
            "model_wrench": wrench,
        }


@hookimpl
def stridelab_register_controllers(register) -> None:
    register("computed-torque", ComputedTorqueController)


__all__ = ["ComputedTorqueController"]
