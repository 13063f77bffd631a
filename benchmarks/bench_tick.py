"""Where a walking tick's time goes, per engine (issue 14's table), and the Pinocchio step
against the number of active sole corners with `pin.constraintDynamics` as the reference.

Each report runs once (``number = 0``: `benchmarks.run` prints it, untimed) and prints its
figures, all CPU time (`time.process_time`: the machine is shared, and wall time counts the
others' work); ratios are what to compare across machines, with the absolute figures
beside them.

Per engine (its walk defaults: dt, options) a `wang2012` walk of ``STEPS`` steps from the
gait's start is run twice: once with ``simulate(profile=...)`` for the phases, once without
for the whole tick and the real-time factor. Phases (µs per tick):

- engine step: ``plant.step``; state read: ``plant.state()``; foot_contacts;
- controller: ``torques`` (+ the ``finished`` check) inside the loop;
- recording: the raw per-tick record (`core.trajectory.Recorder.add`) and the controller's
  ``diagnostics()`` (in brackets: the diagnostics alone);
- fall checks: the finite/height checks, the stance-lift kinematics, body contacts and the
  touchdown logic (body contacts alone in brackets);
- raw engine: ``step`` + ``state()`` with constant torques (the walk's first) for 0.2 s from
  the same start (the robot is still on its feet);
- controller alone: ``torques`` on the walk's recorded states, contacts and touchdowns
  replayed outside the loop;
- loop / (raw + controller): the whole tick over the two, the loop's own overhead.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from benchmarks._walkrig import rig, step_snapshots
from stridelab.core.controller import StepEvent
from stridelab.core.plant import FootContact
from stridelab.core.robot import SIDES
from stridelab.core.simulation import simulate

STEPS = 3
#: the raw-engine run: constant torques this long (s); the robot is still on its feet
RAW_TIME = 0.2


#: every figure is CPU time (the machine is shared: wall time counts the others' work)
_cpu = time.process_time


def _us(s: float) -> str:
    return f"{1e6 * s:8.1f}"


def tick_table(backend: str, dt: float | None = None, steps: int = STEPS):
    """Print the per-phase table of one engine; returns its figures (s per tick)."""
    plant, ctrl, s0, T = rig(backend, dt)
    dur = steps * T * 1.6 + 0.5
    prof: dict[str, float] = {}
    with plant:
        simulate(plant, ctrl, s0, "right", dur, max_steps=steps, profile=prof)
        plant2, ctrl2, _, _ = rig(backend, dt)
        with plant2:
            c0 = _cpu()
            res = simulate(plant2, ctrl2, s0, "right", dur, max_steps=steps)
            cpu_run = _cpu() - c0
            # raw engine: constant torques from the same start
            tr = res.trajectory
            tau0 = tr.torques[0].copy()
            plant2.reset(s0)
            n_raw = int(round(RAW_TIME / plant2.dt))
            t0 = _cpu()
            for _ in range(n_raw):
                plant2.step(tau0)
                plant2.state()
            raw = (_cpu() - t0) / n_raw
    # controller alone, on the recorded states, contacts rebuilt from the record
    touch = {e["time"]: e for e in tr.events if e["kind"] == "touchdown"}
    ctrl2.reset(s0, "right")
    states = [tr.state(i) for i in range(len(tr))]
    contacts = [
        {
            s: FootContact(s, bool(tr.in_contact[i, j]), tr.wrenches[i, j].copy(), np.zeros(3))
            for j, s in enumerate(SIDES)
        }
        for i in range(len(tr))
    ]
    t_ctrl = 0.0
    for i in range(len(tr)):
        t = float(tr.time[i])
        if t in touch:
            e = touch[t]
            ctrl2.on_touchdown(StepEvent(t, e["step"], e["new_stance"], states[i], {}))
        c0 = _cpu()
        ctrl2.torques(states[i], contacts[i], t)
        t_ctrl += _cpu() - c0
    ctrl_alone = t_ctrl / len(tr)
    n = prof["ticks"]
    ph = {
        k: prof[k] / n
        for k in (
            "step",
            "state",
            "contacts",
            "controller",
            "diagnostics",
            "record",
            "checks",
            "body",
        )
    }
    whole = cpu_run / len(tr)
    rtf = res.sim_time / cpu_run
    rtf_wall = res.realtime_factor
    ratio = whole / (raw + ctrl_alone)
    dt_used = plant2.dt
    print(
        f"    tick table, {backend} (dt {1e3 * dt_used:g} ms, {res.steps_completed} steps, "
        f"{len(tr)} ticks), µs per tick:"
    )
    rows = [
        ("engine step", ph["step"]),
        ("state read", ph["state"]),
        ("foot_contacts", ph["contacts"]),
        ("controller torques", ph["controller"]),
        (
            f"recording (+ controller diagnostics {1e6 * ph['diagnostics']:.1f})",
            ph["record"] + ph["diagnostics"],
        ),
        (f"fall checks (body contacts {1e6 * ph['body']:.1f})", ph["checks"]),
        ("whole tick", whole),
        ("raw engine (step + state, constant torques)", raw),
        ("controller alone", ctrl_alone),
    ]
    for label, v in rows:
        print(f"      {label:46s} {_us(v)}")
    print(f"      {'loop / (raw engine + controller)':46s} {ratio:8.2f}")
    print(f"      {'real-time factor (CPU time; wall time)':46s} {rtf:8.2f} ({rtf_wall:.2f})")
    return {
        "whole": whole,
        "raw": raw,
        "controller": ctrl_alone,
        "ratio": ratio,
        "rtf": rtf,
        "rtf_wall": rtf_wall,
        **ph,
    }


def constraint_dynamics_case():
    """``pin.constraintDynamics`` with the 4 corners of the right sole as rigid 3D contacts
    on the standing robot (the reference of the step figures)."""
    from stridelab.core.models import FloatingModel
    from stridelab.core.robot import RobotParams
    from stridelab.core.state import RobotState

    robot = RobotParams()
    fm = FloatingModel(robot)
    m = fm.model
    d = m.createData()
    q, v = fm.to_pinocchio(RobotState.standing(robot))
    F = m.frames[fm.foot_frame["right"]]
    cms = pin.StdVec_RigidConstraintModel()
    for c in robot.sole_corners_in_foot():
        pl = F.placement * pin.SE3(np.eye(3), np.asarray(c, float))
        cms.append(
            pin.RigidConstraintModel(
                pin.ContactType.CONTACT_3D,
                m,
                F.parentJoint,
                pl,
                pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
            )
        )
    cds = pin.StdVec_RigidConstraintData()
    for cm in cms:
        cds.append(cm.createData())
    pin.initConstraintDynamics(m, d, cms, cds)
    prox = pin.ProximalSettings(1e-12, 1e-12, 1)
    tau = np.zeros(m.nv)
    return lambda: pin.constraintDynamics(m, d, q, v, tau, cms, cds, prox)


def _median_call(fn, n: int, block: int = 20) -> float:
    """Median over ``n // block`` blocks of ``block`` calls, CPU time per call."""
    ts = []
    for _ in range(max(n // block, 1)):
        t0 = _cpu()
        for _ in range(block):
            fn()
        ts.append((_cpu() - t0) / block)
    return float(np.median(ts))


def _tilted(plant) -> dict[int, dict]:
    """Snapshots of ``plant`` with 1 and 2 active corners: the standing robot rotated by
    0.02 rad about a corner / the outer edge of its right sole."""
    from stridelab.core.models import FloatingModel
    from stridelab.core.state import RobotState

    robot = plant.robot
    fm = FloatingModel(robot)
    st = RobotState.standing(robot)
    c = fm.sole_corners(st, "right")
    allc = np.vstack([c, fm.sole_corners(st, "left")])
    out = {}
    # outer = smaller y for the right sole if it is on the right (y < 0)
    ys = np.sign(allc[:, 1].mean() - c[:, 1].mean())  # +1: the other corners are at larger y
    edge = c[np.isclose(c[:, 1], c[:, 1].min() if ys > 0 else c[:, 1].max())]
    pivot = edge[np.argmin(edge[:, 0])]
    for k, w in ((1, np.array([0.02 * ys, -0.02, 0.0])), (2, np.array([0.02 * ys, 0.0, 0.0]))):
        Rt = pin.exp3(w)
        pos = pivot + Rt @ (st.base_pos - pivot)
        quat = pin.Quaternion(Rt @ st.rotation).coeffs()
        plant.reset(st.replace(base_pos=pos, base_quat=quat))
        plant.step(np.zeros(14))
        snap = plant.snapshot()
        plant.step(np.zeros(14))
        if plant.last_solve.get("contacts") == k:
            out[k] = snap
    return out


def step_vs_corners():
    """The Pinocchio step (rigid ground, Lemke, the walking default dt) timed on the states
    of a 2-step walk, grouped by active corners; 0 corners: the robot in the air; the LCP
    alone (warm, as the step solves it) beside it; `pin.constraintDynamics` (4 rigid 3D
    contacts) and ``pin.aba`` in the same run."""
    from stridelab.backends.pinocchio.lcp import lemke

    plant, snaps = step_snapshots(2)
    groups: dict[int, list] = {}
    for s, tau in snaps:
        plant.restore(s)
        plant.step(tau)
        groups.setdefault(plant.last_solve.get("contacts", 0), []).append((s, tau))
    # 1 and 2 corners do not occur in walking: the standing robot tilted by 0.02 rad about
    # one outer corner of the right sole, or about its outer edge (every other corner
    # 1.6 mm or more up), after one step (so that the step timed is warm, as in walking)
    for k, snap in _tilted(plant).items():
        groups.setdefault(k, []).append((snap, np.zeros(14)))
    cd = _median_call(constraint_dynamics_case(), 3000)
    from stridelab.core.models import FloatingModel
    from stridelab.core.robot import RobotParams
    from stridelab.core.state import RobotState

    robot = RobotParams()
    fm = FloatingModel(robot)
    qa, va = fm.to_pinocchio(RobotState.standing(robot))
    da = fm.model.createData()
    aba = _median_call(lambda: pin.aba(fm.model, da, qa, va, np.zeros(20)), 3000)
    air = rig("pinocchio")[0]
    air.reset(RobotState.standing(robot, base_pos=(0.0, 0.0, 1e3)))
    zero = np.zeros(14)
    t_air = _median_call(lambda: air.step(zero), 2000)
    print(
        f"    pinocchio step vs active corners (dt {1e3 * plant.dt:g} ms, rigid, Lemke, "
        f"states of a 2-step walk), µs; reference pin.constraintDynamics (4 rigid 3D "
        f"contacts) {1e6 * cd:.1f}, pin.aba {1e6 * aba:.1f}:"
    )
    print(
        f"      {'corners':>8s} {'ticks':>6s} {'step':>8s} {'/constraintDyn':>15s} "
        f"{'LCP warm':>9s} {'pivots>0':>8s}"
    )
    print(f"      {0:8d} {'(air)':>6s} {_us(t_air)} {t_air / cd:15.2f}")
    out = {"constraintDynamics": cd, "aba": aba, 0: t_air}
    for k in sorted(groups):
        if k == 0:
            continue
        sel = groups[k][:400]
        ts, tl, piv = [], [], 0
        for _ in range(3 if len(sel) > 50 else 20):
            for s, tau in sel:
                plant.restore(s)
                t0 = _cpu()
                plant.step(tau)
                ts.append(_cpu() - t0)
        rs = plant._rigid
        for s, tau in sel:
            plant.restore(s)
            plant.step(tau)  # leaves the LCP of this step in rs
            piv += plant.last_solve.get("pivots", 0) > 0
            guess = rs.guess(s.payload["basis"], s.payload["had_contact"])
            t0 = _cpu()
            if rs.solve_warm(guess, 1e-9) is None:
                lemke(rs.A, rs.c, basis_guess=guess, tol=1e-9)
            tl.append(_cpu() - t0)
        t = float(np.median(ts))
        out[k] = t
        print(
            f"      {k:8d} {len(groups[k]):6d} {_us(t)} {t / cd:15.2f} "
            f"{_us(float(np.median(tl)))} {piv:8d}"
        )
    return out


def cases():
    yield "tick: pinocchio step vs active corners, constraintDynamics (prints)", step_vs_corners, 0
    for b in ("pinocchio", "pybullet", "dart"):
        yield f"tick: per-phase table, {b} (prints)", lambda b=b: tick_table(b), 0
    yield (
        "tick: per-phase table, pinocchio dt 1 ms (prints)",
        lambda: tick_table("pinocchio", 1e-3),
        0,
    )
