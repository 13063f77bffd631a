"""The engine-neutral simulation loop: plant + controller, touchdown, falls, divergence."""

from __future__ import annotations

import dataclasses
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .contact_geometry import combined_wrench, zmp_from_wrench
from .controller import Controller, StepEvent
from .errors import InvalidParameter, SimulationFailed, StridelabError
from .models import FloatingModel
from .plant import Plant
from .robot import SIDES, Side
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
) -> SimulationResult:
    """Run ``controller`` on ``plant`` from ``initial`` for ``duration`` seconds (or until
    ``max_steps`` touchdowns, a fall or divergence). Nothing computed is lost: the
    trajectory up to the failure is returned with the reason and the state where it happened.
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
    sole_corners = robot.sole_corners_in_foot()
    plant.reset(initial)
    controller.reset(initial, stance)
    rec = Recorder()
    n_ticks = int(round(duration / plant.dt))
    step_index = 0
    airborne_since: float | None = None
    loaded_since: float | None = None
    reason, detail = "duration", f"ran {duration:g} s"
    state = initial
    t0 = _time.perf_counter()
    try:
        for k in range(n_ticks):
            t = plant.time
            state = plant.state()
            vec = state.as_vector()
            if not np.all(np.isfinite(vec)) or np.max(np.abs(vec)) > ls.max_abs_state:
                reason, detail = "diverged", f"state not finite or beyond {ls.max_abs_state:g}"
                break
            contacts = plant.foot_contacts()
            # ------------------------------------------------ events from the last step
            if state.base_pos[2] < ls.fall_height * robot.leg_length:
                reason = "fell"
                detail = f"torso at z={state.base_pos[2]:.3f} m below fall height"
                break
            model.update(state)
            # (not while a landing waits to become the stance foot: the outgoing sole may
            # then leave the ground as it should)
            if controller.walks and ls.max_stance_lift is not None and loaded_since is None:
                M = model.data.oMf[model.foot_frame[controller.stance]]
                z = M.rotation[2] @ sole_corners.T + M.translation[2]
                if z.max() > ls.max_stance_lift:
                    reason = "fell"
                    j = int(np.argmax(z))
                    detail = (f"stance foot rotated: corner P{j + 1} of the {controller.stance} "
                              f"sole is {1e3 * z[j]:.1f} mm up (limit "
                              f"{1e3 * ls.max_stance_lift:g} mm)")
                    break
            if has_body:
                touching = plant.body_contacts()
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
                        rec.events.append({"kind": "touchdown", "time": t, "step": step_index,
                                           "new_stance": swing, "points": len(cs.points),
                                           "wait": t - loaded_since, "flat": bool(flat)})
                        airborne_since = None
                        loaded_since = None
                        if max_steps is not None and step_index >= max_steps:
                            reason, detail = "steps", f"completed {step_index} steps"
                            break
            tau = controller.torques(state, contacts, t)
            if not np.all(np.isfinite(tau)):
                reason, detail = "diverged", "controller returned non-finite torques"
                break
            done = _finished(controller)
            if done:
                reason, detail = "done", done
                break
            rec.add(controller.diagnostics(),
                    **_row(model, state, contacts, tau, t, controller.stance, step_index))
            plant.step(tau)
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
    traj = rec.freeze(info)
    return SimulationResult(traj, fell, reason, detail, state, plant.time, wall, step_index)


def _finished(controller: Controller) -> str | None:
    """The controller's own end of the run: ``finished`` (a method or an attribute, optional)
    giving a non-empty string ends it with reason "done" and that string as detail."""
    f = getattr(controller, "finished", None)
    if callable(f):
        f = f()
    return f if isinstance(f, str) and f else None


def _row(model: FloatingModel, state: RobotState, contacts, tau, t, stance: Side, step: int):
    """One tick's record; ``model`` has been updated to ``state``."""
    corners = np.empty((2, 4, 3))
    wrenches = np.empty((2, 6))
    origins = []
    flags = np.zeros(2, bool)
    sc = model.robot.sole_corners_in_foot()
    for i, side in enumerate(SIDES):
        M = model.data.oMf[model.foot_frame[side]]
        corners[i] = (M.rotation @ sc.T).T + M.translation
        c = contacts[side]
        wrenches[i] = c.wrench
        origins.append(c.origin)
        flags[i] = c.in_contact
    st = SIDES.index(stance)
    zmp = np.full(3, np.nan)
    if flags.any():
        total = combined_wrench(wrenches, origins, origins[st])
        if total[2] > 1e-6:
            zmp = zmp_from_wrench(total, origins[st])
    return {
        "time": t,
        "states": state.as_vector(),
        "torques": np.asarray(tau, float),
        "wrenches": wrenches,
        "in_contact": flags,
        "zmp": zmp,
        "sole_corners": corners,
        "stance": st,
        "step_index": step,
    }
