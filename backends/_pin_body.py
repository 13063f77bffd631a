"""Which non-sole links of the robot touch the ground plane (the Pinocchio backend's
`body_contacts`): the torso's collision box, and thighs and shins as segments between their
joint centres with the radius of their visual cylinders. Only reported, not simulated: the
backend's contact model is the soles' corners, as in the paper's simulator."""

from __future__ import annotations

import numpy as np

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


def touching_links(fm: FloatingModel, state: RobotState) -> frozenset[str]:
    """Links below the ground plane z = 0 (torso box corner, or a leg segment within its
    radius of the plane)."""
    fm.update(state)
    d, m = fm.data, fm.model
    out = set()
    R, p = state.rotation, state.base_pos
    if np.min(_CORNERS @ R.T[:, 2] + p[2]) < 0.0:
        out.add("torso")
    for side in SIDES:
        zs = [d.oMi[m.getJointId(f"{side}_{j}")].translation[2]
              for j in ("hip_pitch", "knee", "ankle_pitch")]
        if min(zs[0], zs[1]) < _LEG_RADIUS:
            out.add(f"{side}_thigh")
        if min(zs[1], zs[2]) < _LEG_RADIUS:
            out.add(f"{side}_shin")
    return frozenset(out)
