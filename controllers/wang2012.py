"""`wang2012`: the control law of §4 — ZMP controller, swing-ankle rotation controller and
partial joint-angle controller stacked into one torque law (eq. 30–31, torques by eq. 1).

Everything comes from the controller's own stance-chain model (`core.stance.StanceChain`) in
the paper's coordinates, rooted at the stance sole, which the law assumes flat and fixed:

* ZMP rows (eq. 3–6, 11): the ground wrench on the stance foot is affine in q̈ — the root
  rows of the stance-chain dynamics, F = M_r q̈ + h_r — so the horizontal moment about
  P = ZMP_d(θ) is W q̈ + H.
* Swing-ankle rows (eq. 12–17, 28): ξ from the orientation of the frame after q13 against the
  same frame at q_d = h_d(θ); ω̇ = J_ω q̈ + drift, and ω̇_d = J_ω(q_d) q̈_d + drift_d with
  q̈_d = h'' θ̇² + h' θ̈, θ̈ = −(q̈3 + q̈4/2) on our axes: affine in q̈.
* Partial joint rows (eq. 19–22, 29): u = Q + M1 q2 tracks u_d(θ) + u_c(θ).

The paper builds W, H, W_s, H_s by calling Newton–Euler with unit accelerations (eq. 4–5,
B.3–B.4); the closed forms here (CRBA, nonlinear effects, Jacobians, drift terms) give the
same numbers — `tests/test_wang2012.py` checks it on hypothesis-chosen states.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesv as _dgesv

from ..core.errors import InvalidParameter, SimulationFailed
from ..core.hookspecs import hookimpl
from ..core.plant import FootContacts
from ..core.robot import RobotParams
from ..core.stance import Q_INDEX, THETA_WEIGHTS, StanceChain, theta
from ..core.state import RobotState
from .reference import (
    Correction,
    PathController,
    ReferencePath,
    SteeringCorrection,
)

try:  # the compiled row assembly (controllers/_wang2012_kernel.pyx); numpy otherwise
    from . import _wang2012_kernel as _kernel
except ImportError:  # pragma: no cover - not built (no C compiler)
    _kernel = None
if getattr(_kernel, "API", None) != 3:  # not built, or a stale build
    _kernel = None

_XYZQUAT_ID = np.array([0.0, 0, 0, 0, 0, 0, 1])

#: The law this issue adds over the paper's (issue 20), as `Wang2012Controller` parameters
#: (``--param`` each, or ``controller_params=ROBUST_LAW``): the joint rates projected onto
#: a resting stance sole (the impact transient), torques scaled by the measured mass ratio
#: (0.1 s), and the event-based speed correction through ZMP_d (model error). The paper's
#: law is every one of them at its default.
ROBUST_LAW = {
    "velocity": "projected",
    "mass_feedback": 0.1,
    "speed_gain": 0.1,
    "speed_integral": 0.05,
}

#: the joint rates the law runs on (`Wang2012Controller`'s ``velocity``)
VELOCITIES = ("measured", "projected")


def _orientation_error(R: np.ndarray, Rd: np.ndarray) -> np.ndarray:
    """ξ_xy of eq. (13): ½ Σ_k r_k × r_k^d = ½ vex(R_d Rᵀ − R R_dᵀ), first two components."""
    S = Rd @ R.T
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0]])


@dataclass(frozen=True)
class Wang2012Gains:
    """Gains of eq. (16)/(28) (K1, K2) and (21)/(29) (Kd, Kp) with the time scale ε.

    The paper does not print its values. Ours: each output error obeys
    ÿ + (K/ε) ẏ + (Kp/ε²) y = 0; K1 = Kd = 2, K2 = Kp = 1 make it critically damped with
    both poles at -1/ε; ε = 0.03 s puts them at -33 rad/s, 1/25 of a 0.75 s step and
    far below the control rate. The stance-ankle-yaw row is slower (``eps_yaw`` = 0.2 s,
    poles at -5 rad/s): its torque is the ground's yaw moment, which the sole can only
    resist by friction (about 26 N m here). These are the values `stridelab walk` uses and
    the ones the default M1 and every walking figure in README.md were measured with.
    """

    K1: float = 2.0
    K2: float = 1.0
    Kd: float = 2.0
    Kp: float = 1.0
    eps: float = 0.03
    #: time scale of the first partial-joint row only (u1 = q1 + M1(1,1) q2, the stance ankle
    #: yaw, whose torque the sole must resist by friction alone); None: ``eps``
    eps_yaw: float | None = 0.2

    def __post_init__(self) -> None:
        for k in ("K1", "K2", "Kd", "Kp", "eps"):
            v = getattr(self, k)
            if not (v > 0 and np.isfinite(v)):
                raise InvalidParameter(k, v, "must be positive and finite")
        if self.eps_yaw is not None and not (self.eps_yaw > 0 and np.isfinite(self.eps_yaw)):
            raise InvalidParameter("eps_yaw", self.eps_yaw, "must be positive and finite, or None")
        # the gains K/ε and K/ε² (eq. 16, 21, 29) must be numbers too: an ε of 1e-160 made
        # Kp/ε² infinite (the run then diverged at once), 1e-200 divided by zero, and 1e200
        # overflowed ε² (gains of exactly 0)
        for name, e, (kd, kp) in (
            ("eps", self.eps, (max(self.K1, self.Kd), max(self.K2, self.Kp))),
            ("eps_yaw", self.eps_yaw, (self.Kd, self.Kp)),
        ):
            if e is None:
                continue
            with np.errstate(over="ignore", divide="ignore", under="ignore"):
                e2 = np.float64(e) ** 2
                ok = 0.0 < e2 < np.inf and np.isfinite(kd / np.float64(e)) and kp / e2 < np.inf
            if not ok:
                raise InvalidParameter(
                    name, e, "out of range: eps^2 and the gains K/eps, K/eps^2 must be finite"
                )

    def joint_gains(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-row (Kd/ε, Kp/ε²) of the 10 partial-joint rows (eq. 29)."""
        e = np.full(10, self.eps)
        if self.eps_yaw is not None:
            e[0] = self.eps_yaw
        return self.Kd / e, self.Kp / e**2


#: The M1 `stridelab walk` uses by default (paper indexing 1..10), found for the shipped
#: gait by simulation (`analysis.m1_search`, CMA-ES over the 10 entries): each candidate
#: walked 6 steps on the Pinocchio backend from 1.5 times the paper's perturbation (§6.2),
#: scored on how far it got and its last q2 errors, with penalties on the ideal restricted
#: Poincaré map's spectral radius above 0.85 and on its transient gain (`analysis.poincare`).
#: It has spectral radius 0.89 and transient gain 1.37 and, measured at each engine's walk
#: defaults, walks 20 steps on all three engines from the gait's start, from 1, 1.5 and 2
#: times the paper's perturbation and from four small ones (README.md).
WALKING_M1 = {
    1: 2.145,
    2: 0.4671,
    3: 1.0063,
    4: 0.6779,
    5: 0.0237,
    6: -0.3537,
    7: -1.2449,
    8: 1.5365,
    9: 1.1715,
    10: -1.3252,
}


def parse_m1(m1) -> np.ndarray:
    """M1 (10 entries, paper indexing 1..10) from an array or {index: value} mapping;
    ``"default"`` is `WALKING_M1`, None is M1 = 0."""
    if m1 is None:
        return np.zeros(10)
    if isinstance(m1, str):
        if m1 != "default":
            raise InvalidParameter(
                "M1",
                m1,
                "valid: 'default' (wang2012.WALKING_M1), None "
                "(M1 = 0), 10 entries or a {row: value} mapping",
            )
        m1 = WALKING_M1
    if isinstance(m1, dict):
        out = np.zeros(10)
        for k, v in m1.items():
            i = int(k)
            if not 1 <= i <= 10:
                raise InvalidParameter(f"M1({i},1)", v, "row index must be in 1..10")
            if not np.isfinite(float(v)):
                raise InvalidParameter(f"M1({i},1)", v, "must be finite")
            out[i - 1] = float(v)
        return out
    a = np.asarray(m1, float).reshape(-1)
    if a.shape != (10,):
        raise InvalidParameter("M1", m1, "needs 10 entries (u = Q + M1 q2, eq. 19)")
    if not np.all(np.isfinite(a)):
        raise InvalidParameter("M1", m1, "entries must be finite")
    return a


@dataclass
class _StepMemory:
    """Per-step data fixed at each impact: the corrections u_c and ξ_xyc; and the
    event-based steering term u_s (eq. 44), zero from the impact until it is set at the
    section (`Wang2012Controller.set_steering`)."""

    u_c: Correction = field(default_factory=lambda: Correction.zero(10))
    xi_c: Correction = field(default_factory=lambda: Correction.zero(2))
    u_s: SteeringCorrection = field(default_factory=lambda: SteeringCorrection.zero(10))
    theta_start: float = 0.0
    #: the speed correction's ZMP_d shift along the sole's x for this step (m), from θ_s
    zmp_shift: float = 0.0
    zmp_shift_from: float = float("inf")
    #: whether the Poincaré section has been crossed in this step (the speed correction)
    section_seen: bool = False


#: the ramp (rad of θ) over which the speed correction's ZMP shift goes from 0 to its value
#: (3 s² − 2 s³: ZMP_d, which enters the rows by value only, stays continuous)
ZMP_SHIFT_RAMP = 0.05


class Rows:
    """The affine rows of the three controllers at one state (W q̈ + H = 0 each). W, H, Ws,
    Hs, Wj, Hj, A, B are views of the controller's buffers, overwritten by its next `rows`
    call; Mr, hr, xi, zmp_d are the row's own; theta is θ and h is h_d(θ) they were built at
    (read h only: it may be the reference's memo)."""

    __slots__ = ("Mr", "hr", "xi", "zmp_d", "theta", "h", "A", "B")

    @property
    def W(self) -> np.ndarray:
        return self.A[:2]

    @property
    def H(self) -> np.ndarray:
        return self.B[:2]

    @property
    def Ws(self) -> np.ndarray:
        return self.A[2:4]

    @property
    def Hs(self) -> np.ndarray:
        return self.B[2:4]

    @property
    def Wj(self) -> np.ndarray:
        return self.A[4:]

    @property
    def Hj(self) -> np.ndarray:
        return self.B[4:]


class _NumpyLaw:
    """The numpy twin of the compiled `_wang2012_kernel.Law` (same construction, same calls,
    the same numbers to round-off: tests/test_wang2012.py compares the two); `rows` uses it
    where the kernel is not built, or when asked (``compiled=False``)."""

    def __init__(
        self, M, nle, J, Jd, R, Rd, support, S, c, k1, k2, kd, kp, A, B, xi, qp, vp, qpd, vpd, apd
    ) -> None:
        self.M, self.nle, self.J, self.Jd, self.R, self.Rd = M, nle, J, Jd, R, Rd
        self.support, self.S, self.c, self.k1, self.k2, self.kd, self.kp = (
            support,
            S,
            c,
            k1,
            k2,
            kd,
            kp,
        )
        self.A, self.B, self.xi = A, B, xi
        self.qp, self.vp, self.qpd, self.vpd, self.apd = qp, vp, qpd, vpd, apd

    def state(self, q, dq) -> tuple[float, float]:
        self.q, self.dq = q, dq
        self.qp[7:] = q
        self.vp[6:] = dq
        return float(self.c @ q), float(self.c @ dq)

    def desired(self, h, dh, ddh, dth: float) -> None:
        self.h, self.dh, self.ddh = h, dh, ddh
        self.qpd[7:] = h
        self.vpd[6:] = dh * dth
        self.apd[6:] = ddh * (dth * dth)

    def _angular_rows(self, J) -> np.ndarray:
        """Rows x, y of the frame after q13's angular Jacobian over q1..q14 (zero past its
        support)."""
        out = np.zeros((2, 14))
        out[:, : self.support] = J[3:5, 6 : 6 + self.support]
        return out

    def assemble(self, w, wd, acc, accd, px, py, u_c, xi_c) -> None:
        c, A, B, xi = self.c, self.A, self.B, self.xi
        q, dq, h, dh, ddh = self.q, self.dq, self.h, self.dh, self.ddh
        th, dth = float(c @ q), float(c @ dq)
        Mr, hr = self.M[:6, 6:], self.nle[:6]
        # ZMP rows: moment about P = (px, py, 0): M_P = M_O - P × F
        A[0] = Mr[3] - py * Mr[2]
        A[1] = Mr[4] + px * Mr[2]
        B[0] = hr[3] - py * hr[2]
        B[1] = hr[4] + px * hr[2]
        # ξ̈ = ω̇_d - ω̇ = (J_d h') θ̈ + drift_d - J q̈ - drift;  θ̈ = cᵀ q̈
        dqd = dh * dth
        dth2 = dth * dth
        xi[:] = _orientation_error(self.R, self.Rd)
        dxi = (wd - w)[:2]
        xic, dxic, ddxic = xi_c(th)
        Ws = A[2:4]
        np.multiply((self._angular_rows(self.Jd) @ dh - dxic)[:, None], c, out=Ws)
        Ws -= self._angular_rows(self.J)
        B[2:4] = (
            (accd - acc)[:2] - ddxic * dth2 + self.k1 * (dxi - dxic * dth) + self.k2 * (xi - xic)
        )
        # partial joints: ü = S q̈; ü_d = S (h'' θ̇² + h' θ̈); ü_c = u_c'' θ̇² + u_c' θ̈
        S = self.S
        uc, duc, dduc = u_c(th)
        y = S @ (q - h) - uc
        dy = S @ (dq - dqd) - duc * dth
        Wj = A[4:]
        np.multiply((S @ dh + duc)[:, None], c, out=Wj)
        np.subtract(S, Wj, out=Wj)
        B[4:] = -(S @ ddh + dduc) * dth2 + self.kd * dy + self.kp * y

    def solve(self, ddq) -> int:
        _, _, x, info = _dgesv(self.A, self.B)
        ddq[:] = -x
        return info


class Wang2012Controller(PathController):
    """The paper's walking law. ``reference`` gives h_d(θ) and ZMP_d(θ) (default: the shipped
    `controllers.reference_gait.ReferenceGait`); ``m1`` the 10 entries of M1 (paper indexing;
    ``"default"`` is `WALKING_M1`; None is M1 = 0, unstable for the shipped gait);
    ``gains`` a `Wang2012Gains` (default: the walking gains of `stridelab walk`); ``eps``,
    ``eps_yaw`` replace its ε and ε_yaw (0 for ``eps_yaw``: the paper's single ε).

    ``transition``, ``rest_speed``, ``rest_window``: when the impact corrections are fixed
    (`controllers.reference.PathController`).

    ``mass_feedback``: None (the paper's law) or a time constant (s). The law then scales its
    torques by α̂, the ratio of the measured vertical ground force (both soles) to the one its
    model predicted for the last tick (the root row of eq. 1, M_r q̈ + h_r), each low-passed
    with that time constant, leaving out the landings (the rest window after a touchdown and
    any tick with a sole force above 3 m g: impulses). A plant whose masses and inertias
    are α times the model's needs exactly α times the model's torques for the same q̈, and
    the ZMP rows (eq. 11), homogeneous in mass, give that same q̈; a payload is carried
    approximately (every joint scaled alike). ``mass_ratio`` is the current α̂.

    ``velocity``: the joint rates the law runs on. ``"measured"`` (the paper's law): the
    measured q̇, whatever the stance sole does. ``"projected"``: q̇ projected onto the law's
    own model, a stance sole at rest — the plastic 6D impact of eq. (7) applied to the
    measured state in the stance chain, q̇⁺ = q̇ + M_jj⁻¹ M_jr v_sole (the joint rows of
    M Δv = Jᵀ Λ carry no impulse). While the sole rests (|v_sole| ~ 1e-3 on every engine)
    this moves q̇ by as little; during an engine's 1–3 tick impact, when the landing sole
    still turns at 1–5 rad/s and θ̇ reads −0.06 instead of 1.2 (measured, pybullet), it
    gives the rates the impact is about to produce, to which the corrections of eq. (26–27)
    are fitted (docs/impact_transient.png, analysis/impact_transient.py)."""

    name = "wang2012"
    walks = True
    default_params = {
        "reference": None,
        "m1": None,
        "gains": None,
        "eps": None,
        "eps_yaw": None,
        "correct_impacts": True,
        "transition": "rest",
        "rest_speed": 0.02,
        "rest_window": 0.01,
        "velocity": "measured",
        "mass_feedback": None,
        "speed_gain": None,
        "speed_integral": 0.0,
        "zmp_shift_max": 0.01,
        "joint_noise": 0.0,
        "rate_noise": 0.0,
        "noise_seed": 0,
    }

    def __init__(
        self,
        robot: RobotParams,
        reference: ReferencePath | None = None,
        m1=None,
        gains: Wang2012Gains | None = None,
        correct_impacts: bool = True,
        transition: str = "rest",
        rest_speed: float = 0.02,
        rest_window: float = 0.01,
        eps: float | None = None,
        eps_yaw: float | None = None,
        velocity: str = "measured",
        mass_feedback: float | None = None,
        speed_gain: float | None = None,
        speed_integral: float = 0.0,
        zmp_shift_max: float = 0.01,
        joint_noise: float = 0.0,
        rate_noise: float = 0.0,
        noise_seed: int = 0,
    ) -> None:
        super().__init__(robot, transition, rest_speed, rest_window)
        if velocity not in VELOCITIES:
            raise InvalidParameter("velocity", velocity, f"valid: {', '.join(VELOCITIES)}")
        self.velocity = velocity
        if mass_feedback is not None:
            try:
                mass_feedback = float(mass_feedback)
            except (TypeError, ValueError):
                raise InvalidParameter(
                    "mass_feedback",
                    mass_feedback,
                    "a time constant in s (> 0), or None for the paper's law",
                ) from None
            if not (mass_feedback > 0 and np.isfinite(mass_feedback)):
                raise InvalidParameter(
                    "mass_feedback",
                    mass_feedback,
                    "a time constant in s (> 0), or None for the paper's law",
                )
        #: time constant (s) of the measured mass ratio (None: the paper's law, ratio 1)
        self.mass_feedback = mass_feedback
        self._weight_model = robot.total_mass * 9.81
        self.mass_ratio = 1.0
        for k, v in (
            ("speed_gain", speed_gain),
            ("speed_integral", speed_integral),
            ("zmp_shift_max", zmp_shift_max),
        ):
            if v is None and k == "speed_gain":
                continue
            try:
                ok = float(v) >= 0 and np.isfinite(float(v))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise InvalidParameter(
                    k,
                    v,
                    "a number >= 0 (m per rad/s; zmp_shift_max: m)"
                    + (", or None for the paper's law" if k == "speed_gain" else ""),
                )
        #: the event-based speed correction (None: the paper's law): at the section, ZMP_d
        #: moves along the sole by δ = speed_gain e + speed_integral Σe (m), e the θ̇ error
        self.speed_gain = None if speed_gain is None else float(speed_gain)
        self.speed_integral = float(speed_integral)
        self.zmp_shift_max = float(zmp_shift_max)
        #: per section crossed: θ̇ error, the shift asked and the one applied (saturated)
        self.speed_log: list[dict] = []
        self._speed_sum = 0.0
        for k, v in (("joint_noise", joint_noise), ("rate_noise", rate_noise)):
            try:
                ok = float(v) >= 0 and np.isfinite(float(v))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise InvalidParameter(k, v, "a number >= 0 (rad, rad/s)")
        #: sensor noise: each tick the law reads every joint angle and rate off by a uniform
        #: draw in ±joint_noise (rad) and ±rate_noise (rad/s), seeded by ``noise_seed`` at reset
        self.joint_noise, self.rate_noise = float(joint_noise), float(rate_noise)
        self.noise_seed = int(noise_seed)
        self._rng = np.random.default_rng(self.noise_seed)
        if eps is not None or eps_yaw is not None:  # ε, ε_yaw over ``gains`` (default gains)
            base = gains or Wang2012Gains()
            try:
                e = base.eps if eps is None else float(eps)
                ey = base.eps_yaw if eps_yaw is None else (float(eps_yaw) or None)
            except (TypeError, ValueError):
                raise InvalidParameter("eps/eps_yaw", (eps, eps_yaw), "must be numbers") from None
            gains = Wang2012Gains(base.K1, base.K2, base.Kd, base.Kp, e, ey)
        if reference is None:
            from .reference_gait import ReferenceGait

            reference = ReferenceGait.load()
        self.ref = reference
        self.m1 = parse_m1(m1)
        self.gains = gains or Wang2012Gains()
        self._joint_gains = self.gains.joint_gains()
        self.correct_impacts = correct_impacts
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
        #: the Poincaré section θ* = 0.4 θ_i + 0.6 θ_f (§5.1), where the steering term starts
        self.theta_section = 0.4 * reference.theta_i + 0.6 * reference.theta_f
        #: θ̇ of the reference at the section (the speed correction's target)
        self.dtheta_section = self._reference_rate(self.theta_section)
        self._tick: tuple | None = None
        self._k1 = self.gains.K1 / self.gains.eps
        self._k2 = self.gains.K2 / self.gains.eps**2
        # buffers of the per-tick computation (the law runs every millisecond)
        self._qp = np.concatenate([_XYZQUAT_ID, np.zeros(14)])
        self._qpd = self._qp.copy()
        self._vp, self._vpd, self._apd, self._ap, self._a0 = (np.zeros(20) for _ in range(5))
        self._A, self._B, self._xi = np.zeros((14, 14)), np.zeros(14), np.zeros(2)
        self._bind_law()

    #: the attributes bound to this controller's Pinocchio data and buffers (views into
    #: ``chain.data`` and ``_data_d``, the laws holding them): a copy or an unpickled
    #: controller drops them and binds its own (`_bind_law`)
    _BOUND = ("_M", "_nle", "_R", "_Rd", "_numpy_law", "_compiled_law", "_law", "_ref_at")

    def _bind_law(self, compiled: bool = True) -> None:
        """Bind the law's numbers to ``chain.data``, ``_data_d`` and the buffers, and build
        the numpy and (if built) compiled laws on them; ``compiled=False`` runs the numpy one.
        `__init__` calls it, and `__setstate__` after a copy or unpickling."""
        self._ref_at = getattr(self.ref, "at", None)
        # the law's numbers, in Pinocchio's storage (overwritten in place by each call): M and
        # nle of crba and nonLinearEffects, the joint Jacobians and the frame after q13's
        # rotations, at q and at h_d(θ)
        m, d, dd = self.chain.model, self.chain.data, self._data_d
        self._M, self._nle = d.M, d.nle
        self._R, self._Rd = d.oMi[self._ankle].rotation, dd.oMi[self._ankle].rotation
        # the joints q1..q_n before that frame (its support): q14 moves the sole, not the frame
        cols = sorted(m.joints[j].idx_v - 6 for j in m.supports[self._ankle] if j > 1)
        if cols != list(range(len(cols))):
            raise AssertionError(f"the swing-ankle frame's support is not q1..q_n: {cols}")
        bound = (
            self._M,
            self._nle,
            d.J,
            dd.J,
            self._R,
            self._Rd,
            len(cols),
            self.S_u,
            THETA_WEIGHTS,
            self._k1,
            self._k2,
            *self._joint_gains,
            self._A,
            self._B,
            self._xi,
            self._qp,
            self._vp,
            self._qpd,
            self._vpd,
            self._apd,
        )
        self._numpy_law = _NumpyLaw(*bound)
        self._compiled_law = None if _kernel is None else _kernel.Law(*bound)
        self._law = (compiled and self._compiled_law) or self._numpy_law

    def __getstate__(self) -> dict:
        """Everything but the bound objects (`_BOUND`: the compiled law cannot be pickled, and
        a copied numpy law would hold arrays detached from the copy's Pinocchio data); which
        law was in use is kept."""
        state = self.__dict__.copy()
        state["_law_compiled"] = (
            self._compiled_law is not None and state.get("_law") is self._compiled_law
        )
        for k in self._BOUND:
            state.pop(k, None)
        return state

    def __setstate__(self, state: dict) -> None:
        state = dict(state)
        compiled = state.pop("_law_compiled", True)
        self.__dict__.update(state)
        self._bind_law(compiled)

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

    def _reference_rate(self, th: float) -> float | None:
        """θ̇ of the reference motion at θ (None if the reference has no time law)."""
        f, g = getattr(self.ref, "dq_of_time", None), getattr(self.ref, "time_of_theta", None)
        if f is None or g is None:
            return None
        return float(THETA_WEIGHTS @ np.asarray(f(g(th)), float))

    def _speed_section(self, th: float, dth: float) -> None:
        """The event-based speed correction, once per step at θ*: set ZMP_d's shift."""
        self.mem.section_seen = True
        if self.dtheta_section is None:
            raise InvalidParameter(
                "speed_gain",
                self.speed_gain,
                "needs a reference with a time law (dq_of_time, time_of_theta) for its target θ̇",
            )
        e = dth - self.dtheta_section
        self._speed_sum += e
        ask = self.speed_gain * e + self.speed_integral * self._speed_sum
        d = float(np.clip(ask, -self.zmp_shift_max, self.zmp_shift_max))
        self.mem.zmp_shift, self.mem.zmp_shift_from = d, th
        self.speed_log.append(
            {"theta": th, "dtheta_error": e, "asked": ask, "shift": d, "saturated": d != ask}
        )

    def set_steering(self, beta, theta_s: float | None = None) -> None:
        """Set β (10 entries, in the stance chain's coordinates: mirrored for left stance like
        every output) for the rest of this step: u_s of eq. (44)–(45) from θ_s (default the
        section θ*) to θ_f. The next impact clears it. β = 0 leaves the law as it is."""
        beta = np.asarray(beta, float).reshape(-1)
        if beta.shape != (10,) or not np.all(np.isfinite(beta)):
            raise InvalidParameter("beta", beta, "needs 10 finite entries (one per output u)")
        ts = self.theta_section if theta_s is None else float(theta_s)
        self.mem.u_s = SteeringCorrection(ts, self.ref.theta_f, beta)

    def skip_corrections(self) -> None:
        """Make the impact corrections of the current step inactive (a run started past
        mid-step, e.g. on the Poincaré section, where eq. 27 has them zero)."""
        self.mem.u_c.active = False
        self.mem.xi_c.active = False

    def start_step(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Begin a step from the post-impact paper coordinates (q, q̇): the corrections of
        eq. (27) are fitted to them and u_s is cleared."""
        self._start_step(np.asarray(q, float), np.asarray(dq, float))

    def ankle_error(self, q, dq, qd, dqd) -> tuple[np.ndarray, np.ndarray]:
        """ξ_xy (eq. 13) and ξ̇_xy of the swing ankle at (q, q̇) against (q_d, q̇_d)."""
        return self._ankle_error(q, dq, qd, dqd)

    @property
    def swing_ankle_joint(self) -> int:
        """Joint id, in ``chain.model``, of the frame after q13 (the swing-ankle rows')."""
        return self._ankle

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
    def rows(self, q: np.ndarray, dq: np.ndarray, compiled: bool | None = None) -> Rows:
        """W, H (ZMP), W_s, H_s (swing ankle), W_j, H_j (partial joints) at (q, q̇), and the
        stacked A, B of eq. (30) (``r.A``, ``r.B``; see `Rows` for what the next call reuses).

        Pinocchio computes the model terms; the rows are assembled by the compiled kernel
        (controllers/_wang2012_kernel.pyx) when it is built, else by numpy (``compiled``
        forces one or the other: False for numpy, True raises if the kernel is missing)."""
        if compiled is None:
            law = self._law
        elif not compiled:
            law = self._numpy_law
        elif self._compiled_law is None:
            raise SimulationFailed(
                "the compiled wang2012 kernel is not built (pip install -e . builds it)"
            )
        else:
            law = self._compiled_law
        m, d, dd = self.chain.model, self.chain.data, self._data_d
        jid = self._ankle
        r = Rows()
        th, dth = law.state(q, dq)  # q, q̇ into the configuration; θ = cᵀq, θ̇ = cᵀq̇
        ref = self.ref
        if self._ref_at is not None:  # the shipped gait's one-call query
            h, dh, ddh, px, py = self._ref_at(th)
            p = np.array((px, py))
        else:
            h, dh, ddh = ref.h(th), ref.dh(th), ref.ddh(th)
            p = ref.zmp(th)
            px, py = float(p[0]), float(p[1])
        mem = self.mem
        if self.speed_gain is not None:
            if not mem.section_seen and th >= self.theta_section:
                self._speed_section(th, dth)
            if th > mem.zmp_shift_from:
                s = min(1.0, (th - mem.zmp_shift_from) / ZMP_SHIFT_RAMP)
                px = px + mem.zmp_shift * s * s * (3.0 - 2.0 * s)
                p = np.array((px, py))
        r.zmp_d, r.theta, r.h = p, th, h
        qp, vp = self._qp, self._vp
        # --- dynamics: τ_full = M [0; q̈] + nle; root rows are the ground wrench on the
        # stance foot in the sole frame. crba fills the upper triangle, which holds M[:6, 6:].
        pin.crba(m, d, qp)
        pin.nonLinearEffects(m, d, qp, vp)
        r.Mr, r.hr = self._M[:6, 6:].copy(), self._nle[:6].copy()
        # --- swing ankle: angular velocity, Jacobian and drift of the frame after q13, at
        # the state and at q_d = h, q̇_d = h' θ̇, q̈_d(θ̈ = 0) = h'' θ̇²
        pin.forwardKinematics(m, d, qp, vp, self._a0)
        pin.computeJointJacobians(m, d)  # on the placements forwardKinematics just computed
        w = pin.getVelocity(m, d, jid, pin.LOCAL_WORLD_ALIGNED).angular
        drift = pin.getAcceleration(m, d, jid, pin.LOCAL_WORLD_ALIGNED).angular
        law.desired(h, dh, ddh, dth)
        pin.forwardKinematics(m, dd, self._qpd, self._vpd, self._apd)
        pin.computeJointJacobians(m, dd)
        wd = pin.getVelocity(m, dd, jid, pin.LOCAL_WORLD_ALIGNED).angular
        drift_d = pin.getAcceleration(m, dd, jid, pin.LOCAL_WORLD_ALIGNED).angular  # J_d h'' θ̇²
        law.assemble(w, wd, drift, drift_d, px, py, mem.u_c, mem.xi_c)
        A, B, xi = self._A, self._B, self._xi
        us = self.mem.u_s
        if us.active and th > us.theta_s:
            # eq. (43): y3cs = u − u_d − u_c − u_s, so ü_s = u_s'' θ̇² + u_s' θ̈ joins the rows
            # like u_c does; added after the assembly so that β = 0 is the plain law, bit for bit
            s0, s1, s2 = us(th)
            kd, kp = self._joint_gains
            A[4:] -= np.outer(s1, THETA_WEIGHTS)
            B[4:] -= s2 * (dth * dth) + kd * (s1 * dth) + kp * s0
        r.xi = xi.copy()
        r.A, r.B = A, B
        return r

    def accelerations(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, Rows]:
        """q̈ = -A⁻¹ B (eq. 30–31), by LAPACK dgesv (the kernel's call when it is built)."""
        r = self.rows(q, dq)
        ddq = np.empty(14)
        info = self._law.solve(ddq)
        if info != 0:
            raise SimulationFailed(
                f"wang2012: A (eq. 30) is singular at q={q} (LAPACK dgesv info {info})"
            )
        return ddq, r

    def paper_torques(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, Rows, np.ndarray]:
        """Γ by the stance-chain inverse dynamics of the solved q̈ (eq. 1)."""
        ddq, r = self.accelerations(q, dq)
        ap = self._ap
        ap[6:] = ddq
        tau = pin.rnea(self.chain.model, self.chain.data, self._qp, self._vp, ap)
        return tau[6:].copy(), r, ddq

    def _fit_velocity(self, c) -> np.ndarray:
        if self.velocity == "projected":
            return self.project_velocity(c.q, c.dq, c.sole_pose, c.sole_twist)
        return c.dq

    def project_velocity(
        self, q: np.ndarray, dq: np.ndarray, sole_pose: pin.SE3, sole_twist: np.ndarray
    ) -> np.ndarray:
        """q̇ after a plastic impact that stops the stance sole (eq. 7 in the stance chain):
        q̇ + M_jj⁻¹ M_jr v_r, with v_r the sole's twist in its own frame (``sole_twist``:
        world axes, as `StanceCoordinates` has it)."""
        m, d = self.chain.model, self.chain.data
        qp = self._qp
        qp[7:] = q
        M = pin.crba(m, d, qp)  # upper triangle: M[:6, 6:] is M_rj
        R = sole_pose.rotation
        vr = np.concatenate([R.T @ sole_twist[:3], R.T @ sole_twist[3:]])
        Mjj = np.triu(M[6:, 6:]) + np.triu(M[6:, 6:], 1).T
        return dq + np.linalg.solve(Mjj, M[:6, 6:].T @ vr)

    def reset(self, state: RobotState, stance) -> None:
        super().reset(state, stance)
        self.mass_ratio = 1.0
        self.speed_log, self._speed_sum = [], 0.0
        self._rng = np.random.default_rng(self.noise_seed)
        self._fz_meas = self._fz_model = self._weight_model
        self._fz_last: float | None = None
        self._t_last: float | None = None

    def _update_mass_ratio(self, contacts: FootContacts | None, t: float) -> None:
        """α̂ from the ground force the last step produced against what the model predicted
        for it (`mass_feedback`)."""
        last, self._fz_last = self._fz_last, None
        t_last, self._t_last = self._t_last, t
        if contacts is None or last is None or t_last is None or self._landing_since is not None:
            return
        fz = [contacts[s].force[2] for s in ("right", "left") if contacts[s].in_contact]
        if not fz or max(fz) > 3.0 * self._weight_model or last < 0.3 * self._weight_model:
            return  # an impulse, a foot in the air, or a model force too small to divide by
        a = min(1.0, (t - t_last) / self.mass_feedback)
        self._fz_meas += a * (float(sum(fz)) - self._fz_meas)
        self._fz_model += a * (last - self._fz_model)
        self.mass_ratio = self._fz_meas / self._fz_model

    def torques(self, state: RobotState, contacts: FootContacts, t: float) -> np.ndarray:
        if self.joint_noise or self.rate_noise:  # what the law's sensors read
            n = state.q.shape[0]
            state = state.replace(
                q=state.q + self._rng.uniform(-self.joint_noise, self.joint_noise, n),
                dq=state.dq + self._rng.uniform(-self.rate_noise, self.rate_noise, n),
            )
        self._follow_landing(state, t)
        if self.mass_feedback is not None:
            self._update_mass_ratio(contacts, t)
        if self.velocity == "projected":
            c = self.chain.coordinates(state, self.stance)
            q, dq = c.q, self.project_velocity(c.q, c.dq, c.sole_pose, c.sole_twist)
        else:
            q, dq = self.chain.joint_coordinates(state, self.stance)
        tau_p, r, ddq = self.paper_torques(q, dq)
        self._tick = (state, q, r, ddq)
        if self.mass_feedback is not None:
            self._fz_last = float(r.Mr[2] @ ddq + r.hr[2])
            tau_p = tau_p * self.mass_ratio
        return self.chain.paper_torques_to_canonical(tau_p, self.stance)

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Desired ZMP (stance-sole frame; the run's trajectory derives ``zmp_d_world`` from
        it, `core.trajectory.Recorder.freeze`), θ, q2 error, the model's ground wrench."""
        if self._tick is None:
            return {}
        state, q, r, ddq = self._tick
        out = {
            "zmp_d": r.zmp_d,
            "theta": np.array([r.theta]),
            "q2_error": np.array([q[1] - r.h[1]]),
            "model_wrench": r.Mr @ ddq + r.hr,
        }
        if self.mass_feedback is not None:
            out["mass_ratio"] = np.array([self.mass_ratio])
        return out


@hookimpl
def stridelab_register_controllers(register) -> None:
    register("wang2012", Wang2012Controller)
