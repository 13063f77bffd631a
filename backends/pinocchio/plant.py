"""The Pinocchio backend: stridelab's reference engine, every assumption readable here.

Dynamics: the free-flyer model of `core.models.FloatingModel` (built from the one URDF),
Pinocchio's CRBA, nonlinear effects and frame Jacobians. On the rigid ground with Lemke (the
default) the step factors M = Uᵀ U once (LAPACK) and works with solves only: v_free, and for
the active corners only W = U⁻ᵀ Jᵀ, the Delassus matrix G = Wᵀ W and M⁻¹ Jᵀ = U⁻¹ W
(`contact.RigidStepNumpy`, compiled as backends/step_kernel.pyx, the same numbers
bit for bit); the soft ground and the cone solvers form M⁻¹ from Pinocchio's tree-sparse
Cholesky factorisation. Time stepping at the velocity level, semi-implicit (symplectic)
Euler::

    v_free = v + dt M⁻¹ (Sᵀ τ − h(q, v))
    v⁺     = v_free + M⁻¹ Jᵀ λ              (λ: contact impulses of the step)
    q⁺     = q ⊕ dt v⁺                       (pin.integrate: exact on the unit quaternion)

Contact (the paper's §6.2 simulator): the four corners P1..P4 of each sole against the ground
plane z = 0. A corner enters the step's contact problem when its predicted height
``z + dt min(0, v_n,free)`` is within ``contact_threshold`` (default 0.5 mm). The
prediction catches a fast corner on the tick before it would cross the plane; the margin is
a hundred times the prediction's second-order error (½ ω² r dt² = 5 µm for a foot turning
at 10 rad/s) and leaves out a swing foot in flight, centimetres up. A corner in the problem
but not touching simply gets no impulse. Per corner, rows x, y (friction) and z (normal):

- rigid ground: unilateral ``λ_n ≥ 0 ⟂ v_n⁺ + b_n ≥ 0``, inelastic (restitution 0). A
  corner above the plane that stays above in this step gets the gap term ``b_n = z / dt``
  (it may approach, not cross); a corner that would cross, or is below, gets ``b_n = 0``:
  it stops on this tick, so an impact is resolved on the tick where the sole meets the
  ground. Heights are then corrected at the position level only: the loaded or penetrating
  corners are put on the plane by a mass-weighted displacement ``M⁻¹ J_nᵀ y`` added to the
  position update (a fraction ``penetration_correction`` of the height error, default all
  of it; ``G_nn y = −β z_end / dt`` by a pivoted Cholesky, exact on the rank-3 block of four
  coplanar corners), never by an outward velocity — the correction adds no kinetic energy, and a
  corner stopped at first touch (up to v dt above the plane) lands instead of falling the
  rest of the way onto the ground a second time;
- soft ground (`backends.soft_ground`): the same problem with a compliance on the diagonal
  and spring biases (backward-Euler Kelvin–Voigt), or explicit penalty forces.

Solvers (``contact_solver``): ``"lemke"`` — the Stewart–Trinkle/Anitescu LCP on a friction
pyramid of ``friction_edges`` edges (`lcp`), warm-started from the previous step's
basis; ``"pgs"``/``"admm"`` — Pinocchio's constraint solvers on the exact Coulomb cone
(`cone`). Reported contact forces are the step's impulses divided by dt, at
the corner positions where the problem was set up (the start of the step).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pinocchio as pin

from ...core.errors import InvalidParameter
from ...core.hookspecs import hookimpl
from ...core.models import FloatingModel
from ...core.plant import (
    FootContact,
    FootContacts,
    OptionSpec,
    Plant,
    PlantSettings,
    check_torques,
)
from ...core.robot import SIDES, RobotParams
from ...core.state import RobotState
from ..soft_ground import SoftGround, SoftParams
from .cone import CONE_SOLVERS, PinConeSolver
from .contact import (
    N_CORNERS,
    N_PER_FOOT,
    RigidStepNumpy,
    SoleCorners,
    foot_report_numpy,
)
from .lcp import (
    ContactProblem,
    friction_directions,
    lemke,
    solve_pyramid,
)
from .push import generalized_push

try:  # the compiled twins of RigidStepNumpy, foot_report_numpy, state_arrays_numpy
    from .step_kernel import API as _STEP_API
    from .step_kernel import RigidStep as _RigidStepCompiled
    from .step_kernel import foot_report as _foot_report_compiled
    from .step_kernel import state_arrays as _state_arrays_compiled
except ImportError:  # not built: the numpy step is used
    _STEP_API = _RigidStepCompiled = _foot_report_compiled = _state_arrays_compiled = None
if _STEP_API != 5:  # not built, or a stale build
    _RigidStepCompiled = _foot_report_compiled = _state_arrays_compiled = None
_RigidStep = RigidStepNumpy if _RigidStepCompiled is None else _RigidStepCompiled
_foot_report = foot_report_numpy if _foot_report_compiled is None else _foot_report_compiled
#: which implementation of the rigid-ground step runs: "compiled" or "numpy"
RIGID_STEP = "numpy" if _RigidStepCompiled is None else "compiled"

_NORMAL = np.array([0.0, 0.0, 1.0])
_NORMAL.setflags(write=False)
#: the ground normal of each of a sole's corners (rows sliced for the corners in contact)
_NORMALS = np.tile(_NORMAL, (N_PER_FOOT, 1))
_NORMALS.setflags(write=False)


class PinocchioPlant(Plant):
    """The biped on Pinocchio with its own contact (see the module docstring).

    Options (``default_options``):

    ``contact_solver`` ("lemke"): "lemke" (friction pyramid LCP), "pgs" or "admm"
    (Pinocchio's solvers on the exact cone).
    ``friction_edges`` (4): edges of the friction pyramid (≥ 3), Lemke only; the pyramid is
    inscribed in the cone and exact along its edges (±x, ±y at 4 edges).
    ``contact_threshold`` (5e-4 m): predicted height under which a corner enters the problem.
    ``penetration_correction`` (1.0): fraction of the end-of-step height error of loaded or
    penetrating corners removed by the position projection (rigid ground; 0 turns it off).
    ``lcp_tolerance`` (1e-9): relative feasibility tolerance of Lemke's answer.
    ``lcp_max_pivots`` (None): pivot cap per Lemke run, None for 50 n + 100.
    ``warm_start`` (True): try the previous step's basis (Lemke) or impulses (cone solvers).
    ``cone_tolerance`` (1e-10): absolute/relative tolerance of the cone solvers (impulses
    are O(1e-2) N s and contact velocities O(1e-2) m/s, so this is round-off level).
    ``cone_max_iterations`` (None): iteration cap of the cone solvers; None uses
    ``max(settings.solver_iterations, 1000)`` — the shared default of 100 iterations leaves
    PGS short of convergence on eight redundant corners (it needs ~650 from a cold start on
    the standing robot, a few dozen warm). An iterate stopped by the cap is kept (it is in
    the cone); ``last_solve["converged"]`` says whether it met the tolerance.
    ``soft_integration`` ("implicit"): "implicit" or "explicit" soft-ground forces.
    ``soft_tangential_stiffness`` / ``soft_tangential_damping`` (None): tangential spring and
    damper of the soft ground per corner; None uses the normal ones.
    ``gravity_direction`` (None): unit vector of gravity in world, None for (0, 0, −1); tilting
    it simulates an inclined ground under the same plane z = 0.
    """

    name: ClassVar[str] = "pinocchio"
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {
            "rigid_contact",
            "soft_contact",
            "snapshot",
            "contact_points",
            "forward_dynamics",
            "body_contacts",
            "kinematics",
            "external_wrench",
        }
    )
    option_specs: ClassVar[tuple[OptionSpec, ...]] = (
        OptionSpec(
            "contact_solver",
            "choice",
            "lemke",
            "contact solver: Lemke on the friction "
            "pyramid, or Pinocchio's PGS/ADMM on the exact cone",
            choices=("lemke", *CONE_SOLVERS),
        ),
        OptionSpec("friction_edges", "int", 4, "edges of the friction pyramid (Lemke only)", low=3),
        OptionSpec(
            "contact_threshold",
            "float",
            5e-4,
            "predicted height (m) under which a corner enters the contact problem",
            low=0.0,
            high=0.1,
        ),
        OptionSpec(
            "penetration_correction",
            "float",
            1.0,
            "fraction of the end-of-step height "
            "error removed by the position projection (rigid ground)",
            low=0.0,
            high=1.0,
        ),
        OptionSpec(
            "lcp_tolerance",
            "float",
            1e-9,
            "relative feasibility tolerance of Lemke's answer",
            low=0.0,
            high=1e-3,
        ),
        OptionSpec(
            "lcp_max_pivots",
            "int",
            None,
            "pivot cap per Lemke run (None: 50 n + 100)",
            low=1,
            nullable=True,
        ),
        OptionSpec(
            "warm_start",
            "bool",
            True,
            "start from the previous step's basis (Lemke) or impulses (cone solvers)",
        ),
        OptionSpec(
            "cone_tolerance", "float", 1e-10, "tolerance of the cone solvers", low=0.0, high=1e-3
        ),
        OptionSpec(
            "cone_max_iterations",
            "int",
            None,
            "iteration cap of the cone solvers (None: max(solver_iterations, 1000))",
            low=1,
            nullable=True,
        ),
        OptionSpec(
            "soft_integration",
            "choice",
            "implicit",
            "soft-ground forces: implicit (backward Euler) or explicit",
            choices=("implicit", "explicit"),
        ),
        OptionSpec(
            "soft_tangential_stiffness",
            "float",
            None,
            "tangential spring of the soft ground per corner, N/m (None: the normal one)",
            low=0.0,
            nullable=True,
        ),
        OptionSpec(
            "soft_tangential_damping",
            "float",
            None,
            "tangential damper of the soft ground per corner, N s/m (None: the normal one)",
            low=0.0,
            nullable=True,
        ),
        OptionSpec(
            "gravity_direction",
            "any",
            None,
            "unit vector of gravity in world, None for (0, 0, -1): a non-zero 3-vector or None",
        ),
    )
    #: Walking the flat-foot laws (`analysis.walking.walk`), measured with `wang2012`,
    #: M1(1,1) = 2, 20 steps from 5 starts (the gait's, q2 ± 1e-3, θ̇ + 0.01, q̇2 + 0.01):
    #: dt = 1 ms walks 3 of them (the gait's own start diverges at the 19th impact: the new
    #: stance sole still turns at 3 rad/s after the impulse tick, and the ground yaw moment
    #: the law then asks, 100-380 N m against ~26 N m of friction, makes it slip);
    #: dt = 0.5 ms walks all 5. (Measured on the gait designed without the phase-slope
    #: bound. With the shipped gait and `WALKING_M1`, 1 ms walked all 5 and the paper's
    #: perturbation too, before the actuator limits.) With the 150 N m limits (issue 14's
    #: re-measurement): at 1 ms the new stance sole rocks 10-140 µm over the ticks after a
    #: landing, the law asks 0.4-9 kN m there (at 0.5 ms mostly 155-190 N m), and clipped
    #: to 150 N m the foot rotates: §6.2 falls after 10 steps, the gait's start after 8,
    #: 4 of 8 starts walk 20, Monte Carlo 9/12 (0.5 ms: 20, 20, 8/8, 11/12). 1 ms walks
    #: with ``velocity="projected"``; 0.5 ms stays the default.
    walk_defaults: ClassVar[dict[str, Any]] = {"dt": 5e-4, "sink": 0.0}

    def __init__(self, robot: RobotParams, settings: PlantSettings, **options: Any) -> None:
        super().__init__(robot, settings, **options)
        o = self.options
        if settings.restitution != 0.0:
            raise InvalidParameter(
                "restitution",
                settings.restitution,
                "the pinocchio backend models inelastic contact only (0)",
            )
        solver = o["contact_solver"]
        m_edges = o["friction_edges"]  # values checked against `option_specs` by the base
        self._fm = FloatingModel(robot)
        self._model = self._fm.model
        gdir = o["gravity_direction"]
        if gdir is None:
            gdir = np.array([0.0, 0.0, -1.0])
        else:
            gdir = np.asarray(gdir, float).reshape(-1)
            if gdir.shape != (3,) or not np.all(np.isfinite(gdir)) or np.linalg.norm(gdir) == 0:
                raise InvalidParameter(
                    "gravity_direction", o["gravity_direction"], "must be a non-zero 3-vector"
                )
            gdir = gdir / np.linalg.norm(gdir)
        self._model.gravity.linear = settings.gravity * gdir
        self._data = self._model.createData()
        self._corners = SoleCorners(self._fm)
        self._pin_index = self._fm.pin_index
        self._D = friction_directions(int(m_edges))
        self._mu = float(settings.friction)
        self._soft: SoftGround | None = None
        if settings.ground.kind == "soft":
            self._soft = SoftGround(
                SoftParams.from_ground(
                    settings.ground,
                    o["soft_tangential_stiffness"],
                    o["soft_tangential_damping"],
                    o["soft_integration"],
                ),
                N_CORNERS,
            )
        self._cone: PinConeSolver | None = None
        if solver in CONE_SOLVERS:
            iters = o["cone_max_iterations"]
            if iters is None:
                iters = max(settings.solver_iterations, 1000)
            joints = [self._model.frames[f].parentJoint for f in self._corners.foot_frames]
            self._cone = PinConeSolver(
                self._model,
                solver,
                [j for j in joints for _ in range(N_PER_FOOT)],
                self._mu,
                float(o["cone_tolerance"]),
                int(iters),
            )
        self._tau = np.zeros(self._model.nv)
        self._tau_idx = 6 + self._pin_index
        #: the lean step of the default configuration (rigid ground, Lemke), compiled when
        #: backends/step_kernel.pyx is built (`RIGID_STEP` says which)
        self._rigid = None
        if self._soft is None and self._cone is None:
            self._rigid = _RigidStep(
                self._model.nv,
                self._D,
                self._mu,
                float(o["contact_threshold"]),
                float(o["penetration_correction"]),
            )
            rs = self._rigid
            rs.local = np.ascontiguousarray(self._corners.local, float)
            rs.tau_idx = np.ascontiguousarray(self._tau_idx, dtype=np.intp)
            off = np.empty((2, 3))
            for i, (ff, sf) in enumerate(
                zip(self._corners.foot_frames, self._corners.sole_frames, strict=True)
            ):
                F, S = self._model.frames[ff], self._model.frames[sf]
                assert F.parentJoint == S.parentJoint  # the sole centre is fixed on the foot
                off[i] = (F.placement.inverse() * S.placement).translation
            rs.sole_offset = off
        self._body = None  # `body.BodyCheck`, made on first use
        self.last_solve: dict[str, Any] = {}
        self.reset(RobotState.standing(robot))

    # ------------------------------------------------------------------ state
    def reset(self, state: RobotState) -> None:
        self._q, self._v = self._fm.to_pinocchio(state)
        self._steps = 0
        self._state_cache: RobotState | None = state
        m = self.options["friction_edges"]
        self._basis = np.zeros((N_CORNERS, m + 2), bool)  # Lemke warm start per corner
        self._prev_impulse = np.zeros((N_CORNERS, 3))  # cone-solver warm start per corner
        self._had_contact = np.zeros(N_CORNERS, bool)
        if self._soft is not None:
            self._soft.clear()
        self._report: tuple | None = None
        self._contacts_cache: FootContacts | None = None
        self._terms_fresh = False

    def state(self) -> RobotState:
        if self._state_cache is None:
            self._state_cache = _state_of(self._q, self._v, self._pin_index)
        return self._state_cache

    @property
    def time(self) -> float:
        return self._steps * self.settings.dt

    # ------------------------------------------------------------------ stepping
    def _terms(self) -> None:
        """Pinocchio's terms (``computeAllTerms``: M, nle, joint placements, Jacobians) and
        the frame placements of the current (q, v) in ``_data``, computed once per state:
        the step needs them, and `body_contacts` reads the joint placements of the same
        pass before it (no kinematics pass of its own)."""
        if not self._terms_fresh:
            pin.computeAllTerms(self._model, self._data, self._q, self._v)
            pin.updateFramePlacements(self._model, self._data)
            self._terms_fresh = True

    def _step(self, torques: np.ndarray) -> None:
        if self._rigid is not None:
            self._step_rigid(torques)
            return
        self._step_general(torques)

    def _step_general(self, tau_j: np.ndarray) -> None:
        """The step of the soft ground and the cone solvers (explicit M⁻¹)."""
        dt = self.settings.dt
        m, d = self._model, self._data
        q, v = self._q, self._v
        tau = self._tau
        tau[6 + self._pin_index] = tau_j
        self._terms()
        pin.cholesky.decompose(m, d)
        Minv = pin.cholesky.computeMinv(m, d)
        ext = self._pushed(m, d)
        v_free = v + dt * (Minv @ (tau - d.nle if ext is None else tau - d.nle + ext))
        P, J, centres = self._corners.evaluate(d)
        z = P[:, 2]
        vn_free = J[:, 2, :] @ v_free
        forces = np.zeros((N_CORNERS, 3))
        soft = self._soft
        if soft is not None and soft.p.integration == "explicit":
            f = soft.explicit_forces(z, P[:, :2], J @ v, self._mu)
            loaded = f[:, 2] > 0
            if loaded.any():
                v_new = v_free + dt * (Minv @ (J[loaded].reshape(-1, m.nv).T @ f[loaded].ravel()))
            else:
                v_new = v_free
            forces = f
            self.last_solve = {"contacts": int(loaded.sum())}
        else:
            active = z + dt * np.minimum(vn_free, 0.0) <= self.options["contact_threshold"]
            if active.any():
                idx = np.flatnonzero(active)
                imp, sliding, Ja, MinvJT, G = self._solve_contacts(idx, P, J, Minv, v_free, dt)
                v_new = v_free + MinvJT @ imp.ravel()
                forces[idx] = imp / dt
                if soft is not None:
                    pxy_next = P[idx, :2] + dt * (Ja.reshape(len(idx), 3, -1)[:, :2, :] @ v_new)
                    soft.after_step(idx, imp, sliding, pxy_next, dt)
                else:
                    v_pos = self._projection(idx, imp, z[idx], Ja, MinvJT, G, v_new, dt)
                    if v_pos is not None:
                        self._q = pin.integrate(m, q, v_pos * dt)
                        self._finish(v_new, P, forces, centres)
                        return
            else:
                v_new = v_free
                self._basis[:] = False
                self._prev_impulse[:] = 0.0
                self._had_contact[:] = False
                if soft is not None:
                    soft.clear()
                self.last_solve = {"contacts": 0}
        self._q = pin.integrate(m, q, v_new * dt)
        self._finish(v_new, P, forces, centres)

    def _step_rigid(self, torques) -> None:
        """The rigid-ground Lemke step (the default): `contact.RigidStepNumpy` or its
        compiled twin does everything around Pinocchio's dynamics and Lemke (whose pivoting
        runs only when the previous step's basis does not solve this step's LCP)."""
        tau_j = torques  # checked and limited by `Plant.step`
        m, d, rs = self._model, self._data, self._rigid
        q, v = self._q, self._v
        dt = self.settings.dt
        self._terms()
        fr, fl = self._corners.foot_frames
        Mr, Ml = d.oMf[fr], d.oMf[fl]
        ext = self._pushed(m, d)
        k = rs.prepare(
            d.M,
            d.nle if ext is None else d.nle - ext,
            tau_j,
            v,
            dt,
            pin.getFrameJacobian(m, d, fr, pin.LOCAL_WORLD_ALIGNED),
            pin.getFrameJacobian(m, d, fl, pin.LOCAL_WORLD_ALIGNED),
            Mr.rotation,
            Mr.translation,
            Ml.rotation,
            Ml.translation,
        )
        if k == -1:
            check_torques(tau_j)  # raises: not finite
        if k == -2:  # M not positive definite (the state is going non-finite): the general
            self._step_general(tau_j)  # step carries on as before, the loop sees divergence
            return
        if k == 0:
            forces = np.zeros((N_CORNERS, 3))
            v_new = v_pos = rs.v_free
            self._basis[:] = False
            self._prev_impulse[:] = 0.0
            self._had_contact[:] = False
            self.last_solve = {"contacts": 0}
        else:
            o = self.options
            warm_start, tol = o["warm_start"], o["lcp_tolerance"]
            got = rs.solve(self._basis, self._had_contact, warm_start, tol)
            if got is None:  # the warm basis does not solve it: Lemke pivots
                guess = rs.guess(self._basis, self._had_contact) if warm_start else None
                res = lemke(rs.A, rs.c, basis_guess=guess, tol=tol, max_pivots=o["lcp_max_pivots"])
                forces, v_new, v_pos = rs.finish(res.z)
                rs.store(self._basis, self._had_contact, res.basis)
                pivots, warm = res.pivots, res.warm
            else:
                (forces, v_new, v_pos, warm), pivots = got, 0
            self.last_solve = {"contacts": k, "pivots": pivots, "warm": warm}
        self._q = pin.integrate(m, q, v_pos * dt)
        self._finish(v_new, rs.P, forces, rs.centres)

    def _pushed(self, m, d) -> np.ndarray | None:
        """The generalized force of this step's pushes (`Plant.push`), or None: it enters the
        dynamics as a force on the right of M v̇ + nle = τ, so both steps take it as nle − Jᵀw
        (``data`` holds this configuration's placements and Jacobians)."""
        if not self._pushes:
            return None
        w = self.active_wrenches()
        return generalized_push(m, d, w) if w else None

    def _finish(self, v_new, P, forces, centres) -> None:
        self._v = v_new
        self._terms_fresh = False
        self._steps += 1
        self._state_cache = None
        self._contacts_cache = None
        self._report = _read_only(P, forces, centres)

    def _projection(self, idx, imp, z, Ja, MinvJT, G, v_new, dt):
        """Velocity for the position update that puts the loaded or penetrating corners on
        the plane at the end of the step (None when they are there to 1e-10 m).

        The contact velocities stay those of the LCP: the correction is a mass-weighted
        displacement M⁻¹ J_nᵀ y (least squares on the corners' normal Delassus block) applied
        to the positions only, a fraction ``penetration_correction`` of the height error per
        step. It adds no kinetic energy, and it lands a corner that the LCP stopped at first
        touch (still up to v dt above the plane) instead of letting it fall the rest.
        """
        beta = self.options["penetration_correction"]
        if beta == 0.0:
            return None
        z_end = z + dt * (Ja[2::3] @ v_new)
        fix = (imp[:, 2] > 0.0) | (z_end < 0.0)
        if not fix.any() or np.max(np.abs(z_end[fix])) <= 1e-10:
            return None
        rows = 3 * np.flatnonzero(fix) + 2
        Gnn = G[rows[:, None], rows]
        y = np.linalg.lstsq(Gnn, -beta * z_end[fix] / dt, rcond=1e-12)[0]
        return v_new + MinvJT[:, rows] @ y

    def _solve_contacts(self, idx, P, J, Minv, v_free, dt):
        """Impulses (k × 3) of the active corners ``idx``, sliding flags, their stacked
        Jacobian, M⁻¹ Jᵀ and the Delassus matrix."""
        k = len(idx)
        nv = self._model.nv
        Ja = J[idx].reshape(3 * k, nv)
        MinvJT = Minv @ Ja.T
        G = Ja @ MinvJT
        G = 0.5 * (G + G.T)
        g = Ja @ v_free
        z = P[idx, 2]
        soft = self._soft
        if soft is None:
            R = np.zeros(3 * k)
            # a corner above the plane that stays above in this step may approach it but not
            # cross (gap term z/dt); one that would cross meets the plane now and stops
            # (v_n⁺ ≥ 0, the impact happens on this tick); one below stops too and is lifted
            # by the position projection, never by an outward velocity
            closing = (z > 0.0) & (z + dt * g[2::3] >= 0.0)
            g[2::3] += np.where(closing, z / dt, 0.0)
        else:
            soft.touch(idx, P[idx, :2])
            Rk, bk = soft.compliance(idx, z, P[idx, :2], dt)
            R = Rk.ravel()
            g += bk.ravel()
        prob = ContactProblem(G, g, np.full(k, self._mu), R)
        warm = self.options["warm_start"]
        if self._cone is None:
            guess = self._basis[idx] if warm and self._had_contact[idx].any() else None
            sol = solve_pyramid(
                prob,
                self._D,
                basis_guess=guess,
                tol=self.options["lcp_tolerance"],
                max_pivots=self.options["lcp_max_pivots"],
            )
            self._basis[:] = False
            self._basis[idx] = sol.basis
            self.last_solve = {"contacts": k, "pivots": sol.pivots, "warm": sol.warm}
        else:
            guess = self._prev_impulse[idx] if warm and self._had_contact[idx].any() else None
            sol = self._cone.solve(prob, idx, guess)
            self._prev_impulse[:] = 0.0
            self._prev_impulse[idx] = sol.impulses
            self.last_solve = {
                "contacts": k,
                "iterations": sol.iterations,
                "converged": sol.converged,
            }
        self._had_contact[:] = False
        self._had_contact[idx] = True
        return sol.impulses, sol.sliding, Ja, MinvJT, G

    # ------------------------------------------------------------------ contacts
    def foot_contacts(self) -> FootContacts:
        if self._contacts_cache is not None:
            return self._contacts_cache
        out: FootContacts = {}
        if self._report is None:
            self._fm.update(self.state())
            for side in SIDES:
                o = self._fm.data.oMf[self._fm.sole_frame[side]].translation.copy()
                out[side] = FootContact(side, False, np.zeros(6), o, ())
        else:  # read-only, like the report's arrays (`_finish`): the loaded corners' rows
            P, forces, centres = self._report
            W, _, right, left = _foot_report(P, forces, centres)
            trusted = FootContact.trusted
            for i, (side, (pos, f)) in enumerate(((SIDES[0], right), (SIDES[1], left))):
                k = len(pos)
                out[side] = trusted(side, k > 0, W[i], centres[i], pos, _NORMALS[:k], f)
        self._contacts_cache = out
        return out

    def foot_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World (position, rotation) of each foot link frame at the current state."""
        fm = self._fm
        fm.update(self.state())
        out = {}
        for side in SIDES:
            M = fm.data.oMf[fm.foot_frame[side]]
            out[side] = (M.translation.copy(), M.rotation.copy())
        return out

    def body_contacts(self) -> frozenset[str]:
        """Torso box corners, thighs and shins (segments between joint centres, radius of
        their visual cylinders) touching the ground plane."""
        if self._body is None:
            from .body import BodyCheck

            self._body = BodyCheck(self._fm)
        return self._body(self.state(), self._placements)

    def _placements(self):
        """The joint placements (``oMi``) of the current state: the step's `_terms`."""
        self._terms()
        return self._data.oMi

    # ------------------------------------------------------------------ snapshot
    def _snapshot(self) -> Any:
        soft = self._soft.get_state() if self._soft is not None else None
        return {
            "q": self._q.copy(),
            "v": self._v.copy(),
            "steps": self._steps,
            "basis": self._basis.copy(),
            "prev_impulse": self._prev_impulse.copy(),
            "had_contact": self._had_contact.copy(),
            "soft": soft,
            "report": None if self._report is None else tuple(a.copy() for a in self._report),
            "state": self._state_cache,
        }

    def _restore(self, payload: Any) -> None:
        s = payload
        self._q = s["q"].copy()
        self._v = s["v"].copy()
        self._steps = s["steps"]
        self._basis = s["basis"].copy()
        self._prev_impulse = s["prev_impulse"].copy()
        self._had_contact = s["had_contact"].copy()
        if self._soft is not None:
            self._soft.set_state(s["soft"])
        self._report = None if s["report"] is None else _read_only(*(a.copy() for a in s["report"]))
        self._state_cache = s["state"]
        self._contacts_cache = None
        self._terms_fresh = False

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self) -> np.ndarray:
        return self._fm.mass_matrix(self.state())

    def bias_forces(self) -> np.ndarray:
        return self._fm.bias_forces(self.state())

    def close(self) -> None:
        """Nothing to release (the base class marks the plant closed)."""


def _read_only(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """``arrays``, made read-only (the step's report: corners, forces, centres, which the
    foot contacts hand out by rows)."""
    for a in arrays:
        a.setflags(write=False)
    return arrays


def state_arrays_numpy(q: np.ndarray, v: np.ndarray, pin_index: np.ndarray) -> tuple:
    """The six arrays of the `RobotState` of Pinocchio's (q, v), new and float64: base
    position, unit quaternion, base linear and angular velocity (world), joint angles and
    rates (canonical order); `FloatingModel.from_pinocchio`'s operations, so its numbers."""
    quat = q[3:7] / np.linalg.norm(q[3:7])
    R = pin.Quaternion(quat[3], quat[0], quat[1], quat[2]).toRotationMatrix()
    return q[:3].copy(), quat, R @ v[:3], R @ v[3:6], q[7:][pin_index], v[6:][pin_index]


def _state_of(q: np.ndarray, v: np.ndarray, pin_index: np.ndarray) -> RobotState:
    """The plant's own state without `RobotState`'s validation (`RobotState.trusted`): it is
    finite-shaped by construction and its quaternion is normalised here (the validation
    stays at every public entry)."""
    return RobotState.trusted(*_state_arrays(q, v, pin_index))


_state_arrays = state_arrays_numpy if _state_arrays_compiled is None else _state_arrays_compiled


@hookimpl
def stridelab_register_backends(register) -> None:
    register("pinocchio", PinocchioPlant)
