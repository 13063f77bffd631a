"""The engine-neutral simulation loop: plant + controller, touchdown, falls, divergence."""

from __future__ import annotations

import dataclasses
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .controller import Controller, LoopEvent, StepEvent
from .errors import InvalidParameter, SimulationFailed
from .guards import (
    BodyContact,
    Divergence,
    FootKinematics,
    SectionCrossing,
    StanceLift,
    Tick,
    TorsoHeight,
    Touchdown,
)
from .models import FloatingModel
from .plant import Plant
from .robot import N_JOINTS, SIDES, Side
from .state import RobotState
from .trajectory import Recorder, Trajectory

#: Why a run ended. "done": the controller (or a caller's guard) ended the run on purpose
#: (its ``finished``, a method or attribute, gave a non-empty string, the detail); not a fall.
#: "error": a fault of the controller (it raised, or returned torques of the wrong shape) or
#: a solver failure of the engine; "diverged": the state or the torques left the finite, or
#: the engine could not step or give a state (a blow-up, on whichever engine).
#: "interrupted": Ctrl-C; `simulate` then raises `RunInterrupted` carrying the result so far.
END_REASONS = ("duration", "steps", "fell", "diverged", "error", "done", "interrupted")


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C during `simulate`: a KeyboardInterrupt (so every caller that stops on Ctrl-C
    still stops) that carries the `SimulationResult` up to the interruption (``result``),
    reason "interrupted", so that nothing computed is lost."""

    def __init__(self, result: SimulationResult) -> None:
        super().__init__(result.detail)
        self.result = result


@dataclass(frozen=True)
class LoopSettings:
    """Event thresholds of the loop.

    ``fall_height``: a torso origin below this fraction of the leg length above the ground
    is a fall (0.5: the hips at half height mean the knees are folded far past any gait).
    ``touchdown_force``: a swing foot that was airborne and now carries more than this
    fraction of the weight has landed (0.05 of m g ≈ 14 N: above contact noise of every
    engine, far below an impact's load). ``min_step_time``: a touchdown counts only this long
    after the foot left the ground (ignores the released foot grazing the ground at impact).
    """

    fall_height: float = 0.5
    touchdown_force: float = 0.05
    min_step_time: float = 0.05
    max_abs_state: float = 1e3
    #: a landing sole must touch at this many contact points (where the engine reports
    #: points) before the legs are exchanged: a sole landing on an edge (1-2 points) is not
    #: yet the flat, fixed stance foot the controllers assume, and exchanging the legs then
    #: lets the fixed-sole torques spin the new stance foot about the edge (measured on
    #: PyBullet: 749 then 2290 N m then divergence 5 ms after an edge touchdown). Until then
    #: the old stance foot keeps the support and the swing-ankle controller keeps turning the
    #: landing sole flat.
    touchdown_min_points: int = 3
    #: the same on a soft ground, where a landing sole is flat once all 4 corners are in:
    #: with the rigid ground's 3 the legs were exchanged while the sole still rotated onto
    #: its 4th corner, and the fixed-sole law diverged at the 5th impact (Pinocchio backend,
    #: 10x the default soft ground; with 4 it walked 13 steps)
    touchdown_min_points_soft: int = 4
    #: ...unless the landing sole has carried load this long (s) without becoming flat.
    touchdown_max_wait: float = 0.03
    #: a stance-sole corner this high (m) above the ground plane means the sole has rotated
    #: about an edge (1.5 mm: a tilt of 0.02 rad across our 8 cm-wide sole, ten times the
    #: rocking of an engine's impact, and no elastic deflection of a soft ground lifts a
    #: corner above the plane): the run ends as a fall, "stance foot rotated", since every
    #: flat-foot law has lost its assumption (§6.2 reports it for computed torque). Without
    #: the check such a run goes on for a few ticks while the fixed-sole torques spin the
    #: light foot, and ends as a divergence.
    max_stance_lift: float | None = 1.5e-3


@dataclass(frozen=True)
class SimulationResult:
    trajectory: Trajectory
    fell: bool
    reason: str
    detail: str
    end_state: RobotState
    sim_time: float
    wall_time: float
    steps_completed: int

    @property
    def realtime_factor(self) -> float:
        return self.sim_time / self.wall_time if self.wall_time > 0 else float("inf")

    def summary(self) -> dict[str, Any]:
        return {
            "fell": self.fell,
            "reason": self.reason,
            "detail": self.detail,
            "sim_time": self.sim_time,
            "wall_time": self.wall_time,
            "realtime_factor": self.realtime_factor,
            "steps_completed": self.steps_completed,
            "saturation": self.trajectory.saturation(),
            "end_state": {
                k: getattr(self.end_state, k).tolist()
                for k in ("base_pos", "base_quat", "base_lin_vel", "base_ang_vel", "q", "dq")
            },
        }


def simulate(
    plant: Plant,
    controller: Controller,
    initial: RobotState,
    stance: Side = "right",
    duration: float = 1.0,
    *,
    max_steps: int | None = None,
    settings: LoopSettings | None = None,
    progress: Callable[[float], None] | None = None,
    meta: dict[str, Any] | None = None,
    profile: dict[str, float] | None = None,
    observers: Sequence[Callable[[LoopEvent], None]] = (),
    guards: Sequence[Any] = (),
) -> SimulationResult:
    """Run ``controller`` on ``plant`` from ``initial`` for ``duration`` seconds (or until
    ``max_steps`` touchdowns, a fall or divergence). Nothing computed is lost: the
    trajectory up to the failure is returned with the reason and the state where it happened.

    Per tick the loop records only what cannot be recomputed (`Recorder`: state, torques,
    ground wrenches, contact flags and sole centres, stance, step, the controller's
    diagnostics); the ZMP and the sole corners are derived from them after the run,
    vectorised. Its own kinematics is one forward pass per tick (`core.guards.FootKinematics`:
    the two foot frames), shared by the stance-lift guard and the record of the sole corners.

    Events (`core.controller.LoopEvent`: ``step_started``, ``section_crossed``, ``touchdown``,
    then one of ``fell``/``diverged``/``done`` and ``end``) go to the controller's
    ``on_event`` and to each of ``observers`` as they happen; all but ``step_started`` are
    recorded in the trajectory's ``events`` too. ``section_crossed`` is announced, before
    the controller's torques of that tick, on the first tick of a step with θ at or past
    the controller's ``theta_section`` (controllers without one get none).

    ``profile``: a dict that receives the CPU time (s, `time.process_time`, summed over the
    ticks) of each phase of the tick — "state", "contacts", "checks" (with "body" the plant's
    body contacts), "controller", "diagnostics" (the controller's), "record", "step" — and
    "ticks"; for benchmarks. "checks" is everything between the state read and the
    controller but the contacts: the state vector, the divergence guard, the kinematics pass,
    the ending guards, touchdown and section crossing. It costs 11 clock reads per tick when
    given (each phase's figure holds about one read's cost), none otherwise.

    The loop is flow (`Plant.step`), guards (`core.guards`: divergence; torso height, stance
    lift, body contact and the caller's ``guards``, each an object whose ``check(tick)``
    answers None or a `core.guards.Ending`; touchdown and section crossing) and reset (the
    controller's `on_touchdown`). Faults inside the run end it with the trajectory so far and
    the last good state (``end_state``), identically on every engine: a controller that
    raises or returns torques of the wrong shape ("error"), non-finite torques or states, or
    an engine that fails to step or to give a state ("diverged"). Bad input (duration,
    stance, an initial state the plant rejects) still raises before the run starts.
    """
    if not duration > 0:
        raise InvalidParameter("duration", duration, "must be positive (s)")
    if stance not in SIDES:
        raise InvalidParameter("stance", stance, "valid: right, left")
    ls = settings or LoopSettings()
    robot = plant.robot
    kinematics = FootKinematics(FloatingModel(robot))
    weight = robot.total_mass * plant.settings.gravity
    min_points = (
        ls.touchdown_min_points_soft
        if plant.settings.ground.kind == "soft"
        else ls.touchdown_min_points
    )
    clock = _time.process_time
    prof = profile
    # ------------------------------------------------------------------ the guards
    divergence = Divergence(ls.max_abs_state)
    touchdown = Touchdown(
        ls.touchdown_force * weight, ls.min_step_time, min_points, ls.touchdown_max_wait
    )
    body = (
        BodyContact(plant, clock if prof is not None else None)
        if "body_contacts" in plant.capabilities
        else None
    )
    ending: list[Any] = [TorsoHeight(ls.fall_height * robot.leg_length)]
    if ls.max_stance_lift is not None:
        ending.append(StanceLift(kinematics, ls.max_stance_lift, touchdown))
    if body is not None:
        ending.append(body)
    ending.extend(guards)
    plant.reset(initial)
    controller.reset(initial, stance)
    # the plant's actuator limits (`Plant.torque_limits`; plugins written before them have
    # none): the loop records which joints each step saturated
    limits = getattr(plant, "torque_limits", None)
    listeners = [f for f in [getattr(controller, "on_event", None), *observers] if f]
    theta_star = getattr(controller, "theta_section", None)
    section = SectionCrossing(theta_star) if theta_star is not None else None

    def emit(kind: str, t: float, st, info: dict | None = None) -> None:
        ev = LoopEvent(kind, t, step_index, controller.stance, st, info or {})
        for f in listeners:
            f(ev)

    step_index = 0
    emit("step_started", plant.time, initial)
    n_ticks = int(round(duration / plant.dt))
    rec = Recorder(n_ticks)
    reason, detail = "duration", f"ran {duration:g} s"
    state = initial
    good = initial  # the last state that passed the state guards
    interrupted = False
    if prof is not None:
        for key in _PHASES:
            prof.setdefault(key, 0.0)
        prof.setdefault("ticks", 0)
    t0 = _time.perf_counter()
    try:
        for k in range(n_ticks):
            if prof is not None:
                c0 = clock()
            t = plant.time
            try:
                state = plant.state()
            except Exception as e:  # noqa: BLE001 - an engine that cannot give a state
                reason, detail = _engine_fault("state", e)
                break
            if prof is not None:
                c1 = clock()
                prof["state"] += c1 - c0
                prof["ticks"] += 1
            vec = state.as_vector()
            tick = Tick(t, state, vec, None, controller.stance, step_index, controller.walks)
            end = divergence.check(tick)
            if end is not None:
                reason, detail = end.reason, end.detail
                break
            good = state
            kinematics.update(vec)  # the tick's one kinematics pass (guards and record)
            if prof is not None:
                c2 = clock()
                prof["checks"] += c2 - c1
                c1 = c2
            contacts = tick.contacts = plant.foot_contacts()
            if prof is not None:
                c2 = clock()
                prof["contacts"] += c2 - c1
                b0 = body.elapsed if body is not None else 0.0
            # ------------------------------------------------ guards on the last step
            end = None
            for g in ending:
                end = g.check(tick)
                if end is not None:
                    break
            if prof is not None and body is not None:
                prof["body"] += body.elapsed - b0
            if end is not None:
                reason, detail = end.reason, end.detail
                break
            landed = touchdown.check(tick)
            if landed is not None:
                # the reset: the legs exchange roles
                step_index += 1
                controller.on_touchdown(
                    StepEvent(
                        t,
                        step_index,
                        landed.new_stance,
                        state,
                        {"points": landed.points, "force": landed.force, "wait": landed.wait},
                    )
                )
                rec.events.append(
                    {
                        "kind": "touchdown",
                        "time": t,
                        "step": step_index,
                        "new_stance": landed.new_stance,
                        "points": landed.points,
                        "wait": landed.wait,
                        "flat": landed.flat,
                    }
                )
                if listeners:
                    emit(
                        "touchdown",
                        t,
                        state,
                        {
                            "points": landed.points,
                            "wait": landed.wait,
                            "flat": landed.flat,
                            "force": landed.force,
                        },
                    )
                    emit("step_started", t, state)
                if section is not None:
                    section.reset()
                if max_steps is not None and step_index >= max_steps:
                    reason, detail = "steps", f"completed {step_index} steps"
                    break
                tick.stance, tick.step = controller.stance, step_index
            if section is not None:
                crossing = section.check(tick)
                if crossing is not None:
                    rec.events.append(
                        {
                            "kind": "section_crossed",
                            "time": t,
                            "step": step_index,
                            "theta": crossing.theta,
                            "x": crossing.x,
                        }
                    )
                    if listeners:
                        emit(
                            "section_crossed", t, state, {"theta": crossing.theta, "x": crossing.x}
                        )
            if prof is not None:
                c3 = clock()
                prof["checks"] += c3 - c2
            # ------------------------------------------------ the controller
            try:
                tau = controller.torques(state, contacts, t)
                tau = np.asarray(tau, dtype=float)
            except Exception as e:  # noqa: BLE001 - a controller's fault is a failed run
                reason, detail = "error", f"controller raised {type(e).__name__}: {e}"
                break
            if tau.shape != (N_JOINTS,):
                reason, detail = (
                    "error",
                    (
                        f"controller returned torques of shape {tau.shape}, "
                        f"expected ({N_JOINTS},) in canonical joint order"
                    ),
                )
                break
            if not np.isfinite(tau).all():
                reason, detail = "diverged", "controller returned non-finite torques"
                break
            done = _finished(controller)
            if done:
                reason, detail = "done", done
                break
            if prof is not None:
                c4 = clock()
                prof["controller"] += c4 - c3
            try:
                diag = controller.diagnostics()
            except Exception as e:  # noqa: BLE001
                reason, detail = "error", f"controller diagnostics raised {type(e).__name__}: {e}"
                break
            if prof is not None:
                c5 = clock()
                prof["diagnostics"] += c5 - c4
                c4 = c5
            rec.add(
                t, vec, tau, contacts, SIDES.index(controller.stance), step_index, diag, kinematics
            )
            if prof is not None:
                c5 = clock()
                prof["record"] += c5 - c4
            # ------------------------------------------------ the flow
            try:
                plant.step(tau)
                if limits is not None:
                    rec.mark_saturated(plant.saturated)
            except SimulationFailed as e:
                reason, detail = "error", f"{type(e).__name__}: {e}"
                break
            except Exception as e:  # noqa: BLE001 - an engine that could not step
                reason, detail = _engine_fault("step", e)
                break
            if prof is not None:
                prof["step"] += clock() - c5
            if progress is not None and k % 200 == 0:
                progress(t)
        else:
            state = plant.state()
    except KeyboardInterrupt:
        reason, detail = "interrupted", f"interrupted at t={plant.time:.4f} s"
        interrupted = True
    except SimulationFailed as e:  # an engine's solver failure reading contacts or events
        reason, detail = "error", f"{type(e).__name__}: {e}"
    except Exception as e:  # noqa: BLE001 - a listener's or a guard's fault: a failed run
        reason, detail = "error", f"{type(e).__name__} at t={plant.time:.4f} s: {e}"
    wall = _time.perf_counter() - t0
    if progress is not None:
        progress(plant.time)
    fell = reason == "fell"
    rec.events.append({"kind": "end", "time": plant.time, "reason": reason, "detail": detail})
    if listeners:
        if reason in ("fell", "diverged", "done"):
            emit(reason, plant.time, state, {"detail": detail})
        emit("end", plant.time, state, {"reason": reason, "detail": detail})
    info = {
        "backend": plant.name,
        "controller": controller.name,
        "settings": dataclasses.asdict(plant.settings),
        "options": plant.options,
        "robot": robot.to_dict(),
        "initial_stance": stance,
        "torque_limits": (
            None if limits is None else [None if not np.isfinite(v) else float(v) for v in limits]
        ),
        "reason": reason,
        "detail": detail,
        **(meta or {}),
    }
    traj = rec.freeze(info, robot.sole_corners_in_foot(), robot.sole_center_in_foot())
    end_state = state if reason not in ("diverged", "error", "interrupted") else good
    result = SimulationResult(traj, fell, reason, detail, end_state, plant.time, wall, step_index)
    if interrupted:
        raise RunInterrupted(result)
    return result


#: the phases `simulate(profile=...)` times
_PHASES = ("state", "contacts", "checks", "body", "controller", "diagnostics", "record", "step")


def _engine_fault(phase: str, e: Exception) -> tuple[str, str]:
    """An engine that raised while stepping or giving its state, after the loop's own checks
    passed the torques: on every engine seen this is a blow-up (Pinocchio's integrator with
    a non-finite velocity, a quaternion that cannot be normalised), reported as the
    divergence pybullet and DART report through the state guard."""
    return "diverged", f"the engine failed to {phase}: {type(e).__name__}: {e}"


def _finished(controller: Controller) -> str | None:
    """The controller's own end of the run: ``finished`` (a method or an attribute, optional)
    giving a non-empty string ends it with reason "done" and that string as detail."""
    f = getattr(controller, "finished", None)
    if callable(f):
        f = f()
    return f if isinstance(f, str) and f else None
