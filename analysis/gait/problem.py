"""The gait design as a nonlinear program: variables, joint polynomials, cost and constraints.

One step in right stance, s = t/T in [0, 1], T = step_length / speed. The 70 variables are

    x = [q_f (14), q̇_f T (14), via-points q(1/4), q(1/2), q(3/4) (3 x 14)],

and each joint is the degree-6 polynomial in s through q(0) = q_i, q'(0) = q̇_i T, the three
via-points, q(1) = q_f, q'(1) = q̇_f T, where the initial state is the impact-mapped,
relabelled final state, q_i = E q_f, q̇_i = E Δ(q_f) q̇_f (eq. 7): the gait is periodic by
construction. Everything is evaluated in the right-stance chain (`core.stance.StanceChain`)
with the stance sole at the identity; the ground wrench is the root rows of its RNEA.

Cost: ∫₀ᵀ |Γ|² dt / step_length (Simpson on the samples); the objective adds the small
regulariser ``smoothing`` ∫₀ᵀ |q̈|² dt / step_length (`GaitParams`). Constraints
(``ineq >= 0``, each scaled to O(1)) at the samples s_k = k/N, k = 0..N: ZMP inside the sole
with a margin, normal force, friction cone, torque, joint position and speed limits, θ
strictly monotonic (in the direction that moves the hip forward), torso roll/pitch/yaw, the
four leg yaw joints, least knee bend, swing-sole corners above a clearance profile and below
a height, swing-sole roll/pitch, lateral gap between the soles; at the end: the 6D landing
pose (``eq``), the landing sole's corners moving down, not too fast, the impulse's normal
part, cone and centre of pressure, the released sole's four corners moving up.

The optimiser's margins are a little tighter than the acceptance thresholds (`TIGHTEN`) so that
the dense re-check (`gait/check.py`) between samples still meets the thresholds.

`GaitProblem.jacobian` gives the exact derivatives of the objective and of every constraint
(the chain rule of `evaluate_many`'s formulas; `tests/test_gait_derivatives.py` checks them
against finite differences of `evaluate_many`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ...core.robot import RobotParams
from ...core.stance import E_MATRIX, THETA_WEIGHTS, StanceChain
from .impact import (
    ImpactMap,
    ImpactMapDerivative,
    impact_map_derivative,
    impact_map_paper,
    model_without_gravity,
)
from .params import GaitParams

N_Q = 14
VIA_S = np.array([0.25, 0.5, 0.75])
DEGREE = 6
N_VAR = 5 * N_Q  # q_f, q̇_f T and three via-points: 70
#: the hip and ankle yaw joints in paper coordinates (q1, q7, q8, q14)
YAW = np.array([0, 6, 7, 13])

#: design margins beyond the acceptance thresholds (absorb what happens between samples)
TIGHTEN = {
    "zmp": 0.002,
    "friction": 0.03,
    "clearance": 0.002,
    "limits": 0.01,
    "torque": 0.02,
    "tilt": 0.005,
    "knee": 0.01,
    "gap": 0.002,
    "height": 0.002,
    "slope": 0.1,
}

#: the polynomial conditions: rows of A (power basis) for [q(0), q'(0), q(1), q'(1), vias]
_COND_S = np.array([0.0, 0.0, 1.0, 1.0, *VIA_S])
_COND_D = np.array([0, 1, 0, 1, 0, 0, 0])


def power_basis(s: np.ndarray, deriv: int = 0) -> np.ndarray:
    """d^deriv/ds^deriv of [1, s, ..., s^6] at each s: shape (len(s), 7)."""
    s = np.atleast_1d(np.asarray(s, float))
    out = np.zeros((s.size, DEGREE + 1))
    for j in range(deriv, DEGREE + 1):
        c = 1.0
        for k in range(deriv):
            c *= j - k
        out[:, j] = c * s ** (j - deriv)
    return out


def _condition_matrix() -> np.ndarray:
    A = np.zeros((7, DEGREE + 1))
    for r, (s, d) in enumerate(zip(_COND_S, _COND_D, strict=True)):
        A[r] = power_basis(np.array([s]), int(d))[0]
    return A


#: coefficients (7, 14), lowest power first = COND_INV @ [q_i; v_i; q_f; v_f; via1; via2; via3]
COND_INV = np.linalg.inv(_condition_matrix())


@dataclass
class Evaluation:
    """Scaled objective (``f``), equality and inequality vectors (``eq == 0``,
    ``ineq >= 0``), the physical torque cost (N² m s / m) and the worst violation."""

    f: float
    eq: np.ndarray
    ineq: np.ndarray
    cost: float
    violation: float


class GaitProblem:
    """The transcription of `GaitParams` into x -> (cost, eq, ineq)."""

    def __init__(
        self,
        params: GaitParams,
        robot: RobotParams | None = None,
        chain: StanceChain | None = None,
        cost_scale: float = 1.0,
    ) -> None:
        self.params = params
        self.robot = RobotParams() if robot is None else robot
        self.chain = StanceChain(self.robot) if chain is None else chain
        self.model = self.chain.model
        self.data = self.model.createData()
        self.data_imp = self.model.createData()
        self.T = params.duration
        self.cost_scale = cost_scale
        N = int(params.samples)
        self.s = np.linspace(0.0, 1.0, N + 1)
        self.phi = [power_basis(self.s, d) @ COND_INV for d in range(3)]
        w = np.ones(N + 1)
        w[1:-1:2], w[2:-1:2] = 4.0, 2.0
        self.simpson = w / (3.0 * N)
        r = self.robot
        lo, hi = r.joint_limits()
        # paper-coordinate limits: q_j is the physical angle of canonical joint PAPER_FROM_CAN.
        from ...core.stance import PAPER_FROM_CANONICAL

        self.q_lo, self.q_hi = lo[PAPER_FROM_CANONICAL], hi[PAPER_FROM_CANONICAL]
        self.q_mid = 0.5 * (self.q_lo + self.q_hi)
        self.q_half = 0.5 * (self.q_hi - self.q_lo) - params.joint_margin - TIGHTEN["limits"]
        self.effort = r.limits.effort * (1.0 - TIGHTEN["torque"])
        self.speed_max = r.limits.velocity * (1.0 - TIGHTEN["torque"])
        a, b = r.foot_length / 2.0, r.foot_width / 2.0
        self.half_sole = np.array([a, b])
        self.corners = np.array([[a, b, 0.0], [a, -b, 0.0], [-a, -b, 0.0], [-a, b, 0.0]])
        self.weight = self.chain.mass * 9.81
        self._q0 = np.concatenate([pin.SE3ToXYZQUAT(pin.SE3.Identity()), np.zeros(N_Q)])
        self._zero6 = np.zeros(6)
        self._impact_cache: dict[bytes, ImpactMap] = {}
        self._no_gravity = model_without_gravity(self.model)
        self.data_der = self.model.createData()
        self.direction = self._forward_theta_sign()
        lo_x = np.concatenate([self.q_lo, np.full(N_Q, -10.0 * self.T), np.tile(self.q_lo, 3)])
        hi_x = np.concatenate([self.q_hi, np.full(N_Q, 10.0 * self.T), np.tile(self.q_hi, 3)])
        self.bounds = (lo_x, hi_x)

    def _forward_theta_sign(self) -> float:
        """Sign of dθ/dt when the pelvis moves forward over the flat stance foot: the sign of
        ∂x_pelvis/∂θ along the joint direction that changes θ fastest (-1 in this repository,
        where θ = q3 + q4/2 of physical angles about y pointing left)."""
        m, d = self.model, self.data
        w = THETA_WEIGHTS / (THETA_WEIGHTS @ THETA_WEIGHTS)  # moves θ by one per unit
        x = []
        for eps in (0.0, 1e-3):
            q = self._q0.copy()
            q[7:] = 0.1 * np.abs(THETA_WEIGHTS) + eps * w  # a slightly bent stance leg
            pin.framesForwardKinematics(m, d, q)
            x.append(d.oMf[self.chain.torso_frame].translation[0])
        return 1.0 if x[1] > x[0] else -1.0

    # ------------------------------------------------------------------ variables
    @staticmethod
    def split(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x = np.asarray(x, float)
        return x[:N_Q], x[N_Q : 2 * N_Q], x[2 * N_Q :].reshape(3, N_Q)

    def impact(self, q_f: np.ndarray) -> ImpactMap:
        key = np.asarray(q_f, float).tobytes()
        m = self._impact_cache.get(key)
        if m is None:
            if len(self._impact_cache) > 64:
                self._impact_cache.clear()
            m = impact_map_paper(self.chain, q_f, self.data_imp)
            self._impact_cache[key] = m
        return m

    def conditions(self, x: np.ndarray) -> tuple[np.ndarray, ImpactMap]:
        """The 7 x 14 right-hand sides [q_i; q̇_i T; q_f; q̇_f T; vias] and the impact map."""
        q_f, v_f, via = self.split(x)
        imp = self.impact(q_f)
        B = np.vstack([E_MATRIX @ q_f, imp.relabel @ v_f, q_f, v_f, via])
        return B, imp

    def coefficients(self, x: np.ndarray) -> np.ndarray:
        """Power-basis coefficients in s, lowest power first, shape (7, 14)."""
        return COND_INV @ self.conditions(x)[0]

    # ------------------------------------------------------------------ evaluation
    def samples(self, X: np.ndarray) -> dict[str, np.ndarray]:
        """Per-sample physics of the step at the design samples for a batch of variables
        ``X`` (b, 70): arrays with axes (iterate, sample, ...), and the impact maps."""
        T = self.T
        conds = [self.conditions(x) for x in X]
        B = np.array([c[0] for c in conds])
        Q = self.phi[0] @ B
        dQ = self.phi[1] @ B / T
        ddQ = self.phi[2] @ B / (T * T)
        m, d = self.model, self.data
        nb, n = Q.shape[:2]
        # the stance model's configuration, velocity and acceleration at every (iterate,
        # sample): the root (the stance sole) fixed at the identity
        qp = np.empty((nb * n, 21))
        qp[:, :7] = self._q0[:7]
        qp[:, 7:] = Q.reshape(-1, N_Q)
        vp = np.zeros((nb * n, 20))
        vp[:, 6:] = dQ.reshape(-1, N_Q)
        ap = np.zeros((nb * n, 20))
        ap[:, 6:] = ddQ.reshape(-1, N_Q)
        tau = np.empty((nb * n, 20))
        Rt = np.empty((nb * n, 3, 3))
        Ps = np.empty((nb * n, 3))
        Rs = np.empty((nb * n, 3, 3))
        tf, sf = self.chain.torso_frame, self.chain.swing_sole_frame
        for k in range(nb * n):
            tau[k] = pin.rnea(m, d, qp[k], vp[k], ap[k])
            pin.forwardKinematics(m, d, qp[k])
            Rt[k] = pin.updateFramePlacement(m, d, tf).rotation
            Ms = pin.updateFramePlacement(m, d, sf)
            Ps[k] = Ms.translation
            Rs[k] = Ms.rotation
        tau = tau.reshape(nb, n, 20)
        Rt, Ps, Rs = Rt.reshape(nb, n, 3, 3), Ps.reshape(nb, n, 3), Rs.reshape(nb, n, 3, 3)
        return {
            "Q": Q,
            "dQ": dQ,
            "ddQ": ddQ,
            "G": tau[..., 6:],
            "W": tau[..., :6],
            "Rt": Rt,
            "Ps": Ps,
            "Rs": Rs,
            "impact": [c[1] for c in conds],
        }

    def evaluate(self, x: np.ndarray) -> Evaluation:
        """Cost, constraints and violation at the variables ``x`` (70)."""
        return self.evaluate_many(np.asarray(x, float)[None])[0]

    def evaluate_many(self, X: np.ndarray) -> list[Evaluation]:
        """`evaluate` of each row of ``X`` (b, 70), the numpy work done for all rows at once
        (what the forward-difference Jacobians need); each number is what `evaluate` of
        that row alone gives."""
        p = self.params
        T = self.T
        S = self.samples(X)
        Q, dQ, G, W, Rt, Ps, Rs = (S[k] for k in ("Q", "dQ", "G", "W", "Rt", "Ps", "Rs"))
        nb = Q.shape[0]
        ax, ay = self.half_sole - p.zmp_margin - TIGHTEN["zmp"]
        fr = (p.friction_use * p.mu) * (1.0 - TIGHTEN["friction"])
        fz = W[..., 2]
        fzs = np.maximum(fz, 1.0)
        zx, zy = -W[..., 4] / fzs, W[..., 3] / fzs
        roll = np.arctan2(Rt[..., 2, 1], Rt[..., 2, 2])
        pitch = np.arcsin(np.clip(-Rt[..., 2, 0], -1.0, 1.0))
        yaw = np.arctan2(Rt[..., 1, 0], Rt[..., 0, 0])
        tilt = p.torso_tilt_max - TIGHTEN["tilt"]
        yawm = p.torso_yaw_max - TIGHTEN["tilt"]
        swt = p.swing_tilt_max - TIGHTEN["tilt"]
        # swing-sole corners of the interior samples: (b, n-2, 4, 3)
        cz = Ps[:, 1:-1, None, :] + np.einsum("bkij,cj->bkci", Rs[:, 1:-1], self.corners)
        si = self.s[1:-1]
        clear = p.clearance + TIGHTEN["clearance"]
        need = clear * np.minimum(1.0, np.minimum(si / 0.2, (1.0 - si) / 0.2))
        side_min = self.half_sole[1] + p.feet_gap + TIGHTEN["gap"]
        kmin = p.knee_min + TIGHTEN["knee"]
        th_rate = self.direction * (dQ @ THETA_WEIGHTS)
        slope = p.phase_slope_max - TIGHTEN["slope"]
        ineq = [
            (ax - zx) / ax,
            (ax + zx) / ax,
            (ay - zy) / ay,
            (ay + zy) / ay,
            (fz - p.normal_force_min) / self.weight,
            1.0 - (W[..., 0] ** 2 + W[..., 1] ** 2) / (fr * fzs) ** 2,
            1.0 - (roll / tilt) ** 2,
            1.0 - (pitch / tilt) ** 2,
            1.0 - (yaw / yawm) ** 2,
            (cz[..., 2] - need[:, None]) / 0.02,
            (cz[..., 1] - side_min) / 0.05,
            1.0 - ((Q - self.q_mid) / self.q_half) ** 2,
            1.0 - (G / self.effort) ** 2,
            1.0 - (dQ / self.speed_max) ** 2,
            1.0 - (Q[..., YAW] / (p.leg_yaw_max - TIGHTEN["tilt"])) ** 2,
            (p.swing_height_max - TIGHTEN["height"] - cz[..., 2]) / 0.05,
            1.0 - (np.arctan2(Rs[..., 2, 1], Rs[..., 2, 2]) / swt) ** 2,
            1.0 - (np.arcsin(np.clip(-Rs[..., 2, 0], -1.0, 1.0)) / swt) ** 2,
            th_rate - p.theta_rate_min,
            # |∂h_d/∂θ| = |q̇_j| / θ̇ <= phase_slope_max, every joint and sample
            1.0 - (dQ / (slope * np.maximum(th_rate, 1e-3))[..., None]) ** 2,
            (Q[..., 3] - kmin) / 0.2,
            (Q[..., 10] - kmin) / 0.2,
        ]
        sampled = np.concatenate([c.reshape(nb, -1) for c in ineq], axis=1)
        GG = np.einsum("bij,bij->bi", G, G)
        ddQ = S["ddQ"]
        AA = np.einsum("bij,bij->bi", ddQ, ddQ)
        out = []
        for b in range(nb):
            eq, end = self._end_of_step(Q[b, -1], dQ[b, -1], S["impact"][b])
            ineq_v = np.concatenate([sampled[b], end])
            cost = float(self.simpson @ GG[b]) * T / p.step_length
            reg = p.smoothing * float(self.simpson @ AA[b]) * T / p.step_length
            viol = max(float(np.abs(eq).max()), float(max(0.0, -ineq_v.min())))
            out.append(Evaluation((cost + reg) / self.cost_scale, eq, ineq_v, cost, viol))
        return out

    def _end_of_step(
        self, q_f: np.ndarray, v_f: np.ndarray, imp: ImpactMap
    ) -> tuple[np.ndarray, np.ndarray]:
        """The end of the step from the last sample: the landing pose (``eq``), and the
        landing velocity, the impulse and the release (``ineq``)."""
        p = self.params
        m, d = self.model, self.data
        qp = self._q0.copy()
        qp[7:] = q_f
        vp = np.concatenate([self._zero6, v_f])
        pin.forwardKinematics(m, d, qp, vp)
        Ms = pin.updateFramePlacement(m, d, self.chain.swing_sole_frame)
        target = np.array([p.step_length, p.step_width, 0.0])
        eq = np.concatenate([(Ms.translation - target) / 0.01, pin.log3(Ms.rotation) / 0.01])
        vs = pin.getFrameVelocity(m, d, self.chain.swing_sole_frame, pin.LOCAL_WORLD_ALIGNED)
        rc = self.corners @ Ms.rotation.T
        wr = np.cross(vs.angular, rc)  # ω × r of each landing-sole corner
        vz_land = vs.linear[2] + wr[:, 2]
        lam = imp.impulse @ v_f
        lz = max(lam[2], 1e-9)
        fr = (p.friction_use * p.mu) * (1.0 - TIGHTEN["friction"])
        bx, by = self.half_sole - p.impulse_margin
        cx, cy = -lam[4] / lz, lam[3] / lz
        vz_rel = imp.corner_vz(v_f)
        v_land = vs.linear + wr
        ineq = [
            (-vz_land - p.landing_speed) / 0.1,
            1.0 - np.einsum("ij,ij->i", v_land, v_land) / p.landing_speed_max**2,
            [
                lam[2] / (self.weight * 0.05),
                1.0 - (lam[0] ** 2 + lam[1] ** 2) / (fr * lz) ** 2,
                (bx - cx) / bx,
                (bx + cx) / bx,
                (by - cy) / by,
                (by + cy) / by,
            ],
            (vz_rel - p.release_speed) / 0.1,
        ]
        return eq, np.concatenate(ineq)

    # ------------------------------------------------------------------ derivatives
    def jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact ∂f/∂x (70), ∂eq/∂x (6, 70) and ∂ineq/∂x (m, 70) at ``x``.

        The chain rule of `evaluate_many`'s formulas: the samples' q, q̇, q̈ are linear in the
        polynomial conditions B (``phi``), B is linear in x but for q̇_i T = E Δ(q_f) q̇_f T
        (`impact_map_derivative`); Γ and the ground wrench go through pinocchio's RNEA
        derivatives (∂τ/∂q, ∂τ/∂q̇, M), poses through the frame Jacobians (dR = [Jω dq]× R),
        the landing sole's velocity through the Jacobian's time variation (∂(J q̇)/∂q_j =
        ∂J/∂q_j q̇). Where a formula has a kink (max, clip) this is the derivative of the
        branch taken at ``x``."""
        p = self.params
        T = self.T
        x = np.asarray(x, float)
        q_f, v_x, _ = self.split(x)
        B, imp = self.conditions(x)
        dimp = impact_map_derivative(self.chain, q_f, self.data_der, self._no_gravity)
        eye = np.eye(N_Q)
        D = np.zeros((7, N_Q, N_VAR))  # ∂B[r, :]/∂x
        D[0, :, :N_Q] = E_MATRIX
        D[1, :, :N_Q] = np.einsum("acj,c->aj", dimp.relabel, v_x)
        D[1, :, N_Q : 2 * N_Q] = imp.relabel
        D[2, :, :N_Q] = eye
        D[3, :, N_Q : 2 * N_Q] = eye
        for r in range(3):
            D[4 + r, :, (2 + r) * N_Q : (3 + r) * N_Q] = eye
        Q, dQ, ddQ = self.phi[0] @ B, self.phi[1] @ B / T, self.phi[2] @ B / (T * T)
        n = Q.shape[0]
        Df = D.reshape(7, -1)
        dQx = (self.phi[0] @ Df).reshape(n, N_Q, N_VAR)
        dVx = (self.phi[1] @ Df).reshape(n, N_Q, N_VAR) / T
        dAx = (self.phi[2] @ Df).reshape(n, N_Q, N_VAR) / (T * T)
        m, d = self.model, self.data_der
        tf, sf = self.chain.torso_frame, self.chain.swing_sole_frame
        lwa = pin.LOCAL_WORLD_ALIGNED
        tau = np.empty((n, 20))
        dtau = np.empty((n, 20, N_VAR))
        Rt, Rs, Ps = np.empty((n, 3, 3)), np.empty((n, 3, 3)), np.empty((n, 3))
        Jt, Js = np.empty((n, 3, N_Q)), np.empty((n, 6, N_Q))
        qp, vp, ap = self._q0.copy(), np.zeros(20), np.zeros(20)
        for k in range(n):
            qp[7:], vp[6:], ap[6:] = Q[k], dQ[k], ddQ[k]
            tau[k] = pin.rnea(m, d, qp, vp, ap)
            t_q, t_v, t_a = pin.computeRNEADerivatives(m, d, qp, vp, ap)
            dtau[k] = t_q[:, 6:] @ dQx[k] + t_v[:, 6:] @ dVx[k] + t_a[:, 6:] @ dAx[k]
            pin.computeJointJacobians(m, d, qp)
            Rt[k] = pin.updateFramePlacement(m, d, tf).rotation
            Ms = pin.updateFramePlacement(m, d, sf)
            Rs[k], Ps[k] = Ms.rotation, Ms.translation
            Jt[k] = pin.getFrameJacobian(m, d, tf, lwa)[3:, 6:]
            Js[k] = pin.getFrameJacobian(m, d, sf, lwa)[:, 6:]
        W, G, dW, dG = tau[:, :6], tau[:, 6:], dtau[:, :6], dtau[:, 6:]
        dRt = _rotation_derivative(Rt, Jt @ dQx)
        dRs = _rotation_derivative(Rs, Js[:, 3:] @ dQx)
        dPs = Js[:, :3] @ dQx

        ax, ay = self.half_sole - p.zmp_margin - TIGHTEN["zmp"]
        fr = (p.friction_use * p.mu) * (1.0 - TIGHTEN["friction"])
        fz, dfz = W[:, 2], dW[:, 2]
        fzs = np.maximum(fz, 1.0)
        dfzs = dfz * (fz > 1.0)[:, None]
        c = _col
        dzx = -dW[:, 4] / c(fzs) + c(W[:, 4] / fzs**2) * dfzs
        dzy = dW[:, 3] / c(fzs) - c(W[:, 3] / fzs**2) * dfzs
        roll, droll = _atan2_d(Rt[:, 2, 1], Rt[:, 2, 2], dRt[:, 2, 1], dRt[:, 2, 2])
        pitch, dpitch = _arcsin_neg_d(Rt[:, 2, 0], dRt[:, 2, 0])
        yaw, dyaw = _atan2_d(Rt[:, 1, 0], Rt[:, 0, 0], dRt[:, 1, 0], dRt[:, 0, 0])
        tilt = p.torso_tilt_max - TIGHTEN["tilt"]
        yawm = p.torso_yaw_max - TIGHTEN["tilt"]
        swt = p.swing_tilt_max - TIGHTEN["tilt"]
        # corners c of the interior samples: ∂(P + R r_c)/∂x, (n-2, 4, 3, 70)
        dcz = dPs[1:-1, None] + np.moveaxis(dRs[1:-1].transpose(0, 1, 3, 2) @ self.corners.T, 3, 1)
        th_rate = self.direction * (dQ @ THETA_WEIGHTS)
        dth = self.direction * np.einsum("j,kjx->kx", THETA_WEIGHTS, dVx)
        slope = p.phase_slope_max - TIGHTEN["slope"]
        thm = slope * np.maximum(th_rate, 1e-3)
        dthm = slope * dth * (th_rate > 1e-3)[:, None]
        ratio = dQ / thm[:, None]
        dratio = dVx / thm[:, None, None] - (dQ / thm[:, None] ** 2)[..., None] * dthm[:, None]
        srol, dsrol = _atan2_d(Rs[:, 2, 1], Rs[:, 2, 2], dRs[:, 2, 1], dRs[:, 2, 2])
        spit, dspit = _arcsin_neg_d(Rs[:, 2, 0], dRs[:, 2, 0])
        lyaw = p.leg_yaw_max - TIGHTEN["tilt"]
        w01 = W[:, 0] ** 2 + W[:, 1] ** 2
        dw01 = 2.0 * (c(W[:, 0]) * dW[:, 0] + c(W[:, 1]) * dW[:, 1])
        rows = [
            -dzx / ax,
            dzx / ax,
            -dzy / ay,
            dzy / ay,
            dfz / self.weight,
            -dw01 / c((fr * fzs) ** 2) + c(2.0 * w01 / (fr**2 * fzs**3)) * dfzs,
            -2.0 * c(roll / tilt**2) * droll,
            -2.0 * c(pitch / tilt**2) * dpitch,
            -2.0 * c(yaw / yawm**2) * dyaw,
            dcz[..., 2, :] / 0.02,
            dcz[..., 1, :] / 0.05,
            -2.0 * c((Q - self.q_mid) / self.q_half**2) * dQx,
            -2.0 * c(G / self.effort**2) * dG,
            -2.0 * c(dQ / self.speed_max**2) * dVx,
            -2.0 * c(Q[:, YAW] / lyaw**2) * dQx[:, YAW],
            -dcz[..., 2, :] / 0.05,
            -2.0 * c(srol / swt**2) * dsrol,
            -2.0 * c(spit / swt**2) * dspit,
            dth,
            -2.0 * c(ratio) * dratio,
            dQx[:, 3] / 0.2,
            dQx[:, 10] / 0.2,
        ]
        scale = T / p.step_length
        dcost = 2.0 * scale * np.einsum("k,kj,kjx->x", self.simpson, G, dG)
        dreg = 2.0 * p.smoothing * scale * np.einsum("k,kj,kjx->x", self.simpson, ddQ, dAx)
        gf = (dcost + dreg) / self.cost_scale
        Je, Jend = self._end_of_step_jacobian(Q[-1], dQ[-1], dQx[-1], dVx[-1], imp, dimp)
        Ji = np.concatenate([r.reshape(-1, N_VAR) for r in rows] + [Jend])
        return gf, Je, Ji

    def _end_of_step_jacobian(
        self,
        q: np.ndarray,
        v: np.ndarray,
        dq: np.ndarray,
        dv: np.ndarray,
        imp: ImpactMap,
        dimp: ImpactMapDerivative,
    ) -> tuple[np.ndarray, np.ndarray]:
        """∂/∂x of `_end_of_step` (``eq``, ``ineq``) given ∂q/∂x, ∂q̇/∂x at the last sample."""
        p = self.params
        m, d = self.model, self.data_der
        sf = self.chain.swing_sole_frame
        lwa = pin.LOCAL_WORLD_ALIGNED
        qp = self._q0.copy()
        qp[7:] = q
        pin.computeJointJacobians(m, d, qp)
        R = pin.updateFramePlacement(m, d, sf).rotation
        J = pin.getFrameJacobian(m, d, sf, lwa)[:, 6:]
        JL = pin.getFrameJacobian(m, d, sf, pin.LOCAL)[3:, 6:]
        deq = np.vstack([J[:3] @ dq, pin.Jlog3(R) @ JL @ dq]) / 0.01
        dJv = np.empty((6, N_Q))  # ∂(J q̇)/∂q_j = ∂J/∂q_j q̇
        e = np.zeros(20)
        for j in range(N_Q):
            e[:] = 0.0
            e[6 + j] = 1.0
            pin.computeJointJacobiansTimeVariation(m, d, qp, e)
            dJv[:, j] = pin.getFrameJacobianTimeVariation(m, d, sf, lwa)[:, 6:] @ v
        vs = J @ v
        dvs = dJv @ dq + J @ dv
        rc = self.corners @ R.T
        drc = np.cross((J[3:] @ dq).T[None], rc[:, None]).transpose(0, 2, 1)  # (4, 3, 70)
        wr = np.cross(vs[3:], rc)
        dwr = np.cross(dvs[3:].T[None], rc[:, None]).transpose(0, 2, 1) + np.cross(
            vs[3:][None, :, None], drc, axisa=1, axisb=1, axisc=1
        )
        v_land = vs[:3] + wr
        dv_land = dvs[:3][None] + dwr
        lam = imp.impulse @ v
        dlam = imp.impulse @ dv
        dlam[:, :N_Q] += np.einsum("rcj,c->rj", dimp.impulse, v)
        lz = max(lam[2], 1e-9)
        dlz = dlam[2] if lam[2] > 1e-9 else np.zeros(N_VAR)
        fr = (p.friction_use * p.mu) * (1.0 - TIGHTEN["friction"])
        bx, by = self.half_sole - p.impulse_margin
        dcx = -dlam[4] / lz + lam[4] / lz**2 * dlz
        dcy = dlam[3] / lz - lam[3] / lz**2 * dlz
        l01 = lam[0] ** 2 + lam[1] ** 2
        dtw = imp.root @ dv
        dtw[:, :N_Q] += np.einsum("rcj,c->rj", dimp.root, v)
        cx, cy = imp.corners[:, 0], imp.corners[:, 1]
        dvz_rel = dtw[2][None] + cy[:, None] * dtw[3][None] - cx[:, None] * dtw[4][None]
        rows = [
            -(dvs[2][None] + dwr[:, 2]) / 0.1,
            -2.0 * np.einsum("ci,cix->cx", v_land, dv_land) / p.landing_speed_max**2,
            np.array(
                [
                    dlam[2] / (self.weight * 0.05),
                    -2.0 * (lam[0] * dlam[0] + lam[1] * dlam[1]) / (fr * lz) ** 2
                    + 2.0 * l01 / (fr**2 * lz**3) * dlz,
                    -dcx / bx,
                    dcx / bx,
                    -dcy / by,
                    dcy / by,
                ]
            ),
            dvz_rel / 0.1,
        ]
        return deq, np.concatenate(rows)


def _col(a: np.ndarray) -> np.ndarray:
    """``a`` with a trailing axis for the variables (broadcasts against a derivative)."""
    return np.asarray(a)[..., None]


def _rotation_derivative(R: np.ndarray, w: np.ndarray) -> np.ndarray:
    """∂R/∂x (k, 3, 3, nx) from R (k, 3, 3) and the world angular ∂ω/∂x (k, 3, nx):
    ∂R/∂x_m = [ω_m]× R, column j of it ω_m × R[:, j]."""
    a, b = w[:, :, None, :], R[:, :, :, None]
    out = np.empty((*R.shape, w.shape[-1]))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _atan2_d(y, x, dy, dx) -> tuple[np.ndarray, np.ndarray]:
    """atan2(y, x) and its derivative from those of y and x (trailing variable axis)."""
    r2 = x * x + y * y
    return np.arctan2(y, x), (_col(x) * dy - _col(y) * dx) / _col(r2)


def _arcsin_neg_d(r, dr) -> tuple[np.ndarray, np.ndarray]:
    """arcsin(clip(-r, -1, 1)) and its derivative (zero where clipped)."""
    inside = np.abs(r) < 1.0
    g = np.where(inside, -1.0 / np.sqrt(np.where(inside, 1.0 - r * r, 1.0)), 0.0)
    return np.arcsin(np.clip(-r, -1.0, 1.0)), _col(g) * dr
