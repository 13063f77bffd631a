"""The Pinocchio backend (backends/pinocchio/): stepping, rigid and soft contact, reports,
snapshots. Physics facts are checked against closed forms (weight, Coulomb's angle, sink
depth, free flight) and against the foundation's impact map."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from stridelab.backends.pinocchio import PinocchioPlant
from stridelab.core.errors import InvalidParameter
from stridelab.core.impact import impact_map
from stridelab.core.models import FloatingModel
from stridelab.core.plant import GroundModel, PlantSettings
from stridelab.core.registry import host, make_plant
from stridelab.core.robot import JOINT_NAMES, N_JOINTS, SIDES, RobotParams
from stridelab.core.state import RobotState

ROBOT = RobotParams()
FM = FloatingModel(ROBOT)
MG = ROBOT.total_mass * 9.81
SOLVERS = ("lemke", "pgs", "admm")

# Joint PD for holding a posture. Explicit joint damping is stable only for kd dt < 2 I_eff
# (symplectic Euler): the yaw joints spin a straight leg (axial inertia ~6e-3 kg m²) and the
# ankles a 0.8 kg foot (~1.4e-3 kg m² when the sole can rock on soft ground), so they get
# kd = 2; the other joints move whole legs or the torso and take kd = 20. Kp = 2000 N m/rad
# keeps the standing sag under 1e-3 rad (checked stable on rigid and soft ground at 1 ms).
KP = 2000.0
KD = np.array([2.0 if ("yaw" in n or "ankle" in n) else 20.0 for n in JOINT_NAMES])


def pd(plant, q_ref=None) -> np.ndarray:
    s = plant.state()
    q_ref = np.zeros(N_JOINTS) if q_ref is None else q_ref
    return -KP * (s.q - q_ref) - KD * s.dq


def plant(solver="lemke", ground="rigid", **kw) -> PinocchioPlant:
    settings = kw.pop("settings", None) or PlantSettings(ground=GroundModel(ground))
    return make_plant("pinocchio", settings=settings, contact_solver=solver, **kw)


def total_fz(p) -> float:
    c = p.foot_contacts()
    return sum(c[s].force[2] for s in SIDES)


# ---------------------------------------------------------------------- interface
def test_registered_and_inelastic_only():
    assert host().backend("pinocchio") is PinocchioPlant
    with plant() as p:
        assert {
            "rigid_contact",
            "soft_contact",
            "snapshot",
            "contact_points",
            "forward_dynamics",
        } <= p.capabilities
    # option names and values: the conformance suite's `options` (every declared row)
    with pytest.raises(InvalidParameter, match="restitution"):
        plant(settings=PlantSettings(restitution=0.5))


def test_reset_state_round_trip_is_exact_and_time_restarts():
    s = RobotState(
        (0.1, -0.2, 1.3),
        (0.1, 0.2, 0.3, 0.9273618495495703),
        (0.3, 0, -1),
        (0.5, -0.1, 0.2),
        np.linspace(-0.3, 0.3, 14),
        np.linspace(1, -1, 14),
    )
    with plant() as p:
        p.step(np.zeros(N_JOINTS))
        p.reset(s)
        assert p.time == 0.0
        np.testing.assert_array_equal(p.state().as_vector(), s.as_vector())
        c = p.foot_contacts()
        assert not c["right"].in_contact and not c["left"].in_contact


def test_free_flight_is_semi_implicit_euler_on_aba():
    """In the air one step is exactly v⁺ = v + dt ABA(q, v, τ), q⁺ = q ⊕ dt v⁺."""
    rng = np.random.default_rng(4)
    s = RobotState(
        (0, 0, 2.0),
        (0, 0, 0, 1),
        rng.normal(size=3),
        rng.normal(size=3),
        rng.uniform(-0.3, 0.3, 14),
        rng.normal(size=14),
    )
    tau = rng.normal(0, 10, 14)
    with plant() as p:
        p.reset(s)
        p.step(tau)
        got = FM.to_pinocchio(p.state())
    m, d = FM.model, FM.model.createData()
    q, v = FM.to_pinocchio(s)
    tau_pin = np.zeros(m.nv)
    tau_pin[6 + FM.pin_index] = tau
    v1 = v + 1e-3 * pin.aba(m, d, q, v, tau_pin)
    q1 = pin.integrate(m, q, 1e-3 * v1)
    # ABA vs the Cholesky of CRBA: the same dynamics to round-off (velocities O(1..100))
    np.testing.assert_allclose(got[1], v1, atol=1e-9)
    np.testing.assert_allclose(got[0], q1, atol=1e-12)


def test_forward_dynamics_is_the_floating_model_with_the_plant_gravity():
    rng = np.random.default_rng(5)
    s = RobotState(
        (0, 0, 1.0),
        (0.2, 0.1, 0.0, 0.9746794344808963),
        rng.normal(size=3),
        rng.normal(size=3),
        rng.uniform(-0.3, 0.3, 14),
        rng.normal(size=14),
    )
    with make_plant("pinocchio", settings=PlantSettings(gravity=5.0)) as p:
        p.reset(s)
        np.testing.assert_array_equal(p.mass_matrix(), FM.mass_matrix(s))
        fm5 = FloatingModel(ROBOT)
        fm5.model.gravity.linear = np.array([0.0, 0.0, -5.0])
        np.testing.assert_allclose(p.bias_forces(), fm5.bias_forces(s), atol=1e-12)


# ---------------------------------------------------------------------- standing
@pytest.mark.parametrize("ground", ["rigid", "soft"])
@pytest.mark.parametrize("solver", SOLVERS)
def test_standing_carries_the_weight(solver, ground):
    """Standing still the contact impulses carry m g dt per step. Tolerance 1e-6: after
    0.4 s the PD-held robot is at rest to round-off on rigid ground; on soft ground the
    landing oscillation (ζ ≈ 0.5 at sqrt(8 k / m) ≈ 99 rad/s) has decayed by e^{-15}."""
    with plant(solver, ground) as p:
        p.reset(RobotState.standing(ROBOT))
        fz = []
        for k in range(500):
            p.step(pd(p))
            if k >= 400:
                fz.append(total_fz(p))
        assert abs(np.mean(fz) - MG) / MG < 1e-6
        for side in SIDES:
            c = p.foot_contacts()[side]
            assert c.in_contact
            # the centre of pressure stays inside the sole (half-length 0.1035 m)
            cop_x = c.origin[0] - c.moment[1] / c.force[2]
            assert abs(cop_x - c.origin[0]) < ROBOT.foot_length / 2


@pytest.mark.parametrize("stiffness", [3.4e4, 3.4e5])
def test_soft_ground_sink_depth(stiffness):
    """On soft ground the standing robot sinks m g / (8 k): the CoM is above the middle of
    the two soles, so the eight corners share the weight. Tolerance 1e-6 relative: the
    backward-Euler spring is exact at rest and the settling oscillation is gone after 0.5 s."""
    settings = PlantSettings(ground=GroundModel("soft", stiffness=stiffness))
    with plant(settings=settings) as p:
        p.reset(RobotState.standing(ROBOT))
        for _ in range(500):
            p.step(pd(p))
        s = p.state()
        depth = -np.concatenate([FM.sole_corners(s, side)[:, 2] for side in SIDES])
    expected = MG / (8 * stiffness)
    np.testing.assert_allclose(depth, expected, rtol=1e-6)


def test_soft_ground_spikes_at_impact():
    """Dropped 5 mm on soft ground, the damper meets the landing speed sqrt(2 g h) = 0.31
    m/s: 8 × 300 N s/m × 0.31 m/s ≈ 2.7 m g of force at touchdown (the spike of the paper's
    Fig. 13), after which the load settles to m g."""
    with plant(ground="soft") as p:
        s0 = RobotState.standing(ROBOT)
        p.reset(s0.replace(base_pos=s0.base_pos + np.array([0, 0, 0.005])))
        fz = []
        for _ in range(600):
            p.step(pd(p))
            fz.append(total_fz(p))
    fz = np.array(fz)
    touch = int(np.argmax(fz > 0))
    assert 25 < touch < 40  # sqrt(2 h / g) = 32 ms of free fall
    assert fz[touch : touch + 20].max() > 2.0 * MG
    assert abs(fz[-100:].mean() - MG) / MG < 1e-3  # settled (ζ ≈ 0.5 decays in ~0.1 s)


def test_explicit_soft_ground_needs_small_damping():
    """The explicit (penalty) variant evaluates the damper at the start of the step: stable
    only for c dt / m_eff < 2 on the lightest corner mode (m_eff ≈ 0.15 kg for a foot
    corner pushed sideways). At c = 100 N s/m it matches the implicit sink; at the default
    300 N s/m it diverges within 0.2 s, which is why implicit is the default."""
    ok = PlantSettings(ground=GroundModel("soft", damping=100.0))
    with plant(settings=ok, soft_integration="explicit") as p:
        p.reset(RobotState.standing(ROBOT))
        for _ in range(1000):
            p.step(np.zeros(N_JOINTS))
        sink = ROBOT.leg_length - p.state().base_pos[2]
    # explicit at rest: the spring force is exact; 1e-4 relative for the residual motion
    assert sink == pytest.approx(MG / (8 * 3.4e4), rel=1e-4)
    # at the default damping: the standing robot, which the implicit scheme keeps at rest
    # (velocities ~1e-9), starts rattling on its corners (velocities above 1 m/s or rad/s;
    # the unilateral clamp bounds the motion, it does not stop it)
    peak = {}
    for integration in ("implicit", "explicit"):
        with plant(ground="soft", soft_integration=integration) as p:
            p.reset(RobotState.standing(ROBOT))
            vmax = 0.0
            for _ in range(200):
                p.step(np.zeros(N_JOINTS))
                vmax = max(vmax, float(np.abs(p.state().generalized_velocity()).max()))
            peak[integration] = vmax
    # the 1 mm settling at ω = sqrt(8 k / m) ≈ 99 rad/s peaks below δ ω ≈ 0.1 m/s
    assert peak["implicit"] < 0.1
    assert peak["explicit"] > 1.0


# ---------------------------------------------------------------------- incline
def _static_torques(p, state: RobotState) -> np.ndarray:
    """Joint torques holding ``state`` at rest with both soles fixed, for the plant's own
    (tilted) gravity: base rows of g(q) = Sᵀτ + Jᵀ F solved for the least-norm sole wrenches
    F, then the joint rows give τ."""
    h = p.bias_forces()  # at rest: the generalised gravity
    q, _ = FM.to_pinocchio(state)
    m, d = FM.model, FM.data
    pin.computeJointJacobians(m, d, q)
    pin.updateFramePlacements(m, d)
    T = FM.velocity_map(state)
    J = np.vstack(
        [pin.getFrameJacobian(m, d, FM.sole_frame[s], pin.LOCAL_WORLD_ALIGNED) @ T for s in SIDES]
    )
    F = np.linalg.lstsq(J[:, :6].T, h[:6], rcond=None)[0]
    return h[6:] - J[:, 6:].T @ F


@pytest.mark.parametrize("solver", ["lemke", "admm"])
def test_incline_sticks_below_and_slides_above_friction_angle(solver):
    """Gravity tilted by α about y is a slope of α under the same plane. Held rigidly and
    started in equilibrium, the robot sticks for tan α < μ and slides above it with the
    CoM accelerating at g (sin α − μ cos α). The 4-edge pyramid has edges along ±x, so along
    x it is exactly Coulomb's law, like the cone."""
    mu = 0.1
    n = 300
    for frac, slides in ((0.9, False), (0.99, False), (1.01, True), (1.1, True)):
        a = frac * np.arctan(mu)
        settings = PlantSettings(friction=mu)
        with plant(solver, settings=settings, gravity_direction=(np.sin(a), 0, -np.cos(a))) as p:
            s0 = RobotState.standing(ROBOT)
            p.reset(s0)
            tau0 = _static_torques(p, s0)
            com0 = FM.com(s0)
            for _ in range(n):
                p.step(tau0 + pd(p))
            dx = FM.com(p.state())[0] - com0[0]
        if not slides:
            # in equilibrium from the start: only round-off and the cone solver's 1e-10
            # residual move it (measured 3e-16 m with Lemke, 3e-10 m with ADMM, against
            # 0.44 mm of sliding at 1.01 atan μ)
            assert abs(dx) < 1e-8
        else:
            acc = 9.81 * (np.sin(a) - mu * np.cos(a))
            # symplectic Euler under a constant acceleration: a dt² n (n + 1) / 2 exactly
            # (measured to 1e-5); 1 % for the PD-held body's pitch and bounce while it slides
            expected = acc * 1e-6 * n * (n + 1) / 2
            assert dx == pytest.approx(expected, rel=0.01)


# ---------------------------------------------------------------------- impact
def _landing_state() -> RobotState:
    """Right sole flat on the ground moving down at 0.5 m/s (and drifting 5 cm/s forward),
    left leg folded so its sole is 6 cm up; joints at rest."""
    q = np.zeros(N_JOINTS)
    j = {n: i for i, n in enumerate(JOINT_NAMES)}
    q[j["left_hip_pitch"]], q[j["left_knee"]], q[j["left_ankle_pitch"]] = -0.4, 0.8, -0.4
    s = RobotState.standing(ROBOT, q)
    return s.replace(base_lin_vel=np.array([0.05, 0.0, -0.5]))


@pytest.mark.parametrize("solver", SOLVERS)
def test_flat_foot_landing_matches_the_impact_map(solver):
    """One step of a flat landing equals the impact map applied to the free velocity
    v + dt a_free (the discrete impact), so it differs from the instantaneous impact map of
    the pre-impact velocity by dt P a_free: an error that halves with dt."""
    pre = _landing_state()
    post_map = FM.to_pinocchio(impact_map(FM, pre, "right").state)[1]
    errors = []
    for dt in (2e-3, 1e-3, 5e-4):
        with plant(solver, settings=PlantSettings(dt=dt)) as p:
            p.reset(pre)
            p.step(np.zeros(N_JOINTS))
            v_sim = FM.to_pinocchio(p.state())[1]
            assert not p.foot_contacts()["left"].in_contact
        errors.append(np.abs(v_sim - post_map).max())
        # the discrete identity: impact map of the free velocity (solver tolerance:
        # Lemke exact to round-off, the cone solvers to their 1e-10)
        m, d = FM.model, FM.model.createData()
        q, v = FM.to_pinocchio(pre)
        v_free = v + dt * pin.aba(m, d, q, v, np.zeros(m.nv))
        free_state = FM.from_pinocchio(q, v_free)
        expect = FM.to_pinocchio(impact_map(FM, free_state, "right").state)[1]
        np.testing.assert_allclose(v_sim, expect, atol=1e-7)
    # first order in dt: each halving halves the error (to 1 %: the impact map is linear in
    # the velocity, so the error is exactly dt P a_free with a_free fixed by the pre state)
    assert errors[0] / errors[1] == pytest.approx(2.0, rel=0.01)
    assert errors[1] / errors[2] == pytest.approx(2.0, rel=0.01)


def test_penetration_is_removed_without_outward_velocity():
    """Reset 2 mm into rigid ground, the robot is lifted onto the plane in one step by the
    position projection, and leaves it with no outward velocity: a velocity-level correction
    (Baumgarte) would have launched it at up to 2 m/s."""
    s0 = RobotState.standing(ROBOT)
    with plant() as p:
        p.reset(s0.replace(base_pos=s0.base_pos - np.array([0.0, 0.0, 0.002])))
        p.step(pd(p))
        s = p.state()
    z = np.concatenate([FM.sole_corners(s, side)[:, 2] for side in SIDES])
    # the projection is linear in the step's displacement: exact for a translation, the
    # joints do not move at rest (round-off of the 8-corner least squares)
    np.testing.assert_allclose(z, 0.0, atol=1e-12)
    assert abs(s.base_lin_vel[2]) < 1e-12  # stopped, not pushed out


def test_landing_is_resolved_on_the_tick_it_happens():
    """A sole 0.1 mm above the ground coming down at 0.5 m/s meets it within the tick: the
    tick stops it (impact) and lands it on the plane, rather than closing the gap slowly
    and stopping it on the next tick."""
    pre = _landing_state()
    pre = pre.replace(base_pos=pre.base_pos + np.array([0.0, 0.0, 1e-4]))
    with plant() as p:
        p.reset(pre)
        p.step(np.zeros(N_JOINTS))
        s = p.state()
        assert p.foot_contacts()["right"].in_contact
    # sole stopped to the O(dt) velocity gravity and the joints give it after the impact
    assert np.abs(FM.sole_twist(s, "right")[:3]).max() < 0.5 * 9.81 * 1e-3
    # and on the ground to 1 % of the 0.1 mm gap it closed: the projection is linear in the
    # Jacobian at the start of the step (measured 0.17 µm left, closed by the next tick)
    np.testing.assert_allclose(FM.sole_corners(s, "right")[:, 2], 0.0, atol=1e-6)


# ---------------------------------------------------------------------- reports
def test_foot_contacts_report_the_points():
    with plant() as p:
        p.reset(RobotState.standing(ROBOT))
        for _ in range(20):
            before = p.state()
            p.step(pd(p))
        c = p.foot_contacts()
        for side in SIDES:
            fc = c[side]
            assert fc.in_contact and len(fc.points) >= 2
            # origin: the sole centre where the step's problem was set up (the pre-step state)
            np.testing.assert_allclose(fc.origin, FM.sole_pose(before, side).position, atol=1e-15)
            w = np.zeros(6)
            for pt in fc.points:
                np.testing.assert_array_equal(pt.normal, [0.0, 0.0, 1.0])
                assert pt.normal_force > 0
                assert np.linalg.norm(pt.friction_force) <= 0.7 * pt.normal_force + 1e-9
                w[:3] += pt.force
                w[3:] += np.cross(pt.position - fc.origin, pt.force)
            np.testing.assert_allclose(fc.wrench, w, atol=1e-12)
        assert p.foot_contacts() is c  # cached until the next step
        # the contacts' point arrays are read-only, and not changed by the steps after
        frozen = [(pt.position.copy(), pt.force.copy()) for pt in c["right"].points]
        for pt in c["right"].points:
            with pytest.raises(ValueError):
                pt.force[0] = 1.0
        with pytest.raises(ValueError):
            c["right"].wrench[0] = 1.0
        for _ in range(5):
            p.step(pd(p) + 5.0)
            p.foot_contacts()
        for pt, (pos, f) in zip(c["right"].points, frozen, strict=True):
            assert np.array_equal(pt.position, pos) and np.array_equal(pt.force, f)


def test_body_contacts_and_foot_poses():
    with plant() as p:
        p.reset(RobotState.standing(ROBOT))
        assert p.body_contacts() == frozenset()
        poses = p.foot_poses()
        for side in SIDES:
            M = FM.model.frames[FM.foot_frame[side]]
            assert M.name == f"{side}_foot"
            sole = FM.sole_pose(p.state(), side)
            np.testing.assert_allclose(
                poses[side][0] + poses[side][1] @ ROBOT.sole_center_in_foot(),
                sole.position,
                atol=1e-15,
            )
        # lying on its back: torso box and thighs on the ground
        lying = RobotState(
            (0, 0, 0.06),
            (0, -np.sin(np.pi / 4), 0, np.cos(np.pi / 4)),
            np.zeros(3),
            np.zeros(3),
            np.zeros(14),
            np.zeros(14),
        )
        p.reset(lying)
        assert "torso" in p.body_contacts()


# ---------------------------------------------------------------------- snapshots
@pytest.mark.parametrize(
    "solver,ground", [("lemke", "rigid"), ("lemke", "soft"), ("pgs", "rigid"), ("admm", "soft")]
)
def test_snapshot_restore_is_bit_for_bit(solver, ground):
    rng = np.random.default_rng(9)
    noise = rng.normal(0, 3.0, (150, N_JOINTS))

    def run(p, rows):
        out = []
        for r in rows:
            p.step(pd(p) + r)
            c = p.foot_contacts()
            out.append(np.concatenate([p.state().as_vector(), c["right"].wrench, c["left"].wrench]))
        return np.array(out)

    with plant(solver, ground) as p:
        p.reset(RobotState.standing(ROBOT))
        run(p, noise[:50])
        snap = p.snapshot()
        t = p.time
        a = run(p, noise[50:])
        p.restore(snap)
        assert p.time == t
        b = run(p, noise[50:])
    np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------- the lean rigid step
def _walk_states(monkeypatch, impl=None, general=False, steps=1):
    """States of a ``steps``-step `wang2012` walk on the rigid ground, with the rigid step
    implementation ``impl`` (a class), or with the general step of the soft/cone paths."""
    import stridelab.backends.pinocchio.plant as bp
    from stridelab.analysis.walking import walk

    if impl is not None:
        monkeypatch.setattr(bp, "_RigidStep", impl)
        if impl is not bp._RigidStepCompiled:  # the numpy twins throughout
            monkeypatch.setattr(bp, "_state_arrays", bp.state_arrays_numpy)
    if general:
        orig = bp.PinocchioPlant.__init__

        def init(self, *a, **k):
            orig(self, *a, **k)
            self._rigid = None

        monkeypatch.setattr(bp.PinocchioPlant, "__init__", init)
    r = walk("pinocchio", "wang2012", steps)
    assert r.metrics["steps_completed"] == steps
    return r.sim.trajectory.states


def test_rigid_step_compiled_and_numpy_give_the_same_trajectory(monkeypatch):
    """The compiled step and state read (backends/pinocchio/step_kernel.pyx) and their numpy
    twins make the same BLAS/LAPACK calls and the same element-wise operations: one step of
    walking (~1500 ticks, impacts included) is the same to the last bit."""
    import os

    import stridelab.backends.pinocchio.plant as bp
    from stridelab.backends.pinocchio.contact import RigidStepNumpy

    if bp._RigidStepCompiled is None:
        if os.environ.get("STRIDELAB_ALLOW_NUMPY_LEMKE") == "1":
            pytest.skip("compiled step not built (allowed by STRIDELAB_ALLOW_NUMPY_LEMKE)")
        pytest.fail("backends/pinocchio/step_kernel.pyx is not built (pip install -e .)")
    with monkeypatch.context() as mp:
        a = _walk_states(mp, bp._RigidStepCompiled)
    with monkeypatch.context() as mp:
        b = _walk_states(mp, RigidStepNumpy)
    assert a.shape == b.shape
    assert np.array_equal(a, b)


def test_rigid_step_agrees_with_the_general_step(monkeypatch):
    """The lean step (Cholesky solves, pivoted-Cholesky projection) against the general step
    the soft and cone paths use (explicit M⁻¹, least-squares projection) on the same walk:
    the arithmetic differs, so the states agree to round-off amplified by the closed loop
    (measured 2e-11 over 2 steps); 1e-8 bounds it with room, far below any figure of a walk
    (mm, mrad)."""
    a = _walk_states(monkeypatch)
    with monkeypatch.context() as mp:
        b = _walk_states(mp, general=True)
    n = min(len(a), len(b))
    assert abs(len(a) - len(b)) <= 1
    assert np.max(np.abs(a[:n] - b[:n])) < 1e-8


def test_state_arrays_compiled_numpy_and_from_pinocchio_agree_bit_for_bit():
    """The plant's state read (compiled `state_arrays`, its numpy twin) is
    `FloatingModel.from_pinocchio`'s state to the last bit, on random configurations
    (quaternions of any norm, velocities over five decades)."""
    import os

    import stridelab.backends.pinocchio.plant as bp

    rng = np.random.default_rng(5)
    impls = [bp.state_arrays_numpy]
    if bp._state_arrays_compiled is not None:
        impls.append(bp._state_arrays_compiled)
    elif os.environ.get("STRIDELAB_ALLOW_NUMPY_LEMKE") != "1":
        pytest.fail(
            "the compiled state_arrays (backends/pinocchio/step_kernel.pyx) is not built "
            "(pip install -e . compiles it; set STRIDELAB_ALLOW_NUMPY_LEMKE=1 to accept numpy)"
        )
    for _ in range(500):
        q = rng.normal(size=FM.model.nq) * 10.0 ** rng.uniform(-1, 1)
        v = rng.normal(size=FM.model.nv) * 10.0 ** rng.uniform(-2, 3)
        ref = FM.from_pinocchio(q, v)
        for f in impls:
            got = RobotState.trusted(*f(q, v, FM.pin_index))
            assert np.array_equal(got.as_vector(), ref.as_vector())


def test_psd_solve_on_a_rank_deficient_delassus_block():
    """Four coplanar corners of one sole: G_nn has rank 3; a consistent right-hand side is
    solved exactly (the displacement is that of the least-squares solve)."""
    from stridelab.backends.pinocchio.contact import psd_solve

    rng = np.random.default_rng(1)
    J = rng.normal(size=(3, 20))
    C = np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, -1]])  # 4th = 1st + 2nd − 3rd
    Jn = C @ J
    G = Jn @ Jn.T
    b = Jn @ rng.normal(size=20)
    y = psd_solve(G, b)
    ls = np.linalg.lstsq(G, b, rcond=1e-12)[0]
    assert np.max(np.abs(G @ y - b)) < 1e-12 * np.abs(b).max() * 10
    assert np.allclose(Jn.T @ y, Jn.T @ ls, rtol=0, atol=1e-10)


def test_foot_report_compiled_numpy_and_from_points_agree_bit_for_bit():
    """The sole wrenches of foot_contacts (compiled, numpy twin) are the numbers of
    `FootContact.from_points` on the same corners, exactly, on loads of every pattern; the
    per-sole point arrays are the loaded corners' rows, in order, and every array is
    read-only (the contacts hand them out)."""
    import stridelab.backends.pinocchio.plant as bp
    from stridelab.backends.pinocchio.contact import foot_report_numpy
    from stridelab.core.plant import ContactPoint, FootContact

    rng = np.random.default_rng(3)
    impls = [foot_report_numpy]
    if bp._foot_report_compiled is not None:
        impls.append(bp._foot_report_compiled)
    for _ in range(300):
        P = rng.normal(size=(8, 3)) * 0.1
        F = rng.normal(size=(8, 3)) * 10.0 ** rng.integers(-3, 3, size=(8, 1))
        C = rng.normal(size=(2, 3)) * 0.1
        got = [f(P, F, C) for f in impls]
        for i, side in enumerate(SIDES):
            on = F[4 * i : 4 * i + 4, 2] > 0
            pts = tuple(
                ContactPoint(P[j], np.array([0.0, 0, 1]), F[j])
                for j in range(4 * i, 4 * i + 4)
                if F[j, 2] > 0
            )
            ref = FootContact.from_points(side, C[i], pts).wrench
            for W, loaded, *feet in got:
                pos, frc = feet[i]
                assert np.array_equal(W[i], ref)
                assert np.array_equal(loaded[4 * i : 4 * i + 4], on)
                assert pos.shape == frc.shape == (int(on.sum()), 3)
                assert np.array_equal(pos, P[4 * i : 4 * i + 4][on])
                assert np.array_equal(frc, F[4 * i : 4 * i + 4][on])
                for a in (W, loaded, pos, frc):
                    assert not a.flags.writeable


def test_body_check_shortcuts_give_the_full_answer():
    """`backends.pinocchio.body.BodyCheck` skips joints that cannot be near the ground (reach
    bound): on random poses at heights from below the ground to above standing it answers what the
    full check (FK of every joint, every torso corner) answers."""
    from stridelab.backends.pinocchio.body import _CORNERS, _LEG_RADIUS, BodyCheck

    robot = RobotParams()
    fm = FloatingModel(robot)
    check = BodyCheck(fm)
    rng = np.random.default_rng(0)
    lo, hi = robot.joint_limits()
    hits = 0
    for _ in range(2000):
        quat = rng.normal(size=4)
        s = RobotState(
            np.array([0.0, 0.0, rng.uniform(-0.1, 1.2)]),
            quat / np.linalg.norm(quat),
            np.zeros(3),
            np.zeros(3),
            rng.uniform(lo, hi),
            np.zeros(N_JOINTS),
        )
        fm.update(s)
        full = set()
        if np.min(_CORNERS @ s.rotation.T[:, 2] + s.base_pos[2]) < 0.0:
            full.add("torso")
        for side in SIDES:
            zs = [
                fm.data.oMi[fm.model.getJointId(f"{side}_{j}")].translation[2]
                for j in ("hip_pitch", "knee", "ankle_pitch")
            ]
            if min(zs[0], zs[1]) < _LEG_RADIUS:
                full.add(f"{side}_thigh")
            if min(zs[1], zs[2]) < _LEG_RADIUS:
                full.add(f"{side}_shin")
        assert check(s) == frozenset(full)
        hits += bool(full)
    assert 200 < hits < 1800


def test_body_contacts_read_the_steps_placements_and_follow_the_state():
    """The plant's `body_contacts` reads the joint placements of the step's own
    ``computeAllTerms`` pass (no pass of its own): on random states, reset or stepped into,
    it answers what `touching_links` (its own kinematics) answers on the plant's state, and
    stepping after it gives the trajectory of a plant never asked (the shared pass is the
    step's, not another)."""
    from stridelab.backends.pinocchio.body import touching_links

    robot = RobotParams()
    fm = FloatingModel(robot)
    rng = np.random.default_rng(1)
    lo, hi = robot.joint_limits()
    asked = make_plant("pinocchio", robot, PlantSettings(dt=1e-3))
    quiet = make_plant("pinocchio", robot, PlantSettings(dt=1e-3))
    hits = 0
    for _ in range(60):
        quat = rng.normal(size=4)
        s = RobotState(
            np.array([0.0, 0.0, rng.uniform(0.0, 1.0)]),
            quat / np.linalg.norm(quat),
            rng.normal(size=3),
            rng.normal(size=3),
            rng.uniform(lo, hi),
            rng.normal(size=N_JOINTS),
        )
        asked.reset(s)
        quiet.reset(s)
        for _ in range(3):
            got = asked.body_contacts()
            assert got == touching_links(fm, asked.state())
            hits += bool(got)
            tau = rng.normal(size=N_JOINTS) * 20.0
            asked.step(tau)
            quiet.step(tau)
            assert np.array_equal(asked.state().as_vector(), quiet.state().as_vector())
    assert 20 < hits < 170  # both answers occur
