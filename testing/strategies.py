"""Public hypothesis strategies for stridelab's robot, for your own property tests.

Import as ``from stridelab.testing import strategies as sls``. Every factory takes the robot
(default `RobotParams()`) and caps sizes so examples stay physical.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from hypothesis import assume
from hypothesis import strategies as st

from ..core.robot import N_JOINTS, RobotParams, Side
from ..core.stance import StanceChain, StanceCoordinates
from ..core.state import RobotState

_CHAINS: dict[RobotParams, StanceChain] = {}


def _chain(robot: RobotParams) -> StanceChain:
    if robot not in _CHAINS:
        _CHAINS[robot] = StanceChain(robot)
    return _CHAINS[robot]


def _floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def vectors(n: int, lo: float, hi: float) -> st.SearchStrategy[np.ndarray]:
    """Arrays of ``n`` floats in [lo, hi]."""
    return st.lists(_floats(lo, hi), min_size=n, max_size=n).map(np.array)


def joint_configurations(
    robot: RobotParams | None = None, margin: float = 0.0, scale: float = 1.0
) -> st.SearchStrategy[np.ndarray]:
    """Joint angles (14, canonical order) inside the joint limits shrunk by ``margin`` rad
    at each end; ``scale`` in (0, 1] shrinks the range towards its middle."""
    r = robot or RobotParams()
    lo, hi = r.joint_limits()
    lo, hi = lo + margin, hi - margin
    if np.any(hi <= lo):
        raise ValueError(f"margin {margin} leaves an empty joint range")
    mid, half = (lo + hi) / 2, scale * (hi - lo) / 2
    return vectors(N_JOINTS, 0.0, 1.0).map(lambda u: mid - half + 2 * half * u)


@st.composite
def unit_quaternions(draw, max_tilt: float = np.pi) -> np.ndarray:
    """Unit quaternions (x, y, z, w) whose rotation angle is at most ``max_tilt`` rad."""
    axis = draw(vectors(3, -1.0, 1.0))
    n = np.linalg.norm(axis)
    assume(n > 1e-3)
    angle = draw(_floats(0.0, max_tilt))
    s = np.sin(angle / 2)
    return np.concatenate([axis / n * s, [np.cos(angle / 2)]])


@st.composite
def robot_states(
    draw,
    robot: RobotParams | None = None,
    max_lin_vel: float = 1.0,
    max_ang_vel: float = 2.0,
    max_joint_vel: float = 3.0,
    height: tuple[float, float] = (1.0, 2.0),
    max_tilt: float = np.pi,
    joint_scale: float = 1.0,
) -> RobotState:
    """Floating states: base anywhere above the ground at ``height`` (m), any orientation
    up to ``max_tilt``, base twist and joint rates capped (m/s, rad/s)."""
    r = robot or RobotParams()
    xy = draw(vectors(2, -1.0, 1.0))
    z = draw(_floats(*height))
    return RobotState(
        np.array([xy[0], xy[1], z]),
        draw(unit_quaternions(max_tilt)),
        draw(vectors(3, -max_lin_vel, max_lin_vel)),
        draw(vectors(3, -max_ang_vel, max_ang_vel)),
        draw(joint_configurations(r, scale=joint_scale)),
        draw(vectors(N_JOINTS, -max_joint_vel, max_joint_vel)),
    )


def torques(max_torque: float = 50.0) -> st.SearchStrategy[np.ndarray]:
    """Joint torque vectors (14) with |τ_j| <= ``max_torque`` N m."""
    return vectors(N_JOINTS, -max_torque, max_torque)


def torque_limits(low: float = 1.0, high: float = 300.0) -> st.SearchStrategy:
    """Values of `PlantSettings.torque_limit`: ``"robot"``, ``"none"``, one limit or 14
    per-joint limits in [``low``, ``high``] N m."""
    return st.one_of(
        st.just("robot"),
        st.just("none"),
        _floats(low, high),
        vectors(N_JOINTS, low, high).map(lambda a: tuple(a.tolist())),
    )


@dataclass(frozen=True)
class StandingPosture:
    """A single-support posture at rest: the stance sole flat on z = 0 at the origin, the
    swing sole lifted, the CoM above ``cop`` (world, on the ground) — the centre of pressure
    a quasi-static stance must produce."""

    state: RobotState
    stance: Side
    cop: np.ndarray
    swing_clearance: float


@st.composite
def standing_postures(
    draw, robot: RobotParams | None = None, margin: float = 0.02, stance: Side = "right"
) -> StandingPosture:
    """Single-support postures whose CoM projects on a hypothesis-chosen point of the sole
    at least ``margin`` (m) inside its edges. The stance ankle pitch and roll are solved
    (Newton) to put the CoM there; the swing leg is folded to lift its sole 3–8 cm."""
    r = robot or RobotParams()
    ch = _chain(r)
    hx, hy = r.foot_length / 2 - margin, r.foot_width / 2 - margin
    if hx <= 0 or hy <= 0:
        raise ValueError(f"margin {margin} m leaves no room inside the sole")
    target = np.array([draw(_floats(-hx, hx)), draw(_floats(-hy, hy))])
    q = np.zeros(N_JOINTS)
    # knees bent a little, swing leg folded (paper indexing, 0-based)
    q[3] = draw(_floats(0.1, 0.5))  # stance knee
    q[4] = -q[3] / 2  # stance hip pitch keeps the torso roughly upright
    q[2] = -q[3] / 2  # stance ankle pitch (solved below)
    q[10] = draw(_floats(0.5, 0.9))  # swing knee
    q[9] = -q[10] / 2 - draw(_floats(0.0, 0.2))  # swing hip pitch
    q[11] = -(q[9] + q[10])  # swing ankle pitch: sole parallel to the ground
    m, d = ch.model, ch.model.createData()
    for _ in range(30):
        qp = ch.pin_configuration(q)
        com = pin.centerOfMass(m, d, qp)
        err = com[:2] - target
        if np.max(np.abs(err)) < 1e-10:
            break
        Jc = pin.jacobianCenterOfMass(m, d, qp)[:2, 6:]
        cols = [2, 1]  # stance ankle pitch moves x, ankle roll moves y
        q[cols] -= np.linalg.solve(Jc[:, cols], err)
    else:
        assume(False)
    assume(abs(q[1]) < 0.4 and abs(q[2]) < 0.8)
    c = StanceCoordinates("right", q, np.zeros(N_JOINTS), pin.SE3.Identity(), np.zeros(6))
    s = ch.to_state(c)
    pin.framesForwardKinematics(m, d, ch.pin_configuration(q))
    sw = d.oMf[ch.swing_sole_frame]
    corners = sw.rotation @ (r.sole_corners_in_foot() - r.sole_center_in_foot()).T
    clearance = float((corners[2] + sw.translation[2]).min())
    assume(clearance > 0.03)
    cop = np.array([target[0], target[1], 0.0])
    if stance == "left":
        from ..core.stance import mirror_state

        s = mirror_state(s)
        cop[1] = -cop[1]
    return StandingPosture(s, stance, cop, clearance)


@dataclass(frozen=True)
class ContactScenario:
    """Ground slope (rad, about the world y axis), friction coefficient, drop height (m) of
    the lowest sole corner and landing velocity (m/s, downward negative)."""

    slope: float
    friction: float
    drop_height: float
    landing_velocity: float


def contact_scenarios(
    max_slope_deg: float = 30.0,
    friction: tuple[float, float] = (0.2, 1.2),
    max_drop: float = 0.05,
    max_landing_speed: float = 1.0,
) -> st.SearchStrategy[ContactScenario]:
    """Contact scenarios with documented ranges (defaults: slopes up to 30°, μ in
    [0.2, 1.2], drops up to 5 cm, landing speeds up to 1 m/s)."""
    return st.builds(
        ContactScenario,
        _floats(0.0, np.radians(max_slope_deg)),
        _floats(*friction),
        _floats(0.0, max_drop),
        _floats(-max_landing_speed, 0.0),
    )
