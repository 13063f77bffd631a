"""Kinematics of the eight sole corners for the Pinocchio backend: world positions and point
Jacobians (Pinocchio velocity coordinates) from one kinematics pass; and the lean rigid-ground
step around the LCP (`RigidStepNumpy`, the numpy twin of the compiled
backends/pinocchio/step_kernel.pyx)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from ...core.models import FloatingModel
from ...core.robot import SIDES

#: corners per sole (P1..P4, `RobotParams.sole_corners_in_foot` order)
N_PER_FOOT = 4
N_CORNERS = 2 * N_PER_FOOT


#: Levi-Civita symbol: (ω × r)_a = ε_abc ω_b r_c
_EPS = np.zeros((3, 3, 3))
for _a, _b, _c in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _EPS[_a, _b, _c] = 1.0
    _EPS[_a, _c, _b] = -1.0


class SoleCorners:
    """Corners P1..P4 of the right sole (indices 0–3), then of the left sole (4–7)."""

    def __init__(self, fm: FloatingModel) -> None:
        self.model = fm.model
        self.foot_frames = tuple(fm.foot_frame[s] for s in SIDES)
        self.sole_frames = tuple(fm.sole_frame[s] for s in SIDES)
        #: corners in the foot frame, (4, 3)
        self.local = np.asarray(fm.robot.sole_corners_in_foot(), float)
        self._foot = np.repeat(np.arange(2), N_PER_FOOT)
        self._Jf = np.empty((2, 6, fm.model.nv))

    def evaluate(self, data: pin.Data) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World corner positions (8, 3), their Jacobians (8, 3, nv) and the sole centres
        (2, 3), from ``data`` after ``computeJointJacobians`` (or ``computeAllTerms``) and
        ``updateFramePlacements``."""
        model, (fr, fl) = self.model, self.foot_frames
        Mr, Ml = data.oMf[fr], data.oMf[fl]
        r = np.empty((N_CORNERS, 3))
        r[:N_PER_FOOT] = self.local @ Mr.rotation.T
        r[N_PER_FOOT:] = self.local @ Ml.rotation.T
        P = r.copy()
        P[:N_PER_FOOT] += Mr.translation
        P[N_PER_FOOT:] += Ml.translation
        Jf = self._Jf
        Jf[0] = pin.getFrameJacobian(model, data, fr, pin.LOCAL_WORLD_ALIGNED)
        Jf[1] = pin.getFrameJacobian(model, data, fl, pin.LOCAL_WORLD_ALIGNED)
        # point velocity v_o + ω × r, r = corner − foot origin (world axes): J = Jv + S Jω
        # with S_ab = ε_abc r_c
        S = (_EPS.reshape(9, 3) @ r.T).T.reshape(N_CORNERS, 3, 3)
        Jrep = Jf[self._foot]
        J = Jrep[:, :3] + S @ Jrep[:, 3:]
        centres = np.array(
            [data.oMf[self.sole_frames[0]].translation, data.oMf[self.sole_frames[1]].translation]
        )
        return P, J, centres


def all_corners_problem(fm: FloatingModel, state, dt: float = 1e-3, friction: float = 0.7):
    """The rigid contact problem of one step from ``state`` with all eight corners active
    and zero torques: Delassus G = J M⁻¹ Jᵀ and free corner velocities J (v + dt M⁻¹(−h)).
    For benchmarks and solver tests that want the robot's own LCP without a plant."""
    from .lcp import ContactProblem

    m, d = fm.model, fm.model.createData()
    q, v = fm.to_pinocchio(state)
    pin.computeAllTerms(m, d, q, v)
    pin.updateFramePlacements(m, d)
    pin.cholesky.decompose(m, d)
    Minv = pin.cholesky.computeMinv(m, d)
    v_free = v + dt * Minv @ (-d.nle)
    _, Jc, _ = SoleCorners(fm).evaluate(d)
    J = Jc.reshape(3 * N_CORNERS, m.nv)
    G = J @ Minv @ J.T
    return ContactProblem(
        0.5 * (G + G.T), J @ v_free, np.full(N_CORNERS, friction), np.zeros(3 * N_CORNERS)
    )


# ---------------------------------------------------------------------- the lean rigid step
class RigidStepNumpy:
    """The rigid-ground Lemke step of `PinocchioPlant` around the LCP solve, in numpy: the
    reference of the compiled `step_kernel.RigidStep` (same interface, same numbers bit
    for bit: every dot product is the same scipy BLAS/LAPACK call on the same arrays, every
    other operation one IEEE operation per element in the same order).

    `prepare` factors M = Uᵀ U (LAPACK ``dpotrf``), forms v_free = v + dt M⁻¹ (τ − h)
    (``dpotrs``), the eight corners and their normal velocities from the two foot
    Jacobians, the active set, and for the active corners only: the stacked Jacobian J,
    W = U⁻ᵀ Jᵀ (``dtrsm``), the Delassus G = Wᵀ W (``dsyrk``), M⁻¹ Jᵀ = U⁻¹ W, the
    free velocity with the gap terms and the pyramid LCP (A, c). `solve` answers the LCP when
    the previous step's basis (or z = 0) does, as `lcp.lemke` would without pivoting, then
    finishes and stores the basis; otherwise the plant runs `lcp.lemke`, `finish` and
    `store`. `finish` maps Lemke's z to impulses, v⁺ = v_free + M⁻¹ Jᵀ λ, and the
    position projection: the displacement
    M⁻¹ J_nᵀ y with G_nn y = −β z_end / dt solved by a diagonally pivoted Cholesky that
    drops pivots below 1e-10 of the largest (four coplanar corners of a sole give a rank-3
    G_nn; the system is consistent, so J_nᵀ y, hence the displacement, is the one of any
    exact solution, as with the least-squares solve it replaces).
    """

    def __init__(
        self, nv: int, D: np.ndarray, mu: float, threshold: float, correction: float
    ) -> None:
        self.nv, self.D, self.m = nv, np.ascontiguousarray(D, float), D.shape[1]
        self.mu, self.threshold, self.correction = float(mu), float(threshold), float(correction)
        # set by the plant: corners in the foot frame (4, 3), sole centres in the foot frame
        # (2, 3), where the 14 joint torques go in the velocity vector (14,)
        self.local = self.sole_offset = self.tau_idx = None
        self.tau = np.zeros(nv)

    def prepare(self, M, nle, tau_j, v, dt, Jr, Jl, Rr, tr, Rl, tl) -> int:
        """Everything up to the LCP; returns the number k of active corners, -1 if the joint
        torques ``tau_j`` (14, canonical order) are not all finite, -2 if M is not positive
        definite."""
        from scipy.linalg.blas import dgemv, dsyrk, dtrsm
        from scipy.linalg.lapack import dpotrf, dpotrs

        if not np.all(np.abs(tau_j) <= np.finfo(float).max):
            return -1
        tau = self.tau
        tau[self.tau_idx] = tau_j
        U, info = dpotrf(M, lower=0, clean=0)
        if info != 0:  # M not positive definite (a state gone non-finite): not this step
            return -2
        self._U = U
        x, _ = dpotrs(U, tau - nle, lower=0)
        self.v_free = v + dt * x
        loc = self.local
        P = np.empty((N_CORNERS, 3))
        r = np.empty((N_CORNERS, 3))
        Jn8 = np.empty((N_CORNERS, self.nv), order="F")
        Jfs = (Jr, Jl)
        for f, (R, t) in enumerate(((Rr, tr), (Rl, tl))):
            s = slice(N_PER_FOOT * f, N_PER_FOOT * (f + 1))
            r[s] = loc[:, 0:1] * R[:, 0] + loc[:, 1:2] * R[:, 1] + loc[:, 2:3] * R[:, 2]
            P[s] = r[s] + t
            Jf = Jfs[f]
            Jn8[s] = Jf[2] + r[s, 1:2] * Jf[3] - r[s, 0:1] * Jf[4]
        self.P = P
        off = self.sole_offset
        self.centres = np.array(
            [
                off[f, 0] * R[:, 0] + off[f, 1] * R[:, 1] + off[f, 2] * R[:, 2] + t
                for f, (R, t) in enumerate(((Rr, tr), (Rl, tl)))
            ]
        )
        z = P[:, 2]
        vn = dgemv(1.0, Jn8, self.v_free)
        active = z + dt * np.minimum(vn, 0.0) <= self.threshold
        idx = np.flatnonzero(active)
        self.idx = idx
        k = len(idx)
        if k == 0:
            return 0
        Ja = np.empty((3 * k, self.nv), order="F")
        for a, i in enumerate(idx):
            Jf = Jfs[i // N_PER_FOOT]
            rx, ry, rz = r[i]
            Ja[3 * a] = Jf[0] + rz * Jf[4] - ry * Jf[5]
            Ja[3 * a + 1] = Jf[1] - rz * Jf[3] + rx * Jf[5]
            Ja[3 * a + 2] = Jn8[i]
        W = dtrsm(1.0, U, np.asfortranarray(Ja.T), side=0, lower=0, trans_a=1)
        Gu = dsyrk(1.0, W, trans=1, lower=0)
        G = np.triu(Gu) + np.triu(Gu, 1).T
        self._MinvJT = dtrsm(1.0, U, W, side=0, lower=0, trans_a=0)
        g = dgemv(1.0, Ja, self.v_free)
        za = z[idx]
        gn = g[2::3]
        closing = (za > 0.0) & (za + dt * gn >= 0.0)
        g[2::3] = np.where(closing, gn + za / dt, gn)
        self._Ja, self._G, self._za, self._dt = Ja, G, za, dt
        self.A, self.c = _pyramid(G, g, self.D, self.mu, k)
        return k

    def solve(self, basis8, had8, warm: bool, tol: float):
        """`guess`, `solve_warm`, `finish` and `store` in one call: (forces, v⁺, the velocity
        of the position update, whether the warm basis solved it), or None when the LCP
        needs Lemke's pivoting (nothing is stored then)."""
        got = self.solve_warm(self.guess(basis8, had8) if warm else None, tol)
        if got is None:
            return None
        z, basis, warm_solved = got
        out = self.finish(z)
        self.store(basis8, had8, basis)
        return (*out, warm_solved)

    def guess(self, basis8, had8):
        """The previous step's basis of the active corners in the LCP's [λ_n, β, γ] order,
        or None if none of them was in contact."""
        from .lcp import _to_lcp_layout

        if not had8[self.idx].any():
            return None
        return _to_lcp_layout(basis8[self.idx], len(self.idx), self.m)

    def store(self, basis8, had8, lcp_basis) -> None:
        """Keep ``lcp_basis`` (LCP order) as the per-corner warm start; only the active
        corners are marked in contact."""
        from .lcp import _to_contact_layout

        basis8[:] = False
        basis8[self.idx] = _to_contact_layout(lcp_basis, len(self.idx), self.m)
        had8[:] = False
        had8[self.idx] = True

    def solve_warm(self, guess, tol: float):
        """What `lcp.lemke` answers without pivoting: (z, basis, warm) when c ≥ 0
        (z = 0) or when the principal system of ``guess`` is feasible; None otherwise, and
        when the LCP is not finite (`lemke` then raises)."""
        from .lcp import _try_basis_numpy

        A, c = self.A, self.c
        big = np.finfo(float).max
        if not (np.all(np.abs(A) <= big) and np.all(np.abs(c) <= big)):
            return None
        if c.min() >= 0.0:
            return np.zeros(len(c)), np.zeros(len(c), bool), False
        if guess is None:
            return None
        got = _try_basis_numpy(A, c, guess, tol, float(np.abs(A).max()))
        return None if got is None else (got[0], guess.copy(), True)

    def finish(self, zlcp):
        """(forces (8, 3): the impulses / dt of the active corners, v⁺, the velocity of the
        position update)."""
        from scipy.linalg.blas import dgemv

        k, m, D = len(self.idx), self.m, self.D
        beta = zlcp[k : k + k * m].reshape(k, m)
        imp = np.empty((k, 3))
        for t in range(2):
            acc = beta[:, 0] * D[t, 0]
            for j in range(1, m):
                acc = acc + beta[:, j] * D[t, j]
            imp[:, t] = acc
        imp[:, 2] = zlcp[:k]
        v_new = dgemv(1.0, self._MinvJT, imp.ravel(), beta=1.0, y=self.v_free.copy())
        v_pos = v_new
        if self.correction != 0.0:
            dt = self._dt
            z_end = self._za + dt * dgemv(1.0, self._Ja, v_new)[2::3]
            fix = (imp[:, 2] > 0.0) | (z_end < 0.0)
            if fix.any() and np.max(np.abs(z_end[fix])) > 1e-10:
                rows = 3 * np.flatnonzero(fix) + 2
                y = psd_solve(self._G[rows[:, None], rows], -self.correction * z_end[fix] / dt)
                v_pos = dgemv(
                    1.0, np.asfortranarray(self._MinvJT[:, rows]), y, beta=1.0, y=v_new.copy()
                )
        forces = np.zeros((N_CORNERS, 3))
        forces[self.idx] = imp / self._dt
        return forces, v_new, v_pos


def _pyramid(G, g, D, mu, k):
    """The pyramid LCP (A, c) of `lcp.pyramid_lcp`, entry by entry:
    A = [[T G Tᵀ, E], [μ, −Eᵀ, 0]] with T σ = [σ_n; Dᵀ σ_t]."""
    m = D.shape[1]
    K = k + k * m
    N = K + k
    A = np.zeros((N, N))
    Gr = G.reshape(k, 3, k, 3)
    A[:k, :k] = Gr[:, 2, :, 2]
    # Dᵀ-side products, two terms each: x·D[0] + y·D[1]
    nb = Gr[:, 2, :, 0, None] * D[0] + Gr[:, 2, :, 1, None] * D[1]  # (k, k, m): [i, j, l]
    A[:k, k:K] = nb.reshape(k, k * m)
    bn = D[0][:, None] * Gr[:, 0, :, 2][:, None, :] + D[1][:, None] * Gr[:, 1, :, 2][:, None, :]
    A[k:K, :k] = bn.reshape(k * m, k)  # [i, a, j]
    H0 = Gr[:, 0, :, 0, None] * D[0] + Gr[:, 0, :, 1, None] * D[1]  # [i, j, l], s = 0
    H1 = Gr[:, 1, :, 0, None] * D[0] + Gr[:, 1, :, 1, None] * D[1]  # s = 1
    bb = D[0][None, :, None, None] * H0[:, None] + D[1][None, :, None, None] * H1[:, None]
    A[k:K, k:K] = bb.reshape(k * m, k * m)  # [i, a, j, l]
    for i in range(k):
        A[k + m * i : k + m * (i + 1), K + i] = 1.0
        A[K + i, i] = mu
        A[K + i, k + m * i : k + m * (i + 1)] = -1.0
    c = np.zeros(N)
    gr = g.reshape(k, 3)
    c[:k] = gr[:, 2]
    c[k:K] = (gr[:, 0:1] * D[0] + gr[:, 1:2] * D[1]).ravel()
    return A, c


def psd_solve(A, b, rtol: float = 1e-10):
    """A solution y of A y = b, A symmetric positive semidefinite (n ≤ a few dozen), by a
    Cholesky factorisation with diagonal pivoting that stops at pivots ≤ rtol × the largest
    diagonal entry (those components of y are zero). Scalar Python arithmetic, in the order
    of the compiled kernel's, so that both give the same bits."""
    n = len(b)
    a = [[float(A[i, j]) for j in range(n)] for i in range(n)]
    piv = list(range(n))
    dmax = max((a[i][i] for i in range(n)), default=0.0)
    tol = rtol * dmax
    rank = 0
    for j in range(n):
        p = j
        for i in range(j + 1, n):
            if a[i][i] > a[p][p]:
                p = i
        if not a[p][p] > tol:
            break
        if p != j:
            a[j], a[p] = a[p], a[j]
            for row in a:
                row[j], row[p] = row[p], row[j]
            piv[j], piv[p] = piv[p], piv[j]
        ljj = math.sqrt(a[j][j])
        a[j][j] = ljj
        for i in range(j + 1, n):
            a[i][j] = a[i][j] / ljj
            a[j][i] = a[i][j]
        for c in range(j + 1, n):
            for i in range(c, n):
                a[i][c] = a[i][c] - a[i][j] * a[c][j]
                a[c][i] = a[i][c]
        rank = j + 1
    y = [float(b[piv[i]]) for i in range(rank)]
    for i in range(rank):
        s = y[i]
        for j in range(i):
            s = s - a[i][j] * y[j]
        y[i] = s / a[i][i]
    for i in range(rank - 1, -1, -1):
        s = y[i]
        for j in range(i + 1, rank):
            s = s - a[j][i] * y[j]
        y[i] = s / a[i][i]
    out = np.zeros(n)
    for i in range(rank):
        out[piv[i]] = y[i]
    return out


def foot_report_numpy(P, forces, centres):
    """The wrench (2, 6) of each sole's loaded corners (f_z > 0) about its centre, by
    `FootContact.from_points`'s operations, the loaded mask (8,), and per sole the loaded
    corners' (positions, forces), k x 3 copies of their rows: all read-only."""
    loaded = forces[:, 2] > 0.0
    W = np.zeros((2, 6))
    feet = []
    for i in range(2):
        sel = N_PER_FOOT * i + np.flatnonzero(loaded[N_PER_FOOT * i : N_PER_FOOT * (i + 1)])
        if sel.size:
            r = P[sel] - centres[i]
            f = forces[sel]
            W[i, :3] = f.sum(axis=0)
            W[i, 3] = float((r[:, 1] * f[:, 2] - r[:, 2] * f[:, 1]).sum())
            W[i, 4] = float((r[:, 2] * f[:, 0] - r[:, 0] * f[:, 2]).sum())
            W[i, 5] = float((r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]).sum())
        pos, frc = P[sel], forces[sel]  # fancy indexing: copies
        pos.setflags(write=False)
        frc.setflags(write=False)
        feet.append((pos, frc))
    W.setflags(write=False)
    loaded.setflags(write=False)
    return W, loaded, feet[0], feet[1]
