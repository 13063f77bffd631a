"""`wang2012`: the control law of §4 — ZMP controller, swing-ankle rotation controller and
partial joint-angle controller stacked into one torque law (eq. 30–31, torques by eq. 1).

Everything comes from the controller's own stance-chain model (`core.stance.StanceChain`) in
the paper's coordinates, rooted at the stance sole, which the law assumes flat and fixed:

* ZMP rows (eq. 3–6, 11): the ground wrench on the stance foot is affine in q̈ — the root
  rows of the stance-chain dynamics, F = M_r q̈ + h_r — so the horizontal moment about
  P = ZMP_d(θ) is W q̈ + H.
* Swing-ankle rows (eq. 12–17, 28): ξ from the orientation of the frame after q13 against the
  same frame at q_d = h_d(θ); ω̇ = J_ω q̈ + drift, and ω̇_d = J_ω(q_d) q̈_d + drift_d with
  q̈_d = h'' θ̇² + h' θ̈, θ̈ = q̈3 + q̈4/2: affine in q̈.
* Partial joint rows (eq. 19–22, 29): u = Q + M1 q2 tracks u_d(θ) + u_c(θ).

The paper builds W, H, W_s, H_s by calling Newton–Euler with unit accelerations (eq. 4–5,
B.3–B.4); the closed forms here (CRBA, nonlinear effects, Jacobians, drift terms) give the
same numbers — `tests/test_wang2012.py` checks it on hypothesis-chosen states.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..core.errors import InvalidParameter, SimulationFailed
from ..core.hookspecs import hookimpl
from ..core.plant import FootContacts
from ..core.robot import RobotParams
from ..core.stance import Q_INDEX, THETA_WEIGHTS, StanceChain, theta
from ..core.state import RobotState
from .reference import Correction, PathController, ReferencePath, zmp_world

_XYZQUAT_ID = np.array([0.0, 0, 0, 0, 0, 0, 1])
_ZERO6 = np.zeros(6)
_ZERO20 = np.zeros(20)


def _orientation_error(R: np.ndarray, Rd: np.ndarray) -> np.ndarray:
    """ξ_xy of eq. (13): ½ Σ_k r_k × r_k^d = ½ vex(R_d Rᵀ − R R_dᵀ), first two components."""
    S = Rd @ R.T
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0]])


@dataclass(frozen=True)
class Wang2012Gains:
    """Gains of eq. (16)/(28) (K1, K2) and (21)/(29) (Kd, Kp) with the time scale ε.

    The paper does not print its values. Ours: each output error obeys
    ÿ + (K/ε) ẏ + (Kp/ε²) y = 0; K1 = Kd = 2, K2 = Kp = 1 make it critically damped with
    both poles at -1/ε; ε = 0.05 s puts them at -20 rad/s, a tenth of a 0.7 s step and far
    below the 1 kHz control rate.
    """

    K1: float = 2.0
    K2: float = 1.0
    Kd: float = 2.0
    Kp: float = 1.0
    eps: float = 0.05
    #: time scale of the first partial-joint row only (u1 = q1 + M1(1,1) q2, the stance ankle
    #: yaw, whose torque the sole must resist by friction alone); None: ``eps``
    eps_yaw: float | None = None

    def __post_init__(self) -> None:
        for k in ("K1", "K2", "Kd", "Kp", "eps"):
            if not getattr(self, k) > 0:
                raise InvalidParameter(k, getattr(self, k), "must be positive")
        if self.eps_yaw is not None and not self.eps_yaw > 0:
            raise InvalidParameter("eps_yaw", self.eps_yaw, "must be positive or None")

    def joint_gains(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-row (Kd/ε, Kp/ε²) of the 10 partial-joint rows (eq. 29)."""
        e = np.full(10, self.eps)
        if self.eps_yaw is not None:
            e[0] = self.eps_yaw
        return self.Kd / e, self.Kp / e**2


def parse_m1(m1) -> np.ndarray:
    """M1 (10 entries, paper indexing 1..10) from an array or {index: value} mapping."""
    if m1 is None:
        return np.zeros(10)
    if isinstance(m1, dict):
        out = np.zeros(10)
        for k, v in m1.items():
            i = int(k)
            if not 1 <= i <= 10:
                raise InvalidParameter(f"M1({i},1)", v, "row index must be in 1..10")
            out[i - 1] = float(v)
        return out
    a = np.asarray(m1, float).reshape(-1)
    if a.shape != (10,):
        raise InvalidParameter("M1", m1, "needs 10 entries (u = Q + M1 q2, eq. 19)")
    return a


#: How the law treats the ticks of an impact (see `Wang2012Controller`).
TRANSITIONS = ("paper", "settle")


@dataclass
class _StepMemory:
    """Per-step data fixed at each impact: the corrections u_c and ξ_xyc."""

    u_c: Correction = field(default_factory=lambda: Correction.zero(10))
    xi_c: Correction = field(default_factory=lambda: Correction.zero(2))
    theta_start: float = 0.0


class Rows:
    """The affine rows of the three controllers at one state (W q̈ + H = 0 each)."""

    __slots__ = ("W", "H", "Ws", "Hs", "Wj", "Hj", "Mr", "hr", "xi", "zmp_d")

    def stack(self) -> tuple[np.ndarray, np.ndarray]:
        return np.vstack([self.W, self.Ws, self.Wj]), np.concatenate([self.H, self.Hs, self.Hj])


class Wang2012Controller(PathController):
    """The paper's walking law. ``reference`` gives h_d(θ) and ZMP_d(θ) (default: the shipped
    `analysis.reference_gait.ReferenceGait`); ``m1`` the 10 entries of M1 (paper indexing);
    ``gains`` a `Wang2012Gains`.

    ``transition`` is how the law treats the ticks of an engine's impact, which the paper
    takes as instantaneous: ``"paper"`` (default) fixes u_c, ξ_xyc (eq. 26-27) from the state
    at the touchdown tick; ``"settle"`` recomputes them every tick while the released sole
    still carries more than ``release_force`` (fraction of m g) within ``release_window`` s
    of the touchdown (and for at least ``release_min`` s), and on any tick the stance sole
    carries less than that, so the corrections start from the state after the impact has
    ended. Measured on Pinocchio, M1(1,1)=2, ε=0.03: 6 -> 7 steps with the default yaw row;
    no effect once the yaw row is slowed (``Wang2012Gains.eps_yaw``=0.2: 20 steps either
    way)."""

    name = "wang2012"
    walks = True

    def __init__(self, robot: RobotParams, reference: ReferencePath | None = None, m1=None,
                 gains: Wang2012Gains | None = None, correct_impacts: bool = True,
                 transition: str = "paper", release_force: float = 0.05,
                 release_window: float = 0.03, release_min: float = 0.0) -> None:
        super().__init__(robot)
        if reference is None:
            from ..analysis.reference_gait import ReferenceGait

            reference = ReferenceGait.load()
        self.ref = reference
        self.m1 = parse_m1(m1)
        self.gains = gains or Wang2012Gains()
        self._joint_gains = self.gains.joint_gains()
        self.correct_impacts = correct_impacts
        if transition not in TRANSITIONS:
            raise InvalidParameter("transition", transition, f"valid: {', '.join(TRANSITIONS)}")
        self.transition = transition
        self.release_force = float(release_force) * robot.total_mass * 9.81
        self.release_window = float(release_window)
        self.release_min = float(release_min)
        self._since_touchdown: float | None = None
        self.chain = StanceChain(robot)
        self._data_d = self.chain.model.createData()
        self._ankle = self.chain.model.getJointId("swing_left_ankle_roll")
        # S_u: u = S_u q  (u = Q + M1 q2)
        S = np.zeros((10, 14))
        S[np.arange(10), Q_INDEX] = 1.0
        S[:, 1] += self.m1
        self.S_u = S
        self.mem = _StepMemory()
        self.theta_m = 0.5 * (reference.theta_i + reference.theta_f)
        self._tick: tuple | None = None

    # ------------------------------------------------------------------ events
    def _start_step(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Recompute u_c and ξ_xyc so the outputs start at zero error (eq. 27)."""
        th = theta(q)
        dth = float(THETA_WEIGHTS @ dq)
        self.mem = _StepMemory(theta_start=th)
        if not self.correct_impacts or not dth > 1e-6:
            return
        qd, dqd = self.ref.h(th), self.ref.dh(th) * dth
        y3 = self.S_u @ (q - qd)
        dy3 = self.S_u @ (dq - dqd)
        xi, dxi = self._ankle_error(q, dq, qd, dqd)
        self.mem.u_c = Correction(th, self.theta_m, y3, dy3 / dth)
        self.mem.xi_c = Correction(th, self.theta_m, xi, dxi / dth)

    # ------------------------------------------------------------------ kinematics
    def _ankle_error(self, q, dq, qd, dqd) -> tuple[np.ndarray, np.ndarray]:
        """ξ_xy (eq. 13) and ξ̇_xy = (ω_d - ω)_xy of the frame after q13."""
        m, d, dd = self.chain.model, self.chain.data, self._data_d
        qp, qpd = self.chain.pin_configuration(q), self.chain.pin_configuration(qd)
        pin.forwardKinematics(m, d, qp, self.chain.pin_velocity(dq))
        pin.forwardKinematics(m, dd, qpd, self.chain.pin_velocity(dqd))
        R, Rd = d.oMi[self._ankle].rotation, dd.oMi[self._ankle].rotation
        w = R @ d.v[self._ankle].angular
        wd = Rd @ dd.v[self._ankle].angular
        return _orientation_error(R, Rd), (wd - w)[:2]

    # ------------------------------------------------------------------ the rows
    def rows(self, q: np.ndarray, dq: np.ndarray) -> Rows:
        """W, H (ZMP), W_s, H_s (swing ankle), W_j, H_j (partial joints) at (q, q̇)."""
        g = self.gains
        m, d, dd = self.chain.model, self.chain.data, self._data_d
        jid = self._ankle
        r = Rows()
        c = THETA_WEIGHTS
        th = float(c @ q)
        dth = float(c @ dq)
        h, dh, ddh = self.ref.h(th), self.ref.dh(th), self.ref.ddh(th)
        qp = np.concatenate([_XYZQUAT_ID, q])
        vp = np.concatenate([_ZERO6, dq])
        # --- dynamics: τ_full = M [0; q̈] + nle; root rows are the ground wrench on the
        # stance foot in the sole frame. crba fills the upper triangle, which holds M[:6, 6:].
        M = pin.crba(m, d, qp)
        nle = pin.nonLinearEffects(m, d, qp, vp)
        r.Mr, r.hr = M[:6, 6:].copy(), nle[:6].copy()
        # ZMP rows: moment about P = (px, py, 0): M_P = M_O - P × F
        p = self.ref.zmp(th)
        r.zmp_d = p
        r.W = np.array([r.Mr[3] - p[1] * r.Mr[2], r.Mr[4] + p[0] * r.Mr[2]])
        r.H = np.array([r.hr[3] - p[1] * r.hr[2], r.hr[4] + p[0] * r.hr[2]])
        # --- swing ankle: angular velocity, Jacobian and drift of the frame after q13
        pin.forwardKinematics(m, d, qp, vp, _ZERO20)
        pin.computeJointJacobians(m, d, qp)
        J = pin.getJointJacobian(m, d, jid, pin.LOCAL_WORLD_ALIGNED)[3:5, 6:]
        R = d.oMi[jid].rotation
        w = R @ d.v[jid].angular
        drift = R @ d.a[jid].angular
        # desired: q_d = h, q̇_d = h' θ̇, q̈_d = h'' θ̇² + h' θ̈
        dqd = dh * dth
        qpd = np.concatenate([_XYZQUAT_ID, h])
        pin.forwardKinematics(m, dd, qpd, np.concatenate([_ZERO6, dqd]),
                              np.concatenate([_ZERO6, ddh * (dth * dth)]))
        pin.computeJointJacobians(m, dd, qpd)
        Jd = pin.getJointJacobian(m, dd, jid, pin.LOCAL_WORLD_ALIGNED)[3:5, 6:]
        Rd = dd.oMi[jid].rotation
        wd = Rd @ dd.v[jid].angular
        drift_d = Rd @ dd.a[jid].angular  # includes J_d h'' θ̇²
        xi = _orientation_error(R, Rd)
        dxi = (wd - w)[:2]
        r.xi = xi
        # ξ̈ = ω̇_d - ω̇ = (J_d h') θ̈ + drift_d - J q̈ - drift;  θ̈ = cᵀ q̈
        xi_c, dxi_c, ddxi_c = self.mem.xi_c(th)
        r.Ws = np.outer(Jd @ dh - dxi_c, c) - J
        r.Hs = ((drift_d - drift)[:2] - ddxi_c * (dth * dth)
                + (g.K1 / g.eps) * (dxi - dxi_c * dth) + (g.K2 / g.eps**2) * (xi - xi_c))
        # --- partial joints: ü = S q̈; ü_d = S (h'' θ̇² + h' θ̈); ü_c = u_c'' θ̇² + u_c' θ̈
        S = self.S_u
        uc, duc, dduc = self.mem.u_c(th)
        y = S @ (q - h) - uc
        dy = S @ (dq - dqd) - duc * dth
        r.Wj = S - np.outer(S @ dh + duc, c)
        kd, kp = self._joint_gains
        r.Hj = -(S @ ddh + dduc) * (dth * dth) + kd * dy + kp * y
        return r

    def accelerations(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, Rows]:
        """q̈ = -A⁻¹ B (eq. 30–31)."""
        r = self.rows(q, dq)
        A, B = r.stack()
        try:
            ddq = -np.linalg.solve(A, B)
        except np.linalg.LinAlgError as e:
            raise SimulationFailed(f"wang2012: A (eq. 30) is singular at q={q}: {e}") from None
        return ddq, r

    def paper_torques(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, Rows, np.ndarray]:
        """Γ by the stance-chain inverse dynamics of the solved q̈ (eq. 1)."""
        ddq, r = self.accelerations(q, dq)
        qp = np.concatenate([_XYZQUAT_ID, q])
        tau = pin.rnea(self.chain.model, self.chain.data, qp, np.concatenate([_ZERO6, dq]),
                       np.concatenate([_ZERO6, ddq]))
        return tau[6:].copy(), r, ddq

    def reset(self, state: RobotState, stance) -> None:
        super().reset(state, stance)
        self._since_touchdown = None

    def on_touchdown(self, event) -> None:
        super().on_touchdown(event)
        self._since_touchdown = event.time

    def _settling(self, contacts: FootContacts, t: float) -> bool:
        """Whether the impact is still going on: the released sole still carries load, within
        ``release_window`` of the touchdown."""
        if self._since_touchdown is None:
            return False
        if t - self._since_touchdown > self.release_window:
            self._since_touchdown = None
            return False
        if t - self._since_touchdown < self.release_min - 1e-9:
            return True
        swing = "left" if self.stance == "right" else "right"
        c = contacts.get(swing) if contacts else None
        if c is not None and c.in_contact and c.force[2] > self.release_force:
            return True
        self._since_touchdown = None
        return False

    def _stance_unloaded(self, contacts: FootContacts) -> bool:
        """Whether the stance sole carries less than ``release_force`` (engines that detect
        contact only after overlap report none on the first tick; DART drops it for a tick)."""
        c = contacts.get(self.stance) if contacts else None
        return c is not None and not (c.in_contact and c.force[2] > self.release_force)

    def torques(self, state: RobotState, contacts: FootContacts, t: float) -> np.ndarray:
        q, dq = self.chain.joint_coordinates(state, self.stance)
        if self.transition == "settle" and (self._settling(contacts, t)
                                            or self._stance_unloaded(contacts)):
            # the engine's impact lasts a few ticks (the released sole is still pressed on the
            # ground): the corrections of eq. 26-27 start from the state once it has ended
            self._start_step(q, dq)
        tau_p, r, ddq = self.paper_torques(q, dq)
        self._tick = (state, q, r, ddq)
        return self.chain.paper_torques_to_canonical(tau_p, self.stance)

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Desired ZMP (sole frame and world), θ, q2 error, the model's ground wrench."""
        if self._tick is None:
            return {}
        state, q, r, ddq = self._tick
        c = self.chain.coordinates(state, self.stance)
        th = theta(q)
        return {"zmp_d": r.zmp_d, "zmp_d_world": zmp_world(c, r.zmp_d),
                "theta": np.array([th]), "q2_error": np.array([q[1] - self.ref.h(th)[1]]),
                "model_wrench": r.Mr @ ddq + r.hr}


@hookimpl
def stridelab_register_controllers(register) -> None:
    register("wang2012", Wang2012Controller)
