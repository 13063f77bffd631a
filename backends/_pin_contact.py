"""Kinematics of the eight sole corners for the Pinocchio backend: world positions and point
Jacobians (Pinocchio velocity coordinates) from one kinematics pass."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..core.models import FloatingModel
from ..core.robot import SIDES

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
        centres = np.array([data.oMf[self.sole_frames[0]].translation,
                            data.oMf[self.sole_frames[1]].translation])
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
    return ContactProblem(0.5 * (G + G.T), J @ v_free, np.full(N_CORNERS, friction),
                          np.zeros(3 * N_CORNERS))
