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


def random_state(rng: np.random.Generator, robot: RobotParams) -> RobotState:
    """A floating state with every component non-trivial (for round-trip checks)."""
    lo, hi = robot.joint_limits()
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    return RobotState(
        rng.uniform(-1, 1, 3) + np.array([0, 0, 2.0]),
        quat,
        rng.uniform(-1, 1, 3),
        rng.uniform(-2, 2, 3),
        rng.uniform(lo, hi),
        rng.uniform(-3, 3, N_JOINTS),
    )


def check_round_trip(make: PlantFactory, n: int = 20, seed: int = 0) -> float:
    """reset(state) -> state() returns the same numbers. Returns the worst error.

    Tolerance 1e-9: the mappings (inertial frame offsets, rotation vectors, local/world
    velocities) are a few floating-point operations on O(1) numbers; 1e-9 leaves room for
    rotation-vector <-> quaternion conversions near pi while catching any convention error,
    which shows up at O(0.01) or more.
    """
    rng = np.random.default_rng(seed)
    with make() as plant:
        worst = 0.0
        for _ in range(n):
            s = random_state(rng, plant.robot)
            plant.reset(s)
            r = plant.state()
            b = r.as_vector()
            if np.dot(r.base_quat, s.base_quat) < 0:
                b[3:7] *= -1
            err = float(np.max(np.abs(b - s.as_vector())))
            worst = max(worst, err)
            assert err < 1e-9, f"{plant.name}: round trip error {err:.3e} for {s}"
        assert plant.time == 0.0, f"{plant.name}: reset must set time to 0, got {plant.time}"
    return worst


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
        s0 = RobotState((0.1, -0.2, 3.0), (0, 0, 0, 1), np.zeros(3), np.zeros(3), q0,
                        np.zeros(N_JOINTS))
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


def _run(plant: Plant, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    hold = Holder(plant)
    out = []
    for _ in range(n):
        tau = hold() + rng.normal(0, 2.0, N_JOINTS)
        plant.step(tau)
        out.append(plant.state().as_vector())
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
        for what, foreign in (("an object", object()),
                              ("another backend", dataclasses.replace(snap, backend="other")),
                              ("another robot", dataclasses.replace(snap, robot="0" * 16)),
                              ("another dt", dataclasses.replace(snap, dt=2 * snap.dt)),
                              ("another ground", dataclasses.replace(snap, ground=other_ground))):
            try:
                plant.restore(foreign)
            except InvalidInput as e:
                assert "\n" not in str(e), f"{plant.name}: restore of {what}: {e}"
            else:
                raise AssertionError(f"{plant.name}: restore accepted a snapshot of {what}")
        t0 = plant.time
        a = _run(plant, n, seed=2)
        plant.restore(snap)
        assert plant.time == t0, f"{plant.name}: restore gave time {plant.time}, expected {t0}"
        b = _run(plant, n, seed=2)
        diff = float(np.max(np.abs(a - b)))
        assert np.array_equal(a, b), f"{plant.name}: restored run differs by {diff:.3e}"


def check_independence(make: PlantFactory, n: int = 100) -> None:
    """Two plants in one process, stepped in turn, each give what it gives alone."""
    with make() as alone:
        alone.reset(RobotState.standing(alone.robot))
        ref = _run(alone, n, seed=3)
    a, b = make(), make()
    try:
        a.reset(RobotState.standing(a.robot))
        b.reset(RobotState.standing(b.robot, base_pos=(0.0, 0.0, 1.5)))
        rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(4)
        hold_a, hold_b = Holder(a), Holder(b)
        out = []
        for _ in range(n):
            a.step(hold_a() + rng_a.normal(0, 2.0, N_JOINTS))
            b.step(hold_b() + rng_b.normal(0, 2.0, N_JOINTS))
            out.append(a.state().as_vector())
        diff = float(np.max(np.abs(np.array(out) - ref)))
        assert np.array_equal(np.array(out), ref), (
            f"{a.name}: plant stepped beside another differs from alone by {diff:.3e}"
        )
    finally:
        a.close()
        b.close()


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


def check_walk_grade(make: PlantFactory, hold_time: float = 0.3, drop: float = 2e-3,
                     speed: float = 0.2) -> dict:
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
        s = s.replace(base_pos=s.base_pos + np.array([0.0, 0.0, drop]),
                      base_lin_vel=np.array([0.0, 0.0, -speed]))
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
                    f"(dt = {dt:g}); the walking loop needs {ls.touchdown_min_points}")
                continue
            if k - loaded - flat > n_hold:
                break
            assert c.in_contact and fz > 0.5 * weight, (
                f"{plant.name}: the loaded sole carried {fz:.1f} N at t = {plant.time:.4f} s "
                f"(weight {weight:.1f} N)")
            fewest = min(fewest, len(c.points))
            full += len(c.points) == 4
            assert len(c.points) >= ls.touchdown_min_points, (
                f"{plant.name}: the loaded sole reported {len(c.points)} contact points at "
                f"t = {plant.time:.4f} s (dt = {dt:g}); the walking loop needs "
                f"{ls.touchdown_min_points}")
        assert loaded is not None, f"{plant.name}: the dropped sole never carried load"
        return {"dt": dt, "ticks_to_flat": flat, "fewest_points": fewest,
                "all_four_share": full / max(n_hold, 1)}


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
            assert err_lin < 1e-3, (f"{plant.name}: push on {body}: linear momentum "
                                    f"{got[:3]} vs f t = {want[:3]} (rel. {err_lin:.2e})")
            assert err_ang < 1e-2, (f"{plant.name}: push on {body}: angular momentum "
                                    f"{got[3:]} vs {want[3:]} (rel. {err_ang:.2e})")
            # once the window is over nothing pushes: momentum stays
            for _ in range(3):
                plant.step(np.zeros(N_JOINTS))
            q2, v2 = fm.to_pinocchio(plant.state())
            h2 = pin.computeCentroidalMomentum(fm.model, fm.data, q2, v2)
            assert np.allclose(h2.linear, h.linear, rtol=1e-3, atol=1e-6), (
                f"{plant.name}: the push on {body} went on after its window")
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
            s0 = RobotState((0.0, 0.0, 3.0), (0.0, 0.0, np.sin(0.1), np.cos(0.1)),
                            (0.2, -0.1, 0.0), (0.1, 0.2, -0.3), q0, dq0)
            plant.reset(s0)
            limits = np.asarray(plant.torque_limits, float)
            want_limits = {"robot": lim_robot, "none": np.full(N_JOINTS, np.inf)}.get(
                setting if isinstance(setting, str) else "", np.full(N_JOINTS, 40.0))
            assert limits.shape == (N_JOINTS,) and np.array_equal(limits, want_limits), (
                f"{plant.name}: torque_limits {limits} for torque_limit={setting!r}, "
                f"expected {want_limits}")
            cmd = np.zeros(N_JOINTS)
            cmd[knee], cmd[hip_roll], cmd[hip_pitch] = (3 * lim_robot[knee],
                                                        -3 * lim_robot[hip_roll],
                                                        0.5 * lim_robot[hip_pitch])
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
                f"{limits}, expected {expect}")
            assert np.array_equal(sat, np.abs(cmd) > limits), (
                f"{plant.name}: saturated {sat} for command {cmd} and limits {limits}")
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
                "the right knee)")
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
    cls = type(probe)
    try:
        assert probe.options == cls.default_options, (
            f"{cls.name}: plant options {probe.options} != default_options")
    finally:
        probe.close()
    specs = cls.option_specs
    if specs:
        assert {o.name: o.default for o in specs} == cls.default_options, (
            f"{cls.name}: option_specs defaults differ from default_options")
    bad_values = {"choice": ["no-such-choice"], "bool": ["yes", 1],
                  "int": ["1", 1.5, True], "float": ["1.0", float("nan"), True]}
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
                _construct(make, {o.name: v})
            except InvalidInput as e:
                msg = str(e)
                assert o.name in msg and "\n" not in msg, (
                    f"{cls.name}: option {o.name}={v!r} refused with {msg!r}")
                tried += 1
            else:
                raise AssertionError(f"{cls.name}: option {o.name}={v!r} was accepted")
    try:
        _construct(make, {"no_such_option": 1})
    except InvalidInput as e:
        assert "no_such_option" in str(e) and "valid" in str(e)
    else:
        raise AssertionError(f"{cls.name}: an unknown option name was accepted")
    return {"rows": len(specs), "refused": tried}


def _construct(make: PlantFactory, options: dict) -> None:
    """Build a plant of ``make``'s class and settings with ``options`` (closed at once)."""
    probe = make()
    cls, robot, settings = type(probe), probe.robot, probe.settings
    probe.close()
    cls(robot, settings, **options).close()


def check_lifecycle(make: PlantFactory) -> None:
    """`close` is idempotent and final: after it every interface member raises
    `SimulationFailed` (one line, saying the plant is closed), a second close does nothing."""
    from ..core.errors import SimulationFailed

    plant = make()
    plant.reset(RobotState.standing(plant.robot))
    plant.step(np.zeros(N_JOINTS))
    plant.close()
    plant.close()
    calls = {"step": lambda: plant.step(np.zeros(N_JOINTS)),
             "reset": lambda: plant.reset(RobotState.standing(plant.robot)),
             "state": plant.state, "foot_contacts": plant.foot_contacts}
    optional = {"body_contacts": ("body_contacts", plant.body_contacts),
                "foot_poses": ("kinematics", plant.foot_poses),
                "snapshot": ("snapshot", plant.snapshot),
                "mass_matrix": ("forward_dynamics", plant.mass_matrix),
                "bias_forces": ("forward_dynamics", plant.bias_forces)}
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
    "options": check_options,
    "lifecycle": check_lifecycle,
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
