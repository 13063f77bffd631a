"""Design the reference gait (issue 7): multi-start SLSQP on `gait/problem.py`, dense re-check.

`design` builds the program for `GaitParams`, runs SLSQP (`gait/solver.py`, exact Jacobians)
from ``starts`` hand-shaped starting points (`gait/start.py`; start 0 nominal, the others drawn
with ``seed``), keeps the cheapest start whose dense re-check (`gait/check.py`, 1201 samples,
independent of the transcription) meets every threshold, and returns it as a `ReferenceGait`
carrying the design parameters, the robot, the variables, the metrics and a record of the run
(cost of every start, iterations, wall time). When no start passes the dense re-check, the best
one is re-solved with twice the samples before giving up (`SolverFailure`).

Starts are independent and deterministic, so ``jobs > 1`` (processes) gives the same gait as
``jobs = 1``, only sooner.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ...controllers.reference_gait import ReferenceGait
from ...core.errors import InvalidInput, SolverFailure
from ...core.robot import RobotParams
from .check import evaluate as dense_check
from .params import GaitParams
from .problem import GaitProblem
from .solver import DERIVATIVES, SolveResult, solve
from .start import shapes, starting_point

#: the physical cost is divided by this (N² m s) so the optimiser sees O(1)
COST_SCALE = 1e3
MAX_STARTS = 32
_JACOBIANS = {"exact": "exact", "forward": "forward-difference"}

#: progress callback: (event, start index, iteration, cost, violation); event is "iter",
#: "done" (a start finished: iteration = its iterations) or "refine"
Progress = Callable[[str, int, int, float, float], None]


@dataclass
class StartOutcome:
    index: int
    shape: dict
    result: SolveResult


def _run_start(
    params: dict,
    robot: dict,
    index: int,
    seed: int,
    starts: int,
    progress: Progress | None,
    maxiter: int,
    derivatives: str = "exact",
) -> StartOutcome:
    p = GaitParams.from_dict(params)
    problem = GaitProblem(p, RobotParams.from_dict(robot), cost_scale=COST_SCALE)
    shape = shapes(starts, seed)[index]
    x0 = starting_point(problem.chain, p, shape)
    cb = None
    if progress is not None:

        def cb(it: int, cost: float, viol: float) -> None:
            progress("iter", index, it, cost, viol)

    r = solve(problem, x0, maxiter=maxiter, progress=cb, derivatives=derivatives)
    return StartOutcome(index, shape.__dict__, r)


def start_point(point: dict) -> StartOutcome:
    """One start of the design as a sweep point (`analysis.sweep`): ``params``, ``robot``
    (dicts), ``index``, ``seed``, ``starts``, ``maxiter`` and optionally ``derivatives``. Its
    iterations are not reported while it runs (workers are other processes); the sweep
    reports each start as it ends."""
    return _run_start(
        point["params"],
        point["robot"],
        point["index"],
        point["seed"],
        point["starts"],
        None,
        point["maxiter"],
        point.get("derivatives", "exact"),
    )


def gait_from_x(problem: GaitProblem, x: np.ndarray, design: dict | None = None) -> ReferenceGait:
    """The `ReferenceGait` of the variables ``x`` of ``problem`` (metrics not yet filled)."""
    return ReferenceGait(
        problem.coefficients(x),
        problem.T,
        problem.params.to_dict(),
        robot=problem.robot.to_dict(),
        variables=x,
        design=design,
    )


def design(
    params: GaitParams | None = None,
    robot: RobotParams | None = None,
    starts: int = 4,
    seed: int = 0,
    jobs: int = 1,
    maxiter: int = 400,
    progress: Progress | None = None,
    derivatives: str = "exact",
) -> ReferenceGait:
    """Design the gait; see the module docstring. Raises `SolverFailure` when no start
    meets every constraint on the dense re-check. ``derivatives``: the optimiser's
    Jacobians, "exact" (`GaitProblem.jacobian`) or "forward" (forward differences, the
    design before issue 14; kept for comparison)."""
    p = GaitParams() if params is None else params
    r = RobotParams() if robot is None else robot
    if not (isinstance(starts, int) and 1 <= starts <= MAX_STARTS):
        raise InvalidInput(f"starts={starts!r} out of range: valid 1..{MAX_STARTS}")
    if not (isinstance(jobs, int) and 1 <= jobs <= 64):
        raise InvalidInput(f"jobs={jobs!r} out of range: valid 1..64")
    if not (isinstance(seed, int) and seed >= 0):
        raise InvalidInput(f"seed={seed!r} out of range: valid integers >= 0")
    if derivatives not in DERIVATIVES:
        raise InvalidInput(f"derivatives={derivatives!r} unknown: valid {', '.join(DERIVATIVES)}")
    t0 = time.perf_counter()
    pd, rd = p.to_dict(), r.to_dict()
    outcomes: list[StartOutcome] = []
    if jobs == 1 or starts == 1:
        for i in range(starts):
            o = _run_start(pd, rd, i, seed, starts, progress, maxiter, derivatives)
            outcomes.append(o)
            if progress is not None:
                progress("done", i, o.result.iterations, o.result.cost, o.result.violation)
    else:
        outcomes = _parallel(pd, rd, seed, starts, jobs, maxiter, progress, derivatives)
    problem = GaitProblem(p, r, cost_scale=COST_SCALE)
    ranked = sorted(outcomes, key=lambda o: (not o.result.feasible, o.result.objective))
    chosen, gait, metrics, refined = None, None, None, False
    for o in ranked:
        if not o.result.feasible:
            break
        g = gait_from_x(problem, o.result.x)
        m = dense_check(g)
        if m["feasible"]:
            chosen, gait, metrics = o, g, m
            break
    if chosen is None and ranked[0].result.feasible:
        # the samples missed something between them: re-solve the best with twice as many
        refined = True
        best = ranked[0]
        if progress is not None:
            progress("refine", best.index, 0, best.result.cost, best.result.violation)
        fine = GaitProblem(replace(p, samples=min(2 * p.samples, 60)), r, cost_scale=COST_SCALE)
        rr = solve(fine, best.result.x, maxiter=maxiter, derivatives=derivatives)
        if rr.feasible:
            g = gait_from_x(problem, rr.x)
            m = dense_check(g)
            if m["feasible"]:
                chosen, gait, metrics = StartOutcome(best.index, best.shape, rr), g, m
    secs = time.perf_counter() - t0
    if chosen is None:
        worst = ranked[0].result
        raise SolverFailure(
            f"gait design found no gait meeting every constraint from {starts} starts "
            f"(best: cost {worst.cost:.1f}, violation {worst.violation:.2e}, "
            f"{worst.message}); try other --step-length/--speed or more --starts",
            params=pd,
            costs=[o.result.cost for o in outcomes],
        )
    s_grid = np.linspace(0.0, 1.0, 201)
    q_best = gait.state_at_s(s_grid)[0]
    spread = [
        float(np.abs(gait_from_x(problem, o.result.x).state_at_s(s_grid)[0] - q_best).max())
        for o in sorted(outcomes, key=lambda o: o.index)
    ]
    gait.design = {
        "solver": f"scipy SLSQP, {_JACOBIANS[derivatives]} Jacobians, best feasible iterate",
        "starts": starts,
        "seed": seed,
        "chosen_start": chosen.index,
        "refined": refined,
        "variables": int(problem.bounds[0].size),
        "constraints": int(problem.evaluate(chosen.result.x).ineq.size + 6),
        "start_costs": [o.result.cost for o in sorted(outcomes, key=lambda o: o.index)],
        "start_objectives": [o.result.objective for o in sorted(outcomes, key=lambda o: o.index)],
        "start_feasible": [o.result.feasible for o in sorted(outcomes, key=lambda o: o.index)],
        "start_iterations": [o.result.iterations for o in sorted(outcomes, key=lambda o: o.index)],
        "start_seconds": [o.result.seconds for o in sorted(outcomes, key=lambda o: o.index)],
        "start_max_dq_to_chosen": spread,
        "sampled_cost": chosen.result.cost,
        "maxiter": maxiter,
        "ftol": 1e-10,
        "wall_time": secs,
        "jobs": jobs,
        "versions": _versions(),
    }
    gait.metrics = metrics
    return gait


def _versions() -> dict:
    import platform

    import pinocchio
    import scipy

    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "pinocchio": pinocchio.__version__,
    }


def _parallel(pd, rd, seed, starts, jobs, maxiter, progress, derivatives) -> list[StartOutcome]:
    """The starts on ``jobs`` local worker processes (`analysis.sweep.run_sweep`)."""
    from ..sweep import run_sweep

    def keep(r: dict) -> None:
        if "error" in r:
            return
        o = r["result"]
        if progress is not None:
            progress("done", o.index, o.result.iterations, o.result.cost, o.result.violation)

    recs = run_sweep(
        start_point,
        [
            {
                "params": pd,
                "robot": rd,
                "index": i,
                "seed": seed,
                "starts": starts,
                "maxiter": maxiter,
                "derivatives": derivatives,
            }
            for i in range(starts)
        ],
        jobs=min(jobs, starts),
        on_record=keep,
        label="gait design",
    )
    bad = [r for r in recs if "error" in r]
    if bad:
        raise SolverFailure(f"gait design: {len(bad)} of {starts} starts failed: {bad[0]['error']}")
    return sorted((r["result"] for r in recs), key=lambda o: o.index)


def compare(a: ReferenceGait, b: ReferenceGait, n: int = 401) -> dict:
    """How far two gaits are apart: max |Δq| (rad, ``max_q``) and |Δq̇| (rad/s, ``max_dq``)
    over the step, relative
    difference of duration and cost."""
    s = np.linspace(0.0, 1.0, n)
    qa, dqa, _ = a.state_at_s(s)
    qb, dqb, _ = b.state_at_s(s)
    ca, cb = a.metrics.get("cost", np.nan), b.metrics.get("cost", np.nan)
    return {
        "max_q": float(np.abs(qa - qb).max()),
        "max_dq": float(np.abs(dqa - dqb).max()),
        "duration_rel": abs(a.duration - b.duration) / b.duration,
        "cost_rel": abs(ca - cb) / abs(cb) if cb else float("nan"),
    }
