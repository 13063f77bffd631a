"""ZMP and centre of pressure from ground wrenches and contact points."""

from __future__ import annotations

import numpy as np

from .errors import InvalidInput


def zmp_from_wrench(wrench: np.ndarray, origin: np.ndarray, min_fz: float = 1e-6) -> np.ndarray:
    """ZMP on the horizontal plane through ``origin`` of a ground wrench [F, M] taken at
    ``origin`` (world axes): the point where the horizontal moment vanishes.

    Raises `InvalidInput` when the normal force is below ``min_fz`` (no ZMP without load).
    """
    f, m = np.asarray(wrench[:3], float), np.asarray(wrench[3:], float)
    if not f[2] > min_fz:
        raise InvalidInput(f"no ZMP: normal force {f[2]:.3g} N is not positive")
    o = np.asarray(origin, float)
    return np.array([o[0] - m[1] / f[2], o[1] + m[0] / f[2], o[2]])


def cop_from_points(positions: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """Centre of pressure of point forces: normal-force-weighted mean of the positions."""
    p = np.asarray(positions, float).reshape(-1, 3)
    f = np.asarray(forces, float).reshape(-1, 3)
    fz = f[:, 2]
    if not fz.sum() > 0:
        raise InvalidInput("no centre of pressure: total normal force is not positive")
    return (p * fz[:, None]).sum(axis=0) / fz.sum()


def wrench_about(wrench: np.ndarray, origin: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The same wrench expressed about another point (world axes)."""
    w = np.asarray(wrench, float).copy()
    w[3:] = w[3:] + np.cross(np.asarray(origin) - np.asarray(point), w[:3])
    return w


def combined_wrench(wrenches, origins, point: np.ndarray) -> np.ndarray:
    """Sum of wrenches taken at several origins, about ``point``."""
    total = np.zeros(6)
    for w, o in zip(wrenches, origins, strict=True):
        total += wrench_about(w, o, point)
    return total
