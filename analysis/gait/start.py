"""Starting points of the gait optimisation: inverse kinematics through a hand-shaped step.

The pelvis moves forward at constant speed from half a step behind the stance sole to half a
step ahead, sways towards the stance foot mid-step and rises a little; the swing sole travels
flat from (-L, w, 0) to (L, w, 0) on an arc. Inverse kinematics of the stance chain (torso
pose and swing-sole pose, 12 equations for 14 joints, the remaining freedom regularised
towards bent knees) gives the via-points and q_f; q̇_f T is the backward difference at the
end. Start 0 is the nominal shape; start k > 0 draws the shape's numbers from a seeded
generator, so the set of starts is reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from ...core.stance import StanceChain
from .params import GaitParams
from .problem import VIA_S


@dataclass(frozen=True)
class StepShape:
    """Numbers of the hand-shaped step (m): pelvis height at impact and its rise mid-step,
    lateral sway of the pelvis towards the stance foot, swing-sole apex height, forward shift
    of the pelvis at impact."""

    z_end: float = 0.77
    z_rise: float = 0.02
    sway: float = 0.035
    apex: float = 0.05
    x_shift: float = 0.0

    @classmethod
    def draw(cls, rng: np.random.Generator) -> StepShape:
        return cls(
            z_end=rng.uniform(0.74, 0.79),
            z_rise=rng.uniform(0.0, 0.04),
            sway=rng.uniform(0.0, 0.06),
            apex=rng.uniform(0.035, 0.07),
            x_shift=rng.uniform(-0.04, 0.04),
        )


def _targets(p: GaitParams, shape: StepShape, s: float) -> tuple[np.ndarray, np.ndarray]:
    L, w = p.step_length, p.step_width
    bump = 4.0 * s * (1.0 - s)
    pelvis = np.array(
        [
            -L / 2 + shape.x_shift + L * s,
            w / 2 - shape.sway * bump,
            shape.z_end + shape.z_rise * bump,
        ]
    )
    smooth = s * s * (3.0 - 2.0 * s)
    swing = np.array([-L + 2.0 * L * smooth, w, shape.apex * bump])
    return pelvis, swing


def inverse_kinematics(
    chain: StanceChain, pelvis: np.ndarray, swing: np.ndarray, q0: np.ndarray
) -> np.ndarray:
    """Joint angles putting the upright torso at ``pelvis`` and the flat swing sole at
    ``swing`` (stance sole at the identity), nearest to ``q0`` in the null space."""
    m, d = chain.model, chain.model.createData()
    base = pin.SE3ToXYZQUAT(pin.SE3.Identity())
    ref = np.asarray(q0, float)

    def res(q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(m, d, np.concatenate([base, q]))
        Mt, Ms = d.oMf[chain.torso_frame], d.oMf[chain.swing_sole_frame]
        return np.concatenate(
            [
                Mt.translation - pelvis,
                pin.log3(Mt.rotation),
                Ms.translation - swing,
                pin.log3(Ms.rotation),
                1e-3 * (q - ref),
            ]
        )

    sol = least_squares(res, ref, method="lm", xtol=1e-12, ftol=1e-12)
    return sol.x


def _q_ref() -> np.ndarray:
    q = np.zeros(14)
    q[2], q[3], q[4] = -0.15, 0.3, -0.15  # stance ankle, knee, hip pitch
    q[9], q[10], q[11] = -0.15, 0.3, -0.15  # swing hip pitch, knee, ankle pitch
    return q


def starting_point(chain: StanceChain, p: GaitParams, shape: StepShape) -> np.ndarray:
    """x (70) for a hand-shaped step."""
    q = _q_ref()
    out = {}
    for s in (*VIA_S, 0.98, 1.0):
        q = inverse_kinematics(chain, *_targets(p, shape, s), q)
        out[s] = q
    q_f = out[1.0]
    v_f = (out[1.0] - out[0.98]) / 0.02
    return np.concatenate([q_f, v_f, *(out[s] for s in VIA_S)])


def shapes(n: int, seed: int) -> list[StepShape]:
    """The shapes of ``n`` starts: the nominal one, then ``n - 1`` drawn with ``seed``."""
    rng = np.random.default_rng(seed)
    return [StepShape()] + [StepShape.draw(rng) for _ in range(n - 1)]
