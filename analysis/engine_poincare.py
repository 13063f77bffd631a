"""The restricted Poincaré map of §5 measured on a physics engine (issue 15).

`EnginePoincareMap` P_e: x_k -> x_{k+1} runs the `wang2012` law on a registered backend
instead of the ideal model. From x = [q2, q̇2, θ̇] on Z ∩ S_θ the full state is rebuilt as
the ideal map builds it (`RestrictedPoincareMap.state_on_section`, eq. 32–35), placed on the
engine with the stance sole flat on the ground (sunk by the engine's walk-default sink, as
`analysis.walking.initial_state` does), and `core.simulation.simulate` runs the closed loop
through the engine's impact to the next crossing of θ = θ*, read from the recorded
trajectory by `analysis.walking.poincare_crossings` (paper coordinates; left stance through
the mirror symmetry, so every step's x compares with x*).

Only the public `Plant` interface is used (`make_plant`, `reset`, `step`, `state`,
`foot_contacts`, `walk_defaults` through `walk_settings`), so any registered backend works,
including a plugin.

On top of the map: the engine's fixed point (Broyden from the ideal x*), P_e's noise
(repeats at tiny offsets), A_z by central differences with the step chosen from that noise
and checked at a second step, A_z fitted by least squares to the section errors of a long
perturbed walk, and the basin along a direction (bisection on the scale of the largest
start that still walks ``steps`` steps).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ..core.errors import InvalidInput, SimulationFailed
from ..core.plant import PlantSettings
from ..core.registry import make_controller, make_ground, make_plant
from ..core.robot import RobotParams
from ..core.simulation import LoopSettings, simulate
from ..core.stance import StanceCoordinates
from ..core.state import RobotState
from .poincare import PoincareResult, RestrictedPoincareMap
from .walking import poincare_crossings, walk_settings

#: the perturbation direction of §6.2 in x = [q2, q̇2, θ̇] (0.01 rad, 0.01 rad/s, 0.01 rad/s)
PAPER_DIRECTION = np.array([0.01, 0.01, 0.01])


class EngineRunFailed(SimulationFailed):
    """The engine run did not reach the section it was asked for: it fell, diverged or
    stopped first. ``run`` is the `SectionRun` (where and why)."""

    def __init__(self, message: str, run: SectionRun) -> None:
        super().__init__(message)
        self.run = run


@dataclass(frozen=True)
class SectionRun:
    """One engine run from a section state: the section states reached after it (``xs``,
    one row per later step, paper coordinates), how the run ended and where."""

    x0: np.ndarray
    xs: np.ndarray
    reason: str
    detail: str
    fell: bool
    sim_time: float
    wall_time: float
    steps_completed: int
    times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: the heading q0 (eq. 39, world, rad, continuous) at the start and at each section: the
    #: extended map's fourth coordinate (§7.1), from the feet's directions on the engine
    q0: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def sections(self) -> int:
        return int(len(self.xs))

    def where(self) -> str:
        """Where the run ended, for a report."""
        return (
            f"{self.reason} at t = {self.sim_time:.4f} s after {self.steps_completed} "
            f"touchdown(s), {self.sections} section(s) reached: {self.detail}"
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "x0": self.x0.tolist(),
            "xs": self.xs.tolist(),
            "reason": self.reason,
            "detail": self.detail,
            "fell": self.fell,
            "sim_time": self.sim_time,
            "wall_time": self.wall_time,
            "steps_completed": self.steps_completed,
            "times": self.times.tolist(),
            "q0": self.q0.tolist(),
        }


def _as_x(x) -> np.ndarray:
    a = np.asarray(x, float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InvalidInput(f"a section state is x = [q2, dq2, dtheta] (3 finite numbers), got {x}")
    return a


class EnginePoincareMap:
    """P_e: x_k -> x_{k+1} for `wang2012` with ``m1`` on ``backend``.

    ``m1``: as `controllers.wang2012.parse_m1` ("default" is `WALKING_M1`, None is M1 = 0).
    ``dt``, ``sink``, ``options``: the engine's `walk_settings` unless given; on a soft
    ``ground`` the sink defaults to the ground's static sink m g / (4 k), as in
    `analysis.walking.walk`. ``gains``: a `Wang2012Gains` (default: the walking gains).
    One plant is built and reused (`Plant.reset` starts each run); `close` releases it.
    """

    def __init__(
        self,
        backend: str,
        m1="default",
        gait=None,
        robot: RobotParams | None = None,
        dt: float | None = None,
        sink: float | None = None,
        options: dict[str, Any] | None = None,
        ground="rigid",
        gains=None,
        loop: LoopSettings | None = None,
    ) -> None:
        from ..controllers.reference_gait import ReferenceGait
        from ..controllers.wang2012 import parse_m1

        self.backend = backend
        self.robot = robot or RobotParams()
        self.gait = gait or ReferenceGait.load()
        self.m1 = parse_m1(m1)
        self.gains = gains
        self.ground = make_ground(ground) if isinstance(ground, str) else ground
        if self.ground.kind == "soft" and sink is None:
            sink = self.robot.total_mass * PlantSettings().gravity / (4.0 * self.ground.stiffness)
        self.dt, self.sink, self.options = walk_settings(backend, dt, sink, options)
        self.loop = loop or LoopSettings()
        self.ideal = RestrictedPoincareMap(self.gait, m1=self.m1, robot=self.robot, gains=gains)
        self.chain = self.ideal.chain
        self.theta_star = self.ideal.theta_star
        self.x_star = self.ideal.x_star.copy()
        self._plant = None
        #: engine runs made so far and their wall time (s)
        self.evaluations = 0
        self.wall_time = 0.0

    # ------------------------------------------------------------------ plant
    @property
    def plant(self):
        if self._plant is None:
            settings = PlantSettings(dt=self.dt, ground=self.ground)
            self._plant = make_plant(self.backend, self.robot, settings, **self.options)
        return self._plant

    def close(self) -> None:
        if self._plant is not None:
            self._plant.close()
            self._plant = None

    def __enter__(self) -> EnginePoincareMap:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def settings(self) -> dict[str, Any]:
        """What the map runs with (for a record)."""
        return {
            "backend": self.backend,
            "m1": self.m1.tolist(),
            "dt": self.dt,
            "sink": self.sink,
            "options": self.options,
            "ground": self.ground.kind,
            "theta_star": self.theta_star,
            "x_star": self.x_star.tolist(),
        }

    # ------------------------------------------------------------------ the map
    def initial_state(self, x, lead: float = 0.0) -> RobotState:
        """The floating state at the section for x: the ideal map's state on Z ∩ S_θ in
        right stance, stance sole flat at the origin, lowered by the walk-default sink.
        ``lead`` (s, below one tick): the state the ideal model reaches that long after
        the section (one RK4 step of the law with the sole fixed, which the engine's
        single support follows to its integration error), so that the engine's tick grid
        meets the next touchdown at another phase (see `run`'s ``phase``)."""
        q, dq = self.ideal.state_on_section(_as_x(x))
        if lead > 0:
            q, dq = self._ideal_flow(q, dq, lead)
        c = StanceCoordinates("right", q, dq, pin.SE3.Identity(), np.zeros(6))
        s = self.chain.to_state(c)
        return s.replace(base_pos=s.base_pos - np.array([0.0, 0.0, self.sink]))

    def _ideal_flow(self, q, dq, tau: float) -> tuple[np.ndarray, np.ndarray]:
        """One RK4 step of length ``tau`` of the ideal single-support closed loop
        (q̈ = −A⁻¹B of the law, `Wang2012Controller.accelerations`)."""
        acc = self.ideal.ctrl.accelerations

        def f(y):
            return np.concatenate([y[14:], acc(y[:14], y[14:])[0]])

        y = np.concatenate([q, dq])
        k1 = f(y)
        k2 = f(y + 0.5 * tau * k1)
        k3 = f(y + 0.5 * tau * k2)
        k4 = f(y + tau * k3)
        y = y + tau / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return y[:14], y[14:]

    def run(self, x, steps: int = 1, phase: float = 0.0) -> SectionRun:
        """Run the engine from x until the section of the ``steps``-th step after it (or a
        fall); the returned ``xs`` has one row per section reached. ``phase`` in [0, 1):
        the run starts ``phase`` · dt after the section on the ideal flow (`initial_state`),
        which moves the engine's tick grid against the touchdown by that fraction of a
        tick."""
        x = _as_x(x)
        if steps < 1:
            raise InvalidInput(f"steps must be >= 1, got {steps}")
        if not 0.0 <= phase < 1.0:
            raise InvalidInput(f"phase must be in [0, 1), got {phase}")
        s0 = self.initial_state(x, phase * self.dt)
        ctrl = make_controller(
            "wang2012", self.robot, reference=self.gait, m1=self.m1.tolist(), gains=self.gains
        )
        T = self.gait.duration
        # the section of step k comes about k step durations after the start; a run that
        # has not reached it by then (a slower step) is continued from scratch with more
        # time (the engines are deterministic after reset)
        duration = steps * T + 0.15
        t0 = time.perf_counter()
        for _attempt in range(4):
            sim = simulate(
                self.plant, ctrl, s0, "right", duration, max_steps=steps + 1, settings=self.loop
            )
            tr = sim.trajectory
            cross = [
                c for c in poincare_crossings(tr, self.chain, self.theta_star) if c["step"] >= 1
            ][:steps]
            if len(cross) >= steps or sim.reason != "duration":
                break
            duration *= 1.5
        wall = time.perf_counter() - t0
        self.evaluations += 1
        self.wall_time += wall
        xs = np.array([c["x"] for c in cross]).reshape(-1, 3)
        from ..core.heading import heading, wrap

        q0 = [heading(self.chain.floating, s0)[2]]
        for c in cross:  # the tick at or just past the crossing
            i = min(int(np.searchsorted(tr.time, c["time"] - 1e-12)), len(tr) - 1)
            a = heading(self.chain.floating, tr.state(i))[2]
            q0.append(q0[-1] + float(wrap(a - q0[-1])))
        return SectionRun(
            x,
            xs,
            sim.reason,
            sim.detail,
            sim.fell,
            sim.sim_time,
            wall,
            sim.steps_completed,
            np.array([c["time"] for c in cross]),
            np.array(q0),
        )

    def steps(self, x, n: int, phase: float = 0.0) -> np.ndarray:
        """The n-step map: the section states x_1..x_n (n × 3); raises `EngineRunFailed`
        (with the run: where and why) if the engine falls before the n-th section."""
        r = self.run(x, n, phase)
        if r.sections < n:
            raise EngineRunFailed(
                f"{self.backend}: from x = {r.x0.tolist()} the run reached "
                f"{r.sections} of {n} sections: {r.where()}",
                r,
            )
        return r.xs

    def __call__(self, x, phases: int = 1) -> np.ndarray:
        """One step of P_e; with ``phases`` = K > 1 the mean over K runs started at tick
        phases 0, 1/K, ..(K−1)/K (`run`), which averages out the touchdown's tick (see
        `phase_noise`)."""
        if phases < 1:
            raise InvalidInput(f"phases must be >= 1, got {phases}")
        if phases == 1:
            return self.steps(x, 1)[0]
        return np.mean([self.steps(x, 1, j / phases)[0] for j in range(phases)], axis=0)

    # ------------------------------------------------------------------ noise, A_z
    def phase_noise(self, x=None, phases: int = 8) -> dict[str, Any]:
        """P_e's noise at x (default x*): P_e from the same x started at ``phases`` tick
        phases j/phases (`run`). An engine steps at a fixed dt, so the touchdown lands on
        a tick up to one dt after the sole reaches the ground, and how far depends on x:
        P_e is piecewise smooth with a jump each time the touchdown moves to the next tick
        (a sawtooth in x; on pinocchio at 0.5 ms its period in θ̇ is 1.5e-3 rad/s and its
        peak-to-peak 6e-3 rad/s in q̇2, measured). Shifting the start by a fraction of a
        tick walks through one period of it at fixed x. Returns the per-output standard
        deviation over the phases (``sigma``, the plain map's noise), the mean (the
        phase-averaged map at x, ``mean``) and, for each K dividing ``phases``, the spread
        of the K-phase means over the phases/K interleaved sets (``sigma_of_mean``: the
        noise left in the K-phase map `__call__(x, K)`)."""
        x = self.x_star if x is None else _as_x(x)
        if phases < 2:
            raise InvalidInput(f"phase noise needs >= 2 phases, got {phases}")
        ys = np.array([self.steps(x, 1, j / phases)[0] for j in range(phases)])
        sig_k = {}
        for K in range(1, phases):
            s = phases // K
            if phases % K == 0 and s >= 2:
                means = np.array([ys[j::s].mean(axis=0) for j in range(s)])
                sig_k[K] = means.std(axis=0, ddof=1).tolist()
        sigma = ys.std(axis=0, ddof=1)
        return {
            "x": x.tolist(),
            "phases": phases,
            "sigma": sigma.tolist(),
            "level": float(sigma.max()),
            "peak_to_peak": np.ptp(ys, axis=0).tolist(),
            "mean": ys.mean(axis=0).tolist(),
            "outputs": ys.tolist(),
            "sigma_of_mean": sig_k,
        }

    def noise(
        self, x=None, radius: float = 1e-4, points: int = 5, seed: int = 0, phases: int = 1
    ) -> dict[str, Any]:
        """P_e's noise at x (default x*) at the scale ``radius``: P_e (``phases``-averaged)
        at ``points`` offsets t d, t evenly in [−radius, radius] along a random unit
        direction d (seeded), less the least-squares quadratic in t. ``sigma`` (3) is the
        RMS left per output (points − 3 degrees of freedom), ``level`` its max. Offsets
        within one touchdown tick (1e-9 to 1e-5 about x* on pinocchio and pybullet) see
        the smooth piece only; over ±5e-3 the sawtooth of `phase_noise` shows (RMS 2e-3
        in q̇2 on pinocchio, measured)."""
        x = self.x_star if x is None else _as_x(x)
        if points < 5 or points % 2 == 0:
            raise InvalidInput(f"noise needs an odd number of points >= 5, got {points}")
        rng = np.random.default_rng(seed)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        ts = np.linspace(-radius, radius, points)
        ys = np.array([self(x + t * d, phases) for t in ts])
        V = np.vander(ts / radius, 3)
        c, *_ = np.linalg.lstsq(V, ys, rcond=None)
        res = ys - V @ c
        sigma = np.sqrt((res**2).sum(axis=0) / (points - 3))
        return {
            "x": x.tolist(),
            "radius": radius,
            "points": points,
            "direction": d.tolist(),
            "phases": phases,
            "sigma": sigma.tolist(),
            "level": float(sigma.max()),
            "max_residual": float(np.abs(res).max()),
            "slope": (c[1] / radius).tolist(),
            "offsets": ts.tolist(),
            "outputs": ys.tolist(),
            "p_x": ys[points // 2].tolist(),
        }

    @staticmethod
    def step_from_noise(
        level: float, accuracy: float = 0.02, floor: float = 1e-5, ceiling: float = 1e-2
    ) -> float:
        """Central-difference step for a map with noise ``level``: noise adds about
        level / h to each entry of A_z, so h = level / accuracy keeps that below
        ``accuracy``; at least ``floor`` (below it the section interpolation's round-off
        and the engines' solver tolerances show: measured 1e-9 steps agree with 1e-7 to
        1e-3 relative only), at most ``ceiling`` = 0.01, the paper's perturbation: beyond
        it P_e is not linear (PyBullet: a quadratic fit over ±0.01 leaves 1.5e-3, and the
        ideal map's A_z moves by 0.02-0.1 between steps of 0.01 and 0.02)."""
        if not np.isfinite(level) or level < 0:
            raise InvalidInput(f"noise level must be finite and >= 0, got {level}")
        return float(min(max(level / accuracy, floor), ceiling))

    def linearize(self, x=None, delta=1e-2, phases: int = 1, p_x=None) -> PoincareResult:
        """A_z at x (default x*) by central differences, as a `PoincareResult` (``x_star``
        is x, ``residual`` is P_e(x) − x; ``p_x``: P_e(x) if known)."""
        x = self.x_star if x is None else _as_x(x)
        d = np.broadcast_to(np.asarray(delta, float), (3,))
        A = np.zeros((3, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = d[k]
            A[:, k] = (self(x + e, phases) - self(x - e, phases)) / (2 * d[k])
        p = self(x, phases) if p_x is None else _as_x(p_x)
        return PoincareResult(self.m1.copy(), x.copy(), A, np.linalg.eigvals(A), p - x)

    def fixed_point(
        self, x0=None, J0=None, tol: float = 1e-6, max_iter: int = 8, p0=None, phases: int = 1
    ) -> dict[str, Any]:
        """Broyden on F(x) = P_e(x) − x (the ``phases``-averaged map) from x0 (default the
        ideal x*) with the initial Jacobian J0 of F (default A_z(ideal) − I, the model's).
        Stops when |F| <= ``tol`` (max entry; set it at P_e's noise: below it the iterates
        only follow the noise) or after ``max_iter`` updates. ``p0``: the map at x0 if
        known. Returns x (the iterate of least |F|), |F|, its shift from x*, the iterates."""
        x = self.x_star.copy() if x0 is None else _as_x(x0)
        if J0 is None:
            J0 = self.ideal.linearize().A - np.eye(3)
        J = np.array(J0, float)
        F = (self(x, phases) if p0 is None else _as_x(p0)) - x
        hist = [{"x": x.tolist(), "residual": float(np.abs(F).max()), "F": F.tolist()}]
        best = (float(np.abs(F).max()), x.copy())
        n = 0
        while np.abs(F).max() > tol and n < max_iter:
            dx = -np.linalg.solve(J, F)
            x1 = x + dx
            F1 = self(x1, phases) - x1
            n += 1
            dF = F1 - F
            J = J + np.outer(dF - J @ dx, dx) / float(dx @ dx)  # Broyden's good update
            x, F = x1, F1
            hist.append({"x": x.tolist(), "residual": float(np.abs(F).max()), "F": F.tolist()})
            if float(np.abs(F).max()) < best[0]:
                best = (float(np.abs(F).max()), x.copy())
        xb = best[1]
        return {
            "x": xb.tolist(),
            "residual": best[0],
            "converged": bool(best[0] <= tol),
            "tol": tol,
            "phases": phases,
            "updates": n,
            "shift": (xb - self.x_star).tolist(),
            "iterates": hist,
        }

    def analyse(
        self,
        phases: int = 2,
        noise_phases: int = 8,
        accuracy: float = 0.02,
        fixed_point_iter: int = 3,
    ) -> dict[str, Any]:
        """The engine's map beside the ideal one, at P_e's measured noise:

        1. `phase_noise` at x* (``noise_phases`` runs): the plain map's noise and that of
           the ``phases``-averaged map used below (``sigma_of_mean``; 2 phases halve the
           plain map's, 4 take it to 0.35-0.4 of it, measured on pinocchio and pybullet);
        2. the fixed point: Broyden on the averaged map from x* (J0 from the ideal A_z),
           stopped at 2x its noise;
        3. A_z there by central differences of the averaged map at the step h chosen from
           its noise (`step_from_noise`) and at h/2: the two must agree to within what
           the noise allows, about noise/h (``A_step_difference`` and
           ``A_noise_bound``);
        4. the ideal map's A_z at x*."""
        t_all = time.perf_counter()
        ideal = self.ideal.linearize()
        nz = self.phase_noise(self.x_star, noise_phases)
        sk = nz["sigma_of_mean"].get(phases)
        level = float(max(sk)) if sk is not None else nz["level"] / np.sqrt(phases)
        h = self.step_from_noise(level, accuracy)
        p0 = (
            np.mean(np.array(nz["outputs"])[:: noise_phases // phases], axis=0)
            if noise_phases % phases == 0
            else None
        )
        fp = self.fixed_point(
            self.x_star,
            ideal.A - np.eye(3),
            tol=max(2.0 * level, 1e-7),
            max_iter=fixed_point_iter,
            p0=p0,
            phases=phases,
        )
        xe = np.array(fp["x"])
        p_xe = np.array(fp["x"]) + _residual_at(fp, xe)
        # a step whose run falls is recorded and halved (pybullet diverged after the
        # impact from x_e − 0.01 in q2 at the default M1, measured)
        failed = []
        while True:
            t0 = time.perf_counter()
            try:
                r1 = self.linearize(xe, h, phases, p_x=p_xe)
                wall_az = time.perf_counter() - t0
                r2 = self.linearize(xe, h / 2, phases, p_x=p_xe)
                break
            except EngineRunFailed as e:
                failed.append({"step": h, "x": e.run.x0.tolist(), "where": e.run.where()})
                h /= 2
                if h < 1e-4:
                    raise
        diff = float(np.abs(r1.A - r2.A).max())
        # one Newton step with the measured A_z: where the fixed point is when the Broyden
        # residual is already at the noise (the shift is then below what one map
        # evaluation resolves, but A_z averages 6 of them)
        # its standard deviation from the noise of P_e(x_e) alone: (I − A)⁻¹ diag(σ_K²) (I − A)⁻ᵀ
        sig = np.asarray(sk if sk is not None else np.full(3, level), float)
        try:
            Minv = np.linalg.inv(np.eye(3) - r1.A)
            x_newton = xe + Minv @ r1.residual
            shift_std = np.sqrt(np.diag(Minv @ np.diag(sig**2) @ Minv.T))
        except np.linalg.LinAlgError:
            x_newton = shift_std = np.full(3, np.nan)
        return {
            **self.settings(),
            "phases": phases,
            "noise": nz,
            "noise_level": level,
            "step": h,
            "step2": h / 2,
            "failed_steps": failed,
            "fixed_point": fp,
            "newton_fixed_point": x_newton.tolist(),
            "newton_shift": (x_newton - self.x_star).tolist(),
            "newton_shift_std": shift_std.tolist(),
            "engine": _result_dict(r1),
            "engine_step2": _result_dict(r2),
            "A_step_difference": diff,
            # each entry of A(h) carries noise of std level √2 / (2h), A(h/2) twice that:
            # their difference has std √5 times A(h)'s
            "A_noise": level * np.sqrt(2) / (2 * h),
            "A_step_difference_expected": np.sqrt(5) * level * np.sqrt(2) / (2 * h),
            # the two steps agree as far as the noise measured at x* allows (3 std): if not,
            # P_e is noisier off x* than at it, or not linear over the step (DART at the
            # default M1: 0.35 against 0.04, measured)
            "A_consistent": bool(diff <= 3 * np.sqrt(5) * level * np.sqrt(2) / (2 * h)),
            "ideal": _result_dict(ideal),
            # the ideal map at the engine's step: the model is not linear over ±0.01 (its
            # halving defect is 24 % at the paper's perturbation, 2 % at a fifth of it)
            "ideal_same_step": _result_dict(self.ideal.linearize(np.full(3, h))),
            "az_wall_time": wall_az,
            "wall_time": time.perf_counter() - t_all,
            "evaluations": self.evaluations,
        }

    # ------------------------------------------------------------------ least squares
    def fit_from_walk(
        self, x_fixed=None, perturbation=PAPER_DIRECTION, steps: int = 20, x_start=None
    ) -> dict[str, Any]:
        """A_z fitted by least squares to the section errors of a ``steps``-step walk from
        x_fixed + perturbation: δx_{k+1} = A δx_k, δx = x − x_fixed (default the ideal x*;
        pass the engine's fixed point). Also the affine fit x_{k+1} = A x_k + b, which
        needs no fixed point (its own is (I − A)⁻¹ b). Falls are reported, and the pairs
        before the fall are used."""
        xf = self.x_star if x_fixed is None else _as_x(x_fixed)
        x0 = xf + np.asarray(perturbation, float) if x_start is None else _as_x(x_start)
        r = self.run(x0, steps)
        X = np.vstack([x0, r.xs])
        out: dict[str, Any] = {
            "x_fixed": xf.tolist(),
            "x_start": x0.tolist(),
            "sections": r.sections,
            "run": r.to_dict(),
            "completed": r.sections >= steps,
        }
        if len(X) < 5:
            out["error"] = f"too few sections to fit ({len(X) - 1} pairs): {r.where()}"
            return out
        D0, D1 = X[:-1] - xf, X[1:] - xf
        At, res, rank, sv = np.linalg.lstsq(D0, D1, rcond=None)
        A = At.T
        Xa = np.hstack([X[:-1], np.ones((len(X) - 1, 1))])
        Ct, *_ = np.linalg.lstsq(Xa, X[1:], rcond=None)
        Aa, b = Ct[:3].T, Ct[3]
        try:
            xa = np.linalg.solve(np.eye(3) - Aa, b)
        except np.linalg.LinAlgError:
            xa = np.full(3, np.nan)
        pred = D0 @ A.T
        out.update(
            {
                "A": A.tolist(),
                "eigenvalues": _eig(A),
                "spectral_radius": _rho(A),
                "fit_rms": float(np.sqrt(np.mean((D1 - pred) ** 2))),
                "condition": float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf"),
                "affine_A": Aa.tolist(),
                "affine_eigenvalues": _eig(Aa),
                "affine_spectral_radius": _rho(Aa),
                "affine_fixed_point": xa.tolist(),
                "errors": D0.tolist() + [D1[-1].tolist()],
            }
        )
        return out

    # ------------------------------------------------------------------ basin
    def walks(self, x, steps: int = 20) -> SectionRun:
        """Run ``steps`` steps from x (the basin's test: did it reach all ``steps`` sections)."""
        return self.run(x, steps)

    def basin(
        self,
        direction=PAPER_DIRECTION,
        x_fixed=None,
        steps: int = 20,
        start: float = 1.0,
        rtol: float = 0.1,
        max_scale: float = 16.0,
        progress=None,
    ) -> dict[str, Any]:
        """The largest scale s for which x_fixed + s · direction walks ``steps`` steps on
        the engine (reaches ``steps`` sections), by `bisect_scale`; every run is recorded
        with how it ended (fell, diverged, and when)."""
        d = _as_x(direction)
        xf = self.x_star if x_fixed is None else _as_x(x_fixed)

        def ok(s: float) -> tuple[bool, dict[str, Any]]:
            r = self.walks(xf + s * d, steps)
            return r.sections >= steps, {
                "sections": r.sections,
                "reason": r.reason,
                "detail": r.detail,
                "sim_time": r.sim_time,
                "wall_time": r.wall_time,
            }

        out = bisect_scale(ok, start, rtol, max_scale, progress)
        out.update(direction=d.tolist(), x_fixed=xf.tolist(), steps=steps)
        return out


def bisect_scale(
    ok, start: float = 1.0, rtol: float = 0.1, max_scale: float = 16.0, progress=None
) -> dict[str, Any]:
    """Largest s in [0, max_scale] with ok(s) true, assuming the scales that pass form an
    interval from 0: ok(0) first (false: the basin is 0), then doubling or halving from
    ``start`` to bracket the edge, then bisection to relative width ``rtol``. ``ok(s)``
    returns (passed, info); every call is in ``runs`` (a non-monotone case shows there)."""
    runs: list[dict[str, Any]] = []

    def test(s: float) -> bool:
        good, info = ok(s)
        runs.append({"scale": s, "walks": bool(good), **info})
        if progress is not None:
            progress(runs[-1])
        return bool(good)

    out: dict[str, Any] = {"runs": runs}
    if not test(0.0):
        out.update(scale=0.0, lower=0.0, upper=0.0, bracketed=True)
        return out
    lo, hi = 0.0, None
    s = start
    if test(s):
        lo = s
        while hi is None and 2 * s <= max_scale:
            s *= 2
            if test(s):
                lo = s
            else:
                hi = s
    else:
        hi = s
        while s / 2 >= start / 64:
            s /= 2
            if test(s):
                lo = s
                break
            hi = s
    if hi is not None and lo > 0:
        while hi - lo > rtol * hi:
            mid = 0.5 * (lo + hi)
            if test(mid):
                lo = mid
            else:
                hi = mid
    out.update(scale=lo, lower=lo, upper=hi, bracketed=hi is not None)
    return out


def ideal_basin(
    pmap: RestrictedPoincareMap,
    direction=PAPER_DIRECTION,
    steps: int = 20,
    mu: float = 0.7,
    start: float = 1.0,
    rtol: float = 0.1,
    max_scale: float = 16.0,
) -> dict[str, Any]:
    """What the ideal model predicts for the basin along ``direction``: the largest scale
    from which the ideal map (`RestrictedPoincareMap`) goes ``steps`` steps with the law's
    ground force inside the friction cone with a positive normal force at every step
    (`contact_demands`; the ideal map itself never falls, it only stops when its flow
    diverges or finds no impact)."""
    d = _as_x(direction)

    def ok(s: float) -> tuple[bool, dict[str, Any]]:
        x = pmap.x_star + s * d
        for k in range(steps):
            try:
                c = pmap.contact_demands(x, mu)
            except SimulationFailed as e:
                return False, {"sections": k, "reason": "error", "detail": str(e)}
            if not (c["min_normal_force"] > 0 and c["within_friction"]):
                return False, {
                    "sections": k,
                    "reason": "contact",
                    "detail": f"step {k + 1}: least normal force "
                    f"{c['min_normal_force']:.1f} N, |Ft|/Fn "
                    f"{c['max_friction_ratio']:.3g} (mu {mu})",
                }
            x = np.array(c["x_next"])
            if not np.all(np.abs(x - pmap.x_star) < 10.0):
                return False, {
                    "sections": k + 1,
                    "reason": "diverged",
                    "detail": f"x = {x.tolist()}",
                }
        return True, {"sections": steps, "reason": "steps", "detail": ""}

    out = bisect_scale(ok, start, rtol, max_scale)
    out.update(direction=d.tolist(), steps=steps, mu=mu)
    return out


def random_directions(n: int, seed: int = 0, norm: float | None = None) -> np.ndarray:
    """``n`` random directions in x (seeded), each of the paper direction's length
    (|0.01 (1, 1, 1)| = 0.0173) unless ``norm`` is given."""
    if n < 0:
        raise InvalidInput(f"the number of directions must be >= 0, got {n}")
    rng = np.random.default_rng(seed)
    D = rng.normal(size=(n, 3))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    return D * (float(np.linalg.norm(PAPER_DIRECTION)) if norm is None else norm)


# ---------------------------------------------------------------------- scans (Fig. 5)
#: central-difference step and tick phases of the scans' engine A_z. P_e's noise is the
#: touchdown's tick (`EnginePoincareMap.phase_noise`; at the default M1 about x*, 8 phases:
#: std 2e-3 in q̇2 on pinocchio, PyBullet and DART alike in order of magnitude), so the
#: step is the largest the linear range allows, 0.01, and each point is the mean of 2
#: phases (the noise of the 2-phase mean is about half the plain map's, measured); an
#: entry of A_z then carries noise of about 0.07 — enough for Fig. 5's decades, not
#: for telling ρ = 0.95 from 1.05 (`poincare-engine` does that with 4 phases).
SCAN_STEP = 1e-2
SCAN_PHASES = 2

#: version of `scan_point`'s record: a scan file of another version is not resumed
SCAN_VERSION = 1


def scan_point(
    backend: str,
    m1,
    step: float | None = None,
    gait_path: str | None = None,
    phases: int = SCAN_PHASES,
) -> dict[str, Any]:
    """One point of Fig. 5: ρ(A_z) for ``m1`` on the ideal map (``backend`` "ideal") or
    an engine (A_z by central differences about the ideal x*, step ``step`` or
    `SCAN_STEP`, of the ``phases``-averaged map; P_e(x*) and the one-Newton-step fixed
    point estimate beside it). A run
    that falls is recorded as such, with where (``fell``, ``where``)."""
    from ..controllers.reference_gait import ReferenceGait
    from ..controllers.wang2012 import parse_m1

    gait = ReferenceGait.load(gait_path) if gait_path else ReferenceGait.load()
    m = parse_m1(m1)
    rec: dict[str, Any] = {"backend": backend, "m1": m.tolist()}
    t0 = time.perf_counter()
    if backend == "ideal":
        try:
            r = RestrictedPoincareMap(gait, m1=m).linearize()
            rec.update(_result_dict(r), fell=False)
        except SimulationFailed as e:
            rec.update(fell=False, error=str(e))
        rec["wall_time"] = time.perf_counter() - t0
        return rec
    h = float(step if step is not None else SCAN_STEP)
    rec.update(step=h, phases=phases)
    try:
        with EnginePoincareMap(backend, m1=m, gait=gait) as em:
            r = em.linearize(em.x_star, h, phases)
            F = r.residual
            try:
                xe = em.x_star - np.linalg.solve(r.A - np.eye(3), F)
            except np.linalg.LinAlgError:
                xe = np.full(3, np.nan)
            rec.update(
                _result_dict(r),
                fell=False,
                newton_fixed_point=xe.tolist(),
                newton_shift=(xe - em.x_star).tolist(),
            )
    except EngineRunFailed as e:
        rec.update(
            fell=True,
            where=e.run.where(),
            x_from=e.run.x0.tolist(),
            reason=e.run.reason,
            fall_time=e.run.sim_time,
        )
    rec["wall_time"] = time.perf_counter() - t0
    return rec


def scan_key(rec: dict[str, Any]) -> tuple:
    return (
        rec["backend"],
        tuple(np.round(np.asarray(rec["m1"], float), 10)),
        None if rec.get("step") is None else round(float(rec["step"]), 12),
    )


def scan_sweep_point(point: dict) -> dict[str, Any]:
    """`scan_point` as a sweep point (`analysis.sweep`)."""
    return scan_point(point["backend"], point["m1"], point["step"], point["gait"], point["phases"])


def gait_digest(gait_path: str | None) -> str:
    """SHA-256 of the gait file (the shipped one for None)."""
    import hashlib

    from ..controllers.reference_gait import default_path

    p = Path(gait_path) if gait_path else default_path()
    return hashlib.sha256(p.read_bytes()).hexdigest()


def scan(
    points,
    out=None,
    jobs: int = 1,
    gait_path: str | None = None,
    steps: dict[str, float] | None = None,
    progress=None,
    phases: int = SCAN_PHASES,
) -> list[dict[str, Any]]:
    """Fig. 5's points: ``points`` is a list of (backend, m1). Each record is written to
    ``out`` (JSON lines, `records.RecordFile`) as it finishes and a rerun replays the
    stored ones; ``jobs`` processes run the points (OMP_NUM_THREADS=1 in each).
    ``steps``: per-backend central-difference steps (default `SCAN_STEP`); ``phases``:
    tick phases per engine map value (`SCAN_PHASES`; 1 halves the cost, with √2 times
    the noise). Returns the
    records in the order of ``points``."""
    from ..controllers.wang2012 import parse_m1
    from .records import RecordFile
    from .sweep import run_sweep

    st = dict(steps or {})
    todo = []
    for b, m in points:
        m = parse_m1(m)
        h = None if b == "ideal" else float(st.get(b, SCAN_STEP))
        todo.append((b, m, h))
    log = RecordFile(
        out,
        {
            "kind": "engine-poincare-scan",
            "version": SCAN_VERSION,
            "phases": phases,
            "gait_sha256": gait_digest(gait_path),
        },
        scan_key,
        "Poincaré scan",
    )
    stored = log.open()
    keys = [scan_key({"backend": b, "m1": m, "step": h}) for b, m, h in todo]
    missing, seen = [], set()
    for (b, m, h), k in zip(todo, keys, strict=True):
        if k not in stored and k not in seen:  # a point in two scans is computed once
            seen.add(k)
            missing.append((b, m.tolist(), h, gait_path, phases))
    total = len(set(keys))
    n_done = total - len(missing)
    if progress is not None:
        progress(n_done, total, None)

    def keep(r: dict) -> None:  # each written to the scan's file as it finishes
        nonlocal n_done
        rec = r.get("result") or {
            "backend": r["point"]["backend"],
            "m1": r["point"]["m1"],
            "step": r["point"]["step"],
            "fell": False,
            "error": r["error"],
        }
        log.append(rec)
        n_done += 1
        if progress is not None:
            progress(n_done, total, rec)

    run_sweep(
        scan_sweep_point,
        [{"backend": b, "m1": m, "step": h, "gait": g, "phases": ph} for b, m, h, g, ph in missing],
        jobs=jobs if len(missing) > 1 else 1,
        on_record=keep,
        label="poincare-scan",
    )
    return [log.stored[k] for k in keys]


def plot_scan(records: list[dict[str, Any]], rows=(6, 7), path=None):
    """Fig. 5 on every engine: max|λ(A_z)| against M1(row,1) (the other entries as in the
    records) per backend; an engine point whose run fell is drawn as an x at the ideal
    map's ρ for that M1 (or at the top of the axis), not dropped."""
    from ._figures import pyplot, save

    plt = pyplot()
    fig, axes = plt.subplots(1, len(rows), figsize=(6 * len(rows), 4.2), squeeze=False)
    backends = list(dict.fromkeys(r["backend"] for r in records))
    colors = dict(
        zip(backends, plt.rcParams["axes.prop_cycle"].by_key()["color"] * 4, strict=False)
    )
    for ax, row in zip(axes[0], rows, strict=True):
        sel = [r for r in records if all(v == 0 for i, v in enumerate(r["m1"]) if i != row - 1)]
        ideal = {
            round(r["m1"][row - 1], 10): r.get("spectral_radius")
            for r in sel
            if r["backend"] == "ideal"
        }
        top = max([r.get("spectral_radius") or 0 for r in sel] + [2.0])
        for b in backends:
            rs = sorted((r for r in sel if r["backend"] == b), key=lambda r: r["m1"][row - 1])
            ok = [r for r in rs if not r.get("fell") and r.get("spectral_radius") is not None]
            ax.semilogy(
                [r["m1"][row - 1] for r in ok],
                [r["spectral_radius"] for r in ok],
                "o-",
                color=colors[b],
                label=b,
                ms=4,
            )
            bad = [r for r in rs if r.get("fell")]
            if bad:
                ax.semilogy(
                    [r["m1"][row - 1] for r in bad],
                    [ideal.get(round(r["m1"][row - 1], 10)) or top for r in bad],
                    "x",
                    color=colors[b],
                    ms=10,
                    mew=2,
                    label=f"{b}: run falls",
                )
        ax.axhline(1.0, color="k", lw=0.8, ls="--")
        ax.set_xlabel(f"M1({row},1) (other entries 0)")
        ax.set_ylabel("max |λ(A_z)|")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Fig. 5 per engine: spectral radius of the restricted Poincaré map")
    if path is not None:
        return save(fig, Path(path), 110)
    return fig


def _residual_at(fp: dict[str, Any], x: np.ndarray) -> np.ndarray:
    """F(x) = P(x) − x of the Broyden iterate at x, from its history (the last evaluation
    there)."""
    for it in reversed(fp["iterates"]):
        if np.array_equal(np.asarray(it["x"]), x):
            return np.asarray(it["F"], float)
    raise KeyError("x is not an iterate")


def _eig(A) -> list[list[float]]:
    e = np.linalg.eigvals(np.asarray(A, float))
    e = e[np.argsort(-np.abs(e))]
    return [[float(v.real), float(v.imag)] for v in e]


def _rho(A) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(A, float)))))


def _result_dict(r: PoincareResult) -> dict[str, Any]:
    return {
        "x": r.x_star.tolist(),
        "A": r.A.tolist(),
        "eigenvalues": _eig(r.A),
        "spectral_radius": r.spectral_radius,
        "stable": r.stable,
        "transient_gain": r.transient_gain(),
        "residual": r.residual.tolist(),
    }


def ideal_basin_prediction(
    A, direction=PAPER_DIRECTION, limit: float = 0.0278, steps: int = 20
) -> dict[str, Any]:
    """The ideal map's linear prediction beside a measured basin: the section errors
    s A^k d of the linearised map (k = 0..steps), and the scale s at which their largest
    q2 entry reaches ``limit`` (rad; default the 0.0278 rad first-section q2 error from
    which every engine walked the default M1, README), inf if it never grows."""
    A = np.asarray(A, float)
    d = _as_x(direction)
    v, peak = d.copy(), abs(d[0])
    peaks = [abs(d[0])]
    for _ in range(steps):
        v = A @ v
        peaks.append(abs(v[0]))
        peak = max(peak, abs(v[0]))
    return {
        "peak_q2_per_scale": float(peak),
        "q2_limit": limit,
        "scale": float(limit / peak) if peak > 0 else float("inf"),
        "decays": bool(_rho(A) < 1.0),
        "q2_per_step": [float(p) for p in peaks],
    }


# ---------------------------------------------------------------------- basin tables
#: version of `basin_scan`'s records
BASIN_VERSION = 1


def basin_sweep_point(point: dict) -> dict[str, Any]:
    """One direction of `basin_scan` as a sweep point (`analysis.sweep`)."""
    kind, backend, m1, d, x_fixed, steps, rtol = (
        point[k] for k in ("kind", "backend", "m1", "direction", "x_fixed", "steps", "rtol")
    )
    d = np.asarray(d, float)
    t0 = time.perf_counter()
    if kind == "ideal":
        from ..controllers.reference_gait import ReferenceGait

        pm = RestrictedPoincareMap(ReferenceGait.load(), m1=np.asarray(m1, float))
        r = ideal_basin(pm, d, steps, rtol=rtol)
    else:
        with EnginePoincareMap(backend, m1=np.asarray(m1, float)) as em:
            r = em.basin(d, x_fixed, steps, rtol=rtol)
    return {"kind": kind, "direction": d.tolist(), **r, "wall_time": time.perf_counter() - t0}


def basin_scan(
    backend: str,
    m1="default",
    n_directions: int = 0,
    seed: int = 0,
    steps: int = 20,
    origin: str = "engine",
    with_ideal: bool = True,
    jobs: int = 1,
    out=None,
    progress=None,
    rtol: float = 0.1,
) -> dict[str, Any]:
    """The basin on ``backend`` along the paper's direction and ``n_directions`` random
    ones (`random_directions`, seeded), about the engine's fixed point (``origin``
    "engine", Broyden from x*) or the ideal x*; beside each, the ideal model's basin
    (`ideal_basin`) and the linearised ideal map's growth (`ideal_basin_prediction`).
    Each finished direction goes to ``out`` (JSON lines) and a rerun resumes. ``rtol``:
    the bisection's relative width (each test is a ``steps``-step run)."""
    from ..controllers.wang2012 import parse_m1
    from .records import RecordFile
    from .sweep import run_sweep

    if origin not in ("engine", "ideal"):
        raise InvalidInput(f"origin must be 'engine' or 'ideal', got {origin!r}")
    m = parse_m1(m1)
    D = np.vstack([PAPER_DIRECTION, random_directions(n_directions, seed)])

    def key(r):
        if r.get("kind") == "fixed_point":
            return ("fixed_point",)
        return (r["kind"], tuple(np.round(r["direction"], 12)))

    log = RecordFile(
        out,
        {
            "kind": "engine-basin",
            "version": BASIN_VERSION,
            "backend": backend,
            "m1": m.tolist(),
            "steps": steps,
            "origin": origin,
            "rtol": rtol,
            "gait_sha256": gait_digest(None),
        },
        key,
        "basin",
    )
    stored = log.open()
    with EnginePoincareMap(backend, m1=m) as em:
        x_star = em.x_star.copy()
        if origin == "engine" and ("fixed_point",) not in stored:
            # on the 2-phase map, to its noise (2e-3 rad/s in θ̇ on pinocchio and
            # pybullet, measured by `phase_noise`): below it Broyden follows the noise
            fp = em.fixed_point(tol=2e-3, max_iter=3, phases=2)
            log.append({"kind": "fixed_point", **fp})
        A_ideal = em.ideal.linearize().A
    xf = np.array(stored[("fixed_point",)]["x"]) if origin == "engine" else x_star
    tasks = []
    for d in D:
        kinds = ["engine"] + (["ideal"] if with_ideal else [])
        for k in kinds:
            kk = (k, tuple(np.round(d, 12)))
            if kk not in stored:
                tasks.append(
                    {
                        "kind": k,
                        "backend": backend,
                        "m1": m.tolist(),
                        "direction": d.tolist(),
                        "x_fixed": xf.tolist() if k == "engine" else None,
                        "steps": steps,
                        "rtol": rtol,
                    }
                )

    def merged(d) -> dict[str, Any]:
        kd = tuple(np.round(d, 12))
        return {
            "direction": d.tolist(),
            "engine": stored.get(("engine", kd)),
            "ideal": stored.get(("ideal", kd)),
            "linear": ideal_basin_prediction(A_ideal, d, steps=steps),
        }

    def done(rec) -> None:
        log.append(rec)
        d = np.asarray(rec["direction"])
        r = merged(d)
        if (
            progress is not None
            and r["engine"] is not None
            and (not with_ideal or r["ideal"] is not None)
        ):
            progress(r)

    def keep(r: dict) -> None:
        if "error" in r:  # a direction whose runs raised (not a fall: a fault) ends the scan
            from ..core.errors import SimulationFailed

            raise SimulationFailed(
                f"basin direction {r['point']['direction']} ({r['point']['kind']}): {r['error']}"
            )
        done(r["result"])

    run_sweep(
        basin_sweep_point, tasks, jobs=jobs if len(tasks) > 1 else 1, on_record=keep, label="basin"
    )
    return {
        "backend": backend,
        "m1": m.tolist(),
        "steps": steps,
        "origin": origin,
        "x_star": x_star.tolist(),
        "x_fixed": xf.tolist(),
        "fixed_point": stored.get(("fixed_point",)),
        "ideal_A": A_ideal.tolist(),
        "directions": [merged(d) for d in D],
    }


def plot_basin(res: dict[str, Any], path=None):
    """The basin table as a figure: per direction, the engine's largest walking scale (bar,
    with the first failing scale as a tick) beside the ideal model's."""
    from ._figures import pyplot, save

    plt = pyplot()
    rows = res["directions"]
    fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(rows) + 2), 4))
    idx = np.arange(len(rows))
    eng = [r["engine"]["scale"] for r in rows]
    ax.bar(idx - 0.2, eng, 0.4, label=f"{res['backend']}: walks {res['steps']} steps")
    up = [r["engine"]["upper"] for r in rows]
    ax.plot(
        [i - 0.2 for i, u in zip(idx, up, strict=True) if u is not None],
        [u for u in up if u is not None],
        "v",
        color="C3",
        label="first scale that falls",
    )
    if any(r.get("ideal") for r in rows):
        ax.bar(
            idx + 0.2,
            [r["ideal"]["scale"] if r.get("ideal") else 0 for r in rows],
            0.4,
            label="ideal model (contact inside the cone)",
            color="C2",
        )
    ax.set_xticks(idx, ["paper"] + [f"random {i}" for i in range(1, len(rows))])
    ax.set_ylabel("scale of the direction (paper's = 0.01 on each of q2, q̇2, θ̇)")
    ax.set_title(f"basin along directions in x, M1 {np.round(res['m1'], 3).tolist()}", fontsize=8)
    ax.legend(fontsize=8)
    if path is not None:
        return save(fig, Path(path), 110)
    return fig
