"""`Trajectory`: what a run recorded, saved to and loaded from one ``.npz`` file."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InvalidInput
from .robot import N_JOINTS, SIDES
from .state import RobotState

_ARRAYS = (
    "time",
    "states",
    "torques",
    "wrenches",
    "in_contact",
    "zmp",
    "sole_corners",
    "stance",
    "step_index",
    "saturated",
)


@dataclass
class Trajectory:
    """Per-tick records of a run (N ticks).

    time (N,) s; states (N, 41) `RobotState.as_vector`; torques (N, 14) applied after the
    state was read; wrenches (N, 2, 6) ground wrench [F, M] at each sole centre, world,
    [right, left]; in_contact (N, 2) bool; zmp (N, 3) ZMP of the total ground wrench on the
    stance sole plane (NaN when unloaded); sole_corners (N, 2, 4, 3) world P1..P4 of each sole;
    stance (N,) 0 right / 1 left; step_index (N,); saturated (N, 14) bool, the joints whose
    commanded torque (``torques``, what the controller asked) was beyond the plant's actuator
    limit on that tick (``meta["torque_limits"]``; `applied_torques` is what the engine got);
    events: list of dicts (touchdowns, end); meta: run description (backend, controller,
    settings, robot parameters, torque limits, outcome). Files written before the limits
    load with ``saturated`` all False and no ``torque_limits``.
    """

    time: np.ndarray
    states: np.ndarray
    torques: np.ndarray
    wrenches: np.ndarray
    in_contact: np.ndarray
    zmp: np.ndarray
    sole_corners: np.ndarray
    stance: np.ndarray
    step_index: np.ndarray
    saturated: np.ndarray | None = None
    events: list[dict[str, Any]] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    #: per-tick controller diagnostics (`Controller.diagnostics`), name -> (N, ...) array
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.saturated is None:
            self.saturated = np.zeros((len(self.time), N_JOINTS), bool)

    def __len__(self) -> int:
        return len(self.time)

    @property
    def torque_limits(self) -> np.ndarray | None:
        """The plant's per-joint limit (14, N m; inf for none), None if not recorded."""
        lim = self.meta.get("torque_limits")
        return None if lim is None else np.array([np.inf if v is None else v for v in lim])

    @property
    def applied_torques(self) -> np.ndarray:
        """What the engine applied: the commanded ``torques`` saturated at the limits."""
        lim = self.torque_limits
        return self.torques.copy() if lim is None else np.clip(self.torques, -lim, lim)

    def take(self, index) -> Trajectory:
        """The trajectory at the ticks ``index`` (an index array or a slice): every per-tick
        array, ``saturated`` and the extras alike; events and meta are kept whole."""
        from dataclasses import replace

        arrays = {k: getattr(self, k)[index] for k in _ARRAYS}
        return replace(self, **arrays, extras={k: v[index] for k, v in self.extras.items()})

    def saturation(self) -> dict[str, Any]:
        """How often the actuators saturated: ``ticks`` with any joint saturated, per joint
        (canonical names) the ticks it was, and the largest |commanded| / limit."""
        from .robot import JOINT_NAMES

        sat = self.saturated
        lim = self.torque_limits
        ratio = (
            float(np.max(np.abs(self.torques) / lim))
            if lim is not None and len(self) and np.all(lim > 0)
            else None
        )
        per = sat.sum(axis=0)
        return {
            "ticks": int(sat.any(axis=1).sum()),
            "per_joint": {JOINT_NAMES[j]: int(per[j]) for j in np.flatnonzero(per)},
            "max_torque_over_limit": ratio,
        }

    def state(self, i: int) -> RobotState:
        return RobotState.from_vector(self.states[i])

    def stance_side(self, i: int) -> str:
        return SIDES[int(self.stance[i])]

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        # a device or directory given as the path (`--out /dev/full`) is refused, not turned
        # into a file beside it by the suffix rule
        for q in (p, p.with_suffix(p.suffix + ".npz") if p.suffix != ".npz" else p):
            if q.exists() and not q.is_file():
                raise InvalidInput(f"cannot write the trajectory to {q}: not a regular file")
        if p.suffix != ".npz":
            p = p.with_suffix(p.suffix + ".npz") if p.suffix else p.with_suffix(".npz")
        p.parent.mkdir(parents=True, exist_ok=True)
        _remove_stale_temporaries(p)
        # written to a temporary file beside it, then renamed: a kill mid-write leaves either
        # no file or the previous one, never a truncated archive
        tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "wb") as f:
                np.savez_compressed(
                    f,
                    **{k: getattr(self, k) for k in _ARRAYS},
                    events=np.array(json.dumps(self.events, default=_jsonable)),
                    meta=np.array(json.dumps(self.meta, default=_jsonable)),
                    **{f"x_{k}": v for k, v in self.extras.items()},
                )
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, p)
        finally:
            if tmp.exists():
                tmp.unlink()
        return p

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        from .files import check_regular_file

        try:
            check_regular_file(path, "trajectory file")
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in _ARRAYS if k != "saturated"}
                arrays["saturated"] = z["saturated"] if "saturated" in z.files else None
                events = json.loads(str(z["events"]))
                meta = json.loads(str(z["meta"]))
                extras = {k[2:]: z[k] for k in z.files if k.startswith("x_")}
        except FileNotFoundError:
            raise InvalidInput(f"trajectory file not found: {path}") from None
        except (KeyError, ValueError, OSError) as e:
            raise InvalidInput(f"not a stridelab trajectory file: {path}: {e}") from None
        return cls(**arrays, events=events, meta=meta, extras=extras)


def _remove_stale_temporaries(p: Path) -> None:
    """Temporary files of earlier saves to ``p`` whose process no longer runs (a kill -9
    mid-save leaves ``.NAME.PID.tmp``): removed."""
    for tmp in p.parent.glob(f".{p.name}.*.tmp"):
        pid = tmp.name[len(p.name) + 2 : -4]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            tmp.unlink(missing_ok=True)
        except OSError:  # another user's live process
            pass


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if hasattr(o, "__dataclass_fields__"):
        import dataclasses

        return dataclasses.asdict(o)
    return str(o)


class Recorder:
    """The per-tick record of a run: only what cannot be recomputed afterwards (time, state,
    torques, ground wrenches, contact flags, sole centres, stance, step, the controller's
    diagnostics) and the foot poses of the loop's one kinematics pass
    (`core.guards.FootKinematics`), into arrays preallocated for ``n`` ticks; `freeze`
    derives the ZMP, the sole corners and ``zmp_d_world``, vectorised, and makes the
    `Trajectory`."""

    def __init__(self, n: int = 0) -> None:
        self._n = 0
        self._cap = 0
        self._raw: dict[str, np.ndarray] = {}
        self._extras: dict[str, np.ndarray] = {}
        self._grow(max(int(n), 1))
        self.events: list[dict[str, Any]] = []

    _SHAPES = {
        "time": ((), float),
        "states": ((13 + 2 * N_JOINTS,), float),
        "torques": ((14,), float),
        "wrenches": ((2, 6), float),
        "in_contact": ((2,), bool),
        "origins": ((2, 3), float),
        "foot_poses_t": ((2, 4, 4), float),
        "stance": ((), np.int8),
        "step_index": ((), np.int32),
        "saturated": ((N_JOINTS,), bool),
    }

    def _grow(self, cap: int) -> None:
        n = self._n
        for k, (shape, dtype) in self._SHAPES.items():
            a = np.empty((cap, *shape), dtype)
            if k in self._raw:
                a[:n] = self._raw[k][:n]
            self._raw[k] = a
        for k, col in self._extras.items():
            self._extras[k] = a = np.full((cap, *col.shape[1:]), np.nan)
            a[:n] = col[:n]
        self._cap = cap
        r = self._raw
        # the rows `add` writes, bound once
        self._time, self._states, self._torques = r["time"], r["states"], r["torques"]
        self._wrenches, self._in_contact, self._origins = (
            r["wrenches"],
            r["in_contact"],
            r["origins"],
        )
        self._poses = r["foot_poses_t"]
        self._stance, self._step, self._saturated = r["stance"], r["step_index"], r["saturated"]

    def add(
        self,
        t: float,
        state_vector: np.ndarray,
        torques,
        contacts,
        stance: int,
        step: int,
        extras: dict[str, Any] | None = None,
        feet=None,
    ) -> None:
        """One tick: ``contacts`` is the plant's `FootContacts` (right, left); ``feet`` the
        `core.guards.FootKinematics` updated on this tick's state (the sole corners are
        zeros without it); ``extras`` a dict of arrays (a key missing on a tick: NaN there)."""
        n = self._n
        if n == self._cap:
            self._grow(2 * self._cap)
        self._time[n] = t
        self._states[n] = state_vector
        self._torques[n] = torques
        right, left = contacts["right"], contacts["left"]
        w, o = self._wrenches[n], self._origins[n]
        w[0] = right.wrench
        w[1] = left.wrench
        o[0] = right.origin
        o[1] = left.origin
        self._in_contact[n] = right.in_contact, left.in_contact
        self._poses[n] = 0.0 if feet is None else feet.poses_t
        self._stance[n] = stance
        self._step[n] = step
        self._saturated[n] = False
        self._n = n + 1
        if extras:
            for k, v in extras.items():
                col = self._extras.get(k)
                if col is None:
                    col = self._extras[k] = np.full((self._cap, *np.shape(v)), np.nan)
                col[n] = v

    def __len__(self) -> int:
        return self._n

    def mark_saturated(self, saturated: np.ndarray) -> None:
        """The plant's `saturated` after the step of the last recorded tick."""
        self._saturated[self._n - 1] = saturated

    def freeze(
        self, meta: dict[str, Any], corners_in_foot: Any = None, sole_center: Any = None
    ) -> Trajectory:
        """The `Trajectory`; ``corners_in_foot`` (4, 3), P1..P4 in the foot frame
        (`RobotParams.sole_corners_in_foot`), gives the sole corners from the recorded foot
        poses (zeros without it). A `FloatingModel` of the robot (the argument before the
        foot poses were recorded) is accepted too: its robot's corners are used.

        ``sole_center`` (3, `RobotParams.sole_center_in_foot`; default: the corners' mean)
        places the stance sole frame for the one derived diagnostic: a controller's
        ``zmp_d`` (the desired ZMP in the stance-sole frame, the convention of
        `controllers.reference.zmp_world`) gets ``zmp_d_world`` on the recorded stance
        sole (`stance_sole_points`) unless the controller recorded one itself."""
        if hasattr(corners_in_foot, "robot"):
            if sole_center is None:
                sole_center = corners_in_foot.robot.sole_center_in_foot()
            corners_in_foot = corners_in_foot.robot.sole_corners_in_foot()
        n = self._n
        a = {k: v[:n].copy() for k, v in self._raw.items()}
        origins = a.pop("origins")
        poses_t = a.pop("foot_poses_t")
        a["zmp"] = zmp_of_ticks(a["wrenches"], origins, a["in_contact"], a["stance"])
        a["sole_corners"] = (
            sole_corners_of_poses(poses_t, corners_in_foot)
            if corners_in_foot is not None
            else np.zeros((n, 2, 4, 3))
        )
        extras = {k: col[:n].copy() for k, col in self._extras.items()}
        zd = extras.get("zmp_d")
        if zd is not None and zd.shape[1:] == (2,) and "zmp_d_world" not in extras:
            if corners_in_foot is not None:
                c = (
                    np.asarray(corners_in_foot, float).mean(axis=0)
                    if sole_center is None
                    else np.asarray(sole_center, float)
                )
                extras["zmp_d_world"] = stance_sole_points(poses_t, a["stance"], zd, c)
        return Trajectory(**a, events=list(self.events), meta=meta, extras=extras)


def zmp_of_ticks(
    wrenches: np.ndarray,
    origins: np.ndarray,
    in_contact: np.ndarray,
    stance: np.ndarray,
    min_fz: float = 1e-6,
) -> np.ndarray:
    """ZMP (N, 3) of the total ground wrench on the stance sole plane per tick, NaN where no
    foot is in contact or the normal force is not above ``min_fz``: per tick the numbers of
    `core.contact_geometry.combined_wrench` about the stance sole centre and `zmp_from_wrench`,
    for all ticks at once (the same operations, element for element)."""
    n = len(wrenches)
    p = origins[np.arange(n), stance.astype(np.intp)] if n else np.zeros((0, 3))
    total = np.zeros((n, 6))
    for i in range(2):
        w = wrenches[:, i].copy()
        w[:, 3:] = w[:, 3:] + np.cross(origins[:, i] - p, w[:, :3])
        total += w
    zmp = np.full((n, 3), np.nan)
    ok = in_contact.any(axis=1) & (total[:, 2] > min_fz)
    f, m, o = total[ok, 2], total[ok, 3:], p[ok]
    zmp[ok, 0] = o[:, 0] - m[:, 1] / f
    zmp[ok, 1] = o[:, 1] + m[:, 0] / f
    zmp[ok, 2] = o[:, 2]
    return zmp


def sole_corners_of_poses(poses_t: np.ndarray, corners_in_foot: np.ndarray) -> np.ndarray:
    """World P1..P4 of each sole (N, 2, 4, 3) from the transposed foot placements (N, 2, 4, 4)
    (`core.guards.FootKinematics.poses_t`) and the corners in the foot frame (4, 3): for all
    ticks at once the numbers of ``(R @ corners.T).T + p`` per tick, element for element
    (each product is the same BLAS call on the same layout)."""
    rotations = np.swapaxes(poses_t[..., :3, :3], -1, -2)
    prod = np.matmul(rotations, np.asarray(corners_in_foot, float).T)
    return np.swapaxes(prod, -1, -2) + poses_t[:, :, None, 3, :3]


def stance_sole_points(
    poses_t: np.ndarray, stance: np.ndarray, points: np.ndarray, sole_center: np.ndarray
) -> np.ndarray:
    """World points (N, 3) of per-tick points (N, 2) given in the stance-sole frame (x
    forward, y left for right stance; the mirror image's, y right, for left stance: the
    paper's coordinates, `controllers.reference.zmp_world`), from the transposed foot
    placements (N, 2, 4, 4, `core.guards.FootKinematics.poses_t`), the stance index per tick
    (0 right, 1 left) and the sole centre in the foot frame (3): R (c + (x, ±y, 0)) + p of
    the stance foot, for all ticks at once. A tick recorded without placements (zeros,
    `Recorder.add` without ``feet``) is NaN."""
    n = len(points)
    pose = poses_t[np.arange(n), stance.astype(np.intp)]
    local = np.empty((n, 3))
    local[:, 0] = points[:, 0]
    local[:, 1] = np.where(stance == 0, points[:, 1], -points[:, 1])
    local[:, 2] = 0.0
    local += sole_center
    out = np.matmul(local[:, None, :], pose[:, :3, :3])[:, 0, :] + pose[:, 3, :3]
    out[pose[:, 3, 3] != 1.0] = np.nan
    return out
