"""Pinocchio backend: the contact LCP alone (8 sole corners), full steps of the standing
robot with each contact solver, on rigid and soft ground, and the per-tick reads of the
standing robot (foot contacts, state, body contacts), each on hot caches (the walking loop's
figures are in bench_tick.py).

Set-up (plant construction, 0.5 s of settling) happens here and is not timed. The robot is
held by a joint PD (gains as in tests/test_backend_pinocchio.py: stable at dt = 1 ms on both
grounds); computing it costs a few microseconds of each step case. The LCP cases solve the
problem of a standing robot (every corner sticks) and of a robot launched at 0.3 m/s (every
corner slides), cold (Lemke from the all-slack basis) and warm (the basis of the previous
step tried first, as the plant does every step).
"""

from __future__ import annotations

import numpy as np

from stridelab.backends.pinocchio import PinocchioPlant, lcp
from stridelab.backends.pinocchio.contact import all_corners_problem
from stridelab.backends.pinocchio.lcp import ContactProblem, friction_directions, solve_pyramid
from stridelab.core.models import FloatingModel
from stridelab.core.plant import GroundModel, PlantSettings
from stridelab.core.robot import JOINT_NAMES, RobotParams
from stridelab.core.state import RobotState

KP = 2000.0
KD = np.array([2.0 if ("yaw" in n or "ankle" in n) else 20.0 for n in JOINT_NAMES])


def _problem(robot: RobotParams, state: RobotState, dt: float = 1e-3) -> ContactProblem:
    """The contact problem of the first step from ``state`` with all 8 corners."""
    return all_corners_problem(FloatingModel(robot), state, dt)


def _standing(robot: RobotParams, ground: str, solver: str, **opts) -> PinocchioPlant:
    p = PinocchioPlant(
        robot, PlantSettings(ground=GroundModel(ground)), contact_solver=solver, **opts
    )
    p.reset(RobotState.standing(robot))
    for _ in range(500):
        s = p.state()
        p.step(-KP * s.q - KD * s.dq)
    return p


def _numpy_path(fn):
    """``fn`` with backends/lcp.py's numpy pivoting loop, principal solve and cold start."""

    def run():
        saved = lcp._lemke_run, lcp._try_basis, lcp._cold_start
        lcp._lemke_run, lcp._try_basis, lcp._cold_start = (
            lcp._lemke_run_numpy,
            lcp._try_basis_numpy,
            lcp._cold_start_numpy,
        )
        try:
            fn()
        finally:
            lcp._lemke_run, lcp._try_basis, lcp._cold_start = saved

    return run


def cases():
    robot = RobotParams()
    D = friction_directions(4)
    stand = _problem(robot, RobotState.standing(robot))
    # a robot launched at 0.3 m/s with zero torques: every corner slides; the problems of
    # two consecutive steps (the warm case: the previous step's basis on this step's LCP)
    glider = PinocchioPlant(robot, PlantSettings())
    glider.reset(
        RobotState.standing(robot).replace(
            base_lin_vel=np.array([0.3 * np.cos(0.5), 0.3 * np.sin(0.5), 0.0])
        )
    )
    for _ in range(5):
        glider.step(np.zeros(len(JOINT_NAMES)))
    slide_prev = _problem(robot, glider.state())
    glider.step(np.zeros(len(JOINT_NAMES)))
    slide = _problem(robot, glider.state())
    basis_stand = solve_pyramid(stand, D).basis
    basis_slide = solve_pyramid(slide_prev, D).basis

    yield (
        "pinocchio: LCP 8 contacts, Lemke cold, resting feet",
        lambda: solve_pyramid(stand, D),
        200,
    )
    yield (
        "pinocchio: LCP 8 contacts, Lemke cold, sliding feet",
        lambda: solve_pyramid(slide, D),
        50,
    )
    # the same two cold solves on the numpy path (what runs when the compiled kernel,
    # backends/pinocchio/lemke_kernel.pyx, is not built)
    yield (
        "pinocchio: LCP 8 contacts, Lemke cold, resting feet, numpy path",
        _numpy_path(lambda: solve_pyramid(stand, D)),
        50,
    )
    yield (
        "pinocchio: LCP 8 contacts, Lemke cold, sliding feet, numpy path",
        _numpy_path(lambda: solve_pyramid(slide, D)),
        10,
    )
    yield (
        "pinocchio: LCP 8 contacts, Lemke warm (previous step's basis), resting",
        lambda: solve_pyramid(stand, D, basis_guess=basis_stand),
        500,
    )
    yield (
        "pinocchio: LCP 8 contacts, Lemke warm (previous step's basis), sliding",
        lambda: solve_pyramid(slide, D, basis_guess=basis_slide),
        500,
    )

    def step(p: PinocchioPlant):
        def fn():
            s = p.state()
            p.step(-KP * s.q - KD * s.dq)

        return fn

    for solver in ("lemke", "pgs", "admm"):
        yield (
            f"pinocchio: step, both feet down, rigid, {solver}",
            step(_standing(robot, "rigid", solver)),
            500,
        )
    yield (
        "pinocchio: step, both feet down, rigid, lemke without warm start",
        step(_standing(robot, "rigid", "lemke", warm_start=False)),
        100,
    )
    for solver in ("lemke", "admm"):
        yield (
            f"pinocchio: step, both feet down, soft ground, {solver}",
            step(_standing(robot, "soft", solver)),
            500,
        )
    air = PinocchioPlant(robot, PlantSettings())
    air.reset(RobotState.standing(robot, base_pos=(0.0, 0.0, 1e3)))
    yield (
        "pinocchio: step in the air (no contact)",
        lambda: air.step(np.zeros(len(JOINT_NAMES))),
        1000,
    )
    # what the base class's step template (check, saturate at the torque limit, record)
    # costs per tick, on a plant whose engine step does nothing
    bare = PinocchioPlant(robot, PlantSettings())
    bare._step = lambda torques: None
    within = np.zeros(len(JOINT_NAMES))
    over = np.full(len(JOINT_NAMES), 1e3)
    over[::2] *= -1
    yield (
        "plant: Plant.step template alone, torques within the limits",
        lambda: bare.step(within),
        5000,
    )
    yield ("plant: Plant.step template alone, every joint saturated", lambda: bare.step(over), 5000)
    rigid = _standing(robot, "rigid", "lemke")
    rigid.step(np.zeros(len(JOINT_NAMES)))

    def contacts():
        rigid._contacts_cache = None  # foot_contacts() caches its answer until the next step
        rigid.foot_contacts()

    yield ("pinocchio: foot_contacts()", contacts, 1000)

    def state():
        rigid._state_cache = None  # state() caches its answer until the next step
        rigid.state()

    yield ("pinocchio: state()", state, 1000)
    yield (
        "pinocchio: body_contacts() (standing: the ankles are near the ground)",
        rigid.body_contacts,
        1000,
    )
