"""`stand`: hold a posture with gravity compensation from the stance-chain model."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..core.controller import Controller
from ..core.errors import InvalidParameter
from ..core.hookspecs import hookimpl
from ..core.plant import FootContacts
from ..core.robot import N_JOINTS, SIDES, RobotParams, Side
from ..core.stance import StanceChain
from ..core.state import RobotState


class StandController(Controller):
    """Hold a posture on the soles that touch the ground.

    τ = τ_g - I_eff (ω² e + 2 ω ė), e = q - q_ref. The gravity torques τ_g hold the current
    posture at rest with admissible ground wrenches: with one sole loaded, the single-support
    torques of the stance-chain model (unique); with both loaded, the floating model's
    equilibrium Sᵀ τ_g = g(q) - J_Rᵀ F_R - J_Lᵀ F_L with the sole wrenches F chosen by least
    squares to have no moment and no tangential force at the sole centres beyond what the
    base balance needs, and the normal forces split as the measured loads (or
    ``weight_share`` on the right sole). Averaging the two single-support solutions is *not*
    admissible: it puts each sole's centre of pressure 0.095 m outside it, and the feet roll.
    A sole carrying less than ``load_threshold`` (N, default 5 % of the weight) carries
    nothing; with none loaded (in the air, or the first tick before an engine has detected
    contact) there is no gravity compensation.

    The PD is scaled per joint by its smallest effective inertia I_eff = 1/(M⁻¹)_jj of the
    floating model, so every joint gets critically damped error dynamics at ``omega`` rad/s
    that stay stable at dt = 1 ms whatever the contacts do (explicit damping needs
    kd dt < 2 I, and a free ankle moves only the 0.8 kg foot, I ≈ 1.4e-3 kg m²).
    ``omega = 60 rad/s`` keeps ω dt = 0.06 at dt = 1 ms.
    """

    name = "stand"
    walks = False

    default_params = {"posture": None, "omega": 60.0, "weight_share": None, "load_threshold": None}

    def __init__(
        self,
        robot: RobotParams,
        posture=None,
        omega: float = 60.0,
        weight_share: float | None = None,
        load_threshold: float | None = None,
    ) -> None:
        super().__init__(robot)
        self.posture = np.zeros(N_JOINTS) if posture is None else np.asarray(posture, float)
        if self.posture.shape != (N_JOINTS,):
            raise InvalidParameter("posture", posture, "needs 14 joint angles (canonical order)")
        if not omega >= 0:
            raise InvalidParameter("omega", omega, "must be >= 0 (rad/s)")
        if weight_share is not None and not 0.0 <= weight_share <= 1.0:
            raise InvalidParameter("weight_share", weight_share, "must be in [0, 1] or None")
        self.omega, self.weight_share = omega, weight_share
        self.load_threshold = (
            0.05 * robot.total_mass * 9.81 if load_threshold is None else load_threshold
        )
        self.chain = StanceChain(robot)

    def _gravity(self, state: RobotState, side: Side) -> np.ndarray:
        c = self.chain.coordinates(state, side)
        g = self.chain.gravity_torques(c.q, c.sole_pose)
        return self.chain.paper_torques_to_canonical(g, side)

    def loads(self, contacts: FootContacts) -> dict[Side, float]:
        """Normal force on each sole that counts as loaded."""
        out = {}
        for side in SIDES:
            c = contacts.get(side) if contacts else None
            if c is not None and c.in_contact and c.force[2] > self.load_threshold:
                out[side] = float(c.force[2])
        return out

    def torques(self, state: RobotState, contacts: FootContacts, t: float) -> np.ndarray:
        loads = self.loads(contacts)
        pd = self._free_pd(state)
        if not loads:
            return pd
        self.stance = max(loads, key=loads.get)
        if len(loads) == 1:
            return self._gravity(state, self.stance) + pd
        w = self.weight_share
        if w is None:
            w = loads["right"] / (loads["right"] + loads["left"])
        return self._double_support_gravity(state, w) + pd

    def _double_support_gravity(self, state: RobotState, w: float) -> np.ndarray:
        fm = self.chain.floating
        m, d = fm.model, fm.data
        q, v = fm.to_pinocchio(state)
        g = pin.computeGeneralizedGravity(m, d, q)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        J = np.vstack(
            [pin.getFrameJacobian(m, d, fm.sole_frame[s], pin.LOCAL_WORLD_ALIGNED) for s in SIDES]
        )  # 12 x 20
        # unknown F = [F_R, F_L] (12); base rows: J_bᵀ F = g_b. Minimise the moments,
        # tangential forces and the departure of the normal split from w.
        Jb = J[:, :6].T
        total = fm.mass * 9.81
        target = np.zeros(12)
        target[2], target[8] = w * total, (1 - w) * total
        Wt = np.ones(12)
        Wt[[2, 8]] = 1e-2  # the normal split may move to balance the base
        Winv = np.diag(1.0 / Wt)
        # min (F - t)ᵀ W (F - t) s.t. Jb F = g_b  ->  F = t + W⁻¹ Jbᵀ (Jb W⁻¹ Jbᵀ)⁻¹ (g_b - Jb t)
        K = Jb @ Winv @ Jb.T
        F = target + Winv @ Jb.T @ np.linalg.solve(K, g[:6] - Jb @ target)
        tau_pin = (g - J.T @ F)[6:]
        return tau_pin[fm.pin_index]

    def _free_pd(self, state: RobotState) -> np.ndarray:
        fm = self.chain.floating
        q, _ = fm.to_pinocchio(state)
        Minv = pin.computeMinverse(fm.model, fm.data, q)
        Minv = np.triu(Minv) + np.triu(Minv, 1).T
        inertia = 1.0 / np.diag(Minv)[6:][fm.pin_index]
        w0 = self.omega
        return -inertia * (w0 * w0 * (state.q - self.posture) + 2.0 * w0 * state.dq)


@hookimpl
def stridelab_register_controllers(register) -> None:
    register("stand", StandController)
