"""The walking direction of §7.1: each foot's direction q_l, q_r in the ground plane and the
robot's heading q0 = (q_l + q_r)/2 (eq. 39), and the feet's midpoint.

A foot's direction is the angle of its sole's x axis (toe direction) projected on the ground,
measured from the world x axis, positive about +z. The mean of two angles is taken on the
circle (q_r plus half the wrapped difference), so q0 is continuous through ±180°.
"""

from __future__ import annotations

import numpy as np

from .models import FloatingModel
from .state import RobotState


def wrap(a):
    """An angle (or array of angles) in (−π, π]."""
    return np.pi - np.mod(np.pi - np.asarray(a, float), 2.0 * np.pi)


def yaw_of(R: np.ndarray) -> float:
    """Direction in the ground plane of the x axis of a frame with rotation ``R`` (rad)."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def mean_angle(a: float, b: float) -> float:
    """The midpoint of two directions, b + wrap(a − b)/2 (the shorter arc between them)."""
    return float(b + 0.5 * wrap(a - b))


def feet(model: FloatingModel, state: RobotState) -> dict[str, tuple[np.ndarray, float]]:
    """Per side, the sole centre (world, 3) and the foot's direction (rad)."""
    model.update(state)
    out = {}
    for side, fid in model.sole_frame.items():
        M = model.data.oMf[fid]
        out[side] = (M.translation.copy(), yaw_of(M.rotation))
    return out


def heading(model: FloatingModel, state: RobotState) -> tuple[float, float, float, np.ndarray]:
    """(q_l, q_r, q0, midpoint of the two sole centres in the ground plane) at ``state``."""
    f = feet(model, state)
    (pl, ql), (pr, qr) = f["left"], f["right"]
    return ql, qr, mean_angle(ql, qr), 0.5 * (pl[:2] + pr[:2])
