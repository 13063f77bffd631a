"""The flat-foot impact (eq. 7) as a linear map in paper coordinates, for the gait design.

`core.impact.impact_map` works on floating states; the optimiser needs the same physics many
times per iterate and its Jacobian, so here it is written once in the right-stance chain's own
coordinates: the chain is rooted at the old stance sole (at the identity pose), whose free-flyer
root becomes free at impact, and the swing sole is stopped in 6D. With v = [root twist (6); q̇]
and v⁻ = [0; q̇⁻], the KKT system [M Jᵀ; J 0][v⁺; -Λ] = [M v⁻; 0] gives

    v⁺ = (I - M⁻¹Jᵀ (J M⁻¹ Jᵀ)⁻¹ J) v⁻,     Λ = -(J M⁻¹ Jᵀ)⁻¹ J v⁻,

linear in q̇⁻ for a configuration q: `ImpactMap` holds those matrices, so the velocity part of
the design variables costs a matrix product. The relabelled post-impact rates are E q̇⁺ (the
joints keep their physical angles; E swaps the legs and mirrors roll and yaw).

`tests/test_gait.py` checks the shipped gait against `core.impact.impact_map` instead, so the
two implementations check each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ...core.stance import E_MATRIX, StanceChain


@dataclass(frozen=True)
class ImpactMap:
    """Linear impact maps at one pre-impact configuration ``q`` (right stance, left lands).

    ``joint``: q̇⁺ = joint @ q̇⁻ (old-chain joint rates after impact); ``relabel``:
    q̇_i = relabel @ q̇⁻ = E joint (the next step's initial rates); ``root``: twist of the
    released sole (local = world axes, the sole is at the identity) = root @ q̇⁻;
    ``impulse``: Λ = impulse @ q̇⁻, [force, moment about the landing sole centre], world axes.
    ``corners``: (4, 2) x, y of the released sole's corners P1..P4 in its own frame.
    """

    q: np.ndarray
    joint: np.ndarray
    relabel: np.ndarray
    root: np.ndarray
    impulse: np.ndarray
    corners: np.ndarray

    def corner_vz(self, dq_minus: np.ndarray) -> np.ndarray:
        """Vertical velocity of the released sole's corners after impact, (4,)."""
        tw = self.root @ dq_minus
        v, w = tw[:3], tw[3:]
        # (v + ω × r)_z with r = (x, y, 0): v_z + ω_x y - ω_y x
        return v[2] + w[0] * self.corners[:, 1] - w[1] * self.corners[:, 0]


def impact_map_paper(chain: StanceChain, q: np.ndarray, data: pin.Data | None = None) -> ImpactMap:
    """The impact's linear maps at pre-impact configuration ``q`` (stance sole at identity)."""
    m = chain.model
    d = chain.model.createData() if data is None else data
    qp = chain.pin_configuration(q)
    M = pin.crba(m, d, qp)
    M = np.triu(M) + np.triu(M, 1).T
    pin.computeJointJacobians(m, d, qp)
    pin.updateFramePlacements(m, d)
    J = pin.getFrameJacobian(m, d, chain.swing_sole_frame, pin.LOCAL_WORLD_ALIGNED)
    Minv_Jt = np.linalg.solve(M, J.T)  # (20, 6)
    G = J @ Minv_Jt  # J M⁻¹ Jᵀ (6, 6), the inverse apparent inertia of the landing sole
    # v⁻ = [0; q̇]: J v⁻ = J[:, 6:] q̇
    lam = -np.linalg.solve(G, J[:, 6:])  # Λ = lam @ q̇   (6, 14)
    P = np.zeros((20, 14))
    P[6:] = np.eye(14)
    vplus = P + Minv_Jt @ lam  # v⁺ = v⁻ + M⁻¹ Jᵀ Λ
    r = chain.robot
    a, b = r.foot_length / 2.0, r.foot_width / 2.0
    corners = np.array([[a, b], [a, -b], [-a, -b], [-a, b]])
    joint = vplus[6:]
    return ImpactMap(np.array(q, float), joint, E_MATRIX @ joint, vplus[:6], lam, corners)
