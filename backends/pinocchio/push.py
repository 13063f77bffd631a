"""External wrenches (`Plant.push`) on the Pinocchio backend, as generalized forces."""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def generalized_push(
    model: pin.Model, data: pin.Data, wrenches: dict[str, np.ndarray]
) -> np.ndarray:
    """Σ Jᵀ w over the pushed links: ``wrenches`` maps a link (frame) name to [force through
    its centre of mass, torque], world axes. ``data`` must hold the joint placements and
    Jacobians of this configuration (``computeAllTerms`` computes both). The wrench is moved
    to the link's joint origin (moment r × f of the CoM's offset r) and mapped by that joint's
    LOCAL_WORLD_ALIGNED Jacobian: linear velocity of the origin and angular velocity, both in
    world axes."""
    out = np.zeros(model.nv)
    for name, w in wrenches.items():
        jid = model.frames[model.getFrameId(name)].parentJoint
        J = pin.getJointJacobian(model, data, jid, pin.LOCAL_WORLD_ALIGNED)
        M = data.oMi[jid]
        r = M.rotation @ model.inertias[jid].lever
        f, t = w[:3], w[3:]
        out += J[:3].T @ f + J[3:].T @ (t + np.cross(r, f))
    return out
