"""Conformance checks every `Plant` backend must pass (gz-physics style).

Each check takes a factory ``make(**settings) -> Plant`` and raises `AssertionError` with the
measured figure when the backend falls short. Checks that need a capability call
`Plant.require`, so a backend lacking it raises `CapabilityMissing` and the pytest wrapper
(`tests/test_conformance.py`) skips by capability, not by name.

Use it on your own engine::

    from stridelab.testing import conformance
    conformance.run_all(lambda **kw: make_plant("myengine", settings=kw))
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.plant import Plant
from ..core.robot import N_JOINTS, RobotParams
from ..core.state import RobotState

PlantFactory = Callable[..., Plant]

G = 9.81


class Holder:
    """Gravity-compensating torques holding a posture: the `stand` controller (gravity
    torques shared between the soles, PD scaled by the stance-chain inertia so it is stable
    for explicit integrators at dt = 1 ms)."""

    def __init__(self, plant: Plant, q_ref: np.ndarray | None = None) -> None:
        from ..controllers.stand import StandController

        self.plant = plant
        self.ctrl = StandController(plant.robot, posture=q_ref)
        self.ctrl.reset(plant.state(), "right")

    def __call__(self) -> np.ndarray:
        p = self.plant
        return self.ctrl.torques(p.state(), p.foot_contacts(), p.time)


def random_state(
    rng: np.random.Generator,
    robot: RobotParams,
    lin: float = 1.0,
    ang: float = 2.0,
    joint: float = 3.0,
) -> RobotState:
    """A floating state with every component non-trivial (for round-trip checks): base
    velocity up to ``lin`` m/s, angular ``ang`` rad/s, joint rates ``joint`` rad/s."""
    lo, hi = robot.joint_limits()
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    return RobotState(
        rng.uniform(-1, 1, 3) + np.array([0, 0, 2.0]),
        quat,
        rng.uniform(-lin, lin, 3),
        rng.uniform(-ang, ang, 3),
        rng.uniform(lo, hi),
        rng.uniform(-joint, joint, N_JOINTS),
    )


def check_round_trip(make: PlantFactory, n: int = 60, seed: int = 0) -> float:
    """reset(state) -> state() returns the same numbers (the quaternion up to its sign), and
    time restarts at 0. Returns the worst error.

    ``n`` random states (base speed up to 3 m/s, spin up to 5 rad/s, joint rates up to
    10 rad/s) plus the rotations where conversions are delicate: the identity, 1e-9 rad,
    and π about x (w = 0). Tolerance 1e-12: each mapping (inertial-frame offsets, rotation
    vectors, local/world velocities) is a handful of roundings on O(1..10) numbers
    (measured worst over 300 states: 0 on pinocchio, 4.4e-16 on pybullet, 5.5e-16 on dart);
    any convention error shows at O(1e-3) or more.
    """
    rng = np.random.default_rng(seed)
    with make() as plant:
        plant.step(np.zeros(N_JOINTS))
        edge = [
            RobotState(
                (0.1, -0.2, 1.5),
                q,
                (0.3, -1.0, 0.2),
                (1.0, -2.0, 3.0),
                np.zeros(N_JOINTS),
                np.linspace(-2.0, 2.0, N_JOINTS),
            )
            for q in ((0.0, 0.0, 0.0, 1.0), (5e-10, 0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0))
        ]
        worst = 0.0
        for s in [*edge, *(random_state(rng, plant.robot, 3.0, 5.0, 10.0) for _ in range(n))]:
            plant.reset(s)
            r = plant.state()
            b = r.as_vector()
            if np.dot(r.base_quat, s.base_quat) < 0:
                b[3:7] *= -1
            err = float(np.max(np.abs(b - s.as_vector())))
            worst = max(worst, err)
            assert err < 1e-12, f"{plant.name}: round trip error {err:.3e} for {s}"
            assert plant.time == 0.0, f"{plant.name}: reset must set time to 0, got {plant.time}"
    return worst


def check_interface(make: PlantFactory) -> None:
    """What every engine's interface promises besides the numbers: declared capabilities
    are known ones; after `reset` the time is 0 and neither foot reports contact before the
    first step (the loop's convention, docs/design.md §3); a torque vector that is not 14
    finite numbers is refused in one line (`InvalidInput`) and the plant does not step."""
    from ..core.errors import InvalidInput
    from ..core.plant import CAPABILITIES

    with make() as plant:
        unknown = set(plant.capabilities) - CAPABILITIES
        assert not unknown, f"{plant.name}: unknown capabilities {unknown}"
        plant.step(np.zeros(N_JOINTS))
        plant.reset(RobotState.standing(plant.robot))
        assert plant.time == 0.0, f"{plant.name}: time {plant.time} after reset"
        for side, c in plant.foot_contacts().items():
            assert not c.in_contact and c.points == () and not np.any(c.wrench), (
                f"{plant.name}: the {side} foot reports contact before the first step"
            )
        before = plant.state().as_vector()
        for bad, word in (
            (np.zeros(N_JOINTS - 1), "14"),
            (np.full(N_JOINTS, np.nan), "finite"),
            (np.zeros((2, N_JOINTS)), "14"),
        ):
            try:
                plant.step(bad)
            except InvalidInput as e:
                assert word in str(e) and "\n" not in str(e), f"{plant.name}: {e}"
            else:
                raise AssertionError(f"{plant.name}: step accepted torques {bad!r}")
        assert plant.time == 0.0 and np.array_equal(plant.state().as_vector(), before), (
            f"{plant.name}: a refused step moved the plant"
        )


def check_free_fall(make: PlantFactory, duration: float = 0.2) -> dict:
    """In the air, with zero torques and zero initial velocity, every body falls alike:
    the base drops g t²/2 and the joints keep their configuration.

    Tolerances: a first-order time stepper (semi-implicit Euler, Bullet, DART) lands within
    g t dt of g t²/2 (the exact symplectic-Euler error is g t dt / 2); joints stay within
    1e-6 rad, where only round-off of the engine's dynamics acts (gravity produces no joint
    torque in free fall).
    """
    with make() as plant:
        robot = plant.robot
        lo, hi = robot.joint_limits()
        q0 = 0.3 * (lo + hi) / 2 + 0.1 * (hi - lo) / 2 * np.sin(np.arange(N_JOINTS))
        s0 = RobotState(
            (0.1, -0.2, 3.0), (0, 0, 0, 1), np.zeros(3), np.zeros(3), q0, np.zeros(N_JOINTS)
        )
        plant.reset(s0)
        n = int(round(duration / plant.dt))
        for _ in range(n):
            plant.step(np.zeros(N_JOINTS))
        s = plant.state()
        t = n * plant.dt
        expect = s0.base_pos[2] - G * t * t / 2
        dz = abs(s.base_pos[2] - expect)
        dq = float(np.max(np.abs(s.q - q0)))
        dxy = float(np.max(np.abs(s.base_pos[:2] - s0.base_pos[:2])))
        assert dz <= G * t * plant.dt + 1e-9, (
            f"{plant.name}: base z {s.base_pos[2]:.6f} after {t:.3f} s, expected {expect:.6f} "
            f"(error {dz:.2e} > g t dt = {G * t * plant.dt:.2e})"
        )
        assert dxy < 1e-6, f"{plant.name}: free fall drifted horizontally by {dxy:.2e} m"
        assert dq < 1e-6, f"{plant.name}: joints moved {dq:.2e} rad in free fall"
        rot = float(np.max(np.abs(s.base_quat - s0.base_quat)))
        assert rot < 1e-6, f"{plant.name}: base rotated in free fall ({rot:.2e})"
    # the settings are the engine's: gravity 5 m/s² and dt = 2 ms give, after 10 steps of
    # a first-order stepper, v_z = -5 · 0.02 m/s and t = 0.02 s to round-off (1e-12)
    with make(gravity=5.0, dt=2e-3) as plant:
        plant.reset(s0)
        for _ in range(10):
            plant.step(np.zeros(N_JOINTS))
        vz = float(plant.state().base_lin_vel[2])
        assert plant.dt == 2e-3 and abs(plant.time - 0.02) <= 1e-12 * 0.02, (
            f"{plant.name}: dt {plant.dt}, time {plant.time} after 10 steps of 2 ms"
        )
        assert abs(vz + 0.1) <= 1e-12 * 0.1, (
            f"{plant.name}: v_z {vz} after 10 steps of 2 ms under 5 m/s², expected -0.1"
        )
    return {"z_error": dz, "joint_drift": dq}


def check_standing_force(make: PlantFactory, settle: float = 0.6, measure: float = 0.2) -> float:
    """Standing still on both soles with joints held, the ground carries the weight:
    the total normal force equals m g. Returns the relative error of the mean over
    ``measure`` seconds after ``settle`` seconds.

    Tolerance 1 %: at rest the vertical momentum is constant, so the time-mean of the
    normal force is m g up to the residual vertical acceleration of the body, which after
    0.6 s of a PD-held stance is far under 1 % of g on a rigid or soft ground; a wrong
    sign, a missing body or a per-point force counted twice errs by 10 % or more.
    """
    with make() as plant:
        robot = plant.robot
        q_ref = np.zeros(N_JOINTS)
        plant.reset(RobotState.standing(robot, q_ref))
        n_settle = int(round(settle / plant.dt))
        n_meas = int(round(measure / plant.dt))
        hold = Holder(plant, q_ref)
        for _ in range(n_settle):
            plant.step(hold())
        fz = []
        for _ in range(n_meas):
            plant.step(hold())
            c = plant.foot_contacts()
            fz.append(sum(c[side].force[2] for side in ("right", "left")))
            for side in ("right", "left"):
                assert c[side].in_contact, f"{plant.name}: {side} foot lost contact standing"
        mg = robot.total_mass * G
        rel = abs(np.mean(fz) - mg) / mg
        assert rel < 0.01, (
            f"{plant.name}: mean normal force {np.mean(fz):.2f} N vs m g = {mg:.2f} N "
            f"({100 * rel:.2f} % > 1 %)"
        )
        return float(rel)


def _run(plant: Plant, n: int, seed: int, trace: bool = False) -> np.ndarray:
    rng = np.random.default_rng(seed)
    hold = Holder(plant)
    out = []
    for _ in range(n):
        tau = hold() + rng.normal(0, 2.0, N_JOINTS)
        plant.step(tau)
        out.append(_trace(plant) if trace else plant.state().as_vector())
    return np.array(out)


def check_snapshot(make: PlantFactory, n: int = 100) -> None:
    """snapshot() then restore() reproduces the continuation bit for bit (in contact), and
    `restore` refuses, in one line (`InvalidInput`), what is not this plant's kind of
    snapshot: another object, or a `Snapshot` of another backend, robot, dt or ground."""
    import dataclasses

    from ..core.errors import InvalidInput
    from ..core.plant import GroundModel, Snapshot

    with make() as plant:
        plant.require("snapshot")
        plant.reset(RobotState.standing(plant.robot))
        _run(plant, 50, seed=1)
        snap = plant.snapshot()
        assert isinstance(snap, Snapshot), f"{plant.name}: snapshot() gave {type(snap)}"
        other_ground = GroundModel("soft" if plant.settings.ground.kind == "rigid" else "rigid")
        for what, foreign in (
            ("an object", object()),
            ("another backend", dataclasses.replace(snap, backend="other")),
            ("another robot", dataclasses.replace(snap, robot="0" * 16)),
            ("another dt", dataclasses.replace(snap, dt=2 * snap.dt)),
            ("another ground", dataclasses.replace(snap, ground=other_ground)),
        ):
            try:
                plant.restore(foreign)
            except InvalidInput as e:
                assert "\n" not in str(e), f"{plant.name}: restore of {what}: {e}"
            else:
                raise AssertionError(f"{plant.name}: restore accepted a snapshot of {what}")
        t0 = plant.time
        a = _run(plant, n, seed=2, trace=True)
        for _ in range(2):  # a snapshot can be restored again
            plant.restore(snap)
            assert plant.time == t0, f"{plant.name}: restore gave time {plant.time}, expected {t0}"
            b = _run(plant, n, seed=2, trace=True)
            diff = float(np.max(np.abs(a - b)))
            assert np.array_equal(a, b), (
                f"{plant.name}: restored run (state and contact reports) differs by {diff:.3e}"
            )


def _trace(plant: Plant) -> np.ndarray:
    """The state and both feet's contact reports, one row (what a run records)."""
    c = plant.foot_contacts()
    return np.concatenate(
        [
            plant.state().as_vector(),
            c["right"].wrench,
            c["left"].wrench,
            [len(c["right"].points), len(c["left"].points)],
        ]
    )


def check_independence(make: PlantFactory, n: int = 100) -> None:
    """Two plants in one process, stepped in turn, each give what it gives alone, bit for
    bit (state and contact reports), also when the other has other settings (friction 0.3,
    dt 2 ms) and is closed and replaced halfway; and a used plant `reset` to the start runs
    as a new one (no contact cache or solver warm start survives a reset)."""
    with make() as alone:
        alone.reset(RobotState.standing(alone.robot))
        ref = _run(alone, n, seed=3, trace=True)
        alone.reset(RobotState.standing(alone.robot))
        again = _run(alone, n, seed=3, trace=True)
        diff = float(np.max(np.abs(again - ref)))
        assert np.array_equal(again, ref), (
            f"{alone.name}: a used plant reset to the start differs from a new one by {diff:.3e}"
        )
    a, b = make(), make(friction=0.3, dt=2e-3)
    try:
        a.reset(RobotState.standing(a.robot))
        b.reset(RobotState.standing(b.robot, base_pos=(0.0, 0.0, 1.5)))
        rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(4)
        hold_a, hold_b = Holder(a), Holder(b)
        out = []
        for i in range(n):
            a.step(hold_a() + rng_a.normal(0, 2.0, N_JOINTS))
            b.step(hold_b() + rng_b.normal(0, 2.0, N_JOINTS))
            out.append(_trace(a))
            if i == n // 2:  # closing one leaves the other untouched
                b.close()
                b = make()
                b.reset(RobotState.standing(b.robot))
                hold_b = Holder(b)
        diff = float(np.max(np.abs(np.array(out) - ref)))
        assert np.array_equal(np.array(out), ref), (
            f"{a.name}: plant stepped beside another differs from alone by {diff:.3e}"
        )
    finally:
        a.close()
        b.close()


def check_queries(make: PlantFactory, n: int = 50) -> None:
    """Reading a plant does not change its run: a plant asked every read-only query it
    declares (state, contacts, body contacts, foot poses, mass matrix, bias forces) before
    every step runs bit for bit as one that is only stepped (PyBullet's bias forces, e.g.,
    change the world's gravity for one call)."""
    runs = []
    for query in (False, True):
        with make() as plant:
            plant.reset(RobotState.standing(plant.robot))
            hold = Holder(plant)
            rng = np.random.default_rng(9)
            caps = plant.capabilities
            rows = []
            for _ in range(n):
                tau = hold() + rng.normal(0, 2.0, N_JOINTS)
                if query:
                    plant.state()
                    plant.foot_contacts()
                    if "body_contacts" in caps:
                        plant.body_contacts()
                    if "kinematics" in caps:
                        plant.foot_poses()
                    if "forward_dynamics" in caps:
                        plant.bias_forces()
                        plant.mass_matrix()
                plant.step(tau)
                rows.append(plant.state().as_vector())
            runs.append(np.array(rows))
    diff = float(np.max(np.abs(runs[0] - runs[1])))
    assert np.array_equal(runs[0], runs[1]), f"queries changed the run by {diff:.3e}"


def check_joint_limits(make: PlantFactory) -> dict:
    """No engine enforces joint position limits (stridelab's convention: controllers do).
    In the air, the right knee 0.3 rad below its URDF lower limit and moving further at
    1 rad/s under −5 N m: one step's joint accelerations are the limit-free dynamics
    M⁻¹(Sᵀτ − h) (the engine's M and h, core's model without ``forward_dynamics``), and
    0.2 s later the knee is over 1 rad past the limit; the left knee, driven at 3 rad/s
    towards its upper limit, passes it by 0.2 rad within 0.1 s.

    Tolerance 1e-6 of the largest acceleration: both sides are the same rigid-body dynamics
    to round-off (semi-implicit Euler steps velocities by dt times the start-of-step
    accelerations); a limit constraint acting would add an impulse of order 1e2."""
    from ..core.models import FloatingModel
    from ..core.robot import JOINT_NAMES

    with make() as plant:
        robot = plant.robot
        lo, hi = robot.joint_limits()
        k, j = JOINT_NAMES.index("right_knee"), JOINT_NAMES.index("left_knee")
        q = np.zeros(N_JOINTS)
        q[k], q[j] = lo[k] - 0.3, hi[j] - 0.05
        dq = np.zeros(N_JOINTS)
        dq[k], dq[j] = -1.0, 3.0
        s = RobotState((0.0, 0.0, 3.0), (0.0, 0.0, 0.0, 1.0), np.zeros(3), np.zeros(3), q, dq)
        plant.reset(s)
        if "forward_dynamics" in plant.capabilities:
            M, h = plant.mass_matrix(), plant.bias_forces()
        else:
            fm = FloatingModel(robot)
            M, h = fm.mass_matrix(s), fm.bias_forces(s)
        tau = np.zeros(N_JOINTS)
        tau[k], tau[j] = -5.0, 5.0
        plant.step(tau)
        qdd = (plant.state().dq - s.dq) / plant.dt
        ref = np.linalg.solve(M, np.concatenate([np.zeros(6), tau]) - h)[6:]
        err = float(np.abs(qdd - ref).max() / np.abs(ref).max())
        assert err < 1e-6, (
            f"{plant.name}: beyond its URDF limit the knee's acceleration "
            f"differs from the free dynamics by {err:.2e} of the largest"
        )
        t_upper = None
        for i in range(int(round(0.2 / plant.dt))):
            plant.step(tau)
            st = plant.state()
            if t_upper is None and st.q[j] > hi[j] + 0.2:
                t_upper = (i + 2) * plant.dt
        assert st.q[k] < lo[k] - 1.0, (
            f"{plant.name}: the right knee stopped at {st.q[k]:.3f} rad (lower limit {lo[k]:.3f})"
        )
        assert t_upper is not None and t_upper <= 0.1 + 1e-9, (
            f"{plant.name}: the left knee did not pass its upper limit {hi[j]:.3f} by 0.2 rad "
            f"within 0.1 s (at {st.q[j]:.3f} rad after 0.2 s)"
        )
        return {"relative_error": err, "upper_passed_after": t_upper}


def check_body_contacts(make: PlantFactory) -> None:
    """`body_contacts` names the links other than the soles that touch the ground, and only
    those: none while the robot stands, {"torso"} (and no foot contact) for the robot upside
    down with its torso box 2 mm into the ground after one step."""
    with make() as plant:
        plant.require("body_contacts")
        plant.reset(RobotState.standing(plant.robot))
        hold = Holder(plant)
        for _ in range(20):
            plant.step(hold())
            got = plant.body_contacts()
            assert got == frozenset(), f"{plant.name}: standing, body contacts {set(got)}"
        flip = RobotState(
            (0.0, 0.0, 0.4 - 2e-3),
            (1.0, 0.0, 0.0, 0.0),
            np.zeros(3),
            np.zeros(3),
            np.zeros(N_JOINTS),
            np.zeros(N_JOINTS),
        )
        plant.reset(flip)  # upside down: the torso box (0.4 m above the pelvis) hangs below
        plant.step(np.zeros(N_JOINTS))
        got = plant.body_contacts()
        assert got == frozenset({"torso"}), f"{plant.name}: upside down, body contacts {got}"
        c = plant.foot_contacts()
        assert not c["right"].in_contact and not c["left"].in_contact, (
            f"{plant.name}: upside down, a foot reports contact"
        )


def one_leg_posture(robot: RobotParams) -> np.ndarray:
    """Joint angles standing on the right sole alone, at rest: the right leg leans sideways
    by its hip roll (the ankle roll undoing it, so the sole stays flat) until the centre of
    mass is above the sole's centre line (bisection), the left leg folded (its sole about
    5 cm up, flat). A rigid body on a flat sole with its CoM above it rests there."""
    from ..core.models import FloatingModel

    fm = FloatingModel(robot)

    def posture(a: float) -> np.ndarray:
        q = np.zeros(N_JOINTS)
        q[1], q[5], q[8] = a, -a, a  # right hip roll, right ankle roll, left hip roll
        q[9], q[10], q[11] = -0.4, 0.8, -0.4  # left hip pitch, knee, ankle pitch
        return q

    def lateral(a: float) -> float:
        st = fm.standing_state(posture(a))
        return float(fm.com(st)[1] - fm.sole_pose(st, "right").position[1])

    lo, hi = 0.0, 0.3
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if lateral(mid) > 0:
            lo = mid
        else:
            hi = mid
    return posture(0.5 * (lo + hi))


def check_walk_grade(
    make: PlantFactory, hold_time: float = 0.3, drop: float = 2e-3, speed: float = 0.2
) -> dict:
    """What the walking loop needs of contact reports (`core.simulation`, docs/design.md):
    a flat landing is seen as flat, and a loaded single-support sole's contact set stays put.

    At the engine's walk dt (``walk_defaults``, default 1 ms) the robot, standing on its
    right sole alone (`one_leg_posture`), is dropped from ``drop`` (2 mm) at ``speed``
    (0.2 m/s, a landing foot's order) and held by the `stand` controller:

    * landing: within 3 ticks of carrying 5 % of the weight (the loop's touchdown force) the
      sole reports at least ``touchdown_min_points`` (3) contact points — a sole reported on
      an edge is not yet the flat stance foot the walking laws assume;
    * under load, for ``hold_time`` after that: every tick it carries the load on at least 3
      points (the single-support case of walking: with 2 the engine has the sole on an edge,
      and the flat-foot laws turn it about it).

    A double-support stance cannot be asked this: on a rigid LCP two flat soles are
    statically indeterminate, and a vertex solution loads 2 corners of each (measured on the
    Pinocchio backend: 2+2 or 3+3 points, 68 N each). Returns the measured figures."""
    from ..core.simulation import LoopSettings

    ls = LoopSettings()
    probe = make()
    dt = float(getattr(type(probe), "walk_defaults", {}).get("dt", 1e-3))
    probe.close()
    with make(dt=dt) as plant:
        plant.require("contact_points")
        robot = plant.robot
        q_ref = one_leg_posture(robot)
        from ..core.models import FloatingModel

        s = FloatingModel(robot).standing_state(q_ref)
        s = s.replace(
            base_pos=s.base_pos + np.array([0.0, 0.0, drop]),
            base_lin_vel=np.array([0.0, 0.0, -speed]),
        )
        plant.reset(s)
        hold = Holder(plant, q_ref)
        weight = robot.total_mass * G
        loaded = flat = None
        fewest, full, n_hold = 4, 0, int(round(hold_time / dt))
        for k in range(int(round(0.05 / dt)) + n_hold + 3):
            plant.step(hold())
            c = plant.foot_contacts()["right"]
            fz = c.force[2] if c.in_contact else 0.0
            if loaded is None:
                if fz >= ls.touchdown_force * weight:
                    loaded = k
                continue
            if flat is None:
                if len(c.points) >= ls.touchdown_min_points:
                    flat = k - loaded
                assert k - loaded <= 3, (
                    f"{plant.name}: a flat sole landing at {speed} m/s reported "
                    f"{len(c.points)} contact points 3 ticks after taking load "
                    f"(dt = {dt:g}); the walking loop needs {ls.touchdown_min_points}"
                )
                continue
            if k - loaded - flat > n_hold:
                break
            assert c.in_contact and fz > 0.5 * weight, (
                f"{plant.name}: the loaded sole carried {fz:.1f} N at t = {plant.time:.4f} s "
                f"(weight {weight:.1f} N)"
            )
            fewest = min(fewest, len(c.points))
            full += len(c.points) == 4
            assert len(c.points) >= ls.touchdown_min_points, (
                f"{plant.name}: the loaded sole reported {len(c.points)} contact points at "
                f"t = {plant.time:.4f} s (dt = {dt:g}); the walking loop needs "
                f"{ls.touchdown_min_points}"
            )
        assert loaded is not None, f"{plant.name}: the dropped sole never carried load"
        return {
            "dt": dt,
            "ticks_to_flat": flat,
            "fewest_points": fewest,
            "all_four_share": full / max(n_hold, 1),
        }


def check_external_wrench(make: PlantFactory, ticks: int = 5) -> dict:
    """A push (`Plant.push`) is the wrench it says: in the air, gravity off, joints free, a
    force f through a link's centre of mass and a torque τ for ``ticks`` steps change the
    robot's linear momentum by f t and its angular momentum about the centre of mass by
    (c_link − c) × f t + τ t (Newton–Euler of the whole robot; nothing else acts).

    At dt = 0.25 ms, a push of the torso and a 5 times smaller one of the left shin (a light
    link accelerates fast). Tolerances 1e-3 (linear) and 1e-2 (angular) of the impulse: what
    is conserved exactly is the integrator's discrete momentum, not the one evaluated at the
    new state, which differs by O(dt) (measured on the torso, linear: 1.2e-4 on pybullet and
    3.2e-5 on dart at 1 ms, 3.1e-5 and 8e-6 at 0.25 ms; the full push on the shin at 1 ms:
    4.5e-3 on both, which agree to 1e-7); the lever arm also moves while the robot spins
    up. A push on the wrong link, at the wrong point or in a local frame errs by tens of
    percent (DART's ignored force offset put the torso's push 0.2 m low: 74 % of the
    angular impulse off)."""
    import pinocchio as pin

    from ..core.models import FloatingModel

    with make(gravity=0.0, dt=2.5e-4) as plant:
        plant.require("external_wrench")
        robot = plant.robot
        fm = FloatingModel(robot)
        s0 = RobotState.standing(robot, base_pos=(0.0, 0.0, 1.5))
        f0, tau0 = np.array([12.0, -20.0, 30.0]), np.array([1.5, -2.0, 2.5])
        out = {}
        for body, scale in (("torso", 1.0), ("left_shin", 0.2)):
            f, tau = f0 * scale, tau0 * scale
            plant.clear_pushes()
            plant.reset(s0)
            plant.push(body, f, tau, start=0.0, duration=ticks * plant.dt - 1e-12)
            q, v = fm.update(s0)
            pin.ccrba(fm.model, fm.data, q, v)
            c0 = fm.data.com[0].copy()
            fid = fm.model.getFrameId(body)
            jid = fm.model.frames[fid].parentJoint
            lever = fm.data.oMi[jid].act(fm.model.inertias[jid].lever) - c0
            for _ in range(ticks):
                plant.step(np.zeros(N_JOINTS))
            s1 = plant.state()
            q1, v1 = fm.to_pinocchio(s1)
            h = pin.computeCentroidalMomentum(fm.model, fm.data, q1, v1)
            T = ticks * plant.dt
            want = np.concatenate([f * T, np.cross(lever, f) * T + tau * T])
            got = np.concatenate([h.linear, h.angular])
            err_lin = float(np.abs(got[:3] - want[:3]).max() / np.abs(want[:3]).max())
            err_ang = float(np.abs(got[3:] - want[3:]).max() / np.abs(want[3:]).max())
            assert err_lin < 1e-3, (
                f"{plant.name}: push on {body}: linear momentum "
                f"{got[:3]} vs f t = {want[:3]} (rel. {err_lin:.2e})"
            )
            assert err_ang < 1e-2, (
                f"{plant.name}: push on {body}: angular momentum "
                f"{got[3:]} vs {want[3:]} (rel. {err_ang:.2e})"
            )
            # once the window is over nothing pushes: momentum stays
            for _ in range(3):
                plant.step(np.zeros(N_JOINTS))
            q2, v2 = fm.to_pinocchio(plant.state())
            h2 = pin.computeCentroidalMomentum(fm.model, fm.data, q2, v2)
            assert np.allclose(h2.linear, h.linear, rtol=1e-3, atol=1e-6), (
                f"{plant.name}: the push on {body} went on after its window"
            )
            out[body] = (err_lin, err_ang)
        plant.clear_pushes()
        return out


def check_torque_limit(make: PlantFactory) -> dict:
    """The engine applies at most the torque limit (`PlantSettings.torque_limit`), and exactly
    what `Plant.applied_torques` reports.

    In the air (no contact), from a known moving state, one step is commanded 3 times the
    limit on the right knee, −3 times it on the left hip roll and 0.5 times it on the right
    hip pitch (zero elsewhere), under three settings: the robot's limits (the URDF's effort),
    an explicit per-joint limit (40 N m, below the 0.5× command: three joints saturate) and
    ``"none"`` (the engine must apply the full command: its own URDF effort limit must not
    clip behind the base class's back). The joint accelerations of the step, (q̇⁺ − q̇)/dt,
    must be M⁻¹(Sᵀτ_applied − h) with the engine's mass matrix and bias forces at the start
    state (core's model where the engine lacks ``forward_dynamics``: the same URDF).

    Tolerance 1e-6 of the acceleration the 2×limit excess alone would cause: every engine
    steps velocities by dt times the accelerations at the start of the step (semi-implicit
    Euler), so with no contact the difference is the round-off of two mass-matrix solves and
    of the engines' coordinate maps (measured below 1e-9 of it); a limit not applied, or
    applied to another joint, errs by 1 (the whole excess) or more."""
    from ..core.models import FloatingModel

    knee, hip_roll, hip_pitch = 3, 8, 2  # right knee, left hip roll, right hip pitch
    out = {}
    for setting in ("robot", (40.0,) * N_JOINTS, "none"):
        with make(torque_limit=setting) as plant:
            robot = plant.robot
            lim_robot = np.full(N_JOINTS, float(robot.limits.effort))
            lo, hi = robot.joint_limits()
            q0 = 0.3 * (lo + hi) / 2 + 0.1 * (hi - lo) / 2 * np.sin(np.arange(N_JOINTS) + 1.0)
            dq0 = 0.5 * np.cos(np.arange(N_JOINTS))
            s0 = RobotState(
                (0.0, 0.0, 3.0),
                (0.0, 0.0, np.sin(0.1), np.cos(0.1)),
                (0.2, -0.1, 0.0),
                (0.1, 0.2, -0.3),
                q0,
                dq0,
            )
            plant.reset(s0)
            limits = np.asarray(plant.torque_limits, float)
            want_limits = {"robot": lim_robot, "none": np.full(N_JOINTS, np.inf)}.get(
                setting if isinstance(setting, str) else "", np.full(N_JOINTS, 40.0)
            )
            assert limits.shape == (N_JOINTS,) and np.array_equal(limits, want_limits), (
                f"{plant.name}: torque_limits {limits} for torque_limit={setting!r}, "
                f"expected {want_limits}"
            )
            cmd = np.zeros(N_JOINTS)
            cmd[knee], cmd[hip_roll], cmd[hip_pitch] = (
                3 * lim_robot[knee],
                -3 * lim_robot[hip_roll],
                0.5 * lim_robot[hip_pitch],
            )
            if "forward_dynamics" in plant.capabilities:
                M, h = plant.mass_matrix(), plant.bias_forces()
            else:
                fm = FloatingModel(robot)
                M, h = fm.mass_matrix(plant.state()), fm.bias_forces(plant.state())
            v0 = plant.state().generalized_velocity()
            plant.step(cmd)
            applied = np.asarray(plant.applied_torques, float)
            sat = np.asarray(plant.saturated, bool)
            expect = np.clip(cmd, -limits, limits)
            assert np.array_equal(applied, expect), (
                f"{plant.name}: applied_torques {applied} for command {cmd} and limits "
                f"{limits}, expected {expect}"
            )
            assert np.array_equal(sat, np.abs(cmd) > limits), (
                f"{plant.name}: saturated {sat} for command {cmd} and limits {limits}"
            )
            a = (plant.state().generalized_velocity() - v0)[6:] / plant.dt

            def accel(tau, M=M, h=h):
                return np.linalg.solve(M, np.concatenate([np.zeros(6), tau]) - h)[6:]

            a_lim = accel(applied)
            excess = np.abs(accel(cmd) - accel(np.clip(cmd, -lim_robot, lim_robot))).max()
            err = float(np.abs(a - a_lim).max() / excess)
            assert err < 1e-6, (
                f"{plant.name}: with torque_limit={setting!r} the joint accelerations differ "
                f"from those of the applied torques by {err:.2e} of the limit's excess "
                f"(commanding 3x the limit; the engine must apply {applied[knee]:g} N m on "
                "the right knee)"
            )
            out[setting if isinstance(setting, str) else "per_joint"] = err
    return out


def check_options(make: PlantFactory) -> dict:
    """The backend's declared options (`Plant.option_specs`) are what it takes: the table's
    defaults are `default_options` and the plant's options; every default passes its own
    row; a value outside a row (an unknown choice, a number beyond the range, a non-bool, a
    string for a number) is refused at construction in one line naming the option; an
    unknown name is refused naming the valid ones. Returns how many rows were tried."""
    from ..core.errors import InvalidInput

    probe = make()
    cls, robot, settings = type(probe), probe.robot, probe.settings
    try:
        assert probe.options == cls.default_options, (
            f"{cls.name}: plant options {probe.options} != default_options"
        )
    finally:
        probe.close()

    def construct(options: dict) -> None:
        cls(robot, settings, **options).close()

    specs = cls.option_specs
    if specs:
        assert {o.name: o.default for o in specs} == cls.default_options, (
            f"{cls.name}: option_specs defaults differ from default_options"
        )
    bad_values = {
        "choice": ["no-such-choice"],
        "bool": ["yes", 1],
        "int": ["1", 1.5, True],
        "float": ["1.0", float("nan"), True],
    }
    tried = 0
    for o in specs:
        o.check(o.default)
        bad = list(bad_values.get(o.kind, []))
        if o.kind in ("int", "float"):
            if o.low > -np.inf:
                bad.append(o.low - 1)
            if o.high < np.inf:
                bad.append(o.high + 1)
        for v in bad:
            try:
                construct({o.name: v})
            except InvalidInput as e:
                msg = str(e)
                assert o.name in msg and "\n" not in msg, (
                    f"{cls.name}: option {o.name}={v!r} refused with {msg!r}"
                )
                tried += 1
            else:
                raise AssertionError(f"{cls.name}: option {o.name}={v!r} was accepted")
    try:
        construct({"no_such_option": 1})
    except InvalidInput as e:
        msg = str(e)
        assert "no_such_option" in msg and all(k in msg for k in cls.default_options), (
            f"{cls.name}: an unknown option's message does not name the valid ones: {msg}"
        )
    else:
        raise AssertionError(f"{cls.name}: an unknown option name was accepted")
    return {"rows": len(specs), "refused": tried}


def check_lifecycle(make: PlantFactory) -> None:
    """`close` is idempotent and final: after it every interface member raises
    `SimulationFailed` (one line, saying the plant is closed), a second close does nothing."""
    from ..core.errors import SimulationFailed

    plant = make()
    plant.reset(RobotState.standing(plant.robot))
    plant.step(np.zeros(N_JOINTS))
    plant.close()
    plant.close()
    calls = {
        "step": lambda: plant.step(np.zeros(N_JOINTS)),
        "reset": lambda: plant.reset(RobotState.standing(plant.robot)),
        "state": plant.state,
        "foot_contacts": plant.foot_contacts,
    }
    optional = {
        "body_contacts": ("body_contacts", plant.body_contacts),
        "foot_poses": ("kinematics", plant.foot_poses),
        "snapshot": ("snapshot", plant.snapshot),
        "mass_matrix": ("forward_dynamics", plant.mass_matrix),
        "bias_forces": ("forward_dynamics", plant.bias_forces),
    }
    for name, (cap, fn) in optional.items():
        if cap in plant.capabilities:
            calls[name] = fn
    for name, fn in calls.items():
        try:
            fn()
        except SimulationFailed as e:
            assert "closed" in str(e) and "\n" not in str(e), f"{plant.name}.{name}: {e}"
        else:
            raise AssertionError(f"{plant.name}: {name}() worked on a closed plant")


CHECKS = {
    "interface": check_interface,
    "options": check_options,
    "lifecycle": check_lifecycle,
    "queries": check_queries,
    "joint_limits": check_joint_limits,
    "body_contacts": check_body_contacts,
    "external_wrench": check_external_wrench,
    "torque_limit": check_torque_limit,
    "walk_grade": check_walk_grade,
    "round_trip": check_round_trip,
    "free_fall": check_free_fall,
    "standing_force": check_standing_force,
    "snapshot": check_snapshot,
    "independence": check_independence,
}


def run_all(make: PlantFactory) -> dict[str, object]:
    """Run every check; returns {check: result}. Raises on the first failure."""
    return {name: fn(make) for name, fn in CHECKS.items()}
