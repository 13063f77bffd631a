"""Which non-sole links of the robot touch the ground plane (the Pinocchio backend's
`body_contacts`): the torso's collision box, and thighs and shins as segments between their
joint centres with the radius of their visual cylinders. Only reported, not simulated: the
backend's contact model is the soles' corners, as in the paper's simulator."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..core.models import FloatingModel
from ..core.robot import SIDES
from ..core.state import RobotState

#: the torso collision box of `core.robot` (depth x, width y, height z), base at the pelvis
_TORSO_BOX = (0.15, 0.25, 0.40)
#: radius of the leg cylinders in the URDF
_LEG_RADIUS = 0.03


def _torso_corners() -> np.ndarray:
    dx, dy, dz = _TORSO_BOX
    return np.array([[sx * dx / 2, sy * dy / 2, z] for sx in (-1, 1) for sy in (-1, 1)
                     for z in (0.0, dz)])


_CORNERS = _torso_corners()


class BodyCheck:
    """`touching_links` with the joint ids looked up once and a positions-only forward
    kinematics pass (the joint placements it reads do not depend on velocities)."""

    def __init__(self, fm: FloatingModel) -> None:
        self.fm, self.model = fm, fm.model
        self.data = fm.model.createData()
        self.ids = tuple((side, tuple(fm.model.getJointId(f"{side}_{j}")
                                      for j in ("hip_pitch", "knee", "ankle_pitch")))
                         for side in SIDES)
        self.q = np.empty(fm.model.nq)
        self.qj = np.empty(len(fm.pin_index))

    def __call__(self, state: RobotState) -> frozenset[str]:
        out = set()
        R, p = state.rotation, state.base_pos
        if np.min(_CORNERS @ R.T[:, 2] + p[2]) < 0.0:
            out.add("torso")
        q = self.q
        q[:3] = p
        q[3:7] = state.base_quat
        self.qj[self.fm.pin_index] = state.q
        q[7:] = self.qj
        pin.forwardKinematics(self.model, self.data, q)
        oMi = self.data.oMi
        for side, (hip, knee, ankle) in self.ids:
            zh = oMi[hip].translation[2]
            zk = oMi[knee].translation[2]
            za = oMi[ankle].translation[2]
            if min(zh, zk) < _LEG_RADIUS:
                out.add(f"{side}_thigh")
            if min(zk, za) < _LEG_RADIUS:
                out.add(f"{side}_shin")
        return frozenset(out)


def touching_links(fm: FloatingModel, state: RobotState) -> frozenset[str]:
    """Links below the ground plane z = 0 (torso box corner, or a leg segment within its
    radius of the plane)."""
    return BodyCheck(fm)(state)
