"""The floating state of the robot, shared by every backend (docs/design.md, Conventions)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InvalidInput
from .robot import N_JOINTS


def _vec(x, n: int, name: str) -> np.ndarray:
    a = np.array(x, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise InvalidInput(f"RobotState.{name} needs {n} numbers, got shape {np.shape(x)}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class RobotState:
    """Base (torso) pose and twist in world, joints in canonical order.

    ``base_quat`` is a unit quaternion (x, y, z, w); ``base_lin_vel`` is the velocity of the
    base frame origin in world coordinates; ``base_ang_vel`` is the angular velocity in world
    coordinates.
    """

    base_pos: np.ndarray
    base_quat: np.ndarray
    base_lin_vel: np.ndarray
    base_ang_vel: np.ndarray
    q: np.ndarray
    dq: np.ndarray

    def __post_init__(self) -> None:
        for name, n in (
            ("base_pos", 3),
            ("base_quat", 4),
            ("base_lin_vel", 3),
            ("base_ang_vel", 3),
            ("q", N_JOINTS),
            ("dq", N_JOINTS),
        ):
            object.__setattr__(self, name, _vec(getattr(self, name), n, name))
        nq = float(np.linalg.norm(self.base_quat))
        if not abs(nq - 1.0) < 1e-6:
            raise InvalidInput(f"RobotState.base_quat must be a unit quaternion, norm is {nq}")

    # -------------------------------------------------------------- constructors
    @classmethod
    def trusted(
        cls,
        base_pos: np.ndarray,
        base_quat: np.ndarray,
        base_lin_vel: np.ndarray,
        base_ang_vel: np.ndarray,
        q: np.ndarray,
        dq: np.ndarray,
    ) -> RobotState:
        """A state an engine built itself, without the checks of the public constructor
        (about 19 µs of a tick): each argument must already be a float64 array of the right
        length that nothing else holds (it is made read-only here, not copied), and the
        quaternion of unit norm to the engine's own precision. Every public entry (a user's
        state, a file, ``reset``) goes through ``RobotState(...)``, which checks."""
        self = object.__new__(cls)
        for name, a in (
            ("base_pos", base_pos),
            ("base_quat", base_quat),
            ("base_lin_vel", base_lin_vel),
            ("base_ang_vel", base_ang_vel),
            ("q", q),
            ("dq", dq),
        ):
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        return self

    @classmethod
    def standing(cls, robot, q: np.ndarray | None = None, base_pos=None) -> RobotState:
        """Upright torso at rest, joints at ``q`` (zero: straight legs, soles flat on z = 0)."""
        q = np.zeros(N_JOINTS) if q is None else np.asarray(q, float)
        pos = (0.0, 0.0, robot.leg_length) if base_pos is None else base_pos
        return cls(pos, (0, 0, 0, 1), np.zeros(3), np.zeros(3), q, np.zeros(N_JOINTS))

    # -------------------------------------------------------------- views
    @property
    def rotation(self) -> np.ndarray:
        """Base orientation as a 3x3 rotation matrix, world from base."""
        x, y, z, w = self.base_quat
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )

    def generalized_velocity(self) -> np.ndarray:
        """[base_lin_vel (world), base_ang_vel (world), dq]: 20 numbers."""
        return np.concatenate([self.base_lin_vel, self.base_ang_vel, self.dq])

    def as_vector(self) -> np.ndarray:
        """All 40 numbers: pos, quat, lin vel, ang vel, q, dq."""
        return np.concatenate(
            [self.base_pos, self.base_quat, self.base_lin_vel, self.base_ang_vel, self.q, self.dq]
        )

    @classmethod
    def from_vector(cls, x: np.ndarray) -> RobotState:
        x = np.asarray(x, float)
        n = N_JOINTS
        return cls(x[0:3], x[3:7], x[7:10], x[10:13], x[13 : 13 + n], x[13 + n : 13 + 2 * n])

    def replace(self, **kw) -> RobotState:
        d = {
            k: getattr(self, k)
            for k in ("base_pos", "base_quat", "base_lin_vel", "base_ang_vel", "q", "dq")
        }
        d.update(kw)
        return RobotState(**d)

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(self.as_vector())))

    def allclose(self, other: RobotState, atol: float = 1e-12) -> bool:
        a, b = self.as_vector(), other.as_vector()
        # q and -q are the same orientation
        if np.dot(self.base_quat, other.base_quat) < 0:
            b = b.copy()
            b[3:7] *= -1
        return bool(np.allclose(a, b, atol=atol, rtol=0))

    def __repr__(self) -> str:
        f = np.array2string
        return (
            f"RobotState(base_pos={f(self.base_pos, precision=4)}, "
            f"base_quat={f(self.base_quat, precision=4)}, "
            f"base_lin_vel={f(self.base_lin_vel, precision=4)}, "
            f"base_ang_vel={f(self.base_ang_vel, precision=4)}, "
            f"q={f(self.q, precision=4)}, dq={f(self.dq, precision=4)})"
        )
