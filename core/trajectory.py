"""`Trajectory`: what a run recorded, saved to and loaded from one ``.npz`` file."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InvalidInput
from .robot import SIDES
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
)


@dataclass
class Trajectory:
    """Per-tick records of a run (N ticks).

    time (N,) s; states (N, 40) `RobotState.as_vector`; torques (N, 14) applied after the
    state was read; wrenches (N, 2, 6) ground wrench [F, M] at each sole centre, world,
    [right, left]; in_contact (N, 2) bool; zmp (N, 3) ZMP of the total ground wrench on the
    stance sole plane (NaN when unloaded); sole_corners (N, 2, 4, 3) world P1..P4 of each sole;
    stance (N,) 0 right / 1 left; step_index (N,); events: list of dicts (touchdowns, end);
    meta: run description (backend, controller, settings, robot parameters, outcome).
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
    events: list[dict[str, Any]] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)
    #: per-tick controller diagnostics (`Controller.diagnostics`), name -> (N, ...) array
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.time)

    def state(self, i: int) -> RobotState:
        return RobotState.from_vector(self.states[i])

    def stance_side(self, i: int) -> str:
        return SIDES[int(self.stance[i])]

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_suffix(p.suffix + ".npz") if p.suffix else p.with_suffix(".npz")
        p.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            p,
            **{k: getattr(self, k) for k in _ARRAYS},
            events=np.array(json.dumps(self.events, default=_jsonable)),
            meta=np.array(json.dumps(self.meta, default=_jsonable)),
            **{f"x_{k}": v for k, v in self.extras.items()},
        )
        return p

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in _ARRAYS}
                events = json.loads(str(z["events"]))
                meta = json.loads(str(z["meta"]))
                extras = {k[2:]: z[k] for k in z.files if k.startswith("x_")}
        except FileNotFoundError:
            raise InvalidInput(f"trajectory file not found: {path}") from None
        except (KeyError, ValueError, OSError) as e:
            raise InvalidInput(f"not a stridelab trajectory file: {path}: {e}") from None
        return cls(**arrays, events=events, meta=meta, extras=extras)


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
    """Appends ticks into growing lists, then freezes them into a `Trajectory`."""

    def __init__(self) -> None:
        self._rows: dict[str, list] = {k: [] for k in _ARRAYS}
        self._extras: dict[str, list] = {}
        self.events: list[dict[str, Any]] = []

    def add(self, extras: dict[str, Any] | None = None, **row: Any) -> None:
        for k in _ARRAYS:
            self._rows[k].append(row[k])
        n = len(self._rows["time"]) - 1
        for k, v in (extras or {}).items():
            col = self._extras.setdefault(k, [])
            if len(col) < n:  # a key that appeared late: pad earlier ticks with NaN
                col.extend([np.full(np.shape(v), np.nan)] * (n - len(col)))
            col.append(np.asarray(v, float))

    def __len__(self) -> int:
        return len(self._rows["time"])

    def freeze(self, meta: dict[str, Any]) -> Trajectory:
        shapes = {
            "time": (0,),
            "states": (0, 40),
            "torques": (0, 14),
            "wrenches": (0, 2, 6),
            "in_contact": (0, 2),
            "zmp": (0, 3),
            "sole_corners": (0, 2, 4, 3),
            "stance": (0,),
            "step_index": (0,),
        }
        arrays = {
            k: (np.array(v) if v else np.zeros(shapes[k])) for k, v in self._rows.items()
        }
        arrays["in_contact"] = arrays["in_contact"].astype(bool)
        arrays["stance"] = arrays["stance"].astype(np.int8)
        arrays["step_index"] = arrays["step_index"].astype(np.int32)
        n = len(self._rows["time"])
        extras = {}
        for k, col in self._extras.items():
            if len(col) < n:
                col = col + [np.full(np.shape(col[0]), np.nan)] * (n - len(col))
            extras[k] = np.array(col)
        return Trajectory(**arrays, events=list(self.events), meta=meta, extras=extras)
