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
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import tomli_w

from .errors import InvalidInput, InvalidParameter, reject_unknown_fields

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
        for f in (
            "thigh_length",
            "shin_length",
            "hip_width",
            "ankle_height",
            "foot_length",
            "foot_width",
            "sole_thickness",
        ):
            v = getattr(self, f)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InvalidParameter(f, v, "must be a positive finite length in metres")
        if self.sole_thickness > self.ankle_height:
            raise InvalidParameter(
                "sole_thickness", self.sole_thickness, "must not exceed ankle_height"
            )
        for bname in ("torso", "thigh", "shin", "foot", "housing"):
            _validate_body(bname, getattr(self, bname))
        for jn, _ in LEG_JOINTS:
            lo, hi = getattr(self.limits, jn)
            if not lo < hi:
                raise InvalidParameter(f"limits.{jn}", (lo, hi), "lower must be below upper")
        if self.limits.effort <= 0:
            raise InvalidParameter("limits.effort", self.limits.effort, "must be positive")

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
        reject_unknown_fields(cls, data, "robot parameter")
        kw: dict = {}
        for k, v in data.items():
            if k in ("torso", "thigh", "shin", "foot", "housing"):
                try:
                    kw[k] = Body(
                        float(v["mass"]),
                        tuple(float(x) for x in v["com"]),
                        tuple(float(x) for x in v["inertia"]),
                    )
                except (KeyError, TypeError, ValueError) as e:
                    raise InvalidInput(
                        f"robot parameter {k} needs mass, com[3], inertia[3]: {e}"
                    ) from None
            elif k == "limits":
                reject_unknown_fields(JointLimits, v, "joint-limit field")
                kw[k] = JointLimits(
                    **{
                        a: (tuple(float(x) for x in b) if isinstance(b, list | tuple) else b)
                        for a, b in v.items()
                    }
                )
            else:
                kw[k] = v
        return cls(**kw)

    def save_toml(self, path: str | Path) -> None:
        Path(path).write_text(tomli_w.dumps(_tomlable(self.to_dict())))

    @classmethod
    def load_toml(cls, path: str | Path) -> RobotParams:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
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


def _side_sign(side: Side) -> float:
    if side == "right":
        return -1.0
    if side == "left":
        return 1.0
    raise InvalidInput(f"unknown side {side!r}; valid: right, left")


def _validate_body(name: str, b: Body) -> None:
    if not (math.isfinite(b.mass) and b.mass > 0):
        raise InvalidParameter(f"{name}.mass", b.mass, "must be positive (kg)")
    if len(b.com) != 3 or not all(math.isfinite(c) for c in b.com):
        raise InvalidParameter(f"{name}.com", b.com, "must be three finite numbers (m)")
    if len(b.inertia) != 3:
        raise InvalidParameter(f"{name}.inertia", b.inertia, "must be three principal moments")
    i1, i2, i3 = b.inertia
    if min(b.inertia) <= 0 or not all(math.isfinite(x) for x in b.inertia):
        raise InvalidParameter(f"{name}.inertia", b.inertia, "moments must be positive")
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
    out = [f'<?xml version="1.0"?>\n<robot name="{p.name}">\n']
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
    f"{side}_{n}" for side in ("right", "left")
    for n in ("hip_yaw_link", "hip_roll_link", "thigh", "shin", "ankle_pitch_link",
              "ankle_roll_link", "foot"))
