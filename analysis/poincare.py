"""The restricted Poincaré map of the hybrid zero dynamics (§5) on the ideal model.

The ideal hybrid model: single support with the stance sole fixed, the `wang2012` law applied
exactly (q̈ = −A⁻¹B, eq. 31), the flat-foot impact map (eq. 7) when the swing sole reaches the
ground, the impact corrections u_c, ξ_xyc recomputed from the post-impact state (eq. 27).
The section is θ = θ* = 0.4 θ_i + 0.6 θ_f; on Z ∩ S_θ the state is rebuilt from
x = [q2, q̇2, θ̇] (eq. 32–35): Q = u_d(θ*) − M1 q2, the swing-ankle pitch and roll (q12, q13)
from ξ_xy = 0 and ξ̇_xy = 0, q3 from θ. A_z = ∂P/∂x at the gait's fixed point; the gait is
stable for that M1 iff every |λ(A_z)| < 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..controllers.wang2012 import Wang2012Controller
from ..core.errors import SimulationFailed
from ..core.impact import impact_map
from ..core.robot import RobotParams
from ..core.stance import Q_INDEX, THETA_WEIGHTS, StanceCoordinates, theta


@dataclass(frozen=True)
class PoincareResult:
    """A_z at the fixed point x*, its eigenvalues, and the map's residual P(x*) − x*."""

    m1: np.ndarray
    x_star: np.ndarray
    A: np.ndarray
    eigenvalues: np.ndarray
    residual: np.ndarray

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.eigenvalues)))

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0

    def transient_gain(self, steps: int = 20) -> float:
        """max over k = 1..steps of ‖A_z^k‖₂: the most a section error can grow before it
        decays (x in rad and rad/s, so the paper's perturbation, 0.01 on each, is measured
        evenly). ρ < 1 only says it decays eventually; a non-normal A_z can first grow it far:
        on the gait shipped before the phase-slope bound, M1(1,1) = 2 had ρ = 0.82 but gain
        24 (‖A_z²‖), and a 0.01 rad q2 error became a 0.11 rad/s θ̇ error one step later
        (the default M1 on the shipped gait: ρ 0.89, gain 1.37)."""
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        P = np.eye(self.A.shape[0])
        best = 0.0
        for _ in range(steps):
            P = P @ self.A
            best = max(best, float(np.linalg.norm(P, 2)))
        return best


class RestrictedPoincareMap:
    """P: x_k -> x_{k+1} for the `wang2012` law with a given M1 on the ideal model."""

    def __init__(
        self, gait, m1=None, robot: RobotParams | None = None, h: float = 1e-3, gains=None
    ) -> None:
        self.robot = robot or RobotParams()
        self.gait = gait
        self.ctrl = Wang2012Controller(self.robot, reference=gait, m1=m1, gains=gains)
        self.chain = self.ctrl.chain
        self.h = h
        self.theta_star = 0.4 * gait.theta_i + 0.6 * gait.theta_f
        t = gait.time_of_theta(self.theta_star)
        dq = np.asarray(gait.dq_of_time(t), float)
        self.x_star = np.array([gait.h(self.theta_star)[1], dq[1], float(THETA_WEIGHTS @ dq)])
        self._data = self.chain.model.createData()
        #: ground wrenches (sole frame) the law asks at each accepted RK4 step, while recording
        self._wrenches: list[np.ndarray] | None = None

    # ------------------------------------------------------------------ Z ∩ S_θ
    def state_on_section(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) on Z at θ = θ* from x = [q2, q̇2, θ̇] (eq. 32–35)."""
        q2, dq2, dth = (float(v) for v in x)
        th = self.theta_star
        ref = self.gait
        hq, dh = ref.h(th), ref.dh(th)
        m1 = self.ctrl.m1
        q = hq.copy()
        dq = dh * dth
        # u = Q + M1 q2 = u_d(θ) = Q_d + M1 q2_d  =>  Q = Q_d − M1 (q2 − q2_d)
        q[1], dq[1] = q2, dq2
        q[Q_INDEX] = hq[Q_INDEX] - m1 * (q2 - hq[1])
        dq[Q_INDEX] = dh[Q_INDEX] * dth - m1 * (dq2 - dh[1] * dth)
        # θ = −(q3 + q4/2) fixes q3 (and θ̇ fixes q̇3)
        c = THETA_WEIGHTS
        q[2] = (th - c[3] * q[3]) / c[2]
        dq[2] = (dth - c[3] * dq[3]) / c[2]
        # swing ankle pitch, roll (q12, q13) from ξ_xy = 0, then ξ̇_xy = 0 (linear)
        cols = np.array([11, 12])
        for _ in range(30):
            xi, _ = self.ctrl.ankle_error(q, dq, hq, dh * dth)
            if np.max(np.abs(xi)) < 1e-13:
                break
            J = self._xi_jacobian(q, hq, cols)
            q[cols] -= np.linalg.solve(J, xi)
        else:
            raise SimulationFailed(f"no swing-ankle angles put ξ_xy = 0 for x = {x}")
        _, dxi = self.ctrl.ankle_error(q, dq, hq, dh * dth)
        Jw = self._omega_jacobian(q)
        dq[cols] += np.linalg.solve(Jw[:, cols], dxi)
        return q, dq

    def _xi_jacobian(self, q, qd, cols, eps: float = 1e-7) -> np.ndarray:
        J = np.zeros((2, len(cols)))
        z = np.zeros(14)
        for k, j in enumerate(cols):
            a, b = q.copy(), q.copy()
            a[j] += eps
            b[j] -= eps
            J[:, k] = (
                self.ctrl.ankle_error(a, z, qd, z)[0] - self.ctrl.ankle_error(b, z, qd, z)[0]
            ) / (2 * eps)
        return J

    def _omega_jacobian(self, q) -> np.ndarray:
        m, d = self.chain.model, self._data
        qp = self.chain.pin_configuration(q)
        pin.computeJointJacobians(m, d, qp)
        J = pin.getJointJacobian(m, d, self.ctrl.swing_ankle_joint, pin.LOCAL_WORLD_ALIGNED)
        return J[3:5, 6:]

    # ------------------------------------------------------------------ flow, guard, reset
    def _f(self, y: np.ndarray, record: bool = False) -> np.ndarray:
        ddq, r = self.ctrl.accelerations(y[:14], y[14:])
        if record and self._wrenches is not None:
            self._wrenches.append(r.Mr @ ddq + r.hr)  # the ground wrench on the stance sole
        return np.concatenate([y[14:], ddq])

    def _rk4(self, y: np.ndarray, h: float, record: bool = False) -> np.ndarray:
        k1 = self._f(y, record)
        k2 = self._f(y + 0.5 * h * k1)
        k3 = self._f(y + 0.5 * h * k2)
        k4 = self._f(y + h * k3)
        return y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    def _swing_height(self, q: np.ndarray) -> float:
        m, d = self.chain.model, self._data
        pin.framesForwardKinematics(m, d, self.chain.pin_configuration(q))
        return float(d.oMf[self.chain.swing_sole_frame].translation[2])

    #: bisection steps on the RK4 step length for an event (1 ms / 2^40: 1e-15 s)
    BISECTIONS = 40
    #: half-width of the bracket about the regula-falsi estimate of an event, in steps of
    #: h / 2^40: 64 (6e-14 s at h = 1 ms) is 60x the instants over which round-off can make
    #: the sign of the event function flicker (1e-16 m or rad over 0.1-1 m/s or rad/s)
    BRACKET = 64

    def _event(self, y: np.ndarray, y_end: np.ndarray, g, g0: float, g1: float) -> np.ndarray:
        """The state at the event in the RK4 step from ``y`` (``y_end`` at its end): the step
        length ``hi`` that `BISECTIONS` bisections of [0, h] on the sign of ``g(state) > 0``
        give (g0 = g(y) > 0 >= g1 = g(y_end)), and ``rk4(y, hi)``.

        The bisection's midpoints and decisions are replayed exactly, but a midpoint is
        integrated only where its sign is not known already: regula-falsi steps find an
        instant r within about w/16 of the crossing (w: `BRACKET` grid steps), and g > 0 at
        r - w, g <= 0 at r + w (both integrated, both well clear of the round-off about the
        crossing) decide every midpoint outside (r - w, r + w): about 14 integrations
        instead of 41. That relies on g (the swing sole's height, θ* - θ) being monotone
        over the one RK4 step ``h`` that holds the event, which is not checked: the sole is
        descending and θ rising through it (at 1 ms a step is 0.1 % of a gait step). Where
        the regula falsi does not settle, or a check at r ± w fails, every midpoint is
        integrated, as before; a g that turned back within the step but outside (r - w,
        r + w) would not be caught."""
        h = self.h
        cache = {h: y_end}

        def at(t: float) -> np.ndarray:
            if t not in cache:
                cache[t] = self._rk4(y, t)
            return cache[t]

        pos, neg = 0.0, h  # every midpoint <= pos has g > 0, every one >= neg has g <= 0
        w = h * self.BRACKET / 2.0**self.BISECTIONS
        slope = (g0 - g1) / h  # |g'| over the step, near enough to turn g into a distance
        a, ga, b, gb, side = 0.0, g0, h, g1, 0
        for _ in range(8):  # Illinois regula falsi: g(a) > 0 >= g(b)
            t = (a * gb - b * ga) / (gb - ga)
            if not a < t < b:
                break
            gt = g(at(t))
            if abs(gt) <= slope * w / 16:  # t within about w/16 of the crossing
                lo_t, hi_t = t - w, t + w
                if 0.0 < lo_t and hi_t < h and g(at(lo_t)) > 0 and not g(at(hi_t)) > 0:
                    pos, neg = lo_t, hi_t
                break
            if gt > 0:
                a, ga = t, gt
                if side == 1:
                    gb *= 0.5
                side = 1
            else:
                b, gb = t, gt
                if side == -1:
                    ga *= 0.5
                side = -1
        lo, hi = 0.0, h
        for _ in range(self.BISECTIONS):
            mid = 0.5 * (lo + hi)
            if mid <= pos:
                above = True
            elif mid >= neg:
                above = False
            else:
                above = g(at(mid)) > 0
            if above:
                lo = mid
            else:
                hi = mid
        return at(hi)

    def flow_to_impact(self, q, dq, t_max: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
        """Integrate until the swing sole reaches the ground after mid-step."""
        y = np.concatenate([q, dq])
        th_mid = 0.5 * (self.gait.theta_i + self.gait.theta_f)
        hprev = self._swing_height(y[:14])
        for _ in range(int(t_max / self.h)):
            y1 = self._rk4(y, self.h, record=True)
            h1 = self._swing_height(y1[:14])
            if theta(y1[:14]) > th_mid and h1 <= 0.0 < hprev:
                # the touchdown instant: bisection on the RK4 step length
                y1 = self._event(y, y1, lambda s: self._swing_height(s[:14]), hprev, h1)
                return y1[:14], y1[14:]
            y, hprev = y1, h1
            if not np.all(np.isfinite(y)) or np.abs(y).max() > 1e3:
                raise SimulationFailed("ideal-model flow diverged before impact")
        raise SimulationFailed("no impact within the time limit")

    def impact(self, q, dq) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (7): pre-impact right-stance coordinates -> post-impact, relabelled (E)."""
        c = StanceCoordinates("right", q, dq, pin.SE3.Identity(), np.zeros(6))
        s = self.chain.to_state(c)
        res = impact_map(self.chain.floating, s, "left")
        post = self.chain.coordinates(res.state, "left")
        return post.q, post.dq

    def _before_section(self, y: np.ndarray) -> float:
        return self.theta_star - theta(y[:14])

    def flow_to_section(self, q, dq, t_max: float = 3.0, full: bool = False):
        """From the start of a step, integrate to θ = θ*; return x = [q2, q̇2, θ̇] there
        (and, with ``full``, the stance coordinates q, q̇ there too)."""
        y = np.concatenate([q, dq])
        th_prev = theta(y[:14])
        for _ in range(int(t_max / self.h)):
            y1 = self._rk4(y, self.h, record=True)
            th1 = theta(y1[:14])
            if th_prev < self.theta_star <= th1:
                # θ* - θ > 0 iff θ < θ* (IEEE subtraction): the plain bisection's test
                ts = self.theta_star
                y1 = self._event(y, y1, self._before_section, ts - th_prev, ts - th1)
                x = np.array([y1[1], y1[15], float(THETA_WEIGHTS @ y1[14:])])
                return (x, y1[:14], y1[14:]) if full else x
            y, th_prev = y1, th1
            if not np.all(np.isfinite(y)) or np.abs(y).max() > 1e3:
                raise SimulationFailed("ideal-model flow diverged before the section")
        raise SimulationFailed("θ did not reach the section within the time limit")

    def __call__(self, x: np.ndarray, beta: np.ndarray | None = None) -> np.ndarray:
        """One step of the restricted Poincaré map; ``beta`` (10 entries) is the steering
        term of eq. (44)–(45) over this step, from the section to θ_f (§7.2: P(x, β))."""
        return self.step_with_impact(x, beta)[0]

    def step_with_impact(self, x: np.ndarray, beta: np.ndarray | None = None):
        """(P(x, β), (q, q̇) on the section, (q, q̇) just before the impact, (q, q̇) just
        after it, relabelled, (q, q̇) at the next section): what the extended map of §7.1
        needs to follow the feet's yaw."""
        q, dq = self.state_on_section(np.asarray(x, float))
        # past mid-step: the corrections of the current step are zero (θ* > θ_m)
        self.ctrl.skip_corrections()
        if beta is not None:
            self.ctrl.set_steering(beta)
        qm, dqm = self.flow_to_impact(q, dq)
        qp, dqp = self.impact(qm, dqm)
        self.ctrl.start_step(qp, dqp)  # clears u_s: β acts on one step only
        x1, q1, dq1 = self.flow_to_section(qp, dqp, full=True)
        return x1, (q, dq), (qm, dqm), (qp, dqp), (q1, dq1)

    def contact_demands(self, x: np.ndarray, mu: float | None = None) -> dict[str, float]:
        """What the law asks of the ground over one step of the map from x (section, impact,
        next section), at every RK4 step: the ideal map holds the stance sole fixed, so
        nothing in P(x) says whether a real ground can give it. Returns the least normal
        force (N; <= 0 is a pull), the largest |F_t|/F_n (a Coulomb ground with friction
        ``mu`` must have it <= mu; inf where F_n <= 0), the largest |yaw moment| (N m) and
        ``x_next`` = P(x). At x* it is the gait's own step (``gait show``: normal force at
        least 233 N, |F_t|/F_n 0.24 = its friction_ratio 0.34 of μ = 0.7, yaw moment
        6.8 N m)."""
        self._wrenches = []
        try:
            x_next = self(x)
            W = np.array(self._wrenches)
        finally:
            self._wrenches = None
        fz = W[:, 2]
        ft = np.hypot(W[:, 0], W[:, 1])
        ratio = np.where(fz > 0, ft / np.maximum(fz, 1e-300), np.inf)
        out = {
            "min_normal_force": float(fz.min()),
            "max_friction_ratio": float(ratio.max()),
            "max_yaw_moment": float(np.abs(W[:, 5]).max()),
            "samples": int(len(W)),
            "x_next": [float(v) for v in x_next],
        }
        if mu is not None:
            out["within_friction"] = bool(out["max_friction_ratio"] <= mu)
        return out

    def linearize(self, delta: np.ndarray | None = None) -> PoincareResult:
        """A_z by central differences about x* (steps ``delta``, default 1e-4 rad, rad/s)."""
        d = np.full(3, 1e-4) if delta is None else np.asarray(delta, float)
        p0 = self(self.x_star)
        A = np.zeros((3, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = d[k]
            A[:, k] = (self(self.x_star + e) - self(self.x_star - e)) / (2 * d[k])
        return PoincareResult(
            self.ctrl.m1.copy(), self.x_star, A, np.linalg.eigvals(A), p0 - self.x_star
        )


def linearize_point(point: dict) -> dict:
    """A_z of one M1 as a sweep point (`analysis.sweep`): ``m1`` (10 entries) and ``gait`` (a
    gait file, or None for the shipped one). Returns ρ, stability, the transient gain, the
    eigenvalues as [re, im] pairs, A_z and the fixed point's residual."""
    from ..controllers.reference_gait import ReferenceGait

    gait = ReferenceGait.load(point.get("gait"))
    r = RestrictedPoincareMap(gait, m1=np.asarray(point["m1"], float)).linearize()
    return {
        "m1": [float(v) for v in point["m1"]],
        "spectral_radius": r.spectral_radius,
        "stable": r.stable,
        "transient_gain": r.transient_gain(),
        "eigenvalues": [[float(e.real), float(e.imag)] for e in r.eigenvalues],
        "A": r.A.tolist(),
        "fixed_point_residual": float(np.abs(r.residual).max()),
    }
