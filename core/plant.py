"""The engine-neutral `Plant` interface, its settings and the foot-contact report."""

from __future__ import annotations

import abc
import dataclasses
import functools
import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .errors import CapabilityMissing, InvalidInput, InvalidParameter, SimulationFailed
from .robot import N_JOINTS, SIDES, RobotParams, Side
from .state import RobotState

#: Capability names a backend may declare (`Plant.capabilities`).
CAPABILITIES: frozenset[str] = frozenset(
    {
        "rigid_contact",  # unilateral rigid contact with friction
        "soft_contact",  # a compliant ground model (settings.ground == "soft")
        "snapshot",  # snapshot()/restore() reproduce a run bit for bit
        "contact_points",  # foot_contacts() lists per-point forces
        "forward_dynamics",  # mass_matrix()/bias_forces() of the engine's own model
        "body_contacts",  # body_contacts() reports non-sole links touching the ground
        "kinematics",  # foot_poses() from the engine's own kinematics
        "external_wrench",  # push(): a wrench on a named link over a time window
    }
)


@dataclass(frozen=True)
class Push:
    """An external wrench on link ``body``: ``force`` (N) through the link's centre of mass
    and ``torque`` (N m), both in world axes, over ``start <= t < start + duration`` (s of
    plant time; a tick acts if it starts inside the window)."""

    body: str
    force: tuple[float, float, float]
    torque: tuple[float, float, float]
    start: float
    duration: float

    def active(self, t: float) -> bool:
        return self.start - 1e-12 <= t < self.start + self.duration - 1e-12


@dataclass(frozen=True)
class GroundModel:
    """The ground a plant simulates. ``kind`` is ``"rigid"`` or ``"soft"``.

    Soft-ground defaults: 8 sole corners carry the robot's 273 N when it stands, 34 N each;
    ``stiffness = 3.4e4 N/m`` per contact point makes the standing robot sink about 1 mm,
    the order of a rubber sole on a gym mat. ``damping = 300 N s/m`` per point gives a
    damping ratio of about 0.5 for the robot's mass on the 8 springs
    (c / (2 sqrt(8 k m)) with m = 27.8 kg), so the bounce dies within a few oscillations.
    """

    kind: str = "rigid"
    stiffness: float = 3.4e4
    damping: float = 300.0

    def __post_init__(self) -> None:
        if self.kind not in ("rigid", "soft"):
            raise InvalidInput(f"unknown ground {self.kind!r}; valid: rigid, soft")
        if not self.stiffness > 0:
            raise InvalidParameter("ground.stiffness", self.stiffness, "must be positive (N/m)")
        if not self.damping >= 0:
            raise InvalidParameter("ground.damping", self.damping, "must be >= 0 (N s/m)")


@dataclass(frozen=True)
class PlantSettings:
    """Settings every backend understands, with the same names and defaults.

    ``friction = 0.7``: Coulomb coefficient of a rubber sole on a hard floor (measured values
    for rubber on concrete or wood lie between 0.6 and 0.8); the paper does not give one.
    ``solver_iterations`` is the iteration cap of iterative contact solvers (Bullet's
    sequential impulses, DART's PGS); pivoting solvers ignore it.

    ``torque_limit`` is what `Plant.step` applies at most per joint (N m, |τ_j| ≤ limit_j):
    ``"robot"`` (default) the robot's actuator effort limits (`RobotParams.limits.effort`, the
    URDF's ``effort``), ``"none"`` no limit, a positive number for every joint, or 14
    positive numbers in canonical joint order. A commanded torque beyond it is saturated to
    it, and `Plant.applied_torques`/`Plant.saturated` say so after every step.
    """

    dt: float = 1e-3
    friction: float = 0.7
    restitution: float = 0.0
    ground: GroundModel = field(default_factory=GroundModel)
    solver_iterations: int = 100
    gravity: float = 9.81
    torque_limit: str | float | tuple[float, ...] = "robot"

    def __post_init__(self) -> None:
        if not (self.dt > 0 and self.dt <= 0.05):
            raise InvalidParameter("dt", self.dt, "time step must be in (0, 0.05] s")
        if not self.friction >= 0:
            raise InvalidParameter("friction", self.friction, "must be >= 0")
        if not 0 <= self.restitution <= 1:
            raise InvalidParameter("restitution", self.restitution, "must be in [0, 1]")
        if self.solver_iterations < 1:
            raise InvalidParameter("solver_iterations", self.solver_iterations, "must be >= 1")
        if isinstance(self.ground, str):
            object.__setattr__(self, "ground", GroundModel(self.ground))
        object.__setattr__(self, "torque_limit", _check_torque_limit(self.torque_limit))

    def replace(self, **kw: Any) -> PlantSettings:
        return dataclasses.replace(self, **kw)


TORQUE_LIMIT_CHOICES = ("robot", "none")


def _check_torque_limit(value: Any) -> str | float | tuple[float, ...]:
    """`PlantSettings.torque_limit` in its stored form: "robot", "none", a float, or a tuple
    of 14 floats; anything else is a one-line `InvalidParameter` naming the valid forms."""
    valid = (
        'valid: "robot" (the robot\'s effort limits), "none", a positive number (N m) '
        f"or {N_JOINTS} positive numbers in canonical joint order"
    )
    if isinstance(value, str):
        if value in TORQUE_LIMIT_CHOICES:
            return value
        raise InvalidParameter("torque_limit", value, valid)
    if isinstance(value, bool):
        raise InvalidParameter("torque_limit", value, valid)
    if isinstance(value, int | float | np.integer | np.floating):
        if np.isfinite(value) and value > 0:
            return float(value)
        raise InvalidParameter("torque_limit", value, valid)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidParameter("torque_limit", value, valid) from None
    if arr.shape != (N_JOINTS,) or not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
        raise InvalidParameter("torque_limit", value, valid)
    return tuple(float(x) for x in arr)


def resolve_torque_limit(
    setting: str | float | tuple[float, ...], robot: RobotParams
) -> np.ndarray:
    """Per-joint limit (14, N m; inf where there is none) of a `PlantSettings.torque_limit`."""
    setting = _check_torque_limit(setting)
    if setting == "robot":
        out = np.full(N_JOINTS, float(robot.limits.effort))
    elif setting == "none":
        out = np.full(N_JOINTS, np.inf)
    elif isinstance(setting, float):
        out = np.full(N_JOINTS, setting)
    else:
        out = np.array(setting, float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class ContactPoint:
    """One contact point on a foot: world position, unit ground normal, and the force the
    ground exerts on the foot there (world), split into normal and friction parts."""

    position: np.ndarray
    normal: np.ndarray
    force: np.ndarray

    @property
    def normal_force(self) -> float:
        return float(self.force @ self.normal)

    @property
    def friction_force(self) -> np.ndarray:
        return self.force - self.normal_force * self.normal


_NO_POINTS = np.zeros((0, 3))
_NO_POINTS.setflags(write=False)
_FLOAT = np.dtype(float)


def _point_array(a: Any) -> np.ndarray:
    """``a`` as a read-only float k x 3 array (no copy when it already is a float ndarray of
    that shape): one of `FootContact`'s point arrays."""
    if not (type(a) is np.ndarray and a.dtype is _FLOAT and a.ndim == 2 and a.shape[1] == 3):
        a = np.asarray(a, float)
        if a.size == 0:
            a = a.reshape(0, 3)
        if a.ndim != 2 or a.shape[1] != 3:
            raise ValueError(f"FootContact point arrays are k x 3, got shape {a.shape}")
    a.setflags(write=False)
    return a


class FootContact:
    """What a robot's foot sensors would give: contact flag and the net ground wrench
    [force, moment] on the foot at the sole centre ``origin``, world frame.

    The per-point report (capability ``contact_points``) is held as arrays, how the engines
    produce it: ``positions``, ``normals`` and ``forces`` (k x 3, world; k = `n_points`).
    `points` builds one `ContactPoint` per row the first time it is read (the walking loop
    only counts the points, so it never builds them). A contact constructed from ``points``
    gives the arrays from them on first reading instead. Immutable: no attribute can be set
    and the three point arrays are read-only, on every engine.

    Not a dataclass (it was a frozen one): `replace` stands for ``dataclasses.replace``,
    pickles of the dataclass still load (`__setstate__`), and there is no field-wise ``==``
    (the dataclass's compared arrays, which raised for any but the same objects): contacts
    compare, and hash, by identity."""

    __slots__ = ("side", "in_contact", "wrench", "origin", "_points", "_arrays")

    side: Side
    in_contact: bool
    wrench: np.ndarray
    origin: np.ndarray

    def __init__(
        self,
        side: Side,
        in_contact: bool,
        wrench: np.ndarray,
        origin: np.ndarray,
        points: tuple[ContactPoint, ...] = (),
        *,
        positions: np.ndarray | None = None,
        normals: np.ndarray | None = None,
        forces: np.ndarray | None = None,
    ) -> None:
        """``points`` (any iterable of `ContactPoint`) or the three arrays ``positions``,
        ``normals``, ``forces`` (float, k x 3 with the same k), not both. A float ndarray of
        that shape is taken as it is and made read-only (the contact owns it from now on);
        anything else is converted."""
        if type(points) is not tuple:
            points = tuple(points)
        arrays = None
        if positions is not None or normals is not None or forces is not None:
            if points:
                raise ValueError("FootContact takes points or arrays, not both")
            if positions is None or normals is None or forces is None:
                raise ValueError("FootContact needs all three of positions, normals and forces")
            arrays = (_point_array(positions), _point_array(normals), _point_array(forces))
            k = len(arrays[0])
            if len(arrays[1]) != k or len(arrays[2]) != k:
                raise ValueError(
                    f"FootContact point arrays differ in length: {k}, {len(arrays[1])}, "
                    f"{len(arrays[2])}"
                )
        elif not points:
            arrays = (_NO_POINTS, _NO_POINTS, _NO_POINTS)
        put = object.__setattr__
        put(self, "side", side)
        put(self, "in_contact", in_contact)
        put(self, "wrench", wrench)
        put(self, "origin", origin)
        put(self, "_points", None if arrays is not None and len(arrays[0]) else points)
        put(self, "_arrays", arrays)

    @classmethod
    def trusted(
        cls,
        side: Side,
        in_contact: bool,
        wrench: np.ndarray,
        origin: np.ndarray,
        positions: np.ndarray,
        normals: np.ndarray,
        forces: np.ndarray,
    ) -> FootContact:
        """A contact an engine built itself from its point arrays, without the checks of the
        constructor (as `RobotState.trusted`): ``positions``, ``normals`` and ``forces`` must
        already be read-only float64 k x 3 arrays of one k that nothing else writes, and
        ``wrench`` and ``origin`` arrays the engine no longer changes. Users and plugins
        build contacts with ``FootContact(...)``, which checks and converts."""
        self = object.__new__(cls)
        put = object.__setattr__
        put(self, "side", side)
        put(self, "in_contact", in_contact)
        put(self, "wrench", wrench)
        put(self, "origin", origin)
        put(self, "_points", None if len(positions) else ())
        put(self, "_arrays", (positions, normals, forces))
        return self

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"FootContact is immutable (cannot set {name!r})")

    def __reduce__(self):
        p, n, f = self._point_arrays()
        kw = {"positions": p, "normals": n, "forces": f}
        return (
            functools.partial(FootContact, **kw),
            (self.side, self.in_contact, self.wrench, self.origin),
        )

    def __setstate__(self, state: Any) -> None:
        """Load a pickle of the frozen dataclass FootContact was: its state is the field
        dict (side, in_contact, wrench, origin, points), or (None, that dict) for slots."""
        if isinstance(state, tuple):
            fields: dict[str, Any] = {}
            for part in state:
                fields.update(part or {})
            state = fields
        FootContact.__init__(self, **state)

    def replace(self, **changes: Any) -> FootContact:
        """A copy with ``changes`` (what ``dataclasses.replace`` gave): any of ``side``,
        ``in_contact``, ``wrench``, ``origin``, and ``points`` or any of ``positions``,
        ``normals``, ``forces`` (the ones not given are this contact's; the wrench is not
        recomputed)."""
        kw = {
            k: changes.pop(k, getattr(self, k)) for k in ("side", "in_contact", "wrench", "origin")
        }
        arrays = {k: changes.pop(k) for k in ("positions", "normals", "forces") if k in changes}
        if "points" in changes:
            if arrays:
                raise ValueError("FootContact takes points or arrays, not both")
            return FootContact(**kw, points=changes.pop("points"), **changes)
        if arrays or self._arrays is not None:
            p, n, f = self._point_arrays()
            arrays = {"positions": p, "normals": n, "forces": f, **arrays}
            return FootContact(**kw, **arrays, **changes)
        return FootContact(**kw, points=self._points, **changes)

    def __repr__(self) -> str:
        return (
            f"FootContact(side={self.side!r}, in_contact={self.in_contact}, "
            f"wrench={np.array2string(self.wrench, precision=4)}, "
            f"origin={np.array2string(self.origin, precision=4)}, n_points={self.n_points})"
        )

    def _point_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = self._arrays
        if a is None:
            pts = self._points
            a = tuple(
                _point_array([getattr(q, k) for q in pts]) for k in ("position", "normal", "force")
            )
            object.__setattr__(self, "_arrays", a)
        return a

    @property
    def points(self) -> tuple[ContactPoint, ...]:
        """One `ContactPoint` per contact point (built from the arrays on first reading)."""
        pts = self._points
        if pts is None:
            P, N, F = self._arrays
            pts = tuple(ContactPoint(P[i], N[i], F[i]) for i in range(len(P)))
            object.__setattr__(self, "_points", pts)
        return pts

    @property
    def n_points(self) -> int:
        """How many contact points the engine reported on this foot."""
        return len(self._arrays[0]) if self._arrays is not None else len(self._points)

    @property
    def positions(self) -> np.ndarray:
        """Contact point positions (k x 3, world)."""
        return self._point_arrays()[0]

    @property
    def normals(self) -> np.ndarray:
        """Unit ground normals at the points (k x 3, world)."""
        return self._point_arrays()[1]

    @property
    def forces(self) -> np.ndarray:
        """Forces of the ground on the foot at the points (k x 3, world, N)."""
        return self._point_arrays()[2]

    @property
    def force(self) -> np.ndarray:
        return self.wrench[:3]

    @property
    def moment(self) -> np.ndarray:
        return self.wrench[3:]

    @staticmethod
    def from_points(
        side: Side, origin: np.ndarray, points: tuple[ContactPoint, ...]
    ) -> FootContact:
        """Sum per-point forces into the wrench at ``origin`` (``points``: any iterable)."""
        o = np.asarray(origin, float)
        points = tuple(points)
        w = np.zeros(6)
        if points:
            r = np.array([p.position for p in points]) - o
            f = np.array([p.force for p in points])
            w[:3] = f.sum(axis=0)
            # Σ r × f written out: np.cross costs tens of µs per call on 3-vectors
            w[3] = float((r[:, 1] * f[:, 2] - r[:, 2] * f[:, 1]).sum())
            w[4] = float((r[:, 2] * f[:, 0] - r[:, 0] * f[:, 2]).sum())
            w[5] = float((r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]).sum())
        return FootContact(side, len(points) > 0, w, o, tuple(points))


FootContacts = dict[Side, FootContact]


# ---------------------------------------------------------------------- options
#: the kinds of value an `OptionSpec` declares
OPTION_KINDS = ("float", "int", "bool", "choice", "any")


@dataclass(frozen=True)
class OptionSpec:
    """One engine option, declared (a row of `Plant.option_specs`): ``name``, ``kind``
    (``"float"``: a real number, ints accepted, bools not; ``"int"``; ``"bool"``;
    ``"choice"``: one of ``choices``; ``"any"``: the backend checks it itself), ``default``,
    the closed range ``low``..``high`` of a number, whether None is allowed (``nullable``) and
    a one-line ``help``. `Plant.__init__` checks every given value against its row."""

    name: str
    kind: str
    default: Any
    help: str
    low: float = -math.inf
    high: float = math.inf
    choices: tuple = ()
    nullable: bool = False

    def __post_init__(self) -> None:
        if self.kind not in OPTION_KINDS:
            raise ValueError(f"option {self.name}: kind {self.kind!r} not in {OPTION_KINDS}")

    def requirement(self) -> str:
        """What a valid value is, in words (the error message's tail)."""
        if self.kind == "choice":
            out = f"valid: {', '.join(map(str, self.choices))}"
        elif self.kind == "bool":
            out = "must be True or False"
        elif self.kind in ("float", "int"):
            what = "a number" if self.kind == "float" else "an integer"
            if self.low == -math.inf and self.high == math.inf:
                out = f"must be {what}"
            elif self.high == math.inf:
                out = f"must be {what} >= {self.low:g}"
            elif self.low == -math.inf:
                out = f"must be {what} <= {self.high:g}"
            else:
                out = f"must be {what} in [{self.low:g}, {self.high:g}]"
        else:
            out = self.help
        return f"{out} or None" if self.nullable else out

    def check(self, value: Any) -> None:
        """Raise a one-line `InvalidParameter` (``options.<name>``) unless ``value`` fits."""
        if value is None and self.nullable or self.kind == "any":
            return
        ok = False
        if self.kind == "choice":
            ok = isinstance(value, str | int | float | bool) and value in self.choices
        elif self.kind == "bool":
            ok = isinstance(value, bool | np.bool_)
        elif self.kind == "int":
            ok = (
                isinstance(value, int | np.integer)
                and not isinstance(value, bool)
                and self.low <= value <= self.high
            )
        elif self.kind == "float":
            ok = (
                isinstance(value, int | float | np.integer | np.floating)
                and not isinstance(value, bool)
                and math.isfinite(value)
                and self.low <= value <= self.high
            )
        if not ok:
            raise InvalidParameter(f"options.{self.name}", value, self.requirement())


# ---------------------------------------------------------------------- snapshots
def robot_hash(robot: RobotParams) -> str:
    """A short SHA-256 of the robot's parameters (`RobotParams.to_dict`), what a snapshot
    records of the robot it belongs to."""
    text = json.dumps(robot.to_dict(), sort_keys=True, default=float)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True, eq=False)
class Snapshot:
    """What `Plant.snapshot` returns and `Plant.restore` takes, on every backend: whose it is
    (``backend`` name, ``robot`` parameters hash, ``dt``, ``ground``) and the engine's own
    ``payload`` (opaque; `Plant._snapshot`). `restore` refuses one that is not its own."""

    backend: str
    robot: str
    dt: float
    ground: GroundModel
    payload: Any

    def __repr__(self) -> str:
        return (
            f"Snapshot(backend={self.backend!r}, robot={self.robot}, dt={self.dt:g}, "
            f"ground={self.ground.kind!r})"
        )


# ---------------------------------------------------------------------- open/closed
#: the interface members a closed plant refuses (checked by `Plant` in every subclass that
#: defines them; a backend adds its own public extras in `Plant.open_only`)
_OPEN_ONLY = (
    "reset",
    "state",
    "foot_contacts",
    "body_contacts",
    "foot_poses",
    "mass_matrix",
    "bias_forces",
)


def _open_only(fn, what: str):
    @functools.wraps(fn)
    def method(self, *args, **kwargs):
        if self._closed:
            raise SimulationFailed(f"the {self.name} plant is closed; cannot {what}")
        return fn(self, *args, **kwargs)

    method.__stridelab_open_only__ = True
    return method


def _closing(fn):
    @functools.wraps(fn)
    def close(self) -> None:
        if self._closed:
            return
        try:
            fn(self)
        finally:
            self._closed = True

    close.__stridelab_open_only__ = True
    return close


_ZERO_TORQUES = np.zeros(N_JOINTS)
_ZERO_TORQUES.setflags(write=False)
_NO_SATURATION = np.zeros(N_JOINTS, bool)
_NO_SATURATION.setflags(write=False)


class Plant(abc.ABC):
    """A simulated biped on one physics engine.

    Subclasses are constructed as ``Backend(robot, settings, **options)``; ``options`` are the
    engine's own knobs (an unknown one raises `InvalidInput` naming the valid ones).
    Torques are in canonical joint order (N m).

    Stepping is a template method: the public `step` validates the torques, saturates them at
    `torque_limits` (`PlantSettings.torque_limit`), records `applied_torques` and `saturated`,
    and hands the applied torques to the engine's `_step`, the one stepping method a backend
    writes. (A backend that overrides ``step`` and defines no ``_step`` anywhere in its
    classes, as written before the limits, has its ``step`` taken as ``_step``: it gets the
    limit too.)
    """

    #: registered name of the backend
    name: ClassVar[str] = "abstract"
    #: what the backend supports (subset of `CAPABILITIES`)
    capabilities: ClassVar[frozenset[str]] = frozenset()
    #: engine-specific options, declared: name, kind, default, range or choices, help
    #: (`OptionSpec`); `Plant.__init__` checks every given value against its row
    option_specs: ClassVar[tuple[OptionSpec, ...]] = ()
    #: engine-specific options and their defaults (derived from ``option_specs`` when the
    #: backend declares them; a backend without a table lists names and defaults here)
    default_options: ClassVar[dict[str, Any]] = {}
    #: the backend's own public methods that a closed plant refuses, besides the interface's
    open_only: ClassVar[tuple[str, ...]] = ()
    #: set by `close` (every backend's `close` is made idempotent and final by the base class)
    _closed: bool = False
    #: what walking the flat-foot laws on this engine needs, as measured by its backend:
    #: ``dt`` (s), ``sink`` (m: the soles start this deep, so that an engine that detects
    #: contact only once shapes overlap has the stance sole on the first tick) and
    #: ``options`` (engine knobs). `analysis.walking.walk` and ``stridelab walk`` use them
    #: unless told otherwise; missing keys mean dt = 1 ms, no sink, the default options.
    walk_defaults: ClassVar[dict[str, Any]] = {}

    def __init__(self, robot: RobotParams, settings: PlantSettings, **options: Any) -> None:
        self.robot = robot
        self.settings = settings
        bad = set(options) - set(self.default_options)
        if bad:
            raise InvalidInput(
                f"unknown option(s) {', '.join(sorted(bad))} for backend {self.name!r}; "
                f"valid: {', '.join(sorted(self.default_options)) or '(none)'}"
            )
        self.options = {**self.default_options, **options}
        for spec in self.option_specs:
            if spec.name in options:
                spec.check(options[spec.name])
        if settings.ground.kind == "soft" and "soft_contact" not in self.capabilities:
            raise CapabilityMissing(self.name, "soft_contact", self.capabilities)
        self._pushes: list[Push] = []
        limits = resolve_torque_limit(settings.torque_limit, robot)
        self._torque_limits = limits
        self._torque_floor = -limits  # the clip's lower bound, negated once
        #: the scalar limit when every joint has the same one (the fast path of `step`),
        #: None when the joints differ, inf when there is none
        self._uniform_limit: float | None = (
            float(limits[0]) if np.all(limits == limits[0]) else None
        )
        self._applied = _ZERO_TORQUES
        self._saturated = _NO_SATURATION

    def __init_subclass__(cls, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        if "option_specs" in cls.__dict__:
            cls.default_options = {o.name: o.default for o in cls.option_specs}
        # the open/closed check, once: every interface member the class defines refuses a
        # closed plant, and its `close` becomes idempotent and final
        for name in (*_OPEN_ONLY, *cls.__dict__.get("open_only", ())):
            member = cls.__dict__.get(name)
            if (
                isinstance(member, property)
                and member.fget is not None
                and not getattr(member.fget, "__stridelab_open_only__", False)
            ):
                setattr(
                    cls,
                    name,
                    property(
                        _open_only(member.fget, f"read {name}"),
                        member.fset,
                        member.fdel,
                        member.__doc__,
                    ),
                )
            elif callable(member) and not getattr(member, "__stridelab_open_only__", False):
                setattr(cls, name, _open_only(member, name.replace("_", " ")))
        close = cls.__dict__.get("close")
        if callable(close) and not getattr(close, "__stridelab_open_only__", False):
            cls.close = _closing(close)
        # the interface before torque limits: an engine that writes `step` itself and no
        # `_step` gets its `step` as `_step`, so that the public `step` still limits
        if "step" in cls.__dict__ and not any(
            "_step" in k.__dict__ for k in cls.__mro__ if k is not Plant
        ):
            cls._step = cls.__dict__["step"]
            cls.step = Plant.step

    # ------------------------------------------------------------------ torques
    def step(self, torques: np.ndarray) -> None:
        """Apply joint torques (14, canonical order, N m) for one time step ``dt``: each
        saturated at `torque_limits` (|τ_j| ≤ limit_j), then the engine's `_step`. After it
        `applied_torques` holds what the engine was given and `saturated` which joints were
        commanded beyond their limit."""
        if self._closed:
            raise SimulationFailed(f"the {self.name} plant is closed; cannot step")
        t = torques
        if not (type(t) is np.ndarray and t.dtype == np.float64 and t.shape == (N_JOINTS,)):
            t = check_torques(torques)
        a = np.abs(t)
        peak = float(a.max())  # NaN propagates: one reduction tells finite and within
        lim = self._uniform_limit
        if lim is not None and peak <= lim and peak != math.inf:
            applied, sat = t.copy(), _NO_SATURATION
        else:
            if not math.isfinite(peak):
                check_torques(t)  # raises: not finite
            limits = self._torque_limits
            sat = a > limits
            # np.clip's result (t finite here), without its Python-level overhead
            applied = (
                np.minimum(np.maximum(t, self._torque_floor), limits) if sat.any() else t.copy()
            )
        applied.setflags(write=False)
        sat.setflags(write=False)
        self._applied, self._saturated = applied, sat
        self._step(applied)

    @abc.abstractmethod
    def _step(self, torques: np.ndarray) -> None:
        """The engine's step: apply ``torques`` (14 finite float64, canonical order, already
        within `torque_limits`, read-only) for one time step ``dt``."""

    @property
    def torque_limits(self) -> np.ndarray:
        """Per-joint torque limit (14, N m, canonical order; inf where there is none)."""
        return self._torque_limits

    @property
    def applied_torques(self) -> np.ndarray:
        """The torques the last `step` applied (14, N m): the command saturated at
        `torque_limits`; zeros before the first step."""
        return self._applied

    @property
    def saturated(self) -> np.ndarray:
        """Per joint (14 bool), whether the last `step`'s command exceeded its limit (and was
        saturated); all False before the first step."""
        return self._saturated

    # ------------------------------------------------------------------ external wrenches
    def push(
        self,
        body: str,
        force=(0.0, 0.0, 0.0),
        torque=(0.0, 0.0, 0.0),
        start: float = 0.0,
        duration: float = 0.1,
    ) -> Push:
        """Schedule an external wrench on link ``body`` (a `core.robot.LINK_NAMES` name):
        ``force`` (N) through its centre of mass and ``torque`` (N m), world axes, from plant
        time ``start`` for ``duration`` s (needs ``external_wrench``). Pushes are kept across
        `reset` (a run scheduled before `core.simulation.simulate` resets the plant) until
        `clear_pushes`."""
        from .robot import LINK_NAMES

        self.require("external_wrench")
        if body not in LINK_NAMES:
            raise InvalidInput(f"unknown body {body!r} for a push; valid: {', '.join(LINK_NAMES)}")
        f = np.asarray(force, float).reshape(-1)
        m = np.asarray(torque, float).reshape(-1)
        if (
            f.shape != (3,)
            or m.shape != (3,)
            or not (np.all(np.isfinite(f)) and np.all(np.isfinite(m)))
        ):
            raise InvalidInput(
                f"a push needs a finite 3-vector force (N) and torque (N m), "
                f"got {force!r}, {torque!r}"
            )
        if not (np.isfinite(start) and start >= 0 and np.isfinite(duration) and duration > 0):
            raise InvalidInput(
                f"a push needs start >= 0 and duration > 0 (s), got "
                f"start={start!r}, duration={duration!r}"
            )
        p = Push(body, tuple(f.tolist()), tuple(m.tolist()), float(start), float(duration))
        self._pushes.append(p)
        return p

    def clear_pushes(self) -> None:
        self._pushes = []

    @property
    def pushes(self) -> tuple[Push, ...]:
        return tuple(self._pushes)

    def active_wrenches(self, t: float | None = None) -> dict[str, np.ndarray]:
        """Per link, the summed external wrench [force, torque] (world, at the link's CoM)
        acting on the step that starts at ``t`` (default: now). What a backend applies."""
        t = self.time if t is None else t
        out: dict[str, np.ndarray] = {}
        for p in self._pushes:
            if p.active(t):
                w = out.setdefault(p.body, np.zeros(6))
                w[:3] += p.force
                w[3:] += p.torque
        return out

    @property
    def dt(self) -> float:
        return self.settings.dt

    def require(self, capability: str) -> None:
        """Raise `CapabilityMissing` unless the backend declares ``capability``."""
        if capability not in self.capabilities:
            raise CapabilityMissing(self.name, capability, self.capabilities)

    @abc.abstractmethod
    def reset(self, state: RobotState) -> None:
        """Put the robot exactly in ``state`` (time back to zero, contact caches cleared)."""

    @abc.abstractmethod
    def state(self) -> RobotState:
        """The current floating state."""

    @abc.abstractmethod
    def foot_contacts(self) -> FootContacts:
        """Per foot, contact flag and ground wrench of the last step."""

    @property
    @abc.abstractmethod
    def time(self) -> float:
        """Simulated time since the last reset (s)."""

    def body_contacts(self) -> frozenset[str]:
        """Links other than the soles touching the ground (needs ``body_contacts``)."""
        self.require("body_contacts")
        return frozenset()

    def foot_poses(self) -> dict[Side, tuple[np.ndarray, np.ndarray]]:
        """World (position, rotation matrix) of each foot link frame (the ankle-yaw joint's
        child frame of the URDF), from the engine's own kinematics (needs ``kinematics``)."""
        self.require("kinematics")
        raise AssertionError("unreachable: a backend declaring 'kinematics' overrides this")

    @property
    def robot_hash(self) -> str:
        """`robot_hash` of this plant's robot (what its snapshots carry)."""
        h = self.__dict__.get("_robot_hash")
        if h is None:
            h = self.__dict__["_robot_hash"] = robot_hash(self.robot)
        return h

    def snapshot(self) -> Snapshot:
        """A `Snapshot` from which `restore` continues the run bit for bit (needs
        ``snapshot``): this plant's backend, robot hash, dt and ground, and the engine's
        payload (`_snapshot`)."""
        self.require("snapshot")
        if self._closed:
            raise SimulationFailed(f"the {self.name} plant is closed; cannot take a snapshot")
        return Snapshot(self.name, self.robot_hash, self.dt, self.settings.ground, self._snapshot())

    def restore(self, snapshot: Snapshot) -> None:
        """Continue from ``snapshot``; one taken on another backend, robot, dt or ground (or
        not a `Snapshot`) is refused in one line (`InvalidInput`)."""
        self.require("snapshot")
        if self._closed:
            raise SimulationFailed(f"the {self.name} plant is closed; cannot restore")
        s = snapshot
        if not isinstance(s, Snapshot):
            raise InvalidInput(
                f"restore needs a Snapshot from a {self.name} plant's "
                f"snapshot(), got {type(s).__name__}"
            )
        if s.backend != self.name:
            why = f"backend {s.backend!r}, this plant is {self.name!r}"
        elif s.robot != self.robot_hash:
            why = f"another robot (parameters hash {s.robot}, this plant's {self.robot_hash})"
        elif s.dt != self.dt:
            why = f"dt = {s.dt:g} s, this plant steps {self.dt:g} s"
        elif s.ground != self.settings.ground:
            why = f"ground {s.ground}, this plant's is {self.settings.ground}"
        else:
            self._restore(s.payload)
            return
        raise InvalidInput(f"restore: the snapshot is of {why}")

    def _snapshot(self) -> Any:
        """The engine's part of a snapshot (a backend declaring ``snapshot`` writes it)."""
        raise AssertionError("unreachable: a backend declaring 'snapshot' overrides this")

    def _restore(self, payload: Any) -> None:
        """Continue from the engine's part of a snapshot (checked to be this plant's kind)."""
        raise AssertionError("unreachable: a backend declaring 'snapshot' overrides this")

    def mass_matrix(self) -> np.ndarray:
        """Engine's joint-space inertia matrix in `RobotState.generalized_velocity` coordinates."""
        self.require("forward_dynamics")
        raise AssertionError("unreachable")

    def bias_forces(self) -> np.ndarray:
        """Engine's Coriolis + gravity vector, same coordinates as `mass_matrix`."""
        self.require("forward_dynamics")
        raise AssertionError("unreachable")

    def close(self) -> None:
        """Release the engine's resources; the plant is unusable afterwards (every interface
        member then raises `SimulationFailed`). Idempotent: a backend's own ``close`` runs
        once (the base class wraps it)."""
        self._closed = True

    def __enter__(self) -> Plant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_torques(torques: np.ndarray) -> np.ndarray:
    """Validate a torque vector (shape and finiteness), return it as float array."""
    t = np.asarray(torques, dtype=float).reshape(-1)
    if t.shape != (14,):
        raise InvalidInput(f"torques need 14 numbers (canonical joint order), got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise InvalidInput(f"torques must be finite, got {t}")
    return t


__all__ = [
    "CAPABILITIES",
    "ContactPoint",
    "FootContact",
    "FootContacts",
    "GroundModel",
    "OptionSpec",
    "Plant",
    "PlantSettings",
    "SIDES",
    "Snapshot",
    "TORQUE_LIMIT_CHOICES",
    "check_torques",
    "resolve_torque_limit",
    "robot_hash",
]
