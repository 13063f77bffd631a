"""The PyBullet backend: state mapping, contacts, friction, snapshots, free dynamics, options.

The joint PD that holds postures here has gains scaled to each joint's effective inertia in
the floating robot (`_gains`): torques are applied explicitly, so a joint damping kd is stable
only while kd dt / I_eff < 2, and the leg's twist about its own axis (hip yaw, ankle yaw)
has I_eff of a few 1e-3 kg m², which kd = 50 N m s/rad would make unstable at dt = 1 ms.
"""

from __future__ import annotations

import gc

import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest
from hypothesis import given, settings
from scipy.spatial import ConvexHull

from stridelab.backends.pybullet import PyBulletPlant
from stridelab.core.contact_geometry import combined_wrench, cop_from_points, zmp_from_wrench
from stridelab.core.errors import InvalidInput, InvalidParameter
from stridelab.core.models import FloatingModel
from stridelab.core.plant import FootContact, GroundModel, PlantSettings
from stridelab.core.registry import make_plant
from stridelab.core.robot import N_JOINTS, SIDES, RobotParams
from stridelab.core.state import RobotState
from stridelab.testing import strategies as sls

ROBOT = RobotParams()
MODEL = FloatingModel(ROBOT)
MG = ROBOT.total_mass * 9.81


def _gains(dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Kp <= 2000, Kd <= 50, capped per joint by the effective inertia 1/(M^-1)_jj of the
    floating robot standing: kd dt / I <= 0.2 and kp dt² / I <= 0.5, well inside the explicit
    stability bounds (2 and 4)."""
    M = MODEL.mass_matrix(RobotState.standing(ROBOT))
    ieff = 1.0 / np.diag(np.linalg.inv(M))[6:]
    return np.minimum(2000.0, 0.5 * ieff / dt**2), np.minimum(50.0, 0.2 * ieff / dt)


KP, KD = _gains()


def hold(plant, q_ref=None, extra=None):
    s = plant.state()
    q_ref = np.zeros(N_JOINTS) if q_ref is None else q_ref
    tau = -KP * (s.q - q_ref) - KD * s.dq
    return tau if extra is None else tau + extra


def settle(plant, seconds: float) -> None:
    for _ in range(int(round(seconds / plant.dt))):
        plant.step(hold(plant))


def run(plant, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        plant.step(hold(plant, extra=rng.normal(0, 5.0, N_JOINTS)))
        out.append(plant.state().as_vector())
    return np.array(out)


@pytest.fixture(scope="module")
def shared():
    p = PyBulletPlant(ROBOT, PlantSettings())
    yield p
    p.close()


@pytest.fixture(scope="module")
def standing():
    """A rigid-ground plant after 0.6 s of PD-held standing (shared, do not step it)."""
    p = PyBulletPlant(ROBOT, PlantSettings())
    p.reset(RobotState.standing(ROBOT))
    settle(p, 0.6)
    yield p
    p.close()


# ------------------------------------------------------------------ registration, options
def test_registered_and_built_by_name():
    with make_plant("pybullet") as p:
        assert isinstance(p, PyBulletPlant)
        assert p.name == "pybullet"
        assert {
            "rigid_contact",
            "soft_contact",
            "snapshot",
            "contact_points",
            "body_contacts",
            "forward_dynamics",
        } <= p.capabilities


def test_settings_pybullet_cannot_honour_are_refused():
    with pytest.raises(InvalidParameter, match="friction"):
        PyBulletPlant(ROBOT, PlantSettings(friction=12.0))
    with pytest.raises(InvalidParameter, match="ground.damping"):
        PyBulletPlant(ROBOT, PlantSettings(ground=GroundModel("soft", damping=0.05)))


# ------------------------------------------------------------------ state mapping
@settings(max_examples=60, deadline=None)
@given(sls.robot_states(ROBOT, max_lin_vel=3.0, max_ang_vel=5.0, max_joint_vel=5.0))
def test_reset_keeps_the_quaternion_sign(shared, s):
    """PyBullet canonicalises quaternions to w >= 0; the plant gives back the sign it was
    given (the round trip's numbers are the conformance suite's `round_trip`, 1e-12)."""
    shared.reset(s)
    assert float(shared.state().base_quat @ s.base_quat) > 0


def test_state_matches_pinocchio_kinematics(shared):
    """The torso origin we report is the URDF torso frame: the soles PyBullet computes from
    it land where Pinocchio puts them (foot_contacts' origin)."""
    rng = np.random.default_rng(5)
    lo, hi = ROBOT.joint_limits()
    q = rng.normal(size=4)
    s = RobotState(
        (0.3, -0.2, 1.5),
        q / np.linalg.norm(q),
        (0.1, 0.2, 0.3),
        (0.5, -0.4, 0.3),
        rng.uniform(lo, hi),
        rng.uniform(-2, 2, N_JOINTS),
    )
    shared.reset(s)
    fc = shared.foot_contacts()
    for side in SIDES:
        assert not fc[side].in_contact  # no step yet: no contact forces
        # tolerance: two forward-kinematics chains of 7 joints in double precision
        np.testing.assert_allclose(
            fc[side].origin, MODEL.sole_pose(s, side).position, rtol=0, atol=1e-12
        )


def test_quaternion_sign_stays_continuous_through_w_zero():
    with PyBulletPlant(ROBOT, PlantSettings()) as p:
        s = RobotState(
            (0, 0, 5.0),
            (0, 0, 0, 1),
            np.zeros(3),
            (0.0, 0.0, 12.0),
            np.zeros(N_JOINTS),
            np.zeros(N_JOINTS),
        )
        p.reset(s)
        prev = p.state().base_quat
        ws = []
        for _ in range(400):  # 0.4 s at 12 rad/s: the angle passes pi, w passes 0
            p.step(np.zeros(N_JOINTS))
            q = p.state().base_quat
            # per step the rotation is 12 mrad, so consecutive quaternions differ by ~6e-3
            assert np.linalg.norm(q - prev) < 0.02
            prev = q
            ws.append(q[3])
        assert min(ws) < -0.1  # it did cross w = 0 without flipping back to w >= 0


# ------------------------------------------------------------------ free dynamics


# ------------------------------------------------------------------ standing contact
def test_standing_weight_cop_and_zmp(standing):
    p = standing
    s = p.state()
    fc = p.foot_contacts()
    for side in SIDES:
        c = fc[side]
        assert c.in_contact and len(c.points) >= 3
        for pt in c.points:
            np.testing.assert_array_equal(pt.normal, [0.0, 0.0, 1.0])
            assert pt.position[2] == 0.0  # reported on the ground surface
    for side in SIDES:
        # the plant's vectorised sums are FootContact.from_points' (rounding only)
        ref = FootContact.from_points(side, fc[side].origin, fc[side].points)
        np.testing.assert_allclose(fc[side].wrench, ref.wrench, rtol=0, atol=1e-11)
    fz = sum(fc[side].force[2] for side in SIDES)
    # tolerance: at rest the vertical impulse per step equals m g dt up to the residual
    # vertical acceleration of the settling body (measured 1e-8 relative after 0.6 s)
    assert abs(fz - MG) / MG < 1e-4
    pos = np.array([pt.position for side in SIDES for pt in fc[side].points])
    frc = np.array([pt.force for side in SIDES for pt in fc[side].points])
    cop = cop_from_points(pos, frc)
    w = combined_wrench(
        [fc[sd].wrench for sd in SIDES], [fc[sd].origin for sd in SIDES], np.zeros(3)
    )
    zmp = zmp_from_wrench(w, np.zeros(3))
    # tolerance: the same numbers summed two ways (points at z = 0 exactly), rounding only
    np.testing.assert_allclose(zmp, cop, rtol=0, atol=1e-12)
    corners = np.vstack([MODEL.sole_corners(s, side)[:, :2] for side in SIDES])
    hull = ConvexHull(corners)
    # inside the support polygon: every facet inequality a.x + b <= 0, with 1 cm to spare
    assert np.all(hull.equations[:, :2] @ cop[:2] + hull.equations[:, 2] < -0.01)
    # quasi-static: the ZMP is below the CoM; tolerance 2 mm for the residual sway of the
    # PD-held body (its accelerations of ~1e-2 m/s² times a CoM height of 0.8 m over g)
    np.testing.assert_allclose(cop[:2], MODEL.com(s)[:2], rtol=0, atol=2e-3)


def test_foot_origin_is_the_sole_centre_of_the_reported_state(standing):
    s = standing.state()
    fc = standing.foot_contacts()
    for side in SIDES:
        # tolerance: two forward-kinematics chains in double precision
        np.testing.assert_allclose(
            fc[side].origin, MODEL.sole_pose(s, side).position, rtol=0, atol=1e-12
        )


def test_dropped_flat_comes_to_rest_on_four_corners_per_foot():
    with PyBulletPlant(ROBOT, PlantSettings()) as p:
        p.reset(RobotState.standing(ROBOT, base_pos=(0.0, 0.0, ROBOT.leg_length + 0.03)))
        settle(p, 1.0)
        s = p.state()
        fc = p.foot_contacts()
        for side in SIDES:
            pts = fc[side].points
            assert len(pts) == 4, f"{side}: {len(pts)} contact points"
            corners = MODEL.sole_corners(s, side)
            for pt in pts:
                assert pt.normal_force > 0
                # each point is a sole corner, on the ground: tolerance 1e-4 m for the
                # penetration (1e-5 m) and the one-step lag of Bullet's contact positions
                d = np.min(np.linalg.norm(corners[:, :2] - pt.position[:2], axis=1))
                assert d < 1e-4
        # tolerance: see test_standing_weight_cop_and_zmp
        assert abs(sum(fc[sd].force[2] for sd in SIDES) - MG) / MG < 1e-4


def test_plane_ground_carries_the_weight():
    """The ``ground_shape="plane"`` variant: the weight is carried as on the box (its contact
    points are found more slowly, see the module docstring)."""
    with PyBulletPlant(ROBOT, PlantSettings(), ground_shape="plane") as p:
        p.reset(RobotState.standing(ROBOT))
        settle(p, 0.6)
        fc = p.foot_contacts()
        assert all(fc[sd].in_contact for sd in SIDES)
        # tolerance: see test_standing_weight_cop_and_zmp
        assert abs(sum(fc[sd].force[2] for sd in SIDES) - MG) / MG < 1e-4


def test_soft_ground_sinks_by_weight_over_eight_springs():
    g = GroundModel("soft")
    with PyBulletPlant(ROBOT, PlantSettings(ground=g)) as p:
        s0 = RobotState.standing(ROBOT)
        p.reset(s0)
        settle(p, 0.6)
        s = p.state()
        fc = p.foot_contacts()
        assert [len(fc[sd].points) for sd in SIDES] == [4, 4]
        sink = s0.base_pos[2] - s.base_pos[2]
        expect = MG / (8 * g.stiffness)
        # tolerance 3 %: Bullet subtracts contact_slop (1e-5 m, 1 %) from each compression
        # and the PD-held legs sag by a few 1e-6 m (measured: 1.012 mm vs 1.003 mm)
        assert abs(sink - expect) / expect < 0.03
        # tolerance: see test_standing_weight_cop_and_zmp
        assert abs(sum(fc[sd].force[2] for sd in SIDES) - MG) / MG < 1e-4


def test_body_contacts_only_after_the_first_step():
    with PyBulletPlant(ROBOT, PlantSettings()) as p:
        # upside down: the torso box (0.4 m tall above the pelvis) pushes 2 mm into the ground
        s = RobotState(
            (0.0, 0.0, 0.398),
            (1.0, 0.0, 0.0, 0.0),
            np.zeros(3),
            np.zeros(3),
            np.zeros(N_JOINTS),
            np.zeros(N_JOINTS),
        )
        p.reset(s)
        # nothing before the first step: Bullet has no contact points until a collision
        # pass (after it the torso is reported: the conformance suite's `body_contacts`)
        assert p.body_contacts() == frozenset()
        p.step(np.zeros(N_JOINTS))
        assert p.body_contacts() == frozenset({"torso"})


# ------------------------------------------------------------------ friction
def _sole_velocity(s: RobotState, side: str) -> np.ndarray:
    return MODEL.sole_twist(s, side)[:3]


def test_sliding_feet_stay_on_the_friction_cone(standing):
    mu = PlantSettings().friction
    with PyBulletPlant(ROBOT, PlantSettings()) as p:
        s = standing.state()
        p.reset(s.replace(base_lin_vel=np.array([0.8, 0.4, 0.0])))
        p.step(hold(p))
        on_cone = 0
        for _ in range(15):
            p.step(hold(p))
            s = p.state()
            for side, c in p.foot_contacts().items():
                v = _sole_velocity(s, side)
                for pt in c.points:
                    ft = np.linalg.norm(pt.friction_force)
                    # tolerance: Bullet projects each point's friction impulses onto the disc
                    # of radius mu f_n, exact up to rounding
                    assert ft <= mu * pt.normal_force * (1 + 1e-9) + 1e-12
                    if np.linalg.norm(v[:2]) > 0.1 and pt.normal_force > 1.0:
                        # sliding: friction at the bound (1e-6: rounding of the projection)
                        # and against the sliding direction
                        assert ft == pytest.approx(mu * pt.normal_force, rel=1e-6)
                        assert pt.friction_force[:2] @ v[:2] < 0
                        on_cone += 1
        assert on_cone >= 20


def _momentum(s: RobotState) -> np.ndarray:
    """Linear momentum of the whole robot (Pinocchio's CoM velocity times the mass)."""
    q, v = MODEL.to_pinocchio(s)
    pin.centerOfMass(MODEL.model, MODEL.data, q, v)
    return ROBOT.total_mass * MODEL.data.vcom[0].copy()


def test_small_push_does_not_slide(standing):
    """A horizontal push of 5 % of the weight at the pelvis: the soles stay put, each foot's
    friction stays well inside its cone, and the reported ground forces are the impulses that
    change the robot's momentum."""
    mu = PlantSettings().friction
    with PyBulletPlant(ROBOT, PlantSettings()) as p:
        p.reset(standing.state())
        push = np.array([0.05 * MG, 0.02 * MG, 0.0])
        s0 = p.state()
        soles0 = {sd: MODEL.sole_pose(s0, sd).position for sd in SIDES}
        impulse = np.zeros(3)
        for i in range(800):
            f = min(1.0, i / 200) * push  # ramped over 0.2 s
            pb.applyExternalForce(
                p._body,
                -1,
                f.tolist(),
                p.state().base_pos.tolist(),
                pb.WORLD_FRAME,
                physicsClientId=p._cid,
            )
            p.step(hold(p))
            fc = p.foot_contacts()
            impulse += p.dt * (f + sum(fc[sd].force for sd in SIDES) - [0.0, 0.0, MG])
            for c in fc.values():
                # each foot as a whole is well inside its cone (a lightly loaded corner of a
                # swaying foot may reach its own bound; Bullet's per-point split of the
                # friction of a sticking foot is not unique)
                assert np.linalg.norm(c.force[:2]) < 0.5 * mu * c.force[2]
                for pt in c.points:
                    # tolerance: rounding of Bullet's projection onto the cone
                    assert np.linalg.norm(pt.friction_force) <= mu * pt.normal_force * (1 + 1e-9)
        s = p.state()
        for side in SIDES:
            # tolerance 0.1 mm: the sequential-impulse solver's velocity residual lets a
            # sticking contact creep by about 1e-5 m/s (measured yaw creep 2.4e-5 rad/s)
            assert np.linalg.norm(MODEL.sole_pose(s, side).position - soles0[side]) < 1e-4
        # momentum balance over 0.8 s, tolerance 1e-4 N s: Bullet applies each step's impulses
        # at the configuration before the step, the momentum here is evaluated after it; the
        # difference (order dt |v|² m l per step for the swaying body) sums to 1.3e-5 N s
        # (measured), while a missing or mis-signed friction force would be off by ~1 N s
        np.testing.assert_allclose(_momentum(s) - _momentum(s0), impulse, rtol=0, atol=1e-4)


# ------------------------------------------------------------------ snapshots, isolation


def test_snapshot_in_the_air_restored_after_landing():
    """Bullet does not save empty contact manifolds: restoring an airborne snapshot after
    the feet touched must not keep the touchdown's contacts."""
    with PyBulletPlant(ROBOT, PlantSettings()) as p:
        p.reset(RobotState.standing(ROBOT, base_pos=(0.0, 0.0, ROBOT.leg_length + 0.01)))
        snap = p.snapshot()
        a = run(p, 120, seed=4)  # lands after about 45 ms
        assert all(c.in_contact for c in p.foot_contacts().values())
        p.restore(snap)
        assert not any(c.in_contact for c in p.foot_contacts().values())
        assert np.array_equal(run(p, 120, seed=4), a)


def test_snapshots_are_released_and_foreign_ones_refused():
    with PyBulletPlant(ROBOT, PlantSettings()) as p, PyBulletPlant(ROBOT, PlantSettings()) as q:
        first = p.snapshot().payload.state_id  # dropped at once: removeState on collection
        gc.collect()
        assert p.snapshot().payload.state_id == first  # Bullet re-uses the freed slot
        # a saved state belongs to its physics client: another plant refuses it in one line
        with pytest.raises(InvalidInput, match="restore it into the plant that took it"):
            q.restore(p.snapshot())


def test_split_impulse_does_not_change_multibody_contacts(standing):
    """Documented in the module: Bullet 3.2.7's multibody contact rows ignore split impulse."""
    runs = []
    for flag in (True, False):
        with PyBulletPlant(ROBOT, PlantSettings(), split_impulse=flag) as p:
            p.reset(RobotState.standing(ROBOT, base_pos=(0.0, 0.0, ROBOT.leg_length + 0.01)))
            runs.append(run(p, 100, seed=6))
    assert np.array_equal(*runs)
