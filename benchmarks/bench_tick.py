"""Where a walking tick's time goes, per engine (issue 14's table), and the Pinocchio step
against the number of active sole corners with `pin.constraintDynamics` as the reference.

Each report runs once (``number = 0``: `benchmarks.run` prints it, untimed) and prints its
figures, all CPU time (`time.process_time`: the machine is shared, and wall time counts the
others' work); ratios are what to compare across machines, with the absolute figures
beside them.

Per engine (its walk defaults: dt, options) a `wang2012` walk of ``STEPS`` steps from the
gait's start, each walk on a fresh plant and controller, after one short warm-up walk (the
process's one-time imports: the gait's first ZMP table pulls in scipy, ~0.25 s that had
landed in the first walk's "controller torques"). Every figure is the median of
``REPEATS`` rounds of: a profiled walk, an unprofiled walk, the replay. Rows (µs per tick):

- engine step, state read, foot_contacts, controller torques (+ the loop's checks of them),
  recording (in brackets: the controller's ``diagnostics()``, the rest is
  `core.trajectory.Recorder.add`), fall checks (the state vector, divergence, the kinematics
  pass, torso height, stance lift, body contacts, touchdown and section crossing; in
  brackets: the engine's ``body_contacts``): ``simulate(profile=...)``, with the cost of
  the profile's own clock reads (measured in the same run, `_READS`) taken out; each
  read is a system call, and the code after it runs from colder caches, so the phases
  can still sum to more than the whole tick;
- whole tick: a second walk without the profile, its CPU time over its ticks (set-up and
  the post-run derivation included);
- raw engine: ``step`` + ``state()`` of a third plant replaying the walk's own torques from
  the same start, which gives the walk's own states (the replay is checked against the
  recorded states; its largest difference is printed);
- controller alone: ``torques`` of a fresh controller on the replay's states and contacts
  (touchdowns replayed), outside the loop; in the loop the same calls cost more, as the
  engine's step between them evicts their data from the caches;
- loop / (raw engine + controller) and the real-time factor (CPU time; wall time), of the
  medians; and the ratio of the minima over the rounds (each figure's fastest round, not
  necessarily the same round: the estimate least moved by the others' load on a shared
  machine, whose noise puts single rounds' ratios 1.3-2.1 apart).
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from benchmarks._walkrig import rig, step_snapshots
from stridelab.core.controller import StepEvent
from stridelab.core.simulation import simulate

STEPS = 3
#: each figure is the median over this many walks (the machine is shared)
REPEATS = 5
#: the raw-engine run: constant torques this long (s); the robot is still on its feet
RAW_TIME = 0.2


#: every figure is CPU time (the machine is shared: wall time counts the others' work)
_cpu = time.process_time


def _us(s: float) -> str:
    return f"{1e6 * s:8.1f}"


#: clock reads' costs each phase of `simulate(profile=...)` holds: about one per timed
#: interval; "checks" (body contacts included) four: its two intervals and the body-contact
#: query's own two reads, which lie wholly inside it ("body" holds one of them)
_READS = {
    "step": 1,
    "state": 1,
    "contacts": 1,
    "controller": 1,
    "diagnostics": 1,
    "record": 1,
    "checks": 4,
    "body": 1,
}
#: reads per tick: the intervals' (body's inside "checks") and the one between ticks
_READS_PER_TICK = sum(_READS.values()) - _READS["body"] + 1


def _walk(backend: str, dt: float | None, steps: int, profile=None):
    """One walk on a fresh rig: (result, CPU time s)."""
    plant, ctrl, s0, T = rig(backend, dt)
    with plant:
        c0 = _cpu()
        res = simulate(
            plant, ctrl, s0, "right", steps * T * 1.6 + 0.5, max_steps=steps, profile=profile
        )
        return res, _cpu() - c0


def _replay(backend: str, dt: float | None, tr) -> tuple[float, float, float]:
    """(raw engine, controller alone: s per tick; the replay's largest state difference)
    on a fresh rig: the engine stepped with the walk's own torques from the same start,
    then a fresh controller on the states and contacts that replay read."""
    plant, ctrl, s0, _ = rig(backend, dt)
    n = len(tr)
    states, contacts, raw, drift = [], [], 0.0, 0.0
    with plant:
        plant.reset(s0)
        st = plant.state()
        for i in range(n):
            states.append(st)  # the state and contacts of tick i, as the loop read them
            contacts.append(plant.foot_contacts())
            drift = max(drift, float(np.max(np.abs(st.as_vector() - tr.states[i]))))
            c0 = _cpu()
            plant.step(tr.torques[i])
            st = plant.state()
            raw += _cpu() - c0
    touch = {e["time"]: e for e in tr.events if e["kind"] == "touchdown"}
    ctrl.reset(s0, "right")
    t_ctrl = 0.0
    for i in range(n):
        t = float(tr.time[i])
        if t in touch:
            e = touch[t]
            ctrl.on_touchdown(StepEvent(t, e["step"], e["new_stance"], states[i], {}))
        c0 = _cpu()
        ctrl.torques(states[i], contacts[i], t)
        t_ctrl += _cpu() - c0
    return raw / n, t_ctrl / n, drift


def tick_table(backend: str, dt: float | None = None, steps: int = STEPS):
    """Print the per-phase table of one engine (medians over ``REPEATS``); returns its
    figures (s per tick)."""
    plant, ctrl, s0, _ = rig(backend, dt)
    with plant:  # warm-up: the process's one-time imports and caches
        simulate(plant, ctrl, s0, "right", 0.01)
    reps = []
    for _ in range(REPEATS):
        prof: dict[str, float] = {}
        _walk(backend, dt, steps, prof)
        read = _median_call(_cpu, 20000, 1000)
        res, cpu_run = _walk(backend, dt, steps)
        tr = res.trajectory
        raw, ctrl_alone, drift = _replay(backend, dt, tr)
        n = prof["ticks"]
        reps.append(
            {
                **{k: prof[k] / n - r * read for k, r in _READS.items()},
                "read": read,
                "whole": cpu_run / len(tr),
                "raw": raw,
                "controller_alone": ctrl_alone,
                "drift": drift,
                "rtf": res.sim_time / cpu_run,
                "rtf_wall": res.realtime_factor,
            }
        )
    ph = {k: float(np.median([r[k] for r in reps])) for k in reps[0]}
    ph["drift"] = max(r["drift"] for r in reps)
    whole, raw, ctrl_alone, read = ph["whole"], ph["raw"], ph["controller_alone"], ph["read"]
    ratio = whole / (raw + ctrl_alone)
    ratios = ", ".join(f"{r['whole'] / (r['raw'] + r['controller_alone']):.2f}" for r in reps)
    rtf, rtf_wall = ph["rtf"], ph["rtf_wall"]
    n_tr = len(tr)
    print(
        f"    tick table, {backend} (dt {1e3 * plant.dt:g} ms, {res.steps_completed} steps, "
        f"{n_tr} ticks), µs per tick, medians of {REPEATS} walks (profile clock reads taken "
        f"out: {1e6 * read:.2f} µs each, {_READS_PER_TICK} per tick):"
    )
    rows = [
        ("engine step", ph["step"]),
        ("state read", ph["state"]),
        ("foot_contacts", ph["contacts"]),
        ("controller torques", ph["controller"]),
        (
            f"recording (controller diagnostics {1e6 * ph['diagnostics']:.1f})",
            ph["record"] + ph["diagnostics"],
        ),
        (f"fall checks (body contacts {1e6 * ph['body']:.1f})", ph["checks"]),
        ("whole tick", whole),
        ("raw engine (step + state, the walk's torques)", raw),
        ("controller alone", ctrl_alone),
    ]
    for label, v in rows:
        print(f"      {label:48s} {_us(v)}")
    lo = {k: min(r[k] for r in reps) for k in ("whole", "raw", "controller_alone")}
    ratio_min = lo["whole"] / (lo["raw"] + lo["controller_alone"])
    print(f"      {'loop / (raw engine + controller)':48s} {ratio:8.2f} (repeats {ratios})")
    print(f"      {'real-time factor (CPU time; wall time)':48s} {rtf:8.2f} ({rtf_wall:.2f})")
    print(
        f"      {'minima: whole, raw engine, controller alone':48s} "
        f"{_us(lo['whole'])} {_us(lo['raw'])} {_us(lo['controller_alone'])}"
    )
    print(
        f"      {'ratio of the minima; RTF of the fastest tick':48s} {ratio_min:8.2f}; "
        f"{plant.dt / lo['whole']:.2f}"
    )
    print(f"      (the raw engine's replay left the walk's states by at most {ph['drift']:.1e})")
    return {**ph, "ratio": ratio, "ratio_min": ratio_min}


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
