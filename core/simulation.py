"""The engine-neutral simulation loop: plant + controller, touchdown, falls, divergence."""

from __future__ import annotations

import dataclasses
import time as _time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from .controller import Controller, LoopEvent, StepEvent
from .errors import InvalidParameter, SimulationFailed, StridelabError
from .models import FloatingModel
from .plant import Plant
from .robot import SIDES, Side
from .stance import THETA_WEIGHTS
from .stance import paper_joint_coordinates as _paper_coordinates
from .state import RobotState
from .trajectory import Recorder, Trajectory

#: Why a run ended. "done": the controller ended the run on purpose (its ``finished``, a
#: method or attribute, gave a non-empty string, the detail); not a fall.
END_REASONS = ("duration", "steps", "fell", "diverged", "error", "done")


@dataclass(frozen=True)
class LoopSettings:
    """Event thresholds of the loop.

    ``fall_height``: a torso origin below this fraction of the leg length above the ground
    is a fall (0.5: the hips at half height mean the knees are folded far past any gait).
    ``touchdown_force``: a swing foot that was airborne and now carries more than this
    fraction of the weight has landed (0.05 of m g ≈ 14 N: above contact noise of every
    engine, far below an impact's load). ``min_step_time``: lift-off must last this long
    before a touchdown counts (ignores the released foot grazing the ground at impact).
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
) -> SimulationResult:
    """Run ``controller`` on ``plant`` from ``initial`` for ``duration`` seconds (or until
    ``max_steps`` touchdowns, a fall or divergence). Nothing computed is lost: the
    trajectory up to the failure is returned with the reason and the state where it happened.

    Per tick the loop records only what cannot be recomputed (`Recorder`: state, torques,
    ground wrenches, contact flags and sole centres, stance, step, the controller's
    diagnostics); the ZMP and the sole corners are derived from them after the run. Its own
    kinematics is one forward pass of the stance foot, for the stance-lift check.

    Events (`core.controller.LoopEvent`: ``step_started``, ``section_crossed``, ``touchdown``,
    then one of ``fell``/``diverged``/``done`` and ``end``) go to the controller's
    ``on_event`` and to each of ``observers`` as they happen; all but ``step_started`` are
    recorded in the trajectory's ``events`` too. ``section_crossed`` is announced, before
    the controller's torques of that tick, on the first tick of a step with θ at or past
    the controller's ``theta_section`` (controllers without one get none).

    ``profile``: a dict that receives the CPU time (s, `time.process_time`, summed over the
    ticks) of each phase of the tick — "state", "contacts", "checks" (with "body" the plant's
    body contacts), "controller", "diagnostics" (the controller's), "record", "step" — and
    "ticks"; for benchmarks (about 15 clock reads per tick when
    given, none otherwise).
    """
    if not duration > 0:
        raise InvalidParameter("duration", duration, "must be positive (s)")
    if stance not in SIDES:
        raise InvalidParameter("stance", stance, "valid: right, left")
    ls = settings or LoopSettings()
    model = FloatingModel(plant.robot)
    robot = plant.robot
    weight = robot.total_mass * plant.settings.gravity
    has_body = "body_contacts" in plant.capabilities
    min_points = (ls.touchdown_min_points_soft if plant.settings.ground.kind == "soft"
                  else ls.touchdown_min_points)
    lift = _StanceLift(model) if ls.max_stance_lift is not None else None
    fall_z = ls.fall_height * robot.leg_length
    plant.reset(initial)
    controller.reset(initial, stance)
    listeners = [f for f in [getattr(controller, "on_event", None), *observers] if f]
    theta_star = getattr(controller, "theta_section", None)
    crossed = False

    def emit(kind: str, t: float, st, info: dict | None = None) -> None:
        ev = LoopEvent(kind, t, step_index, controller.stance, st, info or {})
        for f in listeners:
            f(ev)

    step_index = 0
    emit("step_started", plant.time, initial)
    n_ticks = int(round(duration / plant.dt))
    rec = Recorder(n_ticks)
    airborne_since: float | None = None
    loaded_since: float | None = None
    reason, detail = "duration", f"ran {duration:g} s"
    state = initial
    clock = _time.process_time
    prof = profile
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
            state = plant.state()
            if prof is not None:
                c1 = clock()
                prof["state"] += c1 - c0
                prof["ticks"] += 1
            vec = state.as_vector()
            if not np.abs(vec).max() <= ls.max_abs_state:  # NaN fails too
                reason, detail = "diverged", f"state not finite or beyond {ls.max_abs_state:g}"
                break
            if prof is not None:
                c1 = clock()
            contacts = plant.foot_contacts()
            if prof is not None:
                c2 = clock()
                prof["contacts"] += c2 - c1
            # ------------------------------------------------ events from the last step
            if state.base_pos[2] < fall_z:
                reason = "fell"
                detail = f"torso at z={state.base_pos[2]:.3f} m below fall height"
                break
            # (not while a landing waits to become the stance foot: the outgoing sole may
            # then leave the ground as it should)
            if controller.walks and lift is not None and loaded_since is None:
                z = lift.heights(state, controller.stance)
                if z.max() > ls.max_stance_lift:
                    reason = "fell"
                    j = int(np.argmax(z))
                    detail = (f"stance foot rotated: corner P{j + 1} of the {controller.stance} "
                              f"sole is {1e3 * z[j]:.1f} mm up (limit "
                              f"{1e3 * ls.max_stance_lift:g} mm)")
                    break
            if has_body:
                if prof is not None:
                    c3 = clock()
                touching = plant.body_contacts()
                if prof is not None:
                    prof["body"] += clock() - c3
                if touching:
                    reason = "fell"
                    detail = f"non-sole contact with the ground: {', '.join(sorted(touching))}"
                    break
            if controller.walks:
                swing: Side = "left" if controller.stance == "right" else "right"
                cs = contacts[swing]
                fz = cs.force[2] if cs.in_contact else 0.0
                if fz < ls.touchdown_force * weight:
                    loaded_since = None
                    if airborne_since is None:
                        airborne_since = t
                elif airborne_since is not None and t - airborne_since >= ls.min_step_time:
                    if loaded_since is None:
                        loaded_since = t
                    flat = not cs.points or len(cs.points) >= min_points
                    if flat or t - loaded_since >= ls.touchdown_max_wait:
                        step_index += 1
                        ev = StepEvent(t, step_index, swing, state,
                                       {"points": len(cs.points), "force": float(fz),
                                        "wait": t - loaded_since})
                        controller.on_touchdown(ev)
                        td = {"kind": "touchdown", "time": t, "step": step_index,
                              "new_stance": swing, "points": len(cs.points),
                              "wait": t - loaded_since, "flat": bool(flat)}
                        rec.events.append(td)
                        if listeners:
                            emit("touchdown", t, state, {k: td[k] for k in (
                                "points", "wait", "flat")} | {"force": float(fz)})
                            emit("step_started", t, state)
                        crossed = False
                        airborne_since = None
                        loaded_since = None
                        if max_steps is not None and step_index >= max_steps:
                            reason, detail = "steps", f"completed {step_index} steps"
                            break
            if theta_star is not None and not crossed:
                qp, dqp = _paper_coordinates(state, controller.stance)
                th = float(qp[2] * THETA_WEIGHTS[2] + qp[3] * THETA_WEIGHTS[3])
                if th >= theta_star:
                    crossed = True
                    x = [float(qp[1]), float(dqp[1]),
                         float(dqp[2] * THETA_WEIGHTS[2] + dqp[3] * THETA_WEIGHTS[3])]
                    rec.events.append({"kind": "section_crossed", "time": t,
                                       "step": step_index, "theta": th, "x": x})
                    if listeners:
                        emit("section_crossed", t, state, {"theta": th, "x": x})
            if prof is not None:
                c3 = clock()
                prof["checks"] += c3 - c2
            tau = controller.torques(state, contacts, t)
            if not np.all(np.isfinite(tau)):
                reason, detail = "diverged", "controller returned non-finite torques"
                break
            done = _finished(controller)
            if done:
                reason, detail = "done", done
                break
            if prof is not None:
                c4 = clock()
                prof["controller"] += c4 - c3
            diag = controller.diagnostics()
            if prof is not None:
                c5 = clock()
                prof["diagnostics"] += c5 - c4
                c4 = c5
            rec.add(t, vec, tau, contacts, SIDES.index(controller.stance), step_index, diag)
            if prof is not None:
                c5 = clock()
                prof["record"] += c5 - c4
            plant.step(tau)
            if prof is not None:
                prof["step"] += clock() - c5
            if progress is not None and k % 200 == 0:
                progress(t)
        else:
            state = plant.state()
    except StridelabError as e:
        reason, detail = "error", f"{type(e).__name__}: {e}"
        if not isinstance(e, SimulationFailed):
            raise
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
        "reason": reason,
        "detail": detail,
        **(meta or {}),
    }
    traj = rec.freeze(info, model)
    return SimulationResult(traj, fell, reason, detail, state, plant.time, wall, step_index)


#: the phases `simulate(profile=...)` times
_PHASES = ("state", "contacts", "checks", "body", "controller", "diagnostics", "record",
           "step")


class _StanceLift:
    """Heights of the stance sole's corners P1..P4 from one forward-kinematics pass of the
    joint placements (positions only) and the stance foot's frame placement: the numbers
    of `FloatingModel.update` + ``oMf``, at a fraction of its cost."""

    def __init__(self, model: FloatingModel) -> None:
        self.model, self.m, self.d = model, model.model, model.data
        self.sc = model.robot.sole_corners_in_foot()
        self.qj = np.empty(len(model.pin_index))
        self.q = np.empty(self.m.nq)

    def heights(self, state: RobotState, side: Side) -> np.ndarray:
        q = self.q
        q[:3] = state.base_pos
        q[3:7] = state.base_quat
        self.qj[self.model.pin_index] = state.q
        q[7:] = self.qj
        pin.forwardKinematics(self.m, self.d, q)
        M = pin.updateFramePlacement(self.m, self.d, self.model.foot_frame[side])
        return M.rotation[2] @ self.sc.T + M.translation[2]


def _finished(controller: Controller) -> str | None:
    """The controller's own end of the run: ``finished`` (a method or an attribute, optional)
    giving a non-empty string ends it with reason "done" and that string as detail."""
    f = getattr(controller, "finished", None)
    if callable(f):
        f = f()
    return f if isinstance(f, str) and f else None
