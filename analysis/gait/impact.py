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


def model_without_gravity(model: pin.Model) -> tuple[pin.Model, pin.Data]:
    """A copy of ``model`` with zero gravity, and its data."""
    m0 = pin.Model(model)
    m0.gravity = pin.Motion.Zero()
    return m0, m0.createData()


@dataclass(frozen=True)
class ImpactMapDerivative:
    """∂/∂q_j of the `ImpactMap` matrices at ``q``, the direction j on the last axis:
    ``joint`` (14, 14, 14), ``relabel`` (14, 14, 14), ``root`` (6, 14, 14), ``impulse``
    (6, 14, 14); e.g. ∂(impulse @ q̇)/∂q = einsum("rcj,c->rj", impulse, q̇)."""

    joint: np.ndarray
    relabel: np.ndarray
    root: np.ndarray
    impulse: np.ndarray


def impact_map_derivative(
    chain: StanceChain,
    q: np.ndarray,
    data: pin.Data | None = None,
    no_gravity: tuple[pin.Model, pin.Data] | None = None,
) -> ImpactMapDerivative:
    """Exact derivatives of `impact_map_paper`'s matrices with respect to the configuration.

    With X = M⁻¹Jᵀ, G = J X, Λ-map L = -G⁻¹ J_q (J_q: the joint columns of J) and
    v⁺-map V = P + X L, differentiating along q_j (dM, dJ the derivatives of M and J):

        dX = M⁻¹ (dJᵀ - dM X),   dG = dJ X + J dX,   dL = -G⁻¹ (dJ_q + dG L),   dV = dX L + X dL.

    dM = ∂(M e_i)/∂q column by column, from `pin.computeRNEADerivatives` at v = 0, a = e_i on
    a gravity-free copy of the model (RNEA there is M(q) a; ``no_gravity``: that copy and its
    data, made here when not given); dJ = ∂J/∂q_j from
    `pin.getFrameJacobianTimeVariation` with the velocity e_j (J̇ = Σ_j ∂J/∂q_j q̇_j).
    """
    m = chain.model
    d = m.createData() if data is None else data
    m0, d0 = model_without_gravity(m) if no_gravity is None else no_gravity
    nv = m.nv
    qp = chain.pin_configuration(q)
    sf = chain.swing_sole_frame
    M = pin.crba(m, d, qp)
    M = np.triu(M) + np.triu(M, 1).T
    pin.computeJointJacobians(m, d, qp)
    pin.updateFramePlacements(m, d)
    J = pin.getFrameJacobian(m, d, sf, pin.LOCAL_WORLD_ALIGNED)
    X = np.linalg.solve(M, J.T)  # (20, 6)
    G = J @ X
    L = -np.linalg.solve(G, J[:, 6:])  # (6, 14)
    zero = np.zeros(nv)
    dM = np.empty((14, nv, nv))  # dM[j] = ∂M/∂q_j
    for i in range(nv):
        e = np.zeros(nv)
        e[i] = 1.0
        dtau_dq = pin.computeRNEADerivatives(m0, d0, qp, zero, e)[0]
        dM[:, :, i] = dtau_dq[:, 6:].T
    dJ = np.empty((14, 6, nv))
    for j in range(14):
        e = np.zeros(nv)
        e[6 + j] = 1.0
        pin.computeJointJacobiansTimeVariation(m, d, qp, e)
        dJ[j] = pin.getFrameJacobianTimeVariation(m, d, sf, pin.LOCAL_WORLD_ALIGNED)
    dX = np.linalg.solve(M, (dJ.transpose(0, 2, 1) - dM @ X).transpose(1, 0, 2).reshape(nv, -1))
    dX = dX.reshape(nv, 14, 6).transpose(1, 0, 2)  # (14, 20, 6)
    dG = dJ @ X + J @ dX  # (14, 6, 6)
    dL = -np.linalg.solve(G, (dJ[:, :, 6:] + dG @ L).transpose(1, 0, 2).reshape(6, -1))
    dL = dL.reshape(6, 14, 14).transpose(1, 0, 2)  # (14, 6, 14)
    dV = dX @ L + X @ dL  # (14, 20, 14)
    dV = dV.transpose(1, 2, 0)  # (20, 14, 14): row, column, direction
    joint = dV[6:]
    return ImpactMapDerivative(
        joint, np.einsum("ab,bcj->acj", E_MATRIX, joint), dV[:6], dL.transpose(1, 2, 0)
    )
