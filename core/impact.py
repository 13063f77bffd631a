"""The flat-foot impact map (eq. 7): inelastic, new stance sole flat, old stance sole released.

The impact is instantaneous: positions do not change and the velocity jumps so that the new
stance sole stops (6D: translation and rotation), with the generalised impulse J^T Λ of the
ground on that sole. Solved as the KKT system [M Jᵀ; J 0][v⁺; Λ] = [M v⁻; 0].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .contact_geometry import zmp_from_wrench
from .models import FloatingModel
from .robot import SIDES, Side
from .state import RobotState


@dataclass(frozen=True)
class ImpactResult:
    """Outcome of an impact.

    ``impulse``: [linear, angular about the sole centre] impulse of the ground on the new
    stance foot (world axes, N s and N m s). ``old_corner_vz``: vertical velocity of the
    released sole's corners P1..P4 after impact. ``released``: every one of them moves up or
    stays (no corner is pushed into the ground): the old stance foot really leaves.
    ``impulse_cop``: centre of pressure of the impulse; ``inside_sole`` whether it lies in
    the new stance sole; ``friction_ratio``: |Λ_t| / Λ_n.
    """

    state: RobotState
    impulse: np.ndarray
    old_corner_vz: np.ndarray
    released: bool
    impulse_cop: np.ndarray | None
    inside_sole: bool
    friction_ratio: float


def impact_map(
    model: FloatingModel, pre: RobotState, new_stance: Side, release_tol: float = 1e-9
) -> ImpactResult:
    """Apply the flat-foot impact of the ``new_stance`` sole to the pre-impact ``pre``.

    ``release_tol`` (m/s): a corner moving down slower than this counts as staying; it only
    absorbs round-off of a corner that should be at rest.
    """
    if new_stance not in SIDES:
        from .errors import InvalidInput

        raise InvalidInput(f"unknown side {new_stance!r}; valid: right, left")
    old = "left" if new_stance == "right" else "right"
    m, d = model.model, model.data
    q, v = model.to_pinocchio(pre)
    M = pin.crba(m, d, q)
    M = np.triu(M) + np.triu(M, 1).T
    pin.computeJointJacobians(m, d, q)
    pin.updateFramePlacements(m, d)
    J = pin.getFrameJacobian(m, d, model.sole_frame[new_stance], pin.LOCAL_WORLD_ALIGNED)
    n = m.nv
    K = np.zeros((n + 6, n + 6))
    K[:n, :n] = M
    K[:n, n:] = J.T
    K[n:, :n] = J
    sol = np.linalg.solve(K, np.concatenate([M @ v, np.zeros(6)]))
    v_plus = sol[:n]
    impulse = -sol[n:]  # M (v⁺ - v⁻) = Jᵀ Λ: the ground pushes the foot
    post = model.from_pinocchio(q, v_plus)
    # released foot: corner velocities (P1..P4) after impact
    pin.forwardKinematics(m, d, q, v_plus)
    pin.updateFramePlacements(m, d)
    foot = model.foot_frame[old]
    Mf = d.oMf[foot]
    vf = pin.getFrameVelocity(m, d, foot, pin.LOCAL_WORLD_ALIGNED)
    corners = (Mf.rotation @ model.robot.sole_corners_in_foot().T).T + Mf.translation
    vz = np.array([(vf.linear + np.cross(vf.angular, c - Mf.translation))[2] for c in corners])
    sole = d.oMf[model.sole_frame[new_stance]]
    cop = None
    inside = False
    if impulse[2] > 0:
        cop = zmp_from_wrench(impulse, sole.translation, min_fz=0.0)
        local = sole.rotation.T @ (cop - sole.translation)
        r = model.robot
        inside = bool(abs(local[0]) <= r.foot_length / 2 and abs(local[1]) <= r.foot_width / 2)
    ratio = float(np.linalg.norm(impulse[:2]) / impulse[2]) if impulse[2] > 0 else float("inf")
    return ImpactResult(post, impulse, vz, bool(np.all(vz >= -release_tol)), cop, inside, ratio)
