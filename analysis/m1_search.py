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

import hashlib
import json
import math
import numbers
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InvalidInput, InvalidParameter, StridelabError

#: version of `score`: a record file written by another version is not replayed
SCORE_VERSION = 1
#: the cost of a candidate whose map or walk raised (recorded with its ``error``)
FAILED_COST = 100.0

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
        default_factory=lambda: {k: 1.5 * v for k, v in PAPER_PERTURBATION.items()}
    )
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
        from ..core.registry import host

        host().backend(self.backend)  # an unknown engine is bad input, before any candidate
        # ranges: a candidate walks `steps` steps of 0.75 s, so 1000 is already ~10 min each;
        # M1's entries are of order 1, so a first step of 10 in each is a search of noise
        _check("steps", self.steps, 1, 1000, integer=True)
        _check("popsize", self.popsize, 2, 1000, integer=True)
        _check("generations", self.generations, 1, 10_000, integer=True)
        _check("sigma", self.sigma, 0.0, 10.0, positive=True)
        _check("rho_target", self.rho_target, 0.0, 10.0)
        _check("rho_walk_max", self.rho_walk_max, 0.0, 100.0, positive=True)
        _check("rho_weight", self.rho_weight, 0.0, 1e3)
        _check("gain_weight", self.gain_weight, 0.0, 1e3)
        # cma seeds from the clock for 0 (a rerun would then propose other candidates and
        # never resume); numpy takes seeds below 2**32
        _check("seed", self.seed, 1, 2**32 - 1, integer=True)
        if not isinstance(self.perturb, dict):
            raise InvalidParameter(
                "perturb",
                self.perturb,
                "must be a table of paper coordinates and their initial errors (rad, rad/s)",
            )
        for k, v in self.perturb.items():
            _check(f"perturb.{k}", v, -10.0, 10.0)  # rad, rad/s: past them no start at all


def _check(
    name: str, v: object, lo: float, hi: float, integer: bool = False, positive: bool = False
) -> None:
    """One `InvalidParameter` unless ``v`` is a number (an integer if ``integer``) in
    [lo, hi] (lo excluded if ``positive``)."""
    kind = numbers.Integral if integer else numbers.Real
    ok = (
        isinstance(v, kind)
        and not isinstance(v, bool)
        and math.isfinite(v)
        and lo <= v <= hi
        and (v > lo or not positive)
    )
    if not ok:
        what, lo_, hi_ = (
            ("an integer", f"{lo:d}", f"{hi:d}") if integer else ("a number", f"{lo:g}", f"{hi:g}")
        )
        raise InvalidParameter(
            name, v, f"must be {what} in {'(' if positive else '['}{lo_}, {hi_}]"
        )


def score(m1, settings: SearchSettings, gait=None) -> dict[str, Any]:
    """Score one M1 (10 entries). Lower is better:

    cost = -(steps walked + fraction of the failing step reached, in θ)
           - 3 if all ``steps`` were walked
           + 10 (|q2 error| at the last two sections) + 2 |θ̇ error| at the last one
           + rho_weight max(0, ρ - rho_target) + gain_weight max(0, log transient gain).
    """
    from ..controllers.reference_gait import ReferenceGait
    from .poincare import RestrictedPoincareMap
    from .runspec import RunSpec, run

    m1 = np.asarray(m1, float).reshape(-1)
    if m1.shape != (10,):
        raise InvalidInput(f"M1 needs 10 entries, got {m1.size}")
    gait = gait or ReferenceGait.load()
    s = settings
    out: dict[str, Any] = {"m1": [float(v) for v in m1]}
    try:
        res = RestrictedPoincareMap(gait, m1=m1).linearize()
    except StridelabError as e:  # the ideal map failed (e.g. no impact found)
        out.update(cost=FAILED_COST, steps=None, rho=None, gain=None, error=str(e))
        return out
    rho, gain = res.spectral_radius, res.transient_gain()
    out.update(rho=rho, gain=gain)
    if not (math.isfinite(rho) and math.isfinite(gain)):
        out.update(cost=FAILED_COST, steps=None, error="non-finite A_z")
        return out
    penalty = s.rho_weight * max(0.0, rho - s.rho_target) + s.gain_weight * max(0.0, math.log(gain))
    if not rho <= s.rho_walk_max:
        out.update(cost=50.0 + penalty, steps=None)
        return out
    try:
        r = run(
            RunSpec(
                backend=s.backend,
                controller="wang2012",
                params={"m1": [float(v) for v in m1]},
                steps=s.steps,
                perturb=dict(s.perturb),
            ),
            gait=gait,
        )
    except StridelabError as e:
        out.update(cost=FAILED_COST, steps=None, error=str(e))
        return out
    m = r.metrics
    done = m["steps_completed"] >= s.steps
    th = r.sim.trajectory.extras.get("theta")
    frac = 0.0
    if not done and th is not None and len(th) and np.isfinite(th[-1, 0]):
        frac = float(np.clip((th[-1, 0] - gait.theta_i) / (gait.theta_f - gait.theta_i), 0, 1))
    cost = -(m["steps_completed"] + frac) - (3.0 if done else 0.0) + penalty
    q2 = m.get("q2_error_at_sections", [])
    if q2:
        cost += 10.0 * sum(abs(v) for v in q2[-2:])
        cost += 2.0 * abs(m["sections"][-1]["dtheta_error"])
    out.update(cost=cost, steps=m["steps_completed"], reason=m["reason"], q2_error_at_sections=q2)
    return out


def _gait_digest(gait_path: str | None) -> str:
    """SHA-256 of the gait file (the shipped one for None): a record file is replayed only
    for the gait it was scored on."""
    import hashlib

    from ..controllers.reference_gait import default_path

    p = Path(gait_path) if gait_path else default_path()
    try:
        return hashlib.sha256(p.read_bytes()).hexdigest()
    except OSError as e:
        raise InvalidInput(f"cannot read gait file {str(p)!r}: {e.strerror}") from None


def _key(x) -> tuple:
    return tuple(np.round(np.asarray(x, float), 10))


def score_point(point: dict) -> dict:
    """`score` as a sweep point (`analysis.sweep`): ``m1``, ``settings`` (`SearchSettings` as
    a dict) and ``gait`` (a gait file, or None for the shipped one)."""
    from ..controllers.reference_gait import ReferenceGait

    gait = ReferenceGait.load(point["gait"]) if point.get("gait") else None
    return score(np.asarray(point["m1"], float), SearchSettings(**point["settings"]), gait)


def search(
    x0,
    settings: SearchSettings | None = None,
    out: str | Path | None = None,
    jobs: int | None = 1,
    gait_path: str | None = None,
    progress: Callable[[int, dict], None] | None = None,
    scheduler: str | None = None,
) -> dict[str, Any]:
    """CMA-ES from ``x0`` (10 entries). Returns the best record (with ``generation``);
    every evaluation goes to ``out`` as it finishes, and stored ones are replayed. Each
    generation's new candidates are a sweep (`analysis.sweep`) on ``jobs`` local workers
    (1: in this process; None: every core; the sweep's process pool, started per
    generation: its workers import the engines on their first candidate) or on the Dask
    ``scheduler`` given (one client for the whole search). With local workers, or Dask, a
    generation's candidates are claimed together as it starts (jobs=1: each just before it
    is scored), so two processes on one ``out`` score each candidate once but share a
    generation only with jobs=1."""
    import contextlib
    import os

    from .records import Claims
    from .sweep import SHARE_POLL, check_jobs, run_sweep, sweep_client

    try:
        import cma
    except ImportError:  # pragma: no cover - a dependency of the package
        raise InvalidInput("the M1 search needs the 'cma' package (pip install cma)") from None
    s = settings or SearchSettings()
    x0 = np.asarray(x0, float).reshape(-1)
    if x0.shape != (10,):
        raise InvalidInput(f"the search starts from 10 M1 entries, got {x0.size}")
    if gait_path:  # a missing or broken gait file is bad input, before any candidate
        from ..controllers.reference_gait import ReferenceGait

        ReferenceGait.load(gait_path)
    header = json.loads(
        json.dumps(
            {
                "settings": asdict(s),
                "x0": x0.tolist(),
                "gait_sha256": _gait_digest(gait_path),
                "score_version": SCORE_VERSION,
                "cma": cma.__version__,
            }
        )
    )
    from .records import RecordFile

    log = RecordFile(
        out,
        header,
        lambda r: _key(r["m1"]),
        "m1-search",
        mismatch="holds a search with other settings, start, gait or score "
        "version (or is not an m1-search file); use another --out or "
        "the same settings to resume it",
        fields={"m1": list, "cost": (int, float)},
    )
    stored = log.open()
    # CMA-ES draws its samples from numpy's global random state (seeded by ``seed``):
    # nothing else in this process may draw from it between asks, or a replay diverges
    es = cma.CMAEvolutionStrategy(
        x0.tolist(),
        s.sigma,
        {"popsize": s.popsize, "maxiter": s.generations, "seed": s.seed, "verbose": -9},
    )
    best: dict[str, Any] | None = None
    settings_d = asdict(s)
    # processes searching with the same settings on one --out share each generation's
    # candidates: each is claimed while it is scored (records.Claims), the others wait for it
    claims = Claims(out) if out else None

    def claim_name(x) -> str:
        return hashlib.sha1(repr(_key(x)).encode()).hexdigest()[:24]

    def mine(x) -> bool:
        if claims is None:
            return True
        if not claims.take(claim_name(x)):
            return False
        log.refresh()  # it may have been scored just before we got the claim
        if _key(x) in stored:
            claims.release(claim_name(x))
            return False
        return True

    try:
        if scheduler is None:
            check_jobs(jobs)
        in_process = scheduler is None and (jobs or os.cpu_count() or 1) == 1
        on_dask = scheduler is not None
        with (
            sweep_client(jobs, scheduler, "m1-search") if on_dask else contextlib.nullcontext()
        ) as client:
            gen = 0
            while not es.stop():
                X = es.ask()

                def keep(r: dict, _g: int = gen) -> None:  # each written as it finishes
                    rec = r.get("result") or {
                        "m1": r["point"]["m1"],
                        "cost": FAILED_COST,
                        "steps": None,
                        "error": r.get("error"),
                    }
                    rec["generation"] = _g
                    log.append(rec)
                    if claims is not None:
                        claims.release(claim_name(rec["m1"]))

                def score_ours(xs) -> None:
                    pts = [
                        {
                            "m1": np.asarray(x, float).tolist(),
                            "settings": settings_d,
                            "gait": gait_path,
                        }
                        for x in xs
                    ]
                    if in_process:  # one at a time, each claimed just before
                        for x, p in zip(xs, pts, strict=True):
                            if _key(x) not in stored and mine(x):
                                run_sweep(
                                    score_point, [p], jobs=1, label="m1-search", on_record=keep
                                )
                    else:
                        ours = [
                            p
                            for x, p in zip(xs, pts, strict=True)
                            if _key(x) not in stored and mine(x)
                        ]
                        if ours:  # on the local pool (client None) or the Dask client
                            run_sweep(
                                score_point,
                                ours,
                                jobs=jobs if client is None else None,
                                client=client,
                                label="m1-search",
                                on_record=keep,
                            )

                score_ours(X)
                while claims is not None:  # candidates other processes score: wait
                    log.refresh()
                    left = [x for x in X if _key(x) not in stored]
                    if not left:
                        break
                    score_ours(left)  # those whose process ended without scoring them
                    if any(_key(x) not in stored for x in left):
                        time.sleep(SHARE_POLL)
                recs = [stored[_key(x)] for x in X]
                es.tell(X, [r["cost"] for r in recs])
                for r in recs:
                    if best is None or r["cost"] < best["cost"]:
                        best = dict(r, generation=gen)
                if progress is not None:
                    progress(gen, best)
                gen += 1
    finally:
        if claims is not None:
            claims.close()
    return best
