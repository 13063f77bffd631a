"""Which non-sole links of the robot touch the ground plane (the Pinocchio backend's
`body_contacts`): the torso's collision box, and thighs and shins as segments between their
joint centres with the radius of their visual cylinders. Only reported, not simulated: the
backend's contact model is the soles' corners, as in the paper's simulator."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ...core.models import FloatingModel
from ...core.robot import SIDES
from ...core.state import RobotState

#: the torso collision box of `core.robot` (depth x, width y, height z), base at the pelvis
_TORSO_BOX = (0.15, 0.25, 0.40)
#: radius of the leg cylinders in the URDF
_LEG_RADIUS = 0.03


def _torso_corners() -> np.ndarray:
    dx, dy, dz = _TORSO_BOX
    return np.array(
        [[sx * dx / 2, sy * dy / 2, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, dz)]
    )


_CORNERS = _torso_corners()


class BodyCheck:
    """`touching_links` with the joint ids looked up once, a positions-only forward
    kinematics pass, and exact shortcuts: a joint centre is at most ``reach`` (the summed
    lengths of the joint offsets from the base) from the base origin, so with the base
    higher than ``reach + radius`` (plus 1e-9 m for round-off) it cannot be near the ground
    and is not read; the torso box likewise (its corners are at most ``|c|`` from the
    base). The answers are those of the full check."""

    MARGIN = 1e-9

    def __init__(self, fm: FloatingModel) -> None:
        self.fm, self.model = fm, fm.model
        m = fm.model
        self.data = m.createData()
        reach = np.zeros(m.njoints)
        for jid in range(2, m.njoints):  # 1: the free flyer, at the base origin
            reach[jid] = reach[m.parents[jid]] + np.linalg.norm(m.jointPlacements[jid].translation)
        legs = []
        for side in SIDES:
            ids = tuple(m.getJointId(f"{side}_{j}") for j in ("hip_pitch", "knee", "ankle_pitch"))
            legs.append((side, ids, tuple(float(reach[j]) for j in ids)))
        #: per leg: side, (hip, knee, ankle) joint ids, and their reach
        self.legs = tuple(legs)
        self.torso_reach = float(np.linalg.norm(_CORNERS, axis=1).max())
        self.q = np.empty(m.nq)

    def __call__(self, state: RobotState, placements=None) -> frozenset[str]:
        """The links of ``state`` touching the ground. ``placements``: a callable giving
        this model's joint placements (``data.oMi``) at ``state``, when the caller has (or
        is about to make) that pass anyway; else the check makes its own, positions only."""
        out = set()
        p = state.base_pos
        pz = float(p[2])
        if pz - self.torso_reach <= self.MARGIN:
            R = state.rotation
            if np.min(_CORNERS @ R.T[:, 2] + p[2]) < 0.0:
                out.add("torso")
        far = _LEG_RADIUS + self.MARGIN
        oMi = None
        for side, ids, reach in self.legs:
            if pz - reach[2] >= far:  # the ankle's bound, the lowest of the leg's three
                continue
            if oMi is None and placements is not None:
                oMi = placements()
            if oMi is None:
                q = self.q
                q[:3] = p
                q[3:7] = state.base_quat
                q[7:][self.fm.pin_index] = state.q
                pin.forwardKinematics(self.model, self.data, q)
                oMi = self.data.oMi
            # pz − reach: a lower bound of each joint centre's height; read only the near ones
            z = [
                oMi[j].translation[2] if pz - r < far else np.inf
                for j, r in zip(ids, reach, strict=True)
            ]
            if min(z[0], z[1]) < _LEG_RADIUS:
                out.add(f"{side}_thigh")
            if min(z[1], z[2]) < _LEG_RADIUS:
                out.add(f"{side}_shin")
        return frozenset(out)


def touching_links(fm: FloatingModel, state: RobotState) -> frozenset[str]:
    """Links below the ground plane z = 0 (torso box corner, or a leg segment within its
    radius of the plane)."""
    return BodyCheck(fm)(state)
