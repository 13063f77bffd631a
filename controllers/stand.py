"""`stand`: joint PD around a posture plus gravity compensation from the stance-chain model."""

from __future__ import annotations

import numpy as np

from ..core.controller import Controller
from ..core.errors import InvalidParameter
from ..core.hookspecs import hookimpl
from ..core.plant import FootContacts
from ..core.robot import N_JOINTS, RobotParams, Side
from ..core.stance import StanceChain
from ..core.state import RobotState


class StandController(Controller):
    """Hold a posture on both feet.

    τ = w τ_g(stance) + (1 - w) τ_g(other) - Kp (q - q_ref) - Kd q̇, where τ_g(side) are the
    single-support gravity torques with that sole fixed. Each τ_g balances the robot with the
    whole weight on one foot; their convex combination balances it with the weight shared,
    ``weight_share`` on the stance foot. ``kp = 400 N m/rad`` and ``kd = 20 N m s/rad`` give
    the 3.2 kg thigh a closed-loop frequency of several Hz and keep the standing sag under
    a hundredth of a radian even where gravity compensation is imperfect.
    """

    name = "stand"
    walks = False

    def __init__(self, robot: RobotParams, posture=None, kp: float = 400.0, kd: float = 20.0,
                 weight_share: float = 0.5) -> None:
        super().__init__(robot)
        self.posture = np.zeros(N_JOINTS) if posture is None else np.asarray(posture, float)
        if self.posture.shape != (N_JOINTS,):
            raise InvalidParameter("posture", posture, "needs 14 joint angles (canonical order)")
        if kp < 0 or kd < 0:
            raise InvalidParameter("kp/kd", (kp, kd), "gains must be >= 0")
        if not 0.0 <= weight_share <= 1.0:
            raise InvalidParameter("weight_share", weight_share, "must be in [0, 1]")
        self.kp, self.kd, self.weight_share = kp, kd, weight_share
        self.chain = StanceChain(robot)

    def _gravity(self, state: RobotState, side: Side) -> np.ndarray:
        c = self.chain.coordinates(state, side)
        g = self.chain.gravity_torques(c.q, c.sole_pose)
        return self.chain.paper_torques_to_canonical(g, side)

    def torques(self, state: RobotState, contacts: FootContacts, t: float) -> np.ndarray:
        other: Side = "left" if self.stance == "right" else "right"
        w = self.weight_share
        tau_g = w * self._gravity(state, self.stance) + (1 - w) * self._gravity(state, other)
        return tau_g - self.kp * (state.q - self.posture) - self.kd * state.dq


@hookimpl
def stridelab_register_controllers(register) -> None:
    register("stand", StandController)
