"""The DART backend (dartpy): the generated URDF on a FreeJoint, a rigid box ground, boxed LCP.

Coordinates. DART's FreeJoint positions are ``[rotation vector (3), translation (3)]`` of the
torso frame in world. Its velocities, in dartpy 6.20, are ``[ω, v]`` in *world* coordinates,
``v`` the velocity of the torso frame origin (measured: the torso's world angular and linear
velocity read back equal them, and the translation integrates by ``v dt``; older DART used
the torso's own frame, ``[ω_body, v_body]``). The backend probes which one its dartpy uses
when it builds the robot and maps either exactly: `RobotState` carries a quaternion and
world-frame velocities (docs/design.md). Joints are mapped by DOF name, never by position (DART
orders the URDF's joints its own way: left leg first).

Model. Every DOF is FORCE-actuated with no damping, spring or Coulomb friction, and position,
velocity and force limits are not enforced (the stridelab convention: controllers respect
limits, engines compute the same free dynamics). DART's World puts resting bodies to sleep by
default ("deactivation"); that is switched off, a sleeping robot would ignore its torques.
Self-collision is off. The ground is a fixed box whose top face is z = 0. DART combines two
bodies' friction coefficients by their minimum and restitution coefficients by their product,
so the robot's shapes and the ground both get ``settings.friction``, the robot
``settings.restitution`` and the ground 1.

Contact solver. DART's `BoxedLcpConstraintSolver` builds one boxed LCP per step (per contact
point a normal impulse and two friction impulses bounded by μ times the normal one: a friction
*pyramid*, its axes along world x and y on a horizontal ground) and solves it with Dantzig's
pivoting method or projected Gauss-Seidel (option ``lcp_solver``). DART would fall back to a
secondary solver silently; here the fallback is ours, so that a failure is not ignored. DART
reports a failed solve only by a message on stderr (and zero impulses), so every step runs
with file descriptor 2 redirected to a private file (the text is passed on to the real stderr
unchanged). A failed Dantzig step is re-run from the same state with PGS and counted
(``lcp_failure="fallback"``, the default; `solver_stats`), or raises `SolverFailure` with the
plant left at the state before the step (``lcp_failure="raise"``). PGS stops after
``settings.solver_iterations`` sweeps; DART treats a capped PGS solve as a failure and zeroes
it unless a secondary solver exists, so PGS gets a second PGS instance as its secondary (DART
then re-solves once from zero and keeps that finite, capped answer). A step after which DART
reports non-finite values (it replaces them by identity or zero and carries on) raises
`SimulationFailed`.

Ground wrenches. DART writes each contact's force (normal plus friction impulse over dt, world
frame) into its collision result; it is the force on the contact's first collision object, so
it is negated when the foot is the second. Summed about the sole centre (at the foot's pose
after the step, the pose `state` reports) they give the net wrench. The per-point forces are
checked in the tests against DART's own generalized constraint force
(`generalized_contact_forces`: body constraint impulses through the Jacobians, over dt).

Collision detector: option ``collision_detector``, measured in `DETECTOR_NOTES`.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
import threading
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import dartpy as dart  # without it this plugin fails to load and the registry says so
import numpy as np

from ..core.errors import InvalidInput, SimulationFailed, SolverFailure
from ..core.hookspecs import hookimpl
from ..core.plant import (
    FootContact,
    FootContacts,
    OptionSpec,
    Plant,
    PlantSettings,
)
from ..core.robot import BASE_LINK, FOOT_LINKS, JOINT_NAMES, SIDES, RobotParams
from ..core.state import RobotState

LCP_SOLVERS = ("dantzig", "pgs")
LCP_FAILURE_POLICIES = ("fallback", "raise")
COLLISION_DETECTORS = ("ode", "dart", "fcl", "bullet")

#: Measured on this robot (dartpy 6.20, box ground, dt = 1 ms; tests/test_backend_dart.py and
#: the study behind it): contact points per sole resting flat / landing flat from 3 cm /
#: touching down on its toe edge, and whether a restored snapshot continues bit for bit.
DETECTOR_NOTES: dict[str, str] = {
    "ode": "ODE's box-box test: 4 points flat and after a flat drop (the sole corners), 2 on "
    "an edge (its end corners); snapshots restore bit for bit with Dantzig and PGS in every "
    "case tried (drop, edge landing, sliding). The default.",
    "dart": "DART's own box-box test: 4 points flat, but also 4 on an edge: the 2 penetrating "
    "corners plus 2 depth-0 points where the tilted sole crosses z = 0 (1 cm inside the edge "
    "for 0.5 mm penetration at 0.05 rad), which pull the centre of pressure inward; with PGS "
    "a restored snapshot does not continue bit for bit.",
    "fcl": "FCL (primitive shapes, DART's contact points; dartpy's default): 4 flat, 2 on an "
    "edge, but the order of contacts depends on the broadphase's history, so a restored "
    "snapshot differs (by 1e-12 with Dantzig) when contacts change. With mesh primitives "
    "FCL gives 9 points per flat sole.",
    "bullet": "Bullet: 4 flat, 2 on an edge, but its persistent contact manifolds carry "
    "contacts between steps, so a restored snapshot differs while a foot slides.",
}

#: Half-size (m) of the ground box in x and y, and its thickness (m).
GROUND_HALF_EXTENT = 500.0
GROUND_THICKNESS = 1.0
#: A base farther out than this (m) counts as diverged: ODE's collision space aborts the whole
#: process (an assertion in C, seen with a diverged robot at 1e154 m) instead of failing.
MAX_COORDINATE = 1e6

# DART's messages on stderr meaning the contact impulses of a step are unusable.
_LCP_FAILED = (
    "[BoxedLcpConstraintSolver] Primary LCP solver failed",
    "[BoxedLcpConstraintSolver] The solution of LCP includes",
)
_NON_FINITE = "Non-finite"

_STDERR_LOCK = threading.Lock()


class _StderrCapture:
    """Run a call with file descriptor 2 redirected to a private file; return the text.

    DART reports solver failures and non-finite states only as console messages; this is how
    the backend sees them. The captured text is written on to the previous stderr unchanged.
    Stepping is serialised by a lock (the redirection is process-wide).
    """

    def __init__(self) -> None:
        self._file = tempfile.TemporaryFile()
        self._fd = self._file.fileno()

    def run(self, fn) -> str:
        with _STDERR_LOCK:
            try:
                sys.stderr.flush()
            except (AttributeError, OSError, ValueError):  # no stderr, or a closed one
                pass
            saved = os.dup(2)
            try:
                os.dup2(self._fd, 2)
                try:
                    fn()
                finally:
                    os.dup2(saved, 2)
                n = os.lseek(self._fd, 0, os.SEEK_CUR)
                if n == 0:
                    return ""
                os.lseek(self._fd, 0, os.SEEK_SET)
                data = os.read(self._fd, n)
                os.lseek(self._fd, 0, os.SEEK_SET)
                os.ftruncate(self._fd, 0)
                with contextlib.suppress(OSError):  # the caller's stderr may be closed
                    os.write(saved, data)
                return data.decode("utf-8", "replace")
            finally:
                os.close(saved)

    def close(self) -> None:
        self._file.close()


# ---------------------------------------------------------------------- rotations
# Quaternion (x, y, z, w) <-> rotation vector, with the small-angle series of scipy's
# Rotation (same accuracy, a tenth of its cost on single rotations).
def _quat_from_rotvec(rv: np.ndarray) -> tuple[float, float, float, float]:
    x, y, z = float(rv[0]), float(rv[1]), float(rv[2])
    a2 = x * x + y * y + z * z
    a = math.sqrt(a2)
    s = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0 if a <= 1e-3 else math.sin(0.5 * a) / a
    return (s * x, s * y, s * z, math.cos(0.5 * a))


def _rotvec_from_quat(q) -> np.ndarray:
    x, y, z, w = (float(c) for c in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    a = 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), w)
    s = 2.0 + a * a / 12.0 + 7.0 * a**4 / 2880.0 if a <= 1e-3 else a / math.sin(0.5 * a)
    return np.array([s * x, s * y, s * z])


def _matrix_from_quat(q) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@dataclass(frozen=True, eq=False)
class DartSnapshot:
    """What `DartPlant.restore` needs to continue a run bit for bit: DART's generalized
    positions, velocities and accelerations, the time, and the contact report of the last
    step (nothing else carries over: the boxed LCP starts from zero impulses every step and,
    with the ODE detector, collision detection keeps no history)."""

    robot: RobotParams
    settings: PlantSettings
    options: tuple
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    time: float
    foot_contacts: tuple
    body_contacts: frozenset
    generalized_contact_forces: np.ndarray


class DartPlant(Plant):
    """The biped on DART. Options (`default_options`):

    - ``lcp_solver``: ``"dantzig"`` (default; pivoting, exact up to round-off) or ``"pgs"``
      (projected Gauss-Seidel, at most ``settings.solver_iterations`` sweeps).
    - ``lcp_failure``: when Dantzig fails, ``"fallback"`` (default: re-solve the step with
      PGS, count it in `solver_stats`, warn once) or ``"raise"`` (`SolverFailure`).
    - ``collision_detector``: ``"ode"`` (default), ``"dart"``, ``"fcl"``, ``"bullet"``; see
      `DETECTOR_NOTES` for why ODE.
    """

    name = "dart"
    capabilities = frozenset(
        {
            "rigid_contact",
            "snapshot",
            "contact_points",
            "body_contacts",
            "forward_dynamics",
            "kinematics",
            "external_wrench",
        }
    )
    option_specs: ClassVar[tuple[OptionSpec, ...]] = (
        OptionSpec(
            "lcp_solver",
            "choice",
            "dantzig",
            "boxed LCP solver: Dantzig's pivoting or projected Gauss-Seidel",
            choices=LCP_SOLVERS,
        ),
        OptionSpec(
            "lcp_failure",
            "choice",
            "fallback",
            "when Dantzig fails: re-solve the step with PGS (counted) or raise SolverFailure",
            choices=LCP_FAILURE_POLICIES,
        ),
        OptionSpec(
            "collision_detector",
            "choice",
            "ode",
            "collision detector (see DETECTOR_NOTES)",
            choices=COLLISION_DETECTORS,
        ),
    )
    #: DART's own public members a closed plant refuses (its world is released)
    open_only: ClassVar[tuple[str, ...]] = ("time", "generalized_contact_forces")
    #: Walking the flat-foot laws (`analysis.walking.walk`), measured with `wang2012`,
    #: M1(1,1) = 2: DART reports a contact only for penetrating corners and its
    #: velocity-level step drifts a resting sole's corners by ~5 µm per 1 ms tick, so within
    #: 3-4 ticks of an impact the new stance sole stands on 2 corners (an edge) and the
    #: fixed-sole torques turn it: dt = 1 ms fails at the 1st impact, 0.5 ms at the 2nd-11th;
    #: at 0.25 ms 4 of 5 starts walk 20 steps (the gait's, q2 ± 1e-3, θ̇ + 0.01; q̇2 + 0.01
    #: diverges at the 5th). Even then ~2 % of single-support ticks carry under half the
    #: weight (corners dropped for a tick). The sink of 0.5 mm gives the first stance sole
    #: the depth a landing sole gets (smaller sinks: 2-6 steps at 0.5 ms).
    walk_defaults: ClassVar[dict[str, Any]] = {"dt": 2.5e-4, "sink": 5e-4}

    def __init__(self, robot: RobotParams, settings: PlantSettings, **options: Any) -> None:
        self._closed = True  # until built: close() and __del__ have nothing to release
        super().__init__(robot, settings, **options)  # checks the options' values too
        self._stderr = _StderrCapture()
        self._closed = False
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ construction
    def _build(self) -> None:
        s = self.settings
        world = dart.simulation.World()
        world.setName(f"stridelab_dart_{id(self):x}")
        world.setTimeStep(s.dt)
        world.setGravity(np.array([0.0, 0.0, -s.gravity]))
        deact = world.getDeactivationOptions()
        deact.mEnabled = False
        world.setDeactivationOptions(deact)
        self._world = world
        self._skel = self._load_robot()
        self._ground = self._make_ground()
        world.addSkeleton(self._skel)
        world.addSkeleton(self._ground)
        self._solver = world.getConstraintSolver()
        self._solver.setCollisionDetector(_make_detector(self.options["collision_detector"]))
        self._solver.setSplitImpulseEnabled(False)
        self._configure_lcp()

        # canonical joint i  <->  DART DOF index self._dof[i]
        self._dof = np.array(
            [self._skel.getDof(n).getIndexInSkeleton() for n in JOINT_NAMES], dtype=int
        )
        self._feet = {sd: self._skel.getBodyNode(FOOT_LINKS[sd]) for sd in SIDES}
        self._body_ang, self._body_lin = self._probe_free_joint()
        self._sole = self.robot.sole_center_in_foot()
        self._owner = self._collision_shape_owners()
        self._by_object: dict[Any, tuple[str, str | None] | None] = {}
        self._forces = np.zeros(self._skel.getNumDofs())
        self._fallbacks = 0
        self._failures = 0
        self._warned = False
        self.reset(RobotState.standing(self.robot))

    def _load_robot(self):
        loader = dart.utils.DartLoader()
        text = self.robot.urdf()
        box: list = []
        out = self._stderr.run(
            lambda: box.append(
                loader.parseSkeletonString(text, dart.common.Uri("file:///stridelab.urdf"))
            )
        )
        skel = box[0] if box else None
        if skel is None:
            raise SimulationFailed(f"DART could not load the generated URDF: {out.strip()}")
        root = skel.getRootJoint()
        if root.getType() != "FreeJoint" or skel.getRootBodyNode().getName() != BASE_LINK:
            raise SimulationFailed(
                f"DART loaded the URDF with a {root.getType()} on "
                f"{skel.getRootBodyNode().getName()}; expected a FreeJoint on {BASE_LINK}"
            )
        missing = [n for n in JOINT_NAMES if skel.getDof(n) is None]
        if missing:
            raise SimulationFailed(f"DART's skeleton lacks the joints {missing}")
        inf = math.inf
        for i in range(skel.getNumJoints()):
            j = skel.getJoint(i)
            j.setActuatorType(dart.dynamics.ActuatorType.FORCE)
            j.setLimitEnforcement(False)
            for k in range(j.getNumDofs()):
                j.setDampingCoefficient(k, 0.0)
                j.setSpringStiffness(k, 0.0)
                j.setCoulombFriction(k, 0.0)
                j.setForceLowerLimit(k, -inf)
                j.setForceUpperLimit(k, inf)
                j.setVelocityLowerLimit(k, -inf)
                j.setVelocityUpperLimit(k, inf)
        skel.setSelfCollisionCheck(False)
        for sn in _collision_shape_nodes(skel):
            dyn = sn.getDynamicsAspect() if sn.hasDynamicsAspect() else sn.createDynamicsAspect()
            dyn.setFrictionCoeff(self.settings.friction)
            dyn.setRestitutionCoeff(self.settings.restitution)
        return skel

    def _make_ground(self):
        ground = dart.dynamics.Skeleton("stridelab_ground")
        _, body = ground.createWeldJointAndBodyNodePair()
        body.setName("ground")
        size = np.array([2 * GROUND_HALF_EXTENT, 2 * GROUND_HALF_EXTENT, GROUND_THICKNESS])
        sn = body.createShapeNode(dart.dynamics.BoxShape(size))
        sn.setName("ground_box")
        sn.setRelativeTranslation(np.array([0.0, 0.0, -GROUND_THICKNESS / 2]))
        sn.createCollisionAspect()
        dyn = sn.createDynamicsAspect()
        dyn.setFrictionCoeff(self.settings.friction)
        dyn.setRestitutionCoeff(1.0)  # DART multiplies restitutions: the robot's value rules
        ground.setMobile(False)
        return ground

    def _configure_lcp(self) -> None:
        # dartpy has no constructors for the solvers; a throwaway BoxedLcpConstraintSolver
        # owns a fresh Dantzig primary and PGS secondary.
        spare = [dart.constraint.BoxedLcpConstraintSolver() for _ in range(2)]
        self._dantzig = self._solver.getBoxedLcpSolver()
        self._pgs = spare[0].getSecondaryBoxedLcpSolver()
        self._pgs2 = spare[1].getSecondaryBoxedLcpSolver()
        opt = dart.constraint.PgsBoxedLcpSolverOption(int(self.settings.solver_iterations))
        self._pgs.setOption(opt)
        self._pgs2.setOption(opt)
        self._use_lcp(self.options["lcp_solver"])

    def _use_lcp(self, which: str) -> None:
        if which == "dantzig":
            self._solver.setSecondaryBoxedLcpSolver(None)
            self._solver.setBoxedLcpSolver(self._dantzig)
        else:
            self._solver.setBoxedLcpSolver(self._pgs)
            self._solver.setSecondaryBoxedLcpSolver(self._pgs2)
        self._active_lcp = which

    def _probe_free_joint(self) -> tuple[bool, bool]:
        """Which frame DART's FreeJoint velocities use: (angular in body frame, linear in
        body frame), found by setting a tilted, moving pose and reading the torso's world
        velocities back."""
        sk = self._skel
        n = sk.getNumDofs()
        pos, vel = np.zeros(n), np.zeros(n)
        pos[0:3] = (0.3, -0.2, 1.0)
        vel[0:3] = (0.1, 0.2, 0.3)
        vel[3:6] = (1.0, -2.0, 0.5)
        sk.setPositions(pos)
        sk.setVelocities(vel)
        R = _matrix_from_quat(_quat_from_rotvec(pos[0:3]))
        W = dart.dynamics.Frame.World()
        torso = sk.getBodyNode(BASE_LINK)
        found = []
        for measured, nu in (
            (torso.getAngularVelocity(W, W), vel[0:3]),
            (torso.getLinearVelocity(W, W), vel[3:6]),
        ):
            if np.allclose(measured, nu, rtol=0, atol=1e-12):
                found.append(False)
            elif np.allclose(measured, R @ nu, rtol=0, atol=1e-12):
                found.append(True)
            else:
                raise SimulationFailed(
                    "this dartpy's FreeJoint velocities are neither world- nor body-frame "
                    f"(probe gave {measured} for {nu}); the dart backend cannot map them"
                )
        return found[0], found[1]

    def _collision_shape_owners(self) -> dict[Any, tuple[str, str | None] | None]:
        """The robot's collision shapes -> (link name, side if the link is a foot); the
        ground's -> None. Keyed by the shape objects themselves (dartpy hands back the same
        Python object for a shape that is alive, the cheapest lookup) and by shape id (the
        fallback, should a new wrapper come back)."""
        foot_side = {v: k for k, v in FOOT_LINKS.items()}
        owners: dict[Any, tuple[str, str | None] | None] = {}
        for sn in _collision_shape_nodes(self._skel):
            link = sn.getBodyNodePtr().getName()
            shape = sn.getShape()
            owners[shape] = owners[shape.getID()] = (link, foot_side.get(link))
        for sn in _collision_shape_nodes(self._ground):
            shape = sn.getShape()
            owners[shape] = owners[shape.getID()] = None
        return owners

    def _object_owner(self, obj):
        """The owner of a contact's collision object (as `_collision_shape_owners`), cached
        by the object itself: dartpy hands back the same Python object for a collision
        object that is alive (the world's skeletons and detector never change after the
        build, so its objects live as long as the plant): after the first contact of a shape
        this is one lookup."""
        try:
            return self._by_object[obj]
        except KeyError:
            shape = obj.getShape()
            owner = self._owner
            found = owner[shape] if shape in owner else owner.get(shape.getID())
            self._by_object[obj] = found
            return found

    # ------------------------------------------------------------------ state
    def reset(self, state: RobotState) -> None:
        if not isinstance(state, RobotState):
            raise InvalidInput(f"reset needs a RobotState, got {type(state).__name__}")
        if not state.is_finite():
            raise InvalidInput(f"reset needs a finite state, got {state!r}")
        if np.max(np.abs(state.base_pos)) > MAX_COORDINATE:
            raise InvalidInput(
                f"reset: base position {state.base_pos} beyond ±{MAX_COORDINATE:g} m"
            )
        q = np.asarray(state.base_quat, float)
        q = q / np.linalg.norm(q)
        Rt = _matrix_from_quat(q).T
        n = self._skel.getNumDofs()
        pos = np.zeros(n)
        vel = np.zeros(n)
        pos[0:3] = _rotvec_from_quat(q)
        pos[3:6] = state.base_pos
        pos[self._dof] = state.q
        vel[0:3] = Rt @ state.base_ang_vel if self._body_ang else state.base_ang_vel
        vel[3:6] = Rt @ state.base_lin_vel if self._body_lin else state.base_lin_vel
        vel[self._dof] = state.dq
        self._set_dart_state(pos, vel, np.zeros(n), 0.0)
        self._contacts: FootContacts | None = {
            sd: FootContact(sd, False, np.zeros(6), self._sole_origin(sd)) for sd in SIDES
        }
        self._body_contacts: frozenset[str] = frozenset()
        self._gen_contact: np.ndarray | None = np.zeros(20)

    def _set_dart_state(self, pos, vel, acc, time: float) -> None:
        sk = self._skel
        sk.setPositions(pos)
        sk.setVelocities(vel)
        sk.setAccelerations(acc)
        sk.setForces(np.zeros(sk.getNumDofs()))
        sk.clearConstraintImpulses()
        sk.clearExternalForces()
        self._world.setTime(time)
        self._solver.clearLastCollisionResult()
        self._state: RobotState | None = None
        self._after: tuple[np.ndarray, np.ndarray] | None = None

    def state(self) -> RobotState:
        if self._state is not None:
            return self._state
        pv = self._after
        pos, vel = pv if pv is not None else (self._skel.getPositions(), self._skel.getVelocities())
        quat = _quat_from_rotvec(pos[0:3])
        w, v = vel[0:3], vel[3:6]
        if self._body_ang or self._body_lin:
            R = _matrix_from_quat(quat)
            w = R @ w if self._body_ang else w
            v = R @ v if self._body_lin else v
        # DART's own numbers (checked finite after each step): no validation again; pos and
        # vel are fresh copies that only this state holds (some of its arrays are views of
        # them): the plant lets go of them here
        self._state = RobotState.trusted(
            pos[3:6], np.array(quat), v, w, pos[self._dof], vel[self._dof]
        )
        self._after = None
        return self._state

    @property
    def time(self) -> float:
        return float(self._world.getTime())

    # ------------------------------------------------------------------ stepping
    def _step(self, torques: np.ndarray) -> None:
        tau = torques
        self._forces[:] = 0.0
        self._forces[self._dof] = tau
        sk = self._skel
        before = (
            sk.getPositions(),
            sk.getVelocities(),
            sk.getAccelerations(),
            float(self._world.getTime()),
        )
        out = self._run_step()
        self._check_finite(out, before)
        if out and any(m in out for m in _LCP_FAILED):
            self._failures += 1
            if self._active_lcp != "dantzig":
                self._set_dart_state(*before)
                raise SolverFailure(
                    f"DART's PGS solver produced no usable impulses at t = {before[3]:.6f} s "
                    f"(option lcp_solver='pgs'): {_first_line(out)}",
                    time=before[3],
                    positions=before[0],
                    velocities=before[1],
                    torques=tau,
                )
            if self.options["lcp_failure"] == "raise":
                self._set_dart_state(*before)
                raise SolverFailure(
                    f"DART's Dantzig LCP solver failed at t = {before[3]:.6f} s (option "
                    "lcp_failure='raise'; 'fallback' re-solves the step with PGS): "
                    f"{_first_line(out)}",
                    time=before[3],
                    positions=before[0],
                    velocities=before[1],
                    torques=tau,
                )
            self._set_dart_state(*before)
            self._use_lcp("pgs")
            try:
                out = self._run_step()
            finally:
                self._use_lcp("dantzig")
            self._fallbacks += 1
            self._check_finite(out, before)
            if any(m in out for m in _LCP_FAILED):
                self._failures += 1
                self._set_dart_state(*before)
                raise SolverFailure(
                    f"DART's LCP solvers failed at t = {before[3]:.6f} s, Dantzig and then "
                    f"PGS (option lcp_failure='fallback'): {_first_line(out)}",
                    time=before[3],
                    positions=before[0],
                    velocities=before[1],
                    torques=tau,
                )
            if not self._warned:
                self._warned = True
                warnings.warn(
                    f"DART's Dantzig LCP solver failed at t = {before[3]:.6f} s; the step was "
                    "re-solved with PGS (option lcp_failure='fallback'); later fallbacks are "
                    "counted in solver_stats() without a warning",
                    RuntimeWarning,
                    stacklevel=2,
                )

    def _run_step(self) -> str:
        self._skel.setForces(self._forces)
        pushed = self._apply_pushes() if self._pushes else False
        out = self._stderr.run(self._world.step)
        if pushed:
            self._skel.clearExternalForces()
        self._contacts = None
        self._gen_contact = None
        self._state = self._after = None
        return out

    def _apply_pushes(self) -> bool:
        """External wrenches of this step (`Plant.push`): the force at the body node's
        centre of mass, force and torque in world axes."""
        w = self.active_wrenches()
        for name, v in w.items():
            bn = self._skel.getBodyNode(name)
            # the force at the node's origin and the moment of its offset to the CoM (dartpy
            # 6.x ignored the offset argument of setExtForce here: measured, the torso was
            # pushed at its origin, 0.2 m below its CoM)
            r = bn.getCOM() - bn.getWorldTransform().translation()
            bn.setExtForce(v[:3], np.zeros(3), False, True)
            bn.setExtTorque(v[3:] + np.cross(r, v[:3]), False)
        return bool(w)

    def _check_finite(self, out: str, before) -> None:
        """Raise unless the step left a finite, bounded state; keep the positions and
        velocities read for it, the ones `state` reports."""
        bad = bool(out) and _NON_FINITE in out
        if not bad:
            pos, vel = self._skel.getPositions(), self._skel.getVelocities()
            p = pos.tolist()  # plain floats: two numpy reductions cost more than the sums
            total = sum(p) + sum(vel.tolist())  # nan/inf propagate
            far = max(abs(p[3]), abs(p[4]), abs(p[5]))
            bad = not (math.isfinite(total) and far <= MAX_COORDINATE)
            if not bad:
                self._after = (pos, vel)
        if bad:
            t = before[3]
            self._set_dart_state(*before)
            raise SimulationFailed(
                f"DART's state became non-finite or diverged in the step from t = {t:.6f} s "
                f"(dt = {self.dt} s; a smaller dt or gentler torques may help); the plant is "
                f"left at the state before the step. {_first_line(out)}".rstrip()
            )

    def solver_stats(self) -> dict[str, int]:
        """``fallbacks``: Dantzig steps re-solved with PGS; ``failures``: LCP solves DART
        reported as failed (each fallback counts one)."""
        return {"fallbacks": self._fallbacks, "failures": self._failures}

    # ------------------------------------------------------------------ contacts
    def foot_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Foot link frames from DART's own kinematics (BodyNode world transforms)."""
        out = {}
        for sd in SIDES:
            m = self._feet[sd].getTransform().matrix()
            out[sd] = (m[:3, 3].copy(), m[:3, :3].copy())
        return out

    def _sole_origin(self, side: str) -> np.ndarray:
        m = self._feet[side].getTransform().matrix()
        return m[:3, :3] @ self._sole + m[:3, 3]

    def _update_contacts(self) -> None:
        """The contact report of the last step, per foot: the points as arrays and the
        wrench about the sole centre, summed in plain floats point by point (numpy's
        per-call overhead on a few 3-vectors costs more than the arithmetic; the sums are
        numpy's row-by-row ones, in the same order)."""
        if self._contacts is not None:
            return
        origins = {sd: self._sole_origin(sd) for sd in SIDES}
        o = {sd: origins[sd].tolist() for sd in SIDES}
        feet: dict[str, tuple[list, list, list, list]] = {}
        bodies: set[str] = set()
        owner = self._object_owner
        for c in self._world.getLastCollisionResult().getContacts():
            o1 = owner(c.collisionObject1)
            o2 = owner(c.collisionObject2)
            if (o1 is None) == (o2 is None):
                continue  # not robot-ground (self-collision is off)
            # DART's force acts on the first object: negate it when the robot is the second
            link, side = o1 if o1 is not None else o2
            if side is None:
                bodies.add(link)
                continue
            sg = 1.0 if o1 is not None else -1.0
            px, py, pz = p = c.point.tolist()
            nx, ny, nz = c.normal.tolist()
            fx, fy, fz = c.force.tolist()
            n = [sg * nx, sg * ny, sg * nz]
            fx, fy, fz = sg * fx, sg * fy, sg * fz
            ox, oy, oz = o[side]
            dx, dy, dz = px - ox, py - oy, pz - oz
            w = [fx, fy, fz, dy * fz - dz * fy, dz * fx - dx * fz, dx * fy - dy * fx]
            ps, ns, fs, acc = feet.setdefault(side, ([], [], [], []))
            ps.append(p)
            ns.append(n)
            fs.append(w[:3])
            if acc:
                acc[:] = [a + b for a, b in zip(acc, w, strict=True)]
            else:
                acc.extend(w)
        contacts: FootContacts = {}
        arr = np.array
        for sd in SIDES:
            if sd in feet:
                ps, ns, fs, acc = feet[sd]
                contacts[sd] = FootContact(
                    sd,
                    True,
                    arr(acc),
                    origins[sd],
                    positions=arr(ps),
                    normals=arr(ns),
                    forces=arr(fs),
                )
            else:
                contacts[sd] = FootContact(sd, False, np.zeros(6), origins[sd])
        self._contacts = contacts
        self._body_contacts = frozenset(bodies)

    def foot_contacts(self) -> FootContacts:
        self._update_contacts()
        return dict(self._contacts)

    def body_contacts(self) -> frozenset[str]:
        self._update_contacts()
        return self._body_contacts

    def generalized_contact_forces(self) -> np.ndarray:
        """DART's generalized constraint force of the last step (its bodies' constraint
        impulses through their Jacobians, over dt; DART does not expose the per-body
        impulses in Python) in `RobotState.generalized_velocity` coordinates: T^T τ_c,
        the 20 numbers that add to the joint torques in ``M ẋ + h = [0, τ] + T^T τ_c``."""
        if self._gen_contact is None:
            self._gen_contact = self._velocity_map().T @ self._skel.getConstraintForces()
        return self._gen_contact.copy()

    # ------------------------------------------------------------------ snapshots
    def _key(self) -> tuple:
        return tuple(sorted(self.options.items()))

    def _snapshot(self) -> DartSnapshot:
        self._update_contacts()
        sk = self._skel
        return DartSnapshot(
            robot=self.robot,
            settings=self.settings,
            options=self._key(),
            positions=sk.getPositions(),
            velocities=sk.getVelocities(),
            accelerations=sk.getAccelerations(),
            time=float(self._world.getTime()),
            foot_contacts=tuple(self._contacts[sd] for sd in SIDES),
            body_contacts=self._body_contacts,
            generalized_contact_forces=self.generalized_contact_forces(),
        )

    def _restore(self, snapshot: DartSnapshot) -> None:
        """Continue from ``snapshot`` (taken on this plant or on any dart plant with the same
        robot, settings and options)."""
        if not isinstance(snapshot, DartSnapshot):
            raise InvalidInput(
                f"restore needs a snapshot of a dart plant, got {type(snapshot).__name__}"
            )
        if (
            snapshot.robot != self.robot
            or snapshot.settings != self.settings
            or snapshot.options != self._key()
        ):
            raise InvalidInput(
                "restore: the snapshot comes from a dart plant with other robot parameters, "
                "settings or options"
            )
        self._set_dart_state(
            snapshot.positions, snapshot.velocities, snapshot.accelerations, snapshot.time
        )
        self._contacts = dict(zip(SIDES, snapshot.foot_contacts, strict=True))
        self._body_contacts = snapshot.body_contacts
        self._gen_contact = snapshot.generalized_contact_forces.copy()

    # ------------------------------------------------------------------ dynamics
    def _velocity_map(self) -> np.ndarray:
        """T (20x20): DART's generalized velocity = T @ `RobotState.generalized_velocity`."""
        R = _matrix_from_quat(_quat_from_rotvec(self._skel.getPositions()[0:3]))
        T = np.zeros((20, 20))
        T[0:3, 3:6] = R.T if self._body_ang else np.eye(3)  # DART's angular part from ω
        T[3:6, 0:3] = R.T if self._body_lin else np.eye(3)  # DART's linear part from v
        T[self._dof, 6 + np.arange(14)] = 1.0
        return T

    def mass_matrix(self) -> np.ndarray:
        """T^T M T from DART's mass matrix (`RobotState.generalized_velocity` coordinates)."""
        T = self._velocity_map()
        return T.T @ self._skel.getMassMatrix() @ T

    def bias_forces(self) -> np.ndarray:
        """T^T (h + M Ṫ x) from DART's Coriolis-and-gravity vector h: with ν = T x,
        ν̇ = T ẋ + Ṫ x. With world-frame FreeJoint velocities (dartpy 6.20) T is constant
        and Ṫ x = 0; with body-frame ones (older DART) Ṫ x has no angular part
        (d/dt R^T ω = -ω_b × ω_b = 0) and the linear part -ω_b × v_b."""
        T = self._velocity_map()
        h = self._skel.getCoriolisAndGravityForces()
        if not self._body_lin:
            return T.T @ h
        s = self.state()
        R = s.rotation
        tdot_x = np.zeros(20)
        tdot_x[3:6] = -np.cross(R.T @ s.base_ang_vel, R.T @ s.base_lin_vel)
        return T.T @ (h + self._skel.getMassMatrix() @ tdot_x)

    # ------------------------------------------------------------------ lifetime
    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # never raise from a finaliser
            self.close()

    def close(self) -> None:
        self._closed = True  # (the base class runs this once)
        try:
            world = getattr(self, "_world", None)
            if world is not None:
                world.removeAllSkeletons()
        finally:
            self._stderr.close()
            self._world = self._skel = self._ground = self._solver = None
            self._feet = {}


def _collision_shape_nodes(skel) -> list:
    out = []
    for b in range(skel.getNumBodyNodes()):
        body = skel.getBodyNode(b)
        for s in range(body.getNumShapeNodes()):
            sn = body.getShapeNode(s)
            if sn.hasCollisionAspect():
                out.append(sn)
    return out


def _make_detector(name: str):
    cls = {
        "dart": "DARTCollisionDetector",
        "fcl": "FCLCollisionDetector",
        "bullet": "BulletCollisionDetector",
        "ode": "OdeCollisionDetector",
    }[name]
    try:
        return getattr(dart.collision, cls)()
    except (AttributeError, RuntimeError, TypeError) as e:
        raise InvalidInput(
            f"collision detector {name!r} is not available in this dartpy ({e}); "
            f"valid: {', '.join(COLLISION_DETECTORS)}"
        ) from None


def _first_line(text: str) -> str:
    """The first line of DART's output that says what went wrong."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    for ln in lines:
        if "LCP" in ln or _NON_FINITE in ln:
            return ln
    return lines[0] if lines else ""


@hookimpl
def stridelab_register_known_differences(register) -> None:
    register(
        "impact",
        "dart",
        6.0,
        "DART's boxed LCP stops the sole, but the velocity jump of the rest differs by "
        "1-5 % of the landing speed at dt = 1 ms and 0.1-5 % at 0.25 ms (Dantzig; PGS "
        "2-5 %), not shrinking with dt as ours does",
    )
    register(
        "slide",
        "dart",
        8.0,
        "DART's Dantzig solver fixes each point's friction bounds before the normal "
        "impulses settle: sliding points carry up to 6.5 μ f_n (measured over 12 "
        "launches along x and y) while the foot's total stays near μ; with "
        "lcp_solver='pgs' the feet never stick within 0.4 s",
    )


@hookimpl
def stridelab_register_backends(register) -> None:
    register("dart", DartPlant)
