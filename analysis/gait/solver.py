"""SLSQP on the gait program: scaled variables, cached values and Jacobians, best feasible
iterate kept.

docs/design.md's measured recipe. The program has 70 variables, ~2140 sampled inequalities and 6
equalities; its functions are one sweep of RNEA and kinematics over the samples (~1 ms). The
Jacobians are exact (`GaitProblem.jacobian`: one sweep of RNEA derivatives and frame Jacobians,
~5 ms, where forward differences cost 70 sweeps, ~35 ms, and carry a truncation error of up to
1e-3 on entries of ~700); ``derivatives="forward"`` keeps the forward differences, their 70
stepped iterates evaluated as one batch (`GaitProblem.evaluate_many`: numpy's work done once,
the same numbers as 70 separate evaluations). Values and Jacobians are cached separately by
the exact bytes of the iterate: SLSQP asks for the cost, the constraints and their Jacobians
at the same point through separate callbacks, and its line search must not pay for
Jacobians. Every evaluation that meets the constraints (to ``feas_tol`` in the scaled units)
competes for "best feasible": SLSQP can end on a slightly infeasible or worse iterate than one
it has visited. With exact Jacobians SLSQP's own QP step (2150 constraints) is ~80 % of a
start's time.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from ...core.errors import InvalidInput
from .problem import Evaluation, GaitProblem

#: scale of the variables (rad, and rad for q̇ T): the optimiser sees z = x / X_SCALE
X_SCALE = np.concatenate([np.full(14, 0.5), np.full(14, 1.0), np.full(42, 0.5)])
#: step in z of the forward-difference Jacobian (``derivatives="forward"``)
FD_STEP = 1e-6
#: how `CachedProgram` gets its Jacobians: `GaitProblem.jacobian`, or forward differences
DERIVATIVES = ("exact", "forward")


@dataclass
class SolveResult:
    x: np.ndarray
    cost: float
    objective: float
    violation: float
    feasible: bool
    iterations: int
    evaluations: int
    jacobians: int
    seconds: float
    message: str
    history: list[float] = field(default_factory=list)


class CachedProgram:
    """The scaled program z -> (f, eq, ineq) with caches and best-feasible tracking.

    ``derivatives``: "exact" (`GaitProblem.jacobian`, the default and what `solve` uses) or
    "forward" (one-at-a-time forward differences of step `FD_STEP` in z)."""

    def __init__(
        self,
        problem: GaitProblem,
        x_scale: np.ndarray,
        feas_tol: float = 1e-6,
        derivatives: str = "exact",
    ):
        if derivatives not in DERIVATIVES:
            raise InvalidInput(
                f"derivatives={derivatives!r} unknown: valid {', '.join(DERIVATIVES)}"
            )
        self.derivatives = derivatives
        self.p = problem
        self.scale = np.asarray(x_scale, float)
        self.feas_tol = feas_tol
        self._val: dict[bytes, Evaluation] = {}
        self._jac: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.n_eval = 0
        self.n_jac = 0
        self.best_x: np.ndarray | None = None
        self.best_f = np.inf
        self.best_cost = np.inf

    def value(self, z: np.ndarray) -> Evaluation:
        key = z.tobytes()
        ev = self._val.get(key)
        if ev is None:
            if len(self._val) > 256:
                self._val.clear()
            x = z * self.scale
            ev = self.p.evaluate(x)
            self.n_eval += 1
            self._val[key] = ev
            if ev.violation <= self.feas_tol and ev.f < self.best_f:
                self.best_f, self.best_cost, self.best_x = ev.f, ev.cost, x.copy()
        return ev

    def jacobian(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        key = z.tobytes()
        J = self._jac.get(key)
        if J is None:
            if len(self._jac) > 8:
                self._jac.clear()
            if self.derivatives == "exact":
                gf, Je, Ji = self.p.jacobian(z * self.scale)
                J = (gf * self.scale, Je * self.scale, Ji * self.scale)
            else:
                J = self._forward_difference(z)
            self.n_jac += 1
            self._jac[key] = J
        return J

    def _forward_difference(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One-sided differences with step `FD_STEP` in z, the 70 stepped iterates evaluated
        as one batch (`GaitProblem.evaluate_many`)."""
        e0 = self.value(z)
        n = z.size
        gf = np.empty(n)
        Je = np.empty((e0.eq.size, n))
        Ji = np.empty((e0.ineq.size, n))
        Z = np.tile(z, (n, 1))
        Z[np.arange(n), np.arange(n)] += FD_STEP  # row i: z with its entry i stepped
        for i, e in enumerate(self.p.evaluate_many(Z * self.scale)):
            gf[i] = (e.f - e0.f) / FD_STEP
            Je[:, i] = (e.eq - e0.eq) / FD_STEP
            Ji[:, i] = (e.ineq - e0.ineq) / FD_STEP
        return gf, Je, Ji


def solve(
    problem: GaitProblem,
    x0: np.ndarray,
    maxiter: int = 400,
    ftol: float = 1e-10,
    progress: Callable[[int, float, float], None] | None = None,
    derivatives: str = "exact",
) -> SolveResult:
    """SLSQP from ``x0``; returns the best feasible iterate (or the last one if none was).
    ``derivatives``: "exact" (`GaitProblem.jacobian`) or "forward" (differences)."""
    prog = CachedProgram(problem, X_SCALE, derivatives=derivatives)
    scale = X_SCALE
    lo, hi = problem.bounds
    z0 = np.clip(np.asarray(x0, float), lo, hi) / scale
    bounds = list(zip(lo / scale, hi / scale, strict=True))
    hist: list[float] = []
    it = [0]

    def cb(z: np.ndarray) -> None:
        it[0] += 1
        ev = prog.value(z)
        hist.append(ev.cost)
        if progress is not None:
            progress(it[0], ev.cost, ev.violation)

    cons = [
        {"type": "eq", "fun": lambda z: prog.value(z).eq, "jac": lambda z: prog.jacobian(z)[1]},
        {"type": "ineq", "fun": lambda z: prog.value(z).ineq, "jac": lambda z: prog.jacobian(z)[2]},
    ]
    t0 = time.perf_counter()
    res = minimize(
        lambda z: prog.value(z).f,
        z0,
        jac=lambda z: prog.jacobian(z)[0],
        method="SLSQP",
        bounds=bounds,
        constraints=cons,
        callback=cb,
        options={"maxiter": maxiter, "ftol": ftol},
    )
    secs = time.perf_counter() - t0
    if prog.best_x is not None:
        x, feas = prog.best_x, True
    else:
        x, feas = np.asarray(res.x) * scale, False
    ev = problem.evaluate(x)
    return SolveResult(
        x,
        ev.cost,
        ev.f * problem.cost_scale,
        ev.violation,
        feas,
        int(res.nit),
        prog.n_eval,
        prog.n_jac,
        secs,
        str(res.message),
        hist,
    )
