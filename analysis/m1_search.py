"""Choosing M1 by simulation (issue 8): CMA-ES over the 10 entries of M1, each candidate
walked from the paper's perturbation and scored on how far it got, its last q2 errors and
the ideal restricted Poincaré map (`analysis.poincare`).

This is how `controllers.wang2012.WALKING_M1` was found (README.md, "The paper's
perturbation"). The ideal map alone does not choose M1 for a real engine: it holds the law
exactly and ignores the contact, and M1 with ρ < 1 fell at the first impacts (M1(6,1) = -1.5,
ρ 0.94), while one with ρ 1.22 walked 20 steps. Simulation alone is blind to slow modes that
a short run does not reach. So the score adds penalties on the spectral radius above
``rho_target`` and on the log of the transient gain.

Every evaluation is appended to ``out`` (JSON lines) as it finishes. A rerun with the same
settings replays the stored scores instead of recomputing them: CMA-ES with a fixed seed
proposes the same candidates when it is told the same scores. So an interrupted search
resumes where it stopped, and a finished one reproduces its result at once.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InvalidInput

#: the perturbation of §6.2
PAPER_PERTURBATION = {"q2": 0.01, "dq2": 0.01, "dtheta": 0.01}


@dataclass(frozen=True)
class SearchSettings:
    """What one candidate is scored on (see `score`) and how CMA-ES searches.

    Defaults are those of the search that found `WALKING_M1`: 6 steps on the Pinocchio
    backend (the exact-contact engine, about 5 s per walking candidate) from 1.5 times the
    paper's perturbation, ρ penalised above 0.85, population 10, initial step 0.3 in every
    entry, 25 generations, seed 2."""

    backend: str = "pinocchio"
    steps: int = 6
    perturb: dict[str, float] = field(
        default_factory=lambda: {k: 1.5 * v for k, v in PAPER_PERTURBATION.items()})
    rho_target: float = 0.85
    rho_weight: float = 4.0
    gain_weight: float = 0.3
    #: candidates whose ideal map has ρ above this are not walked (they score 50 + penalty)
    rho_walk_max: float = 1.1
    sigma: float = 0.3
    popsize: int = 10
    generations: int = 25
    seed: int = 2

    def __post_init__(self) -> None:
        if self.steps < 1:
            raise InvalidInput(f"steps must be >= 1, got {self.steps}")
        if self.popsize < 2 or self.generations < 1:
            raise InvalidInput(f"popsize must be >= 2 and generations >= 1, got "
                               f"{self.popsize}, {self.generations}")
        if not self.sigma > 0:
            raise InvalidInput(f"sigma must be positive, got {self.sigma}")


def score(m1, settings: SearchSettings, gait=None) -> dict[str, Any]:
    """Score one M1 (10 entries). Lower is better:

    cost = -(steps walked + fraction of the failing step reached, in θ)
           - 3 if all ``steps`` were walked
           + 10 (|q2 error| at the last two sections) + 2 |θ̇ error| at the last one
           + rho_weight max(0, ρ - rho_target) + gain_weight max(0, log transient gain).
    """
    from .poincare import RestrictedPoincareMap
    from .reference_gait import ReferenceGait
    from .walking import walk

    m1 = np.asarray(m1, float).reshape(-1)
    if m1.shape != (10,):
        raise InvalidInput(f"M1 needs 10 entries, got {m1.size}")
    gait = gait or ReferenceGait.load()
    s = settings
    res = RestrictedPoincareMap(gait, m1=m1).linearize()
    rho, gain = res.spectral_radius, res.transient_gain()
    penalty = s.rho_weight * max(0.0, rho - s.rho_target) \
        + s.gain_weight * max(0.0, math.log(gain))
    out: dict[str, Any] = {"m1": [float(v) for v in m1], "rho": rho, "gain": gain}
    if not rho <= s.rho_walk_max:
        out.update(cost=50.0 + penalty, steps=None)
        return out
    r = walk(s.backend, "wang2012", s.steps, m1=m1, perturb=s.perturb, gait=gait)
    m = r.metrics
    done = m["steps_completed"] >= s.steps
    th = r.sim.trajectory.extras.get("theta")
    frac = 0.0
    if not done and th is not None and len(th):
        frac = float(np.clip((th[-1, 0] - gait.theta_i) / (gait.theta_f - gait.theta_i), 0, 1))
    cost = -(m["steps_completed"] + frac) - (3.0 if done else 0.0) + penalty
    q2 = m.get("q2_error_at_sections", [])
    if q2:
        cost += 10.0 * sum(abs(v) for v in q2[-2:])
        cost += 2.0 * abs(m["sections"][-1]["dtheta_error"])
    out.update(cost=cost, steps=m["steps_completed"], reason=m["reason"],
               q2_error_at_sections=q2)
    return out


def _key(x) -> tuple:
    return tuple(np.round(np.asarray(x, float), 10))


def _score_job(args):  # pragma: no cover - runs in worker processes
    x, settings, gait_path = args
    from .reference_gait import ReferenceGait

    gait = ReferenceGait.load(gait_path) if gait_path else None
    return score(x, settings, gait)


def search(x0, settings: SearchSettings | None = None, out: str | Path | None = None,
           jobs: int = 1, gait_path: str | None = None,
           progress: Callable[[int, dict], None] | None = None) -> dict[str, Any]:
    """CMA-ES from ``x0`` (10 entries). Returns the best record (with ``generation``);
    every evaluation goes to ``out`` as it finishes, and stored ones are replayed."""
    try:
        import cma
    except ImportError:  # pragma: no cover - a dependency of the package
        raise InvalidInput("the M1 search needs the 'cma' package (pip install cma)") from None
    s = settings or SearchSettings()
    x0 = np.asarray(x0, float).reshape(-1)
    if x0.shape != (10,):
        raise InvalidInput(f"the search starts from 10 M1 entries, got {x0.size}")
    header = {"settings": asdict(s), "x0": x0.tolist(), "gait": gait_path}
    stored: dict[tuple, dict] = {}
    path = Path(out) if out else None
    if path is not None and path.exists():
        lines = [json.loads(ln) for ln in path.read_text().splitlines() if ln.strip()]
        if lines and lines[0].get("settings") is not None:
            if lines[0] != json.loads(json.dumps(header)):
                raise InvalidInput(f"{path} holds a search with other settings; use another "
                                   "--out or the same settings to resume it")
            lines = lines[1:]
        stored = {_key(r["m1"]): r for r in lines}
    elif path is not None:
        path.write_text(json.dumps(header) + "\n")
    es = cma.CMAEvolutionStrategy(x0.tolist(), s.sigma, {
        "popsize": s.popsize, "maxiter": s.generations, "seed": s.seed, "verbose": -9})
    best: dict[str, Any] | None = None
    pool = None
    if jobs > 1:
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(jobs)
    try:
        gen = 0
        while not es.stop():
            X = es.ask()
            todo = [x for x in X if _key(x) not in stored]
            args = [(np.asarray(x, float), s, gait_path) for x in todo]
            fresh = pool.map(_score_job, args) if pool is not None else \
                [_score_job(a) for a in args]
            for rec in fresh:
                rec["generation"] = gen
                stored[_key(rec["m1"])] = rec
                if path is not None:
                    with path.open("a") as f:
                        f.write(json.dumps(rec) + "\n")
            recs = [stored[_key(x)] for x in X]
            es.tell(X, [r["cost"] for r in recs])
            for r in recs:
                if best is None or r["cost"] < best["cost"]:
                    best = dict(r, generation=gen)
            if progress is not None:
                progress(gen, best)
            gen += 1
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    return best
