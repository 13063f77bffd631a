"""The DART backend: coordinates, free dynamics, contact, snapshots, options and failures.

Joint PD used throughout: Kp = 2000 N m/rad on every joint; Kd = 50 N m s/rad capped per joint
at 0.5 m_j / dt, m_j = 1 / (M⁻¹)_jj the smallest effective inertia of joint j (the floating,
contact-free mass matrix of the reference model). Reason: a damper applied explicitly (as any
controller's torque is) on an inertia m is stable only for Kd dt / m < 2, and this robot has
light distal modes: the ankle roll carries 1.2e-3 kg m², the straight leg's twist mode (hip
yaw against ankle yaw) 5.7e-3 kg m². With Kd = 50 everywhere the standing robot diverges in
20 ms on DART (measured), on any engine that steps explicitly.
"""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.backends.dart import COLLISION_DETECTORS, DartPlant, DartSnapshot
from stridelab.core.contact_geometry import cop_from_points, zmp_from_wrench
from stridelab.core.errors import (
    CapabilityMissing,
    InvalidInput,
    SimulationFailed,
    SolverFailure,
)
from stridelab.core.models import FloatingModel
from stridelab.core.plant import GroundModel, PlantSettings, Snapshot
from stridelab.core.registry import make_plant
from stridelab.core.robot import FOOT_LINKS, JOINT_NAMES, N_JOINTS, SIDES, RobotParams
from stridelab.core.state import RobotState
from stridelab.testing import strategies as sls

ROBOT = RobotParams()
MODEL = FloatingModel(ROBOT)
MG = ROBOT.total_mass * 9.81
DT = PlantSettings().dt


def _kd(dt: float) -> np.ndarray:
    M = MODEL.mass_matrix(RobotState.standing(ROBOT))
    m = 1.0 / np.diag(np.linalg.inv(M))[6:]
    return np.minimum(50.0, 0.5 * m / dt)


KP, KD = 2000.0, _kd(DT)


def pd(plant, q_ref=None, extra=None):
    s = plant.state()
    q_ref = np.zeros(N_JOINTS) if q_ref is None else q_ref
    tau = -KP * (s.q - q_ref) - KD * s.dq
    return tau if extra is None else tau + extra


def run(plant, n, q_ref=None, extra=None):
    for _ in range(n):
        plant.step(pd(plant, q_ref, extra))


def dart_velocity(plant, state: RobotState) -> np.ndarray:
    """DART's generalized velocity of a state from the state alone, in the FreeJoint frame
    the plant found (world in dartpy 6.20, body in older DART); joints in canonical order."""
    Rt = state.rotation.T
    w = Rt @ state.base_ang_vel if plant._body_ang else state.base_ang_vel
    v = Rt @ state.base_lin_vel if plant._body_lin else state.base_lin_vel
    return np.concatenate([w, v, state.dq])


def test_free_joint_velocities_are_world_frame_in_this_dartpy():
    """dartpy 6.20's FreeJoint velocities are [ω, v] in world coordinates (measured; the
    backend handles body-frame ones too)."""
    import dartpy

    with make_plant("dart") as p:
        if dartpy.__version__.startswith("6.20"):
            assert (p._body_ang, p._body_lin) == (False, False)


# ---------------------------------------------------------------------- construction
def test_registered_and_loads_the_urdf_exactly():
    with make_plant("dart") as p:
        assert isinstance(p, DartPlant) and p.name == "dart"
        assert p.options == DartPlant.default_options
        assert {
            "rigid_contact",
            "snapshot",
            "contact_points",
            "body_contacts",
            "forward_dynamics",
        } <= p.capabilities
        assert "soft_contact" not in p.capabilities
        sk = p._skel
        assert sk.getRootJoint().getType() == "FreeJoint"
        # every link keeps its URDF mass (DART gives default masses to links without
        # <inertial>; ours all have one). 1e-12: the masses are parsed from repr()-printed
        # floats and summed over 15 links.
        assert sk.getMass() == pytest.approx(ROBOT.total_mass, rel=1e-12, abs=0)
        masses = {
            sk.getBodyNode(i).getName(): sk.getBodyNode(i).getMass()
            for i in range(sk.getNumBodyNodes())
        }
        assert masses["torso"] == ROBOT.torso.mass
        assert masses["left_thigh"] == ROBOT.thigh.mass
        assert masses["right_foot"] == ROBOT.foot.mass
        assert masses["right_hip_roll_link"] == ROBOT.housing.mass
        for name in JOINT_NAMES:
            j = sk.getJoint(name)
            assert j.getActuatorType().name == "FORCE"
            assert not j.areLimitsEnforced()
            assert (
                j.getDampingCoefficient(0),
                j.getSpringStiffness(0),
                j.getCoulombFriction(0),
            ) == (0.0, 0.0, 0.0)
        assert not p._world.getDeactivationOptions().mEnabled


def test_soft_ground_is_refused():
    """DART declares no soft_contact (option names and values, bad torques and closing are
    the conformance suite's `options`, `interface` and `lifecycle`)."""
    with pytest.raises(CapabilityMissing, match="soft_contact"):
        make_plant("dart", settings=PlantSettings(ground=GroundModel("soft")))


# ---------------------------------------------------------------------- coordinates
@pytest.fixture(scope="module")
def air():
    """One plant shared by the property tests (each resets it); without torque limits, so
    that the engine's own handling of torques beyond the URDF effort is what is measured."""
    p = DartPlant(ROBOT, PlantSettings(torque_limit="none"))
    yield p
    p.close()


@settings(max_examples=30, deadline=None)
@given(s=sls.robot_states(ROBOT))
def test_dart_frames_match_the_reference_model(air, s):
    """The torso frame DART builds from the FreeJoint coordinates is the state's base pose
    and twist, and the feet land where the reference model puts them (joint mapping by name
    and the kinematics of the URDF)."""
    air.reset(s)
    torso = air._skel.getBodyNode("torso")
    T = torso.getTransform()
    # 2e-10: DART's exponential map switches to its second-order series, I + W + W²/2, for
    # rotation vectors up to 1e-3 rad, which errs by up to 1.35e-10 (measured, at 1e-3);
    # elsewhere it agrees with the quaternion's matrix to 1e-16
    np.testing.assert_allclose(T.rotation(), s.rotation, atol=2e-10)
    np.testing.assert_allclose(T.translation(), s.base_pos, atol=1e-12)
    np.testing.assert_allclose(torso.getLinearVelocity(), s.base_lin_vel, atol=1e-12)
    np.testing.assert_allclose(torso.getAngularVelocity(), s.base_ang_vel, atol=1e-12)
    for side in SIDES:
        foot = air._skel.getBodyNode(FOOT_LINKS[side]).getTransform()
        ref = MODEL.sole_pose(s, side)
        # 1e-12 + the torso's 1.35e-10 (above) carried over a lever of up to 1 m: two
        # forward-kinematics codes through 8 joints on O(1) m
        np.testing.assert_allclose(foot.rotation(), ref.rotation, atol=2e-10)
        sole = foot.rotation() @ ROBOT.sole_center_in_foot() + foot.translation()
        np.testing.assert_allclose(sole, ref.position, atol=2e-10)
        assert np.allclose(air.foot_contacts()[side].origin, ref.position, atol=2e-10)


@settings(max_examples=25, deadline=None)
@given(
    s=sls.robot_states(
        ROBOT, max_lin_vel=2.0, max_ang_vel=4.0, max_joint_vel=15.0, height=(5.0, 6.0)
    ),
    tau=st.lists(st.floats(-400.0, 400.0), min_size=N_JOINTS, max_size=N_JOINTS).map(np.array),
)
def test_one_step_in_the_air_is_the_free_dynamics(air, s, tau):
    """DART's step in the air is semi-implicit Euler on the free dynamics: the velocity
    change over dt is the reference model's acceleration, torques above the URDF effort
    (150 N m) and joint rates above its velocity limit (10 rad/s) included."""
    air.reset(s)
    air.step(tau)
    s1 = air.state()
    xdot = MODEL.forward_dynamics(s, tau)
    R = s.rotation
    w_b = R.T @ s.base_ang_vel
    v_b = R.T @ s.base_lin_vel
    # ν = T x: ν̇ = T ẋ + Ṫ x; world-frame FreeJoint: T constant; body-frame: T = R^T blocks
    # and Ṫ x = [0, -ω_b × v_b, 0]
    wdot = R.T @ xdot[3:6] if air._body_ang else xdot[3:6]
    vdot = R.T @ xdot[0:3] - np.cross(w_b, v_b) if air._body_lin else xdot[0:3]
    nudot = np.concatenate([wdot, vdot, xdot[6:]])
    measured = (dart_velocity(air, s1) - dart_velocity(air, s)) / air.dt
    # 1e-6 rad/s² on accelerations of up to ~1e5: the two dynamics codes agree to ~1e-12
    # relative, and differencing velocities over dt = 1e-3 loses three digits more
    np.testing.assert_allclose(measured, nudot, rtol=1e-9, atol=1e-6)
    assert not air.foot_contacts()["right"].in_contact


# ---------------------------------------------------------------------- standing
@pytest.fixture(scope="module")
def standing():
    """The robot placed with its soles exactly on z = 0, joints held by the PD, after 0.5 s;
    then 0.2 s of contact reports."""
    p = make_plant("dart")
    p.reset(RobotState.standing(ROBOT))
    run(p, 500)
    reports = []
    for _ in range(200):
        p.step(pd(p))
        reports.append((p.state(), p.foot_contacts(), p.generalized_contact_forces()))
    yield p, reports
    p.close()


def test_standing_carries_the_weight(standing):
    p, reports = standing
    fz = np.array([sum(c[s].force[2] for s in SIDES) for _, c, _ in reports])
    # 1e-5 relative (2.7 mN) on the mean and on every step: a step's normal force differs
    # from m g by the change of vertical momentum, m Δv_z / dt (the torso moves relative to
    # the CoM only by the PD's residual sway); at rest Δv_z < 1e-8 m/s per step (measured
    # 6e-9, DART's penetration correction included), i.e. under 1e-6 of m g. Measured
    # force errors: mean 3e-7, worst step 7e-7.
    assert abs(fz.mean() - MG) / MG < 1e-5
    assert np.max(np.abs(fz - MG)) / MG < 1e-5
    for _, c, _ in reports:
        for side in SIDES:
            assert c[side].in_contact and len(c[side].points) == 4
            # each sole carries half the weight (symmetric stance), 1e-5 relative like the
            # total (measured 7e-7)
            assert c[side].force[2] == pytest.approx(MG / 2, rel=1e-5)
    assert p.body_contacts() == frozenset()


def test_standing_contact_points_are_the_sole_corners(standing):
    p, reports = standing
    s, c, _ = reports[-1]
    for side in SIDES:
        corners = MODEL.sole_corners(s, side)
        pts = np.array([q.position for q in c[side].points])
        for corner in corners:
            # 1e-6 m: the corner positions agree to round-off in x, y; z is the penetration
            # depth DART tolerates at rest (~4e-7 m, measured)
            assert np.min(np.linalg.norm(pts - corner, axis=1)) < 1e-6
        for q in c[side].points:
            np.testing.assert_allclose(q.normal, [0.0, 0.0, 1.0], atol=1e-12)
            assert q.normal_force > 0


def test_centre_of_pressure_is_the_zmp_and_inside_the_support(standing):
    p, reports = standing
    for s, c, _ in reports[::20]:
        pts = np.array([q.position for sd in SIDES for q in c[sd].points])
        frc = np.array([q.force for sd in SIDES for q in c[sd].points])
        cop = cop_from_points(pts, frc)
        # the ZMP of the net wrench of both feet, about a point on the ground
        o = c["right"].origin
        total = c["right"].wrench.copy()
        lw = c["left"].wrench
        total[:3] += lw[:3]
        total[3:] += lw[3:] + np.cross(c["left"].origin - o, lw[:3])
        zmp = zmp_from_wrench(total, o)
        # 1e-9 m: the same numbers summed two ways; the only difference is the height of the
        # points (depth ~4e-7 m) times the friction force over the normal force (~1e-6)
        np.testing.assert_allclose(cop[:2], zmp[:2], atol=1e-9)
        for side in SIDES:
            cp = cop_from_points(
                [q.position for q in c[side].points], [q.force for q in c[side].points]
            )
            zp = zmp_from_wrench(c[side].wrench, c[side].origin)
            np.testing.assert_allclose(cp[:2], zp[:2], atol=1e-9)
        # inside the support polygon (the two soles' hull) with margin, and where a robot at
        # rest puts it: under its centre of mass (1 mm: the residual sway of the PD-held
        # stance accelerates the CoM by under 1e-2 m/s², times h / g ~ 0.06 s² -> 0.6 mm)
        half_x = ROBOT.foot_length / 2
        half_y = ROBOT.hip_width / 2 + ROBOT.foot_width / 2
        assert abs(cop[0]) < half_x - 0.05 and abs(cop[1]) < half_y - 0.05
        com = MODEL.com(s)
        np.testing.assert_allclose(zmp[:2], com[:2], atol=1e-3)


def test_point_forces_agree_with_darts_generalized_constraint_force(standing):
    """Σ J_pointᵀ f over the reported points equals DART's own generalized constraint
    force, built from the bodies' constraint impulses (independent of the collision
    result's force field), in RobotState.generalized_velocity coordinates."""
    p, reports = standing
    model, data = MODEL.model, MODEL.data
    for s, c, tau_c in reports[::50]:
        qp, _ = MODEL.to_pinocchio(s)
        pin.computeJointJacobians(model, data, qp)
        pin.updateFramePlacements(model, data)
        T = MODEL.velocity_map(s)
        pred = np.zeros(20)
        for side in SIDES:
            fid = MODEL.foot_frame[side]
            J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            o = data.oMf[fid].translation
            for q in c[side].points:
                Jp = J[:3] - pin.skew(q.position - o) @ J[3:]
                pred += (Jp @ T).T @ q.force
        # 1e-6 N (N m) on entries up to 272 N: the impulses are mapped with the Jacobians
        # after the step and the points are taken before it; at rest that shift is ~1e-9 m
        np.testing.assert_allclose(tau_c, pred, atol=1e-6)
        assert tau_c[2] == pytest.approx(MG, rel=1e-5)


@pytest.mark.parametrize("detector", COLLISION_DETECTORS)
def test_flat_drop_comes_to_rest_on_both_soles(detector):
    """A flat drop from 3 cm: every detector gives the four sole corners per foot."""
    with make_plant("dart", collision_detector=detector) as p:
        p.reset(RobotState.standing(ROBOT, base_pos=(0.0, 0.0, ROBOT.leg_length + 0.03)))
        counts = []
        for _ in range(700):
            p.step(pd(p))
            c = p.foot_contacts()
            counts.append(tuple(len(c[sd].points) for sd in SIDES))
        landed = [k for k in counts if k != (0, 0)]
        # free fall of 3 cm takes 78 ms; the soles land flat together
        assert counts.index(landed[0]) == pytest.approx(78, abs=2)
        assert set(landed) == {(4, 4)}
        s = p.state()
        # at rest after 0.62 s on the ground: 1e-4 m/s (rad/s). What remains is DART's
        # penetration correction, v = ERP · depth / dt with ERP = 0.01: the 0.77 mm the soles
        # sink in the landing step decays at 10 /s, to ~2e-6 m (2e-5 m/s) by then
        assert np.max(np.abs(s.generalized_velocity())) < 1e-4
        fz = sum(c[sd].force[2] for sd in SIDES)
        assert fz == pytest.approx(MG, rel=1e-4)  # the weight, as when standing (see above)
        assert p.body_contacts() == frozenset()


def _tilted_on_toes(depth: float = 5e-4) -> RobotState:
    q = np.array([0.0, np.sin(0.025), 0.0, np.cos(0.025)])  # 0.05 rad pitch, toes down
    s = RobotState.standing(ROBOT).replace(base_quat=q)
    low = min(MODEL.sole_corners(s, sd)[:, 2].min() for sd in SIDES)
    return s.replace(base_pos=s.base_pos - np.array([0.0, 0.0, low + depth]))


@pytest.mark.parametrize("detector, expected", [("ode", 2), ("fcl", 2), ("bullet", 2), ("dart", 4)])
def test_toe_edge_contact_points_per_detector(detector, expected):
    """On a toe edge the true contacts are its two corners; DART's own detector adds two
    depth-0 points where the tilted sole crosses the ground (why ODE is the default)."""
    with make_plant("dart", collision_detector=detector) as p:
        p.reset(_tilted_on_toes())
        p.step(np.zeros(N_JOINTS))
        c = p.foot_contacts()
        assert [len(c[sd].points) for sd in SIDES] == [expected, expected]
        toe_x = MODEL.sole_corners(_tilted_on_toes(), "right")[0, 0]
        if detector != "dart":
            for sd in SIDES:
                for q in c[sd].points:
                    # 1e-4 m: the toe corners, up to the 0.5 mm penetration along the tilt
                    assert abs(q.position[0] - toe_x) < 1e-4


# ---------------------------------------------------------------------- friction
def _sliding(vel, solver, friction=0.1):
    """The robot launched along ``vel`` on both flat soles, 20 ms of sliding. μ = 0.1:
    friction at the soles decelerates the body and shifts the centre of pressure forwards by
    μ h (8.5 cm for the CoM height h ~ 0.85 m), still inside the half sole (10.35 cm); with
    μ = 0.7 the robot tips onto its toes at once. Returns per-foot |F_t| / F_n and, per
    point, (|f_x|, |f_y|, f_n)."""
    with make_plant("dart", settings=PlantSettings(friction=friction), lcp_solver=solver) as p:
        p.reset(RobotState.standing(ROBOT).replace(base_lin_vel=vel))
        feet, points = [], []
        p.step(pd(p))  # soles exactly at z = 0 touch after the first step's fall of 1e-5 m
        for _ in range(20):
            p.step(pd(p))
            s = p.state()
            c = p.foot_contacts()
            for sd in SIDES:
                assert len(c[sd].points) == 4
                assert np.linalg.norm(MODEL.sole_twist(s, sd)[:2]) > 0.05  # still sliding
                f = c[sd].force
                feet.append(np.linalg.norm(f[:2]) / f[2])
                points += [(abs(q.force[0]), abs(q.force[1]), q.normal_force) for q in c[sd].points]
        return np.array(feet), np.array(points)


# per-foot tolerances, measured: Dantzig 1.3e-3, PGS 1e-5 (see the next two tests for why)
@pytest.mark.parametrize("solver, rtol", [("dantzig", 3e-3), ("pgs", 1e-4)])
def test_sliding_foot_friction_is_mu_times_its_load(solver, rtol):
    """A foot sliding along x, a friction-pyramid axis: |F_t| = μ F_n."""
    feet, _ = _sliding((0.6, 0.0, 0.0), solver)
    np.testing.assert_allclose(feet, 0.1, rtol=rtol)


def test_pgs_friction_is_the_pyramid_at_every_point():
    """PGS clamps each friction component to μ times its point's normal force: a friction
    pyramid with axes x, y. 1e-3 relative: PGS stops when no impulse changes by more than
    1e-3 of itself in a sweep, so the final normal can differ that much from the one the
    friction was clamped to (measured: within 1e-5). Sliding diagonally, a foot feels √2 μ:
    the pyramid's corner, not the cone."""
    for vel in ((0.6, 0.0, 0.0), (0.0, 0.6, 0.0), (0.6, 0.6, 0.0)):
        feet, pts = _sliding(vel, "pgs")
        fx, fy, fn = pts.T
        assert np.all(fx <= 0.1 * fn * (1 + 1e-3)) and np.all(fy <= 0.1 * fn * (1 + 1e-3))
    np.testing.assert_allclose(feet, 0.1 * np.sqrt(2), rtol=1e-4)


def test_dantzig_friction_bounds_are_only_approximate():
    """DART's Dantzig solver (ODE's) fixes each friction bound from the normal impulse when
    the friction variable enters the pivoting and does not update it as the normals change,
    so single points exceed μ f_n (measured per axis: up to 1.06 μ sliding along x, 1.32 μ
    along y, 1.8 μ diagonally) while the foot's total stays at μ F_n along x (previous
    test). Recorded here so that a change in DART shows; use lcp_solver='pgs' where the
    per-point bound matters."""
    _, pts = _sliding((0.6, 0.0, 0.0), "dantzig")
    fx, _, fn = pts.T
    ratio = fx / fn
    assert ratio.max() > 0.1 * 1.01 and ratio.max() < 0.1 * 1.2


def test_light_tangential_load_does_not_slide():
    """Hip-roll torques push the feet apart: ±20 N m make about 25 N of friction per sole,
    well inside μ f_n = 95 N; the soles stick. ±150 N m exceed it and they slide."""

    def spread(tau_roll):
        extra = np.zeros(N_JOINTS)
        extra[JOINT_NAMES.index("right_hip_roll")] = -tau_roll
        extra[JOINT_NAMES.index("left_hip_roll")] = tau_roll
        with make_plant("dart") as p:
            p.reset(RobotState.standing(ROBOT))
            run(p, 100)
            s0 = p.state()
            run(p, 300, extra=extra)
            s1 = p.state()
            c = p.foot_contacts()
            moved = max(
                np.linalg.norm(
                    MODEL.sole_pose(s1, sd).position[:2] - MODEL.sole_pose(s0, sd).position[:2]
                )
                for sd in SIDES
            )
            ratio = max(np.linalg.norm(c[sd].force[:2]) / c[sd].force[2] for sd in SIDES)
            return moved, ratio

    moved, ratio = spread(20.0)
    # 1e-6 m over 0.3 s: sticking contacts have zero tangential velocity up to the LCP's
    # constraint-force mixing (1e-5 relative compliance)
    assert moved < 1e-6 and 0.1 < ratio < 0.7
    moved, _ = spread(150.0)
    assert moved > 1e-3


# ---------------------------------------------------------------------- snapshots, worlds
def _trajectory(p, n, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p.step(pd(p) + rng.normal(0.0, 5.0, N_JOINTS))
        c = p.foot_contacts()
        out.append(
            np.concatenate(
                [
                    p.state().as_vector(),
                    c["right"].wrench,
                    c["left"].wrench,
                    [len(c["right"].points), len(c["left"].points)],
                ]
            )
        )
    return np.array(out)


def _scenario(name: str) -> tuple[RobotState, int]:
    """Start states whose contacts change after the snapshot, and the steps before it."""
    if name == "landing":  # touchdown at 64 ms: the snapshot is taken in the air
        return RobotState.standing(ROBOT, base_pos=(0.0, 0.0, ROBOT.leg_length + 0.02)), 60
    if name == "toe edge":  # landing on the toe edges, then rocking onto the soles
        return _tilted_on_toes(-2e-3), 5
    # launched forwards: the soles slide, the robot pitches onto its toes
    return RobotState.standing(ROBOT).replace(base_lin_vel=(0.6, 0.2, 0.0)), 15


@pytest.mark.parametrize("scenario", ["landing", "toe edge", "sliding"])
@pytest.mark.parametrize("solver", ["dantzig", "pgs"])
def test_snapshot_restores_bit_for_bit(solver, scenario):
    start, before = _scenario(scenario)
    with make_plant("dart", lcp_solver=solver) as p, make_plant("dart", lcp_solver=solver) as other:
        p.reset(start)
        _trajectory(p, before, seed=0)
        snap = p.snapshot()
        contacts_then = p.foot_contacts()
        t0 = p.time
        a = _trajectory(p, 150, seed=1)
        p.restore(snap)
        assert p.time == t0
        for sd in SIDES:
            np.testing.assert_array_equal(p.foot_contacts()[sd].wrench, contacts_then[sd].wrench)
        b = _trajectory(p, 150, seed=1)
        assert np.array_equal(a, b)
        other.restore(snap)  # into another plant of the same robot, settings and options
        c = _trajectory(other, 150, seed=1)
        assert np.array_equal(a, c)
        with pytest.raises(InvalidInput, match="other robot parameters, settings or options"):
            with make_plant("dart", lcp_solver="pgs" if solver == "dantzig" else "dantzig") as q:
                q.restore(snap)


# ---------------------------------------------------------------------- body contacts


# ---------------------------------------------------------------------- LCP failures
class _FailingWorld:
    """Proxy of a dartpy World whose step prints DART's Dantzig failure message (dartpy
    offers no way to make Dantzig fail on demand); everything else is the real world."""

    MESSAGE = (
        b"\x1b[1;31mError [BoxedLcpConstraintSolver.cpp:1]\x1b[0m [BoxedLcpConstraint"
        b"Solver] Primary LCP solver failed to find a solution. The constraint impulses"
        b" are set to zero for safety.\n"
    )

    def __init__(self, world, plant, fail_steps):
        self._w, self._plant, self._fail, self.calls = world, plant, set(fail_steps), 0

    def step(self):
        self._w.step()
        self.calls += 1
        if self.calls in self._fail and self._plant._active_lcp == "dantzig":
            os.write(2, self.MESSAGE)

    def __getattr__(self, name):
        return getattr(self._w, name)


def _standing_plant(**options):
    p = make_plant("dart", **options)
    p.reset(RobotState.standing(ROBOT))
    run(p, 50)
    return p


def test_dantzig_failure_falls_back_to_pgs(capfd):
    p = _standing_plant()
    ref = _standing_plant(lcp_solver="pgs")
    try:
        p._world = _FailingWorld(p._world, p, fail_steps={1})
        ref.restore(_snapshot_as(p, ref))
        with pytest.warns(RuntimeWarning, match="re-solved with PGS"):
            p.step(pd(p))
        ref.step(pd(ref))
        # the failed step was redone from the same state with PGS: the same numbers as a
        # PGS plant stepping from that state
        assert np.array_equal(p.state().as_vector(), ref.state().as_vector())
        assert p.solver_stats() == {"fallbacks": 1, "failures": 1}
        assert "Primary LCP solver failed" in capfd.readouterr().err  # passed on to stderr
        p.step(pd(p))  # next step: Dantzig again, no failure
        assert p.solver_stats()["fallbacks"] == 1
    finally:
        p.close()
        ref.close()


def _snapshot_as(src, dst):
    """``src``'s state as a snapshot of ``dst`` (other options)."""
    s = src.snapshot().payload
    return Snapshot(
        "dart",
        dst.robot_hash,
        dst.dt,
        dst.settings.ground,
        DartSnapshot(
            dst.robot,
            dst.settings,
            dst._key(),
            s.positions,
            s.velocities,
            s.accelerations,
            s.time,
            s.foot_contacts,
            s.body_contacts,
            s.generalized_contact_forces,
        ),
    )


def test_dantzig_failure_raises_when_asked_and_keeps_the_state():
    p = _standing_plant(lcp_failure="raise")
    try:
        before = p.state().as_vector()
        t0 = p.time
        p._world = _FailingWorld(p._world, p, fail_steps={1})
        with pytest.raises(SolverFailure, match="lcp_failure='raise'") as e:
            p.step(pd(p))
        assert e.value.problem["time"] == t0 and "positions" in e.value.problem
        assert np.array_equal(p.state().as_vector(), before) and p.time == t0
        assert p.solver_stats() == {"fallbacks": 0, "failures": 1}
    finally:
        p.close()


def test_non_finite_state_raises_simulation_failed():
    p = _standing_plant()
    try:
        v = p._skel.getVelocities()
        v[9] = np.nan  # what a diverged controller would leave behind
        p._skel.setVelocities(v)
        with pytest.raises(SimulationFailed, match="non-finite or diverged"):
            p.step(np.zeros(N_JOINTS))
    finally:
        p.close()
    with make_plant("dart") as q, pytest.raises(InvalidInput, match="finite"):
        q.reset(RobotState.standing(ROBOT).replace(dq=np.full(N_JOINTS, np.nan)))


def test_solver_iterations_cap_pgs_only():
    """settings.solver_iterations caps PGS's sweeps; Dantzig (pivoting) ignores it."""

    def landing(solver, iterations):
        with make_plant(
            "dart", settings=PlantSettings(solver_iterations=iterations), lcp_solver=solver
        ) as p:
            p.reset(RobotState.standing(ROBOT, base_pos=(0.0, 0.0, ROBOT.leg_length + 0.01)))
            run(p, 80)
            return p.state().as_vector()

    assert np.array_equal(landing("dantzig", 1), landing("dantzig", 100))
    assert not np.array_equal(landing("pgs", 1), landing("pgs", 100))
