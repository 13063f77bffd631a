"""One run, described once: `RunSpec` says everything that decides a walking run, and
`run(spec)` is the one way to run it — ``stridelab walk`` (options or ``--spec FILE``),
`m1-search`'s candidates and the tests build a spec and call `run`.

A spec is plain data (JSON and TOML round trip exactly), so every result file can record what
produced it (`Trajectory.meta["spec"]`, ``walk --json``'s ``"spec"``) and ``walk --spec`` can
run it again. What it holds:

* the engine: ``backend``, its ``options``, ``dt`` and initial ``sink`` (None: the backend's
  walk defaults, `analysis.walking.walk_settings`), the ``ground`` ("rigid", "soft", or a
  registered ground) with ``ground_params`` (e.g. stiffness, damping) and ``friction``
  (None: `PlantSettings`' 0.7);
* the controller: ``controller`` and its declared ``params`` (`Controller.default_params`;
  for wang2012, ``m1`` is "default", None or 10 numbers);
* the start: the ``gait`` file (None: the shipped one) and a ``perturb`` of the paper
  coordinates (`analysis.walking.PERTURB_KEYS`), or ``"paper"`` for §6.2's;
* how long: ``steps`` (touchdowns) and/or ``duration`` (s; None with steps: the walk's own
  bound of 1.6 gait steps each);
* the robot that is not its model: ``robot`` is the plant's parameters and ``model`` the
  controller's (`RobotParams.to_dict()`; None: the default robot, and the plant's for the
  model), and ``pushes``: external wrenches on named links over time windows
  (`core.plant.Push`; the ``external_wrench`` capability).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.errors import InvalidInput, StridelabError, reject_unknown_fields
from ..core.files import read_small_file
from ..core.plant import Push

#: the §6.2 perturbation, as ``perturb="paper"`` spells it
PAPER_PERTURBATION = {"q2": 0.01, "dq2": 0.01, "dtheta": 0.01}


def _finite(name: str, v, lo: float | None = None, strict: bool = False) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise InvalidInput(f"{name} must be a number, got {v!r}") from None
    if not math.isfinite(f):
        raise InvalidInput(f"{name} must be finite, got {v!r}")
    if lo is not None and (f <= lo if strict else f < lo):
        raise InvalidInput(f"{name} must be {'>' if strict else '>='} {lo:g}, got {v!r}")
    return f


@dataclass(frozen=True)
class RunSpec:
    """Everything that decides one walking run (module docstring); validated on creation."""

    backend: str = "pinocchio"
    controller: str = "wang2012"
    params: dict[str, Any] = field(default_factory=dict)
    steps: int | None = 20
    duration: float | None = None
    perturb: dict[str, float] | str = field(default_factory=dict)
    gait: str | None = None
    ground: str = "rigid"
    ground_params: dict[str, float] = field(default_factory=dict)
    friction: float | None = None
    dt: float | None = None
    sink: float | None = None
    options: dict[str, Any] = field(default_factory=dict)
    robot: dict[str, Any] | None = None
    model: dict[str, Any] | None = None
    pushes: tuple[Push, ...] = ()

    def __post_init__(self) -> None:
        from ..core.registry import host
        from .walking import parse_perturbation

        h = host()
        h.backend(self.backend)  # unknown names: UnknownName with the valid list
        h.controller(self.controller)
        h.ground(self.ground)
        if self.steps is None and self.duration is None:
            raise InvalidInput("a run needs steps or a duration")
        if self.steps is not None and (
            isinstance(self.steps, bool) or int(self.steps) < 1 or int(self.steps) != self.steps
        ):
            raise InvalidInput(f"steps must be an integer >= 1, got {self.steps!r}")
        if self.duration is not None:
            d = _finite("duration", self.duration, 0.0, strict=True)
            if d > 3600.0:
                raise InvalidInput(f"duration must be at most 3600 s, got {self.duration!r}")
        for k in ("dt", "friction", "sink"):
            v = getattr(self, k)
            if v is not None:
                _finite(k, v, 0.0, strict=(k == "dt"))
        for k, v in self.ground_params.items():
            _finite(f"ground parameter {k}", v)
        h.ground(self.ground)(**self.ground_params)  # the ground's own checks and names
        p = self.perturb
        if isinstance(p, str):
            p = parse_perturbation(p)
        for k, v in p.items():
            parse_perturbation(f"{k}={_finite(f'perturbation {k}', v)}")  # the key's check
        object.__setattr__(self, "perturb", dict(p))
        from ..core.robot import LINK_NAMES

        pushes = []
        for q in self.pushes:
            if isinstance(q, dict):
                reject_unknown_fields(Push, q, "push field")
                for k in ("body", "start", "duration"):
                    if k not in q:
                        raise InvalidInput(
                            f"a push needs {k} (fields: body, force, torque, start, duration)"
                        )
                q = dict(q)
                for k in ("force", "torque"):
                    v = q.get(k, (0.0, 0.0, 0.0))
                    if not isinstance(v, list | tuple) or len(v) != 3:
                        raise InvalidInput(f"push {k} needs 3 numbers, got {v!r}")
                    q[k] = tuple(_finite(f"push {k}", x) for x in v)
                q = Push(**q)
            if q.body not in LINK_NAMES:
                raise InvalidInput(
                    f"unknown body {q.body!r} for a push; valid: {', '.join(LINK_NAMES)}"
                )
            _finite("push start", q.start, 0.0)
            _finite("push duration", q.duration, 0.0, strict=True)
            pushes.append(q)
        object.__setattr__(self, "pushes", tuple(pushes))
        for name in ("robot", "model"):
            d = getattr(self, name)
            if d is not None:
                from ..core.robot import RobotParams

                RobotParams.from_dict(d)  # validated (and rejected) as a parameter file is

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["pushes"] = [dataclasses.asdict(q) for q in self.pushes]
        for q in d["pushes"]:
            q["force"], q["torque"] = list(q["force"]), list(q["torque"])
        return json.loads(json.dumps(d, default=_jsonable))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunSpec:
        if not isinstance(d, dict):
            raise InvalidInput(f"a run spec is a table of fields, got {type(d).__name__}")
        reject_unknown_fields(cls, d, "run-spec field")
        d = dict(d)
        d["pushes"] = tuple(d.get("pushes", ()))
        return cls(**d)

    def save(self, path: str | Path) -> Path:
        """Write the spec as TOML (``.toml``) or JSON (anything else)."""
        p = Path(path)
        d = self.to_dict()
        if p.suffix == ".toml":
            import tomli_w

            p.write_text(tomli_w.dumps(_toml_ready(d)))
        else:
            p.write_text(json.dumps(d, indent=1) + "\n")
        return p

    @classmethod
    def load(cls, path: str | Path) -> RunSpec:
        p = Path(path)
        try:
            text = read_small_file(p, "run spec")
        except OSError as e:
            raise InvalidInput(f"cannot read run spec {str(p)!r}: {e.strerror}") from None
        try:
            if p.suffix == ".toml":
                import tomllib

                d = _from_toml(tomllib.loads(text))
            else:
                d = json.loads(text)
        except ValueError as e:
            raise InvalidInput(
                f"run spec {str(p)!r} is not valid {'TOML' if p.suffix == '.toml' else 'JSON'}: {e}"
            ) from None
        return cls.from_dict(d)

    def replace(self, **kw: Any) -> RunSpec:
        return dataclasses.replace(self, **kw)


def _jsonable(o):
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"run spec holds a {type(o).__name__}, which is not plain data: {o!r}")


#: TOML has no null: a None field is left out, and read back as its default
def _toml_ready(d: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if v is None:
            continue
        if isinstance(v, dict):
            v = _toml_ready(v)
        out[k] = v
    return out


def _from_toml(d: dict[str, Any]) -> dict[str, Any]:
    # a controller parameter explicitly None cannot be written in TOML; "none" stands for it
    params = d.get("params")
    if isinstance(params, dict):
        d["params"] = {k: (None if v == "none" else v) for k, v in params.items()}
    return d


def run(spec: RunSpec, progress=None, gait=None):
    """Run ``spec``: the `analysis.walking.WalkResult` (its trajectory's ``meta["spec"]`` is
    the spec). ``gait``: the `ReferenceGait` already loaded from ``spec.gait`` (a study that
    runs many specs on one gait loads it once); by default it is loaded here."""
    from ..controllers.reference_gait import ReferenceGait
    from ..core.registry import make_ground
    from ..core.robot import RobotParams
    from .walking import walk

    robot = RobotParams.from_dict(spec.robot) if spec.robot is not None else RobotParams()
    model = RobotParams.from_dict(spec.model) if spec.model is not None else None
    try:
        ground = make_ground(spec.ground, **spec.ground_params)
    except StridelabError as e:
        raise InvalidInput(str(e)) from None
    if gait is None:
        gait = ReferenceGait.load(spec.gait) if spec.gait else None
    params = dict(spec.params)
    m1 = params.pop("m1", "default")
    return walk(
        spec.backend,
        spec.controller,
        spec.steps,
        ground=ground,
        m1=m1,
        perturb=spec.perturb or None,
        dt=spec.dt,
        robot=robot,
        gait=gait,
        options=dict(spec.options),
        controller_params=params,
        progress=progress,
        sink=spec.sink,
        model=model,
        friction=spec.friction,
        pushes=spec.pushes,
        duration=spec.duration,
        meta={"spec": spec.to_dict()},
    )
