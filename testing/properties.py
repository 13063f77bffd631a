"""Cross-engine properties: where the backends agree with the model and with each other.

Each property is a function ``check(make, example) -> Measurement`` where ``make(**settings)``
builds a plant of one backend and ``example`` comes from the property's hypothesis strategy
(`PROPERTIES[name].strategy`). A measurement carries the discrepancy, the tolerance it must
stay under and the reason for that tolerance. `tests/test_cross_engine.py` drives them with
hypothesis under pytest; ``stridelab validate`` runs the same checks outside pytest and prints
the worst discrepancy per check and backend.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from hypothesis import strategies as st

from ..core.impact import impact_map
from ..core.models import FloatingModel
from ..core.plant import Plant
from ..core.robot import N_JOINTS, SIDES, RobotParams
from ..core.state import RobotState
from . import strategies as sls
from .conformance import Holder

G = 9.81


@dataclass(frozen=True)
class Measurement:
    """One example's outcome: ``discrepancy`` must be <= ``tolerance``."""

    discrepancy: float
    tolerance: float
    detail: str = ""

    @property
    def passed(self) -> bool:
        return bool(np.isfinite(self.discrepancy) and self.discrepancy <= self.tolerance)


@dataclass(frozen=True)
class Property:
    name: str
    check: Callable[..., Measurement]
    strategy: Callable[[RobotParams], st.SearchStrategy]
    reason: str
    capability: str | None = None
    max_examples: int = 10


_MODELS: dict[RobotParams, FloatingModel] = {}


def _model(robot: RobotParams) -> FloatingModel:
    if robot not in _MODELS:
        _MODELS[robot] = FloatingModel(robot)
    return _MODELS[robot]


# --------------------------------------------------------------------------- dynamics
def check_mass_matrix(make, state: RobotState) -> Measurement:
    """The engine's mass matrix and bias forces equal the model's (relative, max norm)."""
    with make() as plant:
        plant.require("forward_dynamics")
        plant.reset(state)
        fm = _model(plant.robot)
        M, b = plant.mass_matrix(), plant.bias_forces()
        Mm, bm = fm.mass_matrix(state), fm.bias_forces(state)
        e = max(
            np.abs(M - Mm).max() / np.abs(Mm).max(), np.abs(b - bm).max() / (1 + np.abs(bm).max())
        )
        # 1e-9: two rigid-body codes from the same URDF agree to ~1e-13, except where DART's
        # second-order exponential map (torso rotation vectors under 1e-3 rad) tilts its
        # torso by up to 1.35e-10 rad: 7e-9 N m on gravity torques of ~300 N m, 2e-11
        # relative (measured); a convention slip (body vs world twist, the Ṫx term, joint
        # order) shows at 1e-2 or more
        return Measurement(float(e), 1e-9, f"state={state}")


def check_one_step(make, example) -> Measurement:
    """In the air, one step's velocity change over dt equals the model's forward dynamics
    ẋ = M⁻¹(Sᵀτ - b) at the start state, relative to 1 + |ẋ|."""
    state, tau = example
    with make() as plant:
        plant.reset(state)
        plant.step(tau)
        s1 = plant.state()
        fm = _model(plant.robot)
        xdot = fm.forward_dynamics(state, tau)
        meas = (s1.generalized_velocity() - state.generalized_velocity()) / plant.dt
        e = float(np.abs(meas - xdot).max() / (1 + np.abs(xdot).max()))
        return Measurement(e, plant.dt, f"worst DOF {int(np.argmax(np.abs(meas - xdot)))}")


# --------------------------------------------------------------------------- kinematics
def check_kinematics(make, state: RobotState) -> Measurement:
    """Foot poses from the engine's kinematics equal the model's."""
    with make() as plant:
        plant.require("kinematics")
        plant.reset(state)
        fm = _model(plant.robot)
        fm.update(state)
        e = 0.0
        for side, (p, R) in plant.foot_poses().items():
            M = fm.data.oMf[fm.foot_frame[side]]
            e = max(e, np.abs(p - M.translation).max(), np.abs(R - M.rotation).max())
        return Measurement(float(e), 1e-9, "")


# --------------------------------------------------------------------------- contact at rest
def _settle(plant: Plant, state: RobotState, stance: str, seconds: float):
    plant.reset(state)
    hold = Holder(plant, state.q)
    hold.ctrl.reset(state, stance)
    for _ in range(int(round(seconds / plant.dt))):
        plant.step(hold())
    return hold


def check_standing_weight(make, posture: sls.StandingPosture) -> Measurement:
    """A single-support posture held still: the stance sole carries m g (time mean)."""
    with make() as plant:
        hold = _settle(plant, posture.state, posture.stance, 0.5)
        fz = []
        for _ in range(int(round(0.1 / plant.dt))):
            plant.step(hold())
            c = plant.foot_contacts()
            fz.append(sum(c[s].force[2] for s in SIDES))
        mg = plant.robot.total_mass * G
        return Measurement(abs(float(np.mean(fz)) - mg) / mg, 0.01, f"mean fz {np.mean(fz):.2f}")


def check_standing_cop(make, posture: sls.StandingPosture) -> Measurement:
    """Held still, the centre of pressure of the engine's contact forces is the ZMP of the
    model at rest: the CoM's ground projection (m)."""
    with make() as plant:
        hold = _settle(plant, posture.state, posture.stance, 0.5)
        plant.step(hold())
        c = plant.foot_contacts()[posture.stance]
        if not c.points:
            return Measurement(float("inf"), 0.002, "no contact points")
        pos = np.array([p.position for p in c.points])
        frc = np.array([p.force for p in c.points])
        cop = (pos * frc[:, 2:3]).sum(0) / frc[:, 2].sum()
        com = _model(plant.robot).com(plant.state())
        e = float(np.linalg.norm(cop[:2] - com[:2]))
        return Measurement(e, 0.002, f"cop {cop[:2].round(4)} com {com[:2].round(4)}")


# --------------------------------------------------------------------------- friction
def check_slide(make, example) -> Measurement:
    """Coulomb's law at every contact point of a standing robot launched at v0 along a
    horizontal heading (it slides, then sticks): a point that slides (speed > 5 mm/s) has
    |f_t| = μ f_n with f_t opposite to its velocity; a point strictly inside the cone
    (|f_t| < 0.9 μ f_n) does not slide. The discrepancy is the worst of
    | |f_t|/(μ f_n) - 1 | + (1 + cos(f_t, v_t))/2 over sliding points and of
    speed / (5 mm/s) - 1 over points inside the cone (positive when such a point slides)."""
    mu, v0, heading = example
    with make(friction=mu) as plant:
        fm = _model(plant.robot)
        d = np.array([np.cos(heading), np.sin(heading), 0.0])
        plant.reset(RobotState.standing(plant.robot).replace(base_lin_vel=v0 * d))
        hold = Holder(plant)
        worst, where, slid, stuck = 0.0, "", 0, 0
        for _ in range(int(round(0.4 / plant.dt))):
            plant.step(hold())
            s = plant.state()
            contacts = plant.foot_contacts()
            for side in SIDES:
                tw = fm.sole_twist(s, side)
                o = contacts[side].origin
                for p in contacts[side].points:
                    fn = p.normal_force
                    if fn < 1.0:  # unloaded points carry no friction information
                        continue
                    ft = p.friction_force
                    v = tw[:3] + np.cross(tw[3:], p.position - o)
                    vt = v - (v @ p.normal) * p.normal
                    speed = float(np.linalg.norm(vt))
                    ratio = float(np.linalg.norm(ft) / (mu * fn))
                    if speed > 5e-3:
                        slid += 1
                        cosang = float(ft @ vt / (np.linalg.norm(ft) * speed + 1e-300))
                        e = abs(ratio - 1.0) + (1.0 + cosang) / 2.0
                    elif ratio < 0.9:
                        stuck += 1
                        e = max(0.0, speed / 5e-3 - 1.0)
                    else:
                        continue
                    if e > worst:
                        worst, where = (
                            e,
                            f"t={plant.time:.3f} {side} ratio {ratio:.3f} speed {speed:.2e}",
                        )
        if slid == 0 or stuck == 0:
            return Measurement(
                float("inf"),
                0.05,
                f"scenario did not slide and stick ({slid} sliding, {stuck} sticking point-ticks)",
            )
        return Measurement(worst, 0.05, f"{slid} sliding, {stuck} sticking; worst at {where}")


# --------------------------------------------------------------------------- impact
def _impact_error(make, posture, v_down: float, dt: float) -> tuple[float, str]:
    with make(gravity=0.0, dt=dt) as plant:
        fm = _model(plant.robot)
        s = posture.state
        s = s.replace(base_pos=s.base_pos + [0, 0, 0.001], base_lin_vel=np.array([0, 0, v_down]))
        plant.reset(s)
        pre, hit = s, None
        for k in range(int(round(0.05 / dt))):
            before = plant.state()
            plant.step(np.zeros(N_JOINTS))
            c = plant.foot_contacts()[posture.stance]
            if hit is None:
                if c.in_contact and c.force[2] > 0:
                    hit, pre = k, before
                else:
                    continue
            post = plant.state()
            # the impact is over when the sole has stopped; a sole that meets the ground
            # between two ticks is stopped over two ticks by a velocity-level stepper
            if abs(fm.sole_twist(post, posture.stance)[2]) < 0.1 * abs(v_down) or k > hit + 3:
                pred = impact_map(fm, pre, posture.stance).state
                e = np.abs(post.generalized_velocity() - pred.generalized_velocity()).max()
                foot = np.abs(fm.sole_twist(post, posture.stance)).max()
                return float(e / abs(v_down)), f"{k - hit + 1} ticks, sole speed after {foot:.1e}"
        return float("inf"), "the sole never touched the ground"


def check_impact(make, example) -> Measurement:
    """A flat sole landing at speed stops, and the velocity jump of the whole robot on the
    impact tick is the impact map's (eq. 7), relative to the landing speed, within 5 % × dt /
    1 ms: checked at dt = 1 ms and 0.25 ms (the discrepancy is the worse of the two errors
    over their tolerances; <= 1 passes). Gravity is off and the joints are free (zero
    torque: the paper's passive impact)."""
    posture, v_down = example
    from hypothesis import assume

    # the flat-foot map holds only if its impulse is one the sole can give: inside the sole
    # and the friction cone (else the real foot rolls onto an edge or slides)
    res = impact_map(
        _model(RobotParams()),
        posture.state.replace(base_lin_vel=np.array([0, 0, v_down])),
        posture.stance,
    )
    assume(res.inside_sole and res.friction_ratio < 0.7)
    e1, d1 = _impact_error(make, posture, v_down, 1e-3)
    e4, d4 = _impact_error(make, posture, v_down, 2.5e-4)
    return Measurement(
        max(e1 / 0.05, e4 / 0.0125),
        1.0,
        f"error {e1:.2e} at 1 ms ({d1}), {e4:.2e} at 0.25 ms ({d4})",
    )


# --------------------------------------------------------------------------- convergence
def check_convergence(make, example) -> Measurement:
    """A contact-free swing (joint PD towards a posture, 0.2 s) converges to the model's
    accurate solution as dt shrinks: the final-state error at dt = 0.5 ms is below half the
    error at 2 ms (first-order steppers divide it by 4) or below 1e-7."""
    from scipy.integrate import solve_ivp

    state, target = example
    robot = RobotParams()
    fm = _model(robot)
    kp, kd = 20.0, 1.0  # gentle: explicit steppers stay stable at 2 ms on the light links

    def torques(s: RobotState) -> np.ndarray:
        return -kp * (s.q - target) - kd * s.dq

    def rhs(_t, y):
        s = _from_y(y)
        xd = fm.forward_dynamics(s, torques(s))
        return np.concatenate(
            [s.base_lin_vel, _quat_rate(s.base_quat, s.base_ang_vel), s.dq, xd[:3], xd[3:6], xd[6:]]
        )

    y0 = _to_y(state)
    ref = solve_ivp(rhs, (0, 0.2), y0, rtol=1e-10, atol=1e-12).y[:, -1]
    ref_state = _from_y(ref)
    errs = {}
    for dt in (2e-3, 5e-4):
        with make(dt=dt) as plant:
            plant.reset(state)
            for _ in range(int(round(0.2 / dt))):
                plant.step(torques(plant.state()))
            s = plant.state()
        errs[dt] = float(
            max(np.abs(s.q - ref_state.q).max(), np.abs(s.base_pos - ref_state.base_pos).max())
        )
    ratio = errs[5e-4] / errs[2e-3] if errs[2e-3] > 1e-7 else 0.0
    return Measurement(
        ratio if errs[5e-4] > 1e-7 else 0.0,
        0.5,
        f"error {errs[2e-3]:.2e} at 2 ms, {errs[5e-4]:.2e} at 0.5 ms",
    )


def _quat_rate(quat: np.ndarray, w_world: np.ndarray) -> np.ndarray:
    x, y, z, w = quat
    wx, wy, wz = w_world
    # q̇ = ½ (0, ω) ⊗ q for a world-frame angular velocity (Hamilton product, xyzw storage)
    return 0.5 * np.array(
        [
            wx * w + wy * z - wz * y,
            -wx * z + wy * w + wz * x,
            wx * y - wy * x + wz * w,
            -wx * x - wy * y - wz * z,
        ]
    )


def _to_y(s: RobotState) -> np.ndarray:
    return np.concatenate([s.base_pos, s.base_quat, s.q, s.base_lin_vel, s.base_ang_vel, s.dq])


def _from_y(y: np.ndarray) -> RobotState:
    quat = y[3:7] / np.linalg.norm(y[3:7])
    return RobotState(y[0:3], quat, y[21:24], y[24:27], y[7:21], y[27:41])


# --------------------------------------------------------------------------- registry
def _air_states(robot):
    return sls.robot_states(
        robot,
        height=(2.0, 3.0),
        max_lin_vel=1.0,
        max_ang_vel=1.0,
        max_joint_vel=1.0,
        joint_scale=0.5,
    )


PROPERTIES: dict[str, Property] = {
    p.name: p
    for p in (
        Property(
            "mass_matrix",
            check_mass_matrix,
            lambda r: sls.robot_states(
                r, height=(2.0, 3.0), max_lin_vel=2.0, max_ang_vel=4.0, max_joint_vel=6.0
            ),
            "same URDF numbers through different algorithms: only round-off differs",
            capability="forward_dynamics",
            max_examples=20,
        ),
        Property(
            "one_step",
            check_one_step,
            lambda r: st.tuples(_air_states(r), sls.torques(10.0)),
            "a first-order stepper's velocity change matches a(q0, v0) up to O(dt) "
            "terms of the velocity-dependent forces and coordinate maps: measured <= "
            "1.2e-5 relative at dt = 1 ms with velocities <= 1; dt relative leaves two "
            "orders of margin, while a 5 % mass error shows at about 1e-2",
            max_examples=10,
        ),
        Property(
            "kinematics",
            check_kinematics,
            _air_states,
            "the same kinematic tree: only round-off differs",
            capability="kinematics",
            max_examples=10,
        ),
        Property(
            "standing_weight",
            check_standing_weight,
            lambda r: sls.standing_postures(r, margin=0.03),
            "at rest the mean normal force is m g up to the residual vertical "
            "acceleration of the held body",
            max_examples=3,
        ),
        Property(
            "standing_cop",
            check_standing_cop,
            lambda r: sls.standing_postures(r, margin=0.03),
            "at rest the CoP is the CoM projection up to the residual accelerations of "
            "the PD-held joints (< 1 mm) and the engine's contact compliance",
            max_examples=3,
        ),
        Property(
            "slide",
            check_slide,
            lambda r: st.tuples(
                st.floats(0.05, 0.3),
                st.floats(0.1, 0.3),
                st.sampled_from([0.0, np.pi / 2, np.pi, 3 * np.pi / 2]),
            ),
            "Coulomb friction: on the cone when sliding, inside only when sticking. "
            "Launched along x or y, where the exact cone, Bullet's cone, our inscribed "
            "pyramid and DART's box pyramid coincide (off-axis they differ by design: an "
            "inscribed 4-edge pyramid gives 0.71 μ f_n diagonally, a box 1.41 μ f_n); "
            "5 % covers solver tolerances",
            max_examples=3,
        ),
        Property(
            "impact",
            check_impact,
            lambda r: st.tuples(sls.standing_postures(r, margin=0.03), st.floats(-0.5, -0.1)),
            "a time-stepped contact resolves the impact within one tick; what differs from "
            "the instantaneous map is O(dt): the tolerance is 5 % of the landing speed "
            "times dt / 1 ms",
            max_examples=3,
        ),
        Property(
            "convergence",
            check_convergence,
            lambda r: st.tuples(_air_states(r), sls.joint_configurations(r, scale=0.3)),
            "first-order steppers: the error falls with dt",
            max_examples=2,
        ),
    )
}


def known_difference(check: str, backend: str) -> tuple[float, str] | None:
    """(bound, reason) of a measured engine difference (a modelling choice, not a bug) that
    a plugin declared through `stridelab_register_known_differences` (the built-in
    engines declare theirs in their own modules), or None. The suite measures the check,
    asserts it stays under the bound, so a change either way shows."""
    from ..core.registry import host

    return host().known_difference(check, backend)


@dataclass
class Report:
    """Worst measurement of one property on one backend."""

    check: str
    backend: str
    worst: float = 0.0
    tolerance: float = 0.0
    passed: bool = True
    examples: int = 0
    worst_example: str = ""
    skipped: str = ""
    failures: list[str] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        """``pass``, ``FAIL``, ``skip``, or ``known`` (a documented engine difference that
        stays under its measured bound; ``FAIL`` if it grows past it)."""
        if self.skipped:
            return "skip"
        known = known_difference(self.check, self.backend)
        if known is not None:
            return "known" if self.worst <= known[0] else "FAIL"
        return "pass" if self.passed else "FAIL"

    def as_dict(self) -> dict[str, Any]:
        d = {
            k: getattr(self, k)
            for k in (
                "check",
                "backend",
                "worst",
                "tolerance",
                "passed",
                "examples",
                "worst_example",
                "skipped",
            )
        }
        d["verdict"] = self.verdict
        known = known_difference(self.check, self.backend)
        if known is not None:
            d["known_bound"], d["known_reason"] = known
        return d


def run_property(
    prop: Property,
    backend: str,
    examples: int | None = None,
    seed: int = 0,
    robot: RobotParams | None = None,
    make=None,
    options: dict[str, Any] | None = None,
) -> Report:
    """Run one property on one backend over hypothesis-generated examples (no shrinking,
    no example database: a deterministic sweep for ``seed``; ``options`` are the engine's
    knobs, as `make_plant` takes them); never raises on a failed
    example, records the worst."""
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hseed

    from ..core.errors import CapabilityMissing, StridelabError
    from ..core.plant import PlantSettings
    from ..core.registry import host, make_plant

    robot = robot or RobotParams()
    rep = Report(prop.name, backend)
    if make is None:
        cls = host().backend(backend)
        if prop.capability and prop.capability not in cls.capabilities:
            rep.skipped = f"{backend} lacks {prop.capability}"
            return rep

        def make(**kw):
            return make_plant(backend, robot, PlantSettings(**kw), **(options or {}))

    n = examples or prop.max_examples

    @settings(
        max_examples=n,
        database=None,
        deadline=None,
        phases=[Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
    @hseed(seed)
    @given(prop.strategy(robot))
    def sweep(example):
        try:
            m = prop.check(make, example)
        except CapabilityMissing as e:
            rep.skipped = str(e)
            return
        except StridelabError as e:
            m = Measurement(float("inf"), float("nan"), f"{type(e).__name__}: {e}")
        rep.examples += 1
        rep.tolerance = m.tolerance if np.isfinite(m.tolerance) else rep.tolerance
        if not m.passed:
            rep.passed = False
            rep.failures.append(m.detail)
        if not (m.discrepancy <= rep.worst) or rep.examples == 1:
            rep.worst = m.discrepancy
            rep.worst_example = m.detail

    sweep()
    return rep
