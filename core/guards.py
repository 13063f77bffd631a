"""The guards of the simulation loop: the pieces that end a run or switch the hybrid system's
mode, kept apart from the flow (the plant's step) and the reset (the controller's
`on_touchdown`), as Drake's compass-gait example separates flow, guard and reset.

Every tick the loop (`core.simulation.simulate`) reads the state and the foot contacts into a
`Tick` and asks its guards, in order:

1. the *state* guards, before the contacts are read: `Divergence`;
2. the *ending* guards: `TorsoHeight`, `StanceLift`, `BodyContact`, then any the caller adds
   (``simulate(guards=...)``); the first that answers an `Ending` ends the run with its
   reason and detail;
3. the *mode* guards: `Touchdown` (the swing foot has landed flat: the loop makes the reset,
   the legs exchange) and `SectionCrossing` (θ has crossed the controller's Poincaré section
   this step).

A guard is any object with ``check(tick)`` returning None or an `Ending` (ending guards), and
optionally ``start(tick)`` called on the first tick; a user's own guard (walk until x > 5 m,
stop when the swing foot scuffs) is three lines::

    class PastTheLine:
        def check(self, tick):
            if tick.state.base_pos[0] > 5.0:
                return Ending("done", "torso past x = 5 m")

The thresholds are `core.simulation.LoopSettings`' (see there for each one's reason).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import pinocchio as pin

from .models import FloatingModel
from .plant import FootContacts, Plant
from .robot import N_JOINTS, SIDES, Side
from .stance import THETA_WEIGHTS
from .stance import paper_joint_coordinates as _paper_coordinates
from .state import RobotState


@dataclass
class Tick:
    """What the guards see of one tick: time, the state (and its flat vector), the foot
    contacts (None for the state guards, which run before they are read), the stance side,
    the step index and whether the controller walks (exchanges legs at touchdown)."""

    t: float
    state: RobotState
    vector: np.ndarray
    contacts: FootContacts | None
    stance: Side
    step: int
    walks: bool


@dataclass(frozen=True)
class Ending:
    """A guard's answer that ends the run: ``reason`` one of `core.simulation.END_REASONS`
    ("fell", "diverged", "done", ...) and a one-line ``detail``."""

    reason: str
    detail: str


class Guard(Protocol):
    def check(self, tick: Tick) -> Any: ...


class Divergence:
    """Any state entry not finite or beyond ``max_abs`` (NaN fails too): "diverged"."""

    def __init__(self, max_abs: float) -> None:
        self.max_abs = max_abs

    def check(self, tick: Tick) -> Ending | None:
        if not np.abs(tick.vector).max() <= self.max_abs:
            return Ending("diverged", f"state not finite or beyond {self.max_abs:g}")
        return None


class TorsoHeight:
    """The torso origin below ``z`` (m): "fell"."""

    def __init__(self, z: float) -> None:
        self.z = z

    def check(self, tick: Tick) -> Ending | None:
        z = tick.state.base_pos[2]
        if z < self.z:
            return Ending("fell", f"torso at z={z:.3f} m below fall height")
        return None


class FootKinematics:
    """The loop's one kinematics pass per tick, shared by the stance-lift guard and the
    record: forward kinematics (positions) of a `RobotState.as_vector` row and the placements
    of the two foot frames, on its own Pinocchio data of ``model``.

    After `update`, ``poses_t[i]`` is the transposed 4x4 world placement of foot i (`SIDES`
    order): its rows 0-2 hold the rotation's columns, row 3 the origin. Kept transposed so
    that the rotation block read back through ``swapaxes`` has Pinocchio's column-major
    layout: the corners derived after the run (`core.trajectory.sole_corners_of_poses`) are
    then the same BLAS products, bit for bit, as ``(M.rotation @ corners.T).T +
    M.translation`` per tick."""

    def __init__(self, model: FloatingModel) -> None:
        self.m = model.model
        self.d = self.m.createData()
        self.frames = [model.foot_frame[s] for s in SIDES]
        #: P1..P4 in the foot frame, homogeneous (4, 4): rows [x, y, z, 1]
        corners = model.robot.sole_corners_in_foot()
        self.corners_h = np.hstack([corners, np.ones((len(corners), 1))])
        self.q = np.empty(self.m.nq)
        #: where each canonical joint goes in Pinocchio's q
        self.q_index = 7 + model.pin_index
        #: NaN until the first `update` (heights read before it are NaN, not garbage)
        self.poses_t = np.full((2, 4, 4), np.nan)

    def fresh(self) -> FootKinematics:
        """Another pass on the same model: its own Pinocchio data and buffers (NaN poses)."""
        k = object.__new__(FootKinematics)
        k.m, k.frames, k.corners_h, k.q_index = self.m, self.frames, self.corners_h, self.q_index
        k.d = self.m.createData()
        k.q = np.empty(self.m.nq)
        k.poses_t = np.full((2, 4, 4), np.nan)
        return k

    def update(self, vector: np.ndarray) -> None:
        q = self.q
        q[:7] = vector[:7]
        q[self.q_index] = vector[13 : 13 + N_JOINTS]
        pin.forwardKinematics(self.m, self.d, q)
        for i, f in enumerate(self.frames):
            self.poses_t[i] = pin.updateFramePlacement(self.m, self.d, f).homogeneous.T

    def corner_heights(self, i: int) -> np.ndarray:
        """World z of foot i's corners P1..P4 at the last `update` (one product: row z of
        the placement against the homogeneous corners)."""
        return self.poses_t[i, :, 2] @ self.corners_h.T


class StanceLift:
    """A stance-sole corner more than ``max_lift`` (m) above the ground plane: "fell",
    "stance foot rotated". Not checked while a landing waits to become the stance foot
    (``touchdown.landing``): the outgoing sole may then leave the ground as it should.

    ``kinematics`` is either a `FloatingModel` of the robot (as a user builds one for
    ``simulate(guards=...)``): the guard then keeps its own `FootKinematics` and updates it
    from ``tick.vector`` in every `check`; or the loop's shared `FootKinematics`, which the
    loop updates before it asks the ending guards (then `check` reads it, no pass of its
    own)."""

    def __init__(
        self, kinematics: FootKinematics | FloatingModel, max_lift: float, touchdown: Touchdown
    ) -> None:
        #: whether the guard updates ``kinematics`` itself (built from a FloatingModel)
        self.owns_kinematics = not isinstance(kinematics, FootKinematics)
        #: the FloatingModel given, None when given the loop's FootKinematics
        self.model = kinematics if self.owns_kinematics else None
        self.kinematics = FootKinematics(kinematics) if self.owns_kinematics else kinematics
        self.max_lift = max_lift
        self.touchdown = touchdown
        self._scratch: FootKinematics | None = None

    def heights(
        self, state: RobotState | Side | None = None, side: Side | None = None
    ) -> np.ndarray:
        """Heights of a sole's corners P1..P4 (m): ``heights(side)`` at the last
        `FootKinematics.update` (the tick's, in or after `check`); ``heights(state, side)``,
        the form before the shared pass, of that `RobotState` (one pass on a scratch
        kinematics: the tick's is left as it is)."""
        if side is None:
            state, side = None, state
        i = 0 if side == "right" else 1
        if state is None:
            return self.kinematics.corner_heights(i)
        if self._scratch is None:
            self._scratch = self.kinematics.fresh()
        self._scratch.update(state.as_vector())
        return self._scratch.corner_heights(i)

    def check(self, tick: Tick) -> Ending | None:
        if self.owns_kinematics:
            self.kinematics.update(tick.vector)
        if not tick.walks or self.touchdown.landing:
            return None
        z = self.kinematics.corner_heights(0 if tick.stance == "right" else 1)
        if z.max() > self.max_lift:
            j = int(np.argmax(z))
            return Ending(
                "fell",
                f"stance foot rotated: corner P{j + 1} of the {tick.stance} "
                f"sole is {1e3 * z[j]:.1f} mm up (limit "
                f"{1e3 * self.max_lift:g} mm)",
            )
        return None


class BodyContact:
    """Any body other than the soles touching the ground (plants with the
    ``body_contacts`` capability): "fell". ``elapsed`` sums the CPU time of the plant's
    query when the loop profiles."""

    def __init__(self, plant: Plant, clock=None) -> None:
        self.plant = plant
        self.clock = clock
        self.elapsed = 0.0

    def check(self, tick: Tick) -> Ending | None:
        if self.clock is not None:
            c = self.clock()
            touching = self.plant.body_contacts()
            self.elapsed += self.clock() - c
        else:
            touching = self.plant.body_contacts()
        if touching:
            names = ", ".join(sorted(touching))
            return Ending("fell", f"non-sole contact with the ground: {names}")
        return None


@dataclass(frozen=True)
class Landing:
    """`Touchdown`'s answer: the swing foot ``new_stance`` has landed (``points`` contact
    points, ``force`` N normal, after ``wait`` s of load; ``flat``: enough points)."""

    new_stance: Side
    points: int
    force: float
    wait: float
    flat: bool


class Touchdown:
    """The swing foot has landed: it left the ground (normal force below ``force`` N) at
    least ``min_air`` s ago, is loaded now, and is flat (at least ``min_points`` contact
    points where the engine reports points) or loaded for ``max_wait`` s. Stateful over the
    run; ``landing`` is true while a loaded swing sole waits to become flat."""

    def __init__(self, force: float, min_air: float, min_points: int, max_wait: float) -> None:
        self.force, self.min_air = force, min_air
        self.min_points, self.max_wait = min_points, max_wait
        self.airborne_since: float | None = None
        self.loaded_since: float | None = None

    @property
    def landing(self) -> bool:
        return self.loaded_since is not None

    def check(self, tick: Tick) -> Landing | None:
        if not tick.walks:
            return None
        t = tick.t
        swing: Side = "left" if tick.stance == "right" else "right"
        cs = tick.contacts[swing]
        fz = cs.force[2] if cs.in_contact else 0.0
        if fz < self.force:
            self.loaded_since = None
            if self.airborne_since is None:
                self.airborne_since = t
            return None
        if self.airborne_since is None or t - self.airborne_since < self.min_air:
            return None
        if self.loaded_since is None:
            self.loaded_since = t
        flat = cs.n_points == 0 or cs.n_points >= self.min_points
        wait = t - self.loaded_since
        if not (flat or wait >= self.max_wait):
            return None
        self.airborne_since = None
        self.loaded_since = None
        return Landing(swing, cs.n_points, float(fz), wait, bool(flat))


@dataclass(frozen=True)
class Crossing:
    """`SectionCrossing`'s answer: θ (rad) and the reduced state x = [q2, q̇2, θ̇]."""

    theta: float
    x: list[float]


class SectionCrossing:
    """θ at or past ``theta`` on a step that has not crossed yet (`reset` at every touchdown):
    the Poincaré section (§5) of controllers with a ``theta_section``."""

    def __init__(self, theta: float) -> None:
        self.theta = theta
        self.crossed = False

    def reset(self) -> None:
        self.crossed = False

    def check(self, tick: Tick) -> Crossing | None:
        if self.crossed:
            return None
        (i2, s2), (i3, s3) = _THETA_JOINTS[tick.stance]
        q = tick.state.q
        th = float(q[i2] * s2 * THETA_WEIGHTS[2] + q[i3] * s3 * THETA_WEIGHTS[3])
        if th < self.theta:
            return None
        self.crossed = True
        qp, dqp = _paper_coordinates(tick.state, tick.stance)
        return Crossing(
            th,
            [
                float(qp[1]),
                float(dqp[1]),
                float(dqp[2] * THETA_WEIGHTS[2] + dqp[3] * THETA_WEIGHTS[3]),
            ],
        )


def _theta_joints(side: Side) -> tuple[tuple[int, float], tuple[int, float]]:
    """(canonical index, sign) of the paper joints q3 and q4 (θ's, `THETA_WEIGHTS`) in
    ``side`` stance, read off `paper_joint_coordinates` of a probe state with q = 1..14: θ
    per tick from two numbers, the same products as from the whole paper coordinates."""
    probe = np.arange(1.0, N_JOINTS + 1)
    z = np.zeros(3)
    qp, _ = _paper_coordinates(RobotState(z, (0, 0, 0, 1), z, z, probe, np.zeros(N_JOINTS)), side)
    return tuple((int(abs(qp[j])) - 1, float(np.sign(qp[j]))) for j in (2, 3))


_THETA_JOINTS = {side: _theta_joints(side) for side in SIDES}

__all__ = [
    "BodyContact",
    "Crossing",
    "Divergence",
    "Ending",
    "Guard",
    "Landing",
    "SectionCrossing",
    "StanceLift",
    "Tick",
    "TorsoHeight",
    "Touchdown",
]
