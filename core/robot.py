"""The one robot description: parameters of the 14-joint biped, validation, TOML and URDF.

Lengths are the paper's Table 1 (Wang, Chevallereau & Rengifo 2012). Table 2 (masses) is
empty in our copy of the paper, so masses, inertias and centres of mass are *estimates*:
a robot of 0.84 m leg length (a human of about 1.6 m) with a total mass of 27.8 kg, segment
mass fractions between a human's (Winter, *Biomechanics and Motor Control of Human
Movement*, table 4.1) and a legged robot's heavier trunk, and inertias of uniform solids
(cylinders for the leg segments, boxes for torso and feet) of plausible size. Every engine
loads the URDF generated here; no engine gets a hand-written model.

Frames: z up, x forward. The base (torso) frame origin is the pelvis centre, the midpoint of
the two hip joint centres. With every joint at zero the legs hang straight down and the soles
are flat, ``hip_width`` apart, ``thigh + shin + ankle_height`` below the pelvis.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal
from xml.sax.saxutils import quoteattr

import numpy as np
import tomli_w

from .errors import InvalidInput, InvalidParameter
from .files import read_small_file

Side = Literal["right", "left"]
SIDES: tuple[Side, Side] = ("right", "left")

#: Mechanical joints of one leg, pelvis to foot (docs/design.md), with their axis in the parent.
LEG_JOINTS: tuple[tuple[str, str], ...] = (
    ("hip_yaw", "z"),
    ("hip_roll", "x"),
    ("hip_pitch", "y"),
    ("knee", "y"),
    ("ankle_pitch", "y"),
    ("ankle_roll", "x"),
    ("ankle_yaw", "z"),
)
#: Canonical joint order: right leg pelvis to foot, then left leg.
JOINT_NAMES: tuple[str, ...] = tuple(f"{s}_{j}" for s in SIDES for j, _ in LEG_JOINTS)
N_JOINTS = len(JOINT_NAMES)
#: Joints whose angle changes sign under the sagittal mirror (y -> -y): roll and yaw.
MIRROR_SIGN = np.array([-1.0 if j.endswith(("roll", "yaw")) else 1.0 for j in JOINT_NAMES])

_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class Body:
    """Mass properties of one body: mass (kg), CoM in the body frame (m), inertia about the CoM
    in body axes (kg m², diagonal: the estimates are uniform solids aligned with the frame)."""

    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float]

    def inertia_matrix(self) -> np.ndarray:
        return np.diag(self.inertia)


def _cylinder(mass: float, radius: float, length: float, com_z: float) -> Body:
    ixx = mass * (3 * radius**2 + length**2) / 12.0
    return Body(mass, (0.0, 0.0, com_z), (ixx, ixx, mass * radius**2 / 2.0))


def _box(mass: float, sx: float, sy: float, sz: float, com: tuple[float, float, float]) -> Body:
    return Body(
        mass,
        com,
        (mass * (sy**2 + sz**2) / 12, mass * (sx**2 + sz**2) / 12, mass * (sx**2 + sy**2) / 12),
    )


@dataclass(frozen=True)
class JointLimits:
    """Position limits (rad) and torque limit (N m) of one leg's joints, same for both legs;
    roll and yaw limits are given for the left leg and mirrored for the right leg."""

    hip_yaw: tuple[float, float] = (-0.6, 0.6)
    hip_roll: tuple[float, float] = (-0.5, 0.5)
    hip_pitch: tuple[float, float] = (-1.8, 0.8)
    knee: tuple[float, float] = (-0.05, 2.4)
    ankle_pitch: tuple[float, float] = (-0.9, 0.9)
    ankle_roll: tuple[float, float] = (-0.5, 0.5)
    ankle_yaw: tuple[float, float] = (-0.6, 0.6)
    effort: float = 150.0  # N m, a strong hobby/research actuator behind a harmonic drive
    velocity: float = 10.0  # rad/s


@dataclass(frozen=True)
class RobotParams:
    """Parameters of the biped. Lengths in m, masses in kg, inertias in kg m².

    Lengths are from Table 1 of the paper: shin ``d4 = d12 = 0.392``, thigh
    ``d5 = d11 = 0.392``, hip width ``d8 = 0.190``, ankle height ``l1 = l15 = 0.05925``,
    sole ``Lp x lp = 0.207 x 0.08``. Table 1's ``d1 = d15 = 0.185`` has no role stated in our
    copy; we read it as the torso height (pelvis to top of the torso box) only for the torso's
    inertia estimate — it does not enter the kinematics. Everything below ``foot_width`` is an
    estimate (see the module docstring).
    """

    thigh_length: float = 0.392
    shin_length: float = 0.392
    hip_width: float = 0.190
    ankle_height: float = 0.05925
    foot_length: float = 0.207
    foot_width: float = 0.08
    #: x of the sole centre relative to the ankle axis (m); 0 puts the ankle above the sole centre.
    ankle_to_sole_x: float = 0.0
    #: thickness of the collision box of the sole (m); its bottom face is the sole plane.
    sole_thickness: float = 0.02
    torso: Body = field(default_factory=lambda: _box(15.0, 0.15, 0.25, 0.40, (0.0, 0.0, 0.20)))
    thigh: Body = field(default_factory=lambda: _cylinder(3.2, 0.05, 0.392, -0.17))
    shin: Body = field(default_factory=lambda: _cylinder(2.0, 0.04, 0.392, -0.17))
    foot: Body = field(default_factory=lambda: _box(0.8, 0.207, 0.08, 0.05925, (0.0, 0.0, -0.03)))
    #: the massless-in-theory links between the axes of hip and ankle carry the motors' housings.
    housing: Body = field(default_factory=lambda: Body(0.1, (0.0, 0.0, 0.0), (1e-4, 1e-4, 1e-4)))
    limits: JointLimits = field(default_factory=JointLimits)
    name: str = "stridelab_biped"

    def __post_init__(self) -> None:
        for f in _LENGTHS:
            _number(f, getattr(self, f), _LENGTH)
        _number("ankle_to_sole_x", self.ankle_to_sole_x, _OFFSET)
        if self.sole_thickness > self.ankle_height:
            raise InvalidParameter(
                "sole_thickness", self.sole_thickness, "must not exceed ankle_height"
            )
        for bname in _BODIES:
            _validate_body(bname, getattr(self, bname))
        _validate_limits(self.limits)
        _validate_name(self.name)

    # ------------------------------------------------------------------ derived quantities
    @property
    def leg_length(self) -> float:
        return self.thigh_length + self.shin_length + self.ankle_height

    @property
    def total_mass(self) -> float:
        leg = self.thigh.mass + self.shin.mass + self.foot.mass + 4 * self.housing.mass
        return self.torso.mass + 2 * leg

    def hip_offset(self, side: Side) -> np.ndarray:
        """Hip joint centre in the torso frame."""
        return np.array([0.0, _side_sign(side) * self.hip_width / 2.0, 0.0])

    def sole_center_in_foot(self) -> np.ndarray:
        """Sole centre (the point where ground wrenches are reported) in the foot frame."""
        return np.array([self.ankle_to_sole_x, 0.0, -self.ankle_height])

    def sole_corners_in_foot(self) -> np.ndarray:
        """Corners P1..P4 of the sole in the foot frame, shape (4, 3).

        P1 front-left, P2 front-right, P3 rear-right, P4 rear-left (seen from above, x forward).
        """
        c = self.sole_center_in_foot()
        a, b = self.foot_length / 2.0, self.foot_width / 2.0
        return c + np.array([[a, b, 0.0], [a, -b, 0.0], [-a, -b, 0.0], [-a, b, 0.0]])

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper position limits in canonical joint order (right leg mirrored)."""
        lo, hi = [], []
        for s in SIDES:
            for jn, _ in LEG_JOINTS:
                a, b = getattr(self.limits, jn)
                if s == "right" and jn.endswith(("roll", "yaw")):
                    a, b = -b, -a
                lo.append(a)
                hi.append(b)
        return np.array(lo), np.array(hi)

    # ------------------------------------------------------------------ TOML
    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> RobotParams:
        """The robot of a parameter table (TOML, JSON): every field checked by type and value;
        anything else is one `InvalidParameter` naming the field and what is valid."""
        if not isinstance(data, dict):
            raise InvalidParameter(
                "robot", data, f"must be a table of robot parameters; fields: {', '.join(_FIELDS)}"
            )
        _reject_unknown("", data, _FIELDS, "robot parameter")
        kw: dict = {}
        for k, v in data.items():
            if k in _BODIES:
                kw[k] = _body_from(k, v)
            elif k == "limits":
                kw[k] = _limits_from(v)
            elif k == "name":
                kw[k] = _validate_name(v)
            else:
                kw[k] = _number(k, v, _OFFSET if k == "ankle_to_sole_x" else _LENGTH)
        return cls(**kw)

    def save_toml(self, path: str | Path) -> None:
        Path(path).write_text(tomli_w.dumps(_tomlable(self.to_dict())))

    @classmethod
    def load_toml(cls, path: str | Path) -> RobotParams:
        p = Path(path)
        try:
            data = tomllib.loads(read_small_file(p, "robot parameter file", _MAX_FILE))
        except FileNotFoundError:
            raise InvalidInput(f"robot parameter file not found: {p}") from None
        except (OSError, UnicodeDecodeError) as e:
            raise InvalidInput(f"robot parameter file unreadable: {p}: {e}") from None
        except tomllib.TOMLDecodeError as e:
            raise InvalidInput(f"robot parameter file is not valid TOML: {p}: {e}") from None
        return cls.from_dict(data)

    # ------------------------------------------------------------------ URDF
    def urdf(self) -> str:
        """The floating-base URDF every engine loads (the root link is the torso)."""
        return _urdf(self)

    def write_urdf(self, path: str | Path) -> Path:
        p = Path(path)
        p.write_text(self.urdf())
        return p


#: the fields of a robot parameter table (TOML), as `RobotParams.from_dict` takes them
_FIELDS = tuple(f.name for f in dataclasses.fields(RobotParams))


#: a robot parameter file is a few kB; a bigger one is not one (and /dev/zero never ends)
_MAX_FILE = 1 << 20


def _side_sign(side: Side) -> float:
    if side == "right":
        return -1.0
    if side == "left":
        return 1.0
    raise InvalidInput(f"unknown side {side!r}; valid: right, left")


_LENGTHS = (
    "thigh_length",
    "shin_length",
    "hip_width",
    "ankle_height",
    "foot_length",
    "foot_width",
    "sole_thickness",
)
_BODIES = ("torso", "thigh", "shin", "foot", "housing")
_LIMIT_PAIRS = tuple(jn for jn, _ in LEG_JOINTS)
#: a robot name: it becomes the URDF's <robot name="...">, which every engine parses
_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]{0,63}\Z")
_NAME_RULE = "must be 1 to 64 letters, digits, '_', '.' or '-', starting with a letter or '_'"


@dataclass(frozen=True)
class _Range:
    """What a number must be: ``what`` (with its unit) in [lo, hi], or (lo, hi] if
    ``positive``. The bounds are sanity bounds for a walking robot of human size or so
    (lengths to 10 m, masses to 10 t, ...): past them a parameter file is a typo, and the
    engines' sums of masses and inertias stay far from overflow."""

    what: str
    lo: float
    hi: float
    positive: bool = False

    def __str__(self) -> str:
        return f"{self.what} in {'(' if self.positive else '['}{self.lo:g}, {self.hi:g}]"


_LENGTH = _Range("a length (m)", 0.0, 10.0, True)
_OFFSET = _Range("an offset (m)", -10.0, 10.0)
_MASS = _Range("a mass (kg)", 0.0, 1e4, True)
_COORD = _Range("a coordinate (m)", -10.0, 10.0)
_MOMENT = _Range("a principal moment of inertia (kg m²)", 0.0, 1e4, True)
#: a revolute joint's range within one turn either way of its zero
_ANGLE = _Range("an angle (rad)", -2 * math.pi, 2 * math.pi)
_EFFORT = _Range("a torque (N m)", 0.0, 1e6, True)
_SPEED = _Range("a joint speed (rad/s)", 0.0, 1e4, True)


def _number(field: str, v: object, r: _Range) -> float:
    """``v`` as a float if it is a real number (not a bool, not a string) in the range ``r``,
    else one `InvalidParameter` naming ``field`` and what it must be."""
    if isinstance(v, bool | np.bool_) or not isinstance(v, numbers.Real):
        raise InvalidParameter(field, v, f"must be {r}, not {_kind(v)}")
    f = float(v)
    if not (math.isfinite(f) and r.lo <= f <= r.hi and (f > r.lo or not r.positive)):
        raise InvalidParameter(field, v, f"must be {r}")
    return f


def _numbers(field: str, v: object, n: int, r: _Range, what: str) -> tuple[float, ...]:
    """``v`` as ``n`` floats (``what``: the list, e.g. "coordinates x, y, z"), each checked
    by `_number`."""
    if not isinstance(v, list | tuple) or len(v) != n:
        got = (
            f"{len(v)} entr{'y' if len(v) == 1 else 'ies'}"
            if isinstance(v, list | tuple)
            else _kind(v)
        )
        raise InvalidParameter(field, v, f"must be a list of {n} {what}, not {got}")
    return tuple(_number(f"{field}[{i}]", x, r) for i, x in enumerate(v))


_COM = (_COORD, "coordinates x, y, z (m)")
_INERTIA = (_MOMENT, "principal moments Ixx, Iyy, Izz (kg m²)")
_PAIR = (_ANGLE, "angles (rad), lower then upper")


def _kind(v: object) -> str:
    return {
        bool: "a boolean",
        str: "a string",
        dict: "a table",
        list: "a list",
        tuple: "a list",
        int: "an integer",
        float: "a number",
    }.get(type(v), f"a {type(v).__name__}")


def _reject_unknown(prefix: str, given: dict, known: tuple[str, ...], what: str) -> None:
    bad = sorted((k for k in given if k not in known), key=str)
    if bad:
        k = bad[0]  # a key that is no name (a newline in it, ...) is shown quoted
        shown = k if isinstance(k, str) and k.isidentifier() else repr(k)
        raise InvalidParameter(
            prefix + shown, given[k], f"unknown {what}; valid: {', '.join(sorted(known))}"
        )


def _body_from(name: str, v: object) -> Body:
    fields = ("mass", "com", "inertia")
    if not isinstance(v, dict):
        raise InvalidParameter(name, v, f"must be a table with {', '.join(fields)}, not {_kind(v)}")
    _reject_unknown(f"{name}.", v, fields, "body field")
    missing = [f for f in fields if f not in v]
    if missing:
        raise InvalidParameter(
            name,
            v,
            f"needs mass (kg), com (3 numbers, m) and inertia "
            f"(3 numbers, kg m²); missing {', '.join(missing)}",
        )
    return Body(
        _number(f"{name}.mass", v["mass"], _MASS),
        _numbers(f"{name}.com", v["com"], 3, *_COM),
        _numbers(f"{name}.inertia", v["inertia"], 3, *_INERTIA),
    )


def _limits_from(v: object) -> JointLimits:
    known = tuple(f.name for f in dataclasses.fields(JointLimits))
    if not isinstance(v, dict):
        raise InvalidParameter(
            "limits", v, f"must be a table with any of {', '.join(known)}, not {_kind(v)}"
        )
    _reject_unknown("limits.", v, known, "joint-limit field")
    kw: dict = {}
    for k, x in v.items():
        if k in _LIMIT_PAIRS:
            kw[k] = _numbers(f"limits.{k}", x, 2, *_PAIR)
        else:
            kw[k] = _number(f"limits.{k}", x, _EFFORT if k == "effort" else _SPEED)
    return JointLimits(**kw)


def _validate_name(v: object) -> str:
    if not isinstance(v, str):
        raise InvalidParameter("name", v, f"{_NAME_RULE}, not {_kind(v)}")
    if not _NAME_RE.match(v):
        raise InvalidParameter("name", v, _NAME_RULE)
    return v


def _validate_limits(lim: JointLimits) -> None:
    if not isinstance(lim, JointLimits):
        raise InvalidParameter("limits", lim, "must be a JointLimits")
    for jn in _LIMIT_PAIRS:
        pair = getattr(lim, jn)
        lo, hi = _numbers(f"limits.{jn}", pair, 2, *_PAIR)
        if not lo < hi:
            raise InvalidParameter(f"limits.{jn}", pair, "lower must be below upper")
    _number("limits.effort", lim.effort, _EFFORT)
    _number("limits.velocity", lim.velocity, _SPEED)


def _validate_body(name: str, b: Body) -> None:
    if not isinstance(b, Body):
        raise InvalidParameter(name, b, "must be a Body(mass, com, inertia)")
    _number(f"{name}.mass", b.mass, _MASS)
    _numbers(f"{name}.com", b.com, 3, *_COM)
    i1, i2, i3 = _numbers(f"{name}.inertia", b.inertia, 3, *_INERTIA)
    # tolerance: the bound is attained by planar bodies; allow rounding of the printed values
    tol = 1e-12 * max(b.inertia)
    if i1 + i2 < i3 - tol or i2 + i3 < i1 - tol or i1 + i3 < i2 - tol:
        raise InvalidParameter(
            f"{name}.inertia", b.inertia, "violates the triangle inequality (Ia + Ib >= Ic)"
        )


def _tomlable(d):
    if isinstance(d, dict):
        return {k: _tomlable(v) for k, v in d.items()}
    if isinstance(d, tuple | list):
        return [_tomlable(x) for x in d]
    return d


def _f(x: float) -> str:
    return repr(float(x))


def _inertial(b: Body) -> str:
    ixx, iyy, izz = b.inertia
    cx, cy, cz = b.com
    return (
        f'    <inertial>\n      <origin xyz="{_f(cx)} {_f(cy)} {_f(cz)}" rpy="0 0 0"/>\n'
        f'      <mass value="{_f(b.mass)}"/>\n'
        f'      <inertia ixx="{_f(ixx)}" ixy="0" ixz="0" iyy="{_f(iyy)}" iyz="0" '
        f'izz="{_f(izz)}"/>\n'
        f"    </inertial>\n"
    )


def _urdf(p: RobotParams) -> str:
    # the name is checked by RobotParams (_NAME_RE); escaped all the same, as XML wants it
    out = [f'<?xml version="1.0"?>\n<robot name={quoteattr(p.name)}>\n']
    t = p.torso
    tw, td, th = 0.25, 0.15, 0.40  # visual/collision box of the torso (used for fall contacts)
    out.append(
        '  <link name="torso">\n'
        + _inertial(t)
        + f'    <visual><origin xyz="0 0 {th / 2}"/><geometry><box size="{td} {tw} {th}"/>'
        "</geometry></visual>\n"
        f'    <collision><origin xyz="0 0 {th / 2}"/><geometry><box size="{td} {tw} {th}"/>'
        "</geometry></collision>\n"
        "  </link>\n"
    )
    lo, hi = p.joint_limits()
    k = 0
    for side in SIDES:
        parent = "torso"
        for jn, axis in LEG_JOINTS:
            child = {
                "hip_yaw": f"{side}_hip_yaw_link",
                "hip_roll": f"{side}_hip_roll_link",
                "hip_pitch": f"{side}_thigh",
                "knee": f"{side}_shin",
                "ankle_pitch": f"{side}_ankle_pitch_link",
                "ankle_roll": f"{side}_ankle_roll_link",
                "ankle_yaw": f"{side}_foot",
            }[jn]
            if jn == "hip_yaw":
                origin = p.hip_offset(side)
            elif jn == "knee":
                origin = np.array([0.0, 0.0, -p.thigh_length])
            elif jn == "ankle_pitch":
                origin = np.array([0.0, 0.0, -p.shin_length])
            else:
                origin = np.zeros(3)
            body = {
                "hip_pitch": p.thigh,
                "knee": p.shin,
                "ankle_yaw": p.foot,
            }.get(jn, p.housing)
            link = f'  <link name="{child}">\n' + _inertial(body)
            if jn == "ankle_yaw":
                c = p.sole_center_in_foot()
                cz = c[2] + p.sole_thickness / 2.0
                box = f"{_f(p.foot_length)} {_f(p.foot_width)} {_f(p.sole_thickness)}"
                geo = (
                    f'<origin xyz="{_f(c[0])} 0 {_f(cz)}" rpy="0 0 0"/>'
                    f'<geometry><box size="{box}"/></geometry>'
                )
                link += f"    <visual>{geo}</visual>\n    <collision>{geo}</collision>\n"
            elif jn in ("hip_pitch", "knee"):
                length = p.thigh_length if jn == "hip_pitch" else p.shin_length
                geo = (
                    f'<origin xyz="0 0 {_f(-length / 2)}"/>'
                    f'<geometry><cylinder radius="0.03" length="{_f(length)}"/></geometry>'
                )
                link += f"    <visual>{geo}</visual>\n"
            link += "  </link>\n"
            out.append(link)
            ax = " ".join(_f(a) for a in _AXES[axis])
            out.append(
                f'  <joint name="{side}_{jn}" type="revolute">\n'
                f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
                f'    <origin xyz="{_f(origin[0])} {_f(origin[1])} {_f(origin[2])}" rpy="0 0 0"/>\n'
                f'    <axis xyz="{ax}"/>\n'
                f'    <limit lower="{_f(lo[k])}" upper="{_f(hi[k])}" '
                f'effort="{_f(p.limits.effort)}" velocity="{_f(p.limits.velocity)}"/>\n'
                '    <dynamics damping="0" friction="0"/>\n'
                "  </joint>\n"
            )
            parent = child
            k += 1
    out.append("</robot>\n")
    return "".join(out)


#: Links in canonical order of their parent joint; the feet carry the only leg collision boxes.
FOOT_LINKS: dict[Side, str] = {"right": "right_foot", "left": "left_foot"}
BASE_LINK = "torso"
#: every link of the URDF (`RobotParams.urdf`): the torso, then each leg pelvis to foot
LINK_NAMES: tuple[str, ...] = (BASE_LINK,) + tuple(
    f"{side}_{n}"
    for side in ("right", "left")
    for n in (
        "hip_yaw_link",
        "hip_roll_link",
        "thigh",
        "shin",
        "ankle_pitch_link",
        "ankle_roll_link",
        "foot",
    )
)
