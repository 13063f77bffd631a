"""The reference gait: the optimiser's evaluations and the `ReferenceGait` calls a controller
tick makes.

``python -m benchmarks.run -k gait`` times the pieces. The from-scratch design (seconds, not
microseconds) is timed once by ``python -m benchmarks.bench_gait --design [--jobs N]
[--derivatives exact|forward|both]``, which prints its wall and CPU time and how far the result
is from the shipped gait (tolerance `REPRO_Q`, `REPRO_COST`); ``both`` runs the design with
forward-difference Jacobians (the design before issue 14) and with exact ones in the same
process and also prints how far the two results are apart.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")

#: reproduction tolerance of a from-scratch design against the shipped file. With the same
#: library versions the design is deterministic (bit-identical, measured); elsewhere another
#: of the 4 starts may win, and the starts end within 0.8 mrad and 5e-7 relative cost of each
#: other (the spread recorded in the file's ``design.start_max_dq_to_chosen``).
REPRO_Q = 2e-3
REPRO_COST = 1e-5


def cases():
    from stridelab.analysis.gait.check import evaluate
    from stridelab.analysis.gait.impact import impact_map_paper
    from stridelab.analysis.gait.params import GaitParams
    from stridelab.analysis.gait.problem import GaitProblem
    from stridelab.analysis.gait.solver import CachedProgram
    from stridelab.controllers.reference_gait import ReferenceGait

    g = ReferenceGait.load()
    pr = GaitProblem(GaitParams(**g.params), g.robot, cost_scale=1e3)
    x = g.variables
    ev = pr.evaluate(x)
    scale = np.concatenate([np.full(14, 0.5), np.full(14, 1.0), np.full(42, 0.5)])
    z = x / scale

    def jac():
        CachedProgram(pr, scale, derivatives="forward").jacobian(z)

    def jac_exact():
        CachedProgram(pr, scale, derivatives="exact").jacobian(z)

    th = 0.4 * g.theta_i + 0.6 * g.theta_f
    ths = np.linspace(g.theta_i, g.theta_f, 1000)
    g.zmp(th)  # build the ZMP table outside the timing
    counter = [0]

    def h_fresh():  # a new θ each call: no memo of the last inversion
        counter[0] += 1
        g.h(th + 1e-9 * (counter[0] % 1000))

    n_con = ev.ineq.size + ev.eq.size
    yield (
        f"gait: program evaluation ({pr.s.size} samples, {n_con} constraints)",
        (lambda: pr.evaluate(x)),
        50,
    )
    yield "gait: forward-difference Jacobian (70 + 1 evaluations)", jac, 2
    yield "gait: exact Jacobian (RNEA derivatives, impact-map derivative)", jac_exact, 10
    yield "gait: impact map in paper coordinates", lambda: impact_map_paper(pr.chain, x[:14]), 200
    yield "gait: h_d(θ) scalar, new θ", h_fresh, 5000
    yield "gait: path(θ) -> (h, h', h'') scalar", lambda: g.path(th), 5000

    def tick():  # what a wang2012 tick asks, at a new θ
        counter[0] += 1
        t = th + 1e-9 * (counter[0] % 1000)
        g.h(t), g.dh(t), g.ddh(t), g.zmp(t)

    yield "gait: h, dh, ddh, zmp at a new θ (one controller tick)", tick, 2000
    yield "gait: zmp(θ) scalar", lambda: g.zmp(th), 5000
    yield "gait: h_d at 1000 θ (vectorised)", lambda: g.h(ths), 100
    yield "gait: dense re-check (1201 samples, impact)", lambda: evaluate(g), 1


def design_once(jobs: int, starts: int, derivatives: str = "exact"):
    """One design from scratch: prints its figures, returns (ok, gait)."""
    from stridelab.analysis.gait.design import compare, design
    from stridelab.analysis.gait.params import GaitParams
    from stridelab.controllers.reference_gait import ReferenceGait

    shipped = ReferenceGait.load()
    t0, c0 = time.perf_counter(), time.process_time()
    g = design(
        GaitParams(**shipped.params),
        shipped.robot,
        starts=starts,
        seed=int(shipped.design.get("seed", 0)),
        jobs=jobs,
        derivatives=derivatives,
    )
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    d = compare(g, shipped)
    cpu_note = "" if jobs == 1 else " in this process; the starts ran in workers"
    print(
        f"gait design from scratch, {derivatives} Jacobians: {wall:.1f} s wall, "
        f"{cpu:.1f} s CPU{cpu_note} ({starts} starts, {jobs} job(s)); "
        f"start costs {', '.join(f'{c:.3f}' for c in g.design['start_costs'])}, "
        f"iterations {g.design['start_iterations']}, chosen start {g.design['chosen_start']}, "
        f"max |dq| of each start to it "
        f"{', '.join(f'{v:.1e}' for v in g.design['start_max_dq_to_chosen'])} rad"
    )
    print(
        f"vs shipped: max |dq| {d['max_q']:.2e} rad, max |d(dq)| {d['max_dq']:.2e} rad/s, "
        f"cost rel {d['cost_rel']:.2e}, feasible {g.metrics['feasible']}"
    )
    same = d["max_q"] == 0.0 and d["max_dq"] == 0.0
    ok = wall < 300 and d["max_q"] <= REPRO_Q and d["cost_rel"] <= REPRO_COST
    print(
        ("OK" + (" (bit-identical)" if same else ""))
        if ok
        else f"NOT REPRODUCED within {REPRO_Q:g} rad / {REPRO_COST:g} relative cost / 300 s"
    )
    return ok, g


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--design", action="store_true", help="time one design from scratch")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--starts", type=int, default=4)
    ap.add_argument("--derivatives", choices=["exact", "forward", "both"], default="exact")
    a = ap.parse_args()
    if a.design:
        if a.derivatives != "both":
            raise SystemExit(0 if design_once(a.jobs, a.starts, a.derivatives)[0] else 1)
        from stridelab.analysis.gait.design import compare

        ok_f, g_f = design_once(a.jobs, a.starts, "forward")
        ok_e, g_e = design_once(a.jobs, a.starts, "exact")
        d = compare(g_e, g_f)
        print(
            f"exact vs forward-difference design: max |dq| {d['max_q']:.2e} rad, "
            f"max |d(dq)| {d['max_dq']:.2e} rad/s, cost rel {d['cost_rel']:.2e}"
        )
        raise SystemExit(0 if ok_f and ok_e else 1)
    from benchmarks.run import main

    raise SystemExit(main(["-k", "gait"]))
