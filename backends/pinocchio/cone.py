"""The contact problem on the exact Coulomb cone, solved by Pinocchio 4's constraint solvers
(`pin.PGSConstraintSolver`, `pin.ADMMConstraintSolver`) on a dense Delassus operator.

Pinocchio's solvers take the Delassus operator, the free constraint velocity ``g`` and a list
of constraint models that only serve here to give each 3-row block its cone
(``PointContactConstraintModel`` with friction μ; rows tangent, tangent, normal — our world
x, y, z). With ``solve_ncp=True`` they solve the nonlinear complementarity problem of
Coulomb friction with maximum dissipation (De Saxcé's bipotential): λ in the cone,
``σ + μ‖σ_t‖ e_n`` in the dual cone, orthogonal to λ — so a sliding contact keeps
``σ_n = 0`` rather than the lift-off of the convex (CCP) relaxation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ...core.errors import InvalidInput, SolverFailure
from .lcp import ContactProblem, sliding_flags

CONE_SOLVERS = ("pgs", "admm")


@dataclass(frozen=True)
class ConeSolution:
    """Impulses (k × 3, x y z), sliding flags, iterations and the solver's own figures."""

    impulses: np.ndarray
    sliding: np.ndarray
    iterations: int
    converged: bool
    complementarity: float
    feasibility: float


def pgs_relaxation(G: np.ndarray) -> float:
    """Over-relaxation that keeps Pinocchio 4.1's PGS convergent on ``G``.

    Its Coulomb step updates both tangential impulses of a point with the one step size
    ``ω / min(G_xx, G_yy)``, so along the stiffer tangent direction the effective relaxation
    is ``ω max/min``, which must stay below 2. A sole corner's tangential block is
    anisotropic (ratio ≈ 3.4 on a standing foot: the foot is much lighter to push sideways
    than forward through the leg), and with ``ω = 1`` PGS stalls far from the solution; we
    take ``ω = min(1, 1.8 min_i (min/max)_i)``.
    """
    d = np.diag(G).reshape(-1, 3)
    ratio = np.min(np.minimum(d[:, 0], d[:, 1]) / np.maximum(d[:, 0], d[:, 1]))
    return float(min(1.0, 1.8 * ratio))


class PinConeSolver:
    """One of Pinocchio's cone solvers for up to ``n_points`` contact points on ``joints``
    (the joint each point is attached to; only used to build valid constraint models)."""

    def __init__(
        self,
        model: pin.Model,
        kind: str,
        joints: list[int],
        mu: float,
        tol: float,
        max_iterations: int,
    ) -> None:
        if kind not in CONE_SOLVERS:
            raise InvalidInput(f"unknown cone solver {kind!r}; valid: {', '.join(CONE_SOLVERS)}")
        self.kind = kind
        self.mu = float(mu)
        self._cms = []
        for j in joints:
            pc = pin.PointContactConstraintModel(model, int(j))
            pc.setFriction(self.mu)
            self._cms.append(pin.ConstraintModel(pc))
        self._cds = [cm.createData() for cm in self._cms]
        self._vec: dict[bytes, tuple] = {}
        if kind == "pgs":
            self._settings = pin.PGSSolverSettings()
        else:
            self._settings = pin.ADMMSolverSettings()
        s = self._settings
        s.max_iterations = int(max_iterations)
        s.absolute_feasibility_tol = tol
        s.absolute_complementarity_tol = tol
        s.relative_feasibility_tol = tol
        s.relative_complementarity_tol = tol
        s.solve_ncp = True
        self.tol = tol

    def _vectors(self, idx: np.ndarray):
        key = idx.tobytes()
        got = self._vec.get(key)
        if got is None:
            cms = pin.StdVec_ConstraintModel()
            cds = pin.StdVec_ConstraintData()
            for i in idx:
                cms.append(self._cms[i])
                cds.append(self._cds[i])
            got = (cms, cds)
            self._vec[key] = got
        return got

    def solve(self, p: ContactProblem, idx: np.ndarray, guess: np.ndarray | None) -> ConeSolution:
        """Solve ``p`` whose contacts are the points ``idx``; ``guess`` (k × 3) warm-starts.

        Raises
        ------
        SolverFailure
            When the solver returns non-finite impulses; carries ``G``, ``g``, ``R``, ``mu``.
        """
        k = p.k
        n = 3 * k
        G = p.G + np.diag(p.R) if np.any(p.R) else p.G
        cms, cds = self._vectors(idx)
        # a fresh solver and result per call: no hidden state, so runs replay bit for bit
        if self.kind == "pgs":
            solver, result = pin.PGSConstraintSolver(n), pin.PGSSolverResult()
        else:
            solver, result = pin.ADMMConstraintSolver(n), pin.ADMMSolverResult()
        if guess is not None:
            result.setConstraintImpulseGuess(np.ascontiguousarray(guess, float).ravel())
        if self.kind == "pgs":
            self._settings.over_relaxation = pgs_relaxation(G)
        delassus = pin.DelassusOperatorDense(np.ascontiguousarray(G))
        solver.solve(delassus, np.ascontiguousarray(p.g), cms, cds, self._settings, result)
        lam = np.array(result.retrieveConstraintImpulses(), float).reshape(k, 3)
        if not np.all(np.isfinite(lam)):
            raise SolverFailure(
                f"pinocchio {self.kind} returned non-finite impulses",
                G=p.G.copy(),
                g=p.g.copy(),
                R=p.R.copy(),
                mu=p.mu.copy(),
            )
        # impulses below the solver's tolerance are round-off of separating contacts
        scale = max(float(np.max(np.abs(lam[:, 2]), initial=0.0)), 1e-300)
        lam[lam[:, 2] <= self.tol * scale] = 0.0
        sliding = sliding_flags(p, lam)
        return ConeSolution(
            lam,
            sliding,
            int(result.iterations),
            bool(result.converged),
            float(result.complementarity),
            float(max(result.primal_feasibility, result.dual_feasibility)),
        )
