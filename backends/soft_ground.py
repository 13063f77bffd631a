"""Compliant ground for the Pinocchio backend: Kelvin–Voigt normal force and a tangential
spring–damper anchored at the touch-down point, bounded by Coulomb friction (stick–slip).

Per sole corner, with depth ``δ = −z`` (z of the corner) and rates in world axes::

    f_n = max(0, k δ + c δ̇)                                   (Kelvin–Voigt, unilateral)
    f_t = −k_t (p_t − a) − c_t v_t,   |f_t| ≤ μ f_n            (stick, else slip)

``a`` is the anchor: the corner's ground-plane position when it touched down. While the
bound holds the corner sticks elastically; when it saturates the corner slides and the anchor
is dragged so that the spring carries exactly the friction force (``a = p_t + f_t / k_t``).

Time integration (``soft_integration`` option):

- ``"implicit"`` (default): the spring and damper are evaluated at the end of the step,
  ``δ⁺ = δ − dt v_n⁺``, which turns each law into a compliant contact constraint on the step
  impulse ``λ = f dt``::

      σ = v⁺ + R λ + b = 0 while in contact,   R = 1 / (dt (c + k dt)),   b = k z / (c + k dt)

  (and likewise tangentially with ``k_t, c_t`` and ``b_t = k_t (p_t − a) / (c_t + k_t dt)``).
  With unilaterality ``λ_n ≥ 0 ⟂ σ_n ≥ 0`` and the friction cone, this is the same contact
  problem as on rigid ground with a compliance ``R`` added to the Delassus diagonal, solved
  by the same solver (Lemke on the pyramid, or Pinocchio's cone solvers). Backward Euler on
  the spring–damper is unconditionally stable and dissipative (its numerical damping adds
  ``k dt`` to ``c``: 34 N s/m on 300 at the defaults and dt = 1 ms).
- ``"explicit"``: the forces are evaluated from the state at the start of the step and
  applied as generalised forces (penalty method). Explicit damping is stable only while
  ``c dt λ_max(G_foot) < 2``, with ``G_foot`` the Delassus block of one sole's corners: a
  sole is light sideways (a corner's effective mass is 0.18 kg along y, 0.6 kg along x,
  0.23 kg vertically on the standing robot) and its four corners' dampers act in parallel,
  ``λ_max ≈ 15 kg⁻¹``. At the default c = 300 N s/m and dt = 1 ms that is 4.5: the standing
  robot starts rattling on its corners within 0.1 s; at c = 100 N s/m (1.5) it stands and
  sinks the same 1 mm as the implicit scheme (tests/test_backend_pinocchio.py). Hence the
  implicit default, which stays exact at rest for a 100 times stiffer ground.

The defaults of `GroundModel` (k = 3.4e4 N/m, c = 300 N s/m per corner) make the standing
robot sink ``m g / (8 k) ≈ 1.0 mm``; the registered ``soft`` ground (`core.grounds.soft`, what
``--ground soft`` builds) is 10 times stiffer, 3.4e5 N/m and 949 N s/m, because on the former
the one-legged robot is at the edge of static stability (its docstring has the measurement).
The tangential spring and damper default to the normal ones (an isotropic ground), settable
through the backend options.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import InvalidInput, InvalidParameter
from ..core.plant import GroundModel


@dataclass(frozen=True)
class SoftParams:
    """Per-corner spring and damper of the soft ground (SI)."""

    k: float
    c: float
    kt: float
    ct: float
    integration: str = "implicit"

    @classmethod
    def from_ground(
        cls, ground: GroundModel, kt: float | None, ct: float | None, integration: str
    ) -> SoftParams:
        if integration not in ("implicit", "explicit"):
            raise InvalidInput(
                f"unknown soft_integration {integration!r}; valid: implicit, explicit"
            )
        kt = ground.stiffness if kt is None else float(kt)
        ct = ground.damping if ct is None else float(ct)
        if not kt > 0:
            raise InvalidParameter("soft_tangential_stiffness", kt, "must be positive (N/m)")
        if not ct >= 0:
            raise InvalidParameter("soft_tangential_damping", ct, "must be >= 0 (N s/m)")
        return cls(float(ground.stiffness), float(ground.damping), kt, ct, integration)


class SoftGround:
    """Anchors and force laws of the compliant ground for ``n`` contact points."""

    def __init__(self, params: SoftParams, n: int) -> None:
        self.p = params
        self.anchor = np.zeros((n, 2))
        self.anchored = np.zeros(n, bool)

    # ------------------------------------------------------------------ state
    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.anchor.copy(), self.anchored.copy()

    def set_state(self, s: tuple[np.ndarray, np.ndarray]) -> None:
        self.anchor[:] = s[0]
        self.anchored[:] = s[1]

    def clear(self) -> None:
        self.anchor[:] = 0.0
        self.anchored[:] = False

    def touch(self, idx: np.ndarray, pxy: np.ndarray) -> None:
        """Anchor the points ``idx`` that have no anchor yet at their positions ``pxy``."""
        new = ~self.anchored[idx]
        self.anchor[idx[new]] = pxy[new]
        self.anchored[idx[new]] = True

    # ------------------------------------------------------------------ implicit
    def compliance(
        self, idx: np.ndarray, z: np.ndarray, pxy: np.ndarray, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Compliance ``R`` and bias ``b`` (both (k, 3), rows x, y, z) of the backward-Euler
        spring–dampers of the points ``idx`` (anchored), heights ``z``, positions ``pxy``."""
        p = self.p
        bn = p.c + p.k * dt
        bt = p.ct + p.kt * dt
        k = len(idx)
        R = np.empty((k, 3))
        R[:, :2] = 1.0 / (dt * bt)
        R[:, 2] = 1.0 / (dt * bn)
        b = np.empty((k, 3))
        b[:, :2] = p.kt * (pxy - self.anchor[idx]) / bt
        b[:, 2] = p.k * z / bn
        return R, b

    def after_step(
        self,
        idx: np.ndarray,
        impulses: np.ndarray,
        sliding: np.ndarray,
        pxy_next: np.ndarray,
        dt: float,
    ) -> None:
        """Release unloaded points, drag the anchors of sliding ones (``idx`` were in the
        contact problem; ``pxy_next`` their positions at the end of the step)."""
        loaded = impulses[:, 2] > 0.0
        released = np.ones(len(self.anchored), bool)
        released[idx[loaded]] = False
        self.anchored[released] = False
        s = loaded & sliding
        if s.any():
            self.anchor[idx[s]] = pxy_next[s] + impulses[s, :2] / (dt * self.p.kt)

    # ------------------------------------------------------------------ explicit
    def explicit_forces(
        self, z: np.ndarray, pxy: np.ndarray, vel: np.ndarray, mu: float
    ) -> np.ndarray:
        """Penalty forces (n, 3) on every point from heights ``z``, positions ``pxy`` and
        velocities ``vel`` (n, 3) at the start of the step; updates the anchors."""
        p = self.p
        n = len(z)
        f = np.zeros((n, 3))
        inside = z < 0.0
        self.anchored[~inside] = False
        if not inside.any():
            return f
        idx = np.flatnonzero(inside)
        self.touch(idx, pxy[idx])
        fn = np.maximum(0.0, -p.k * z[idx] - p.c * vel[idx, 2])
        ft = -p.kt * (pxy[idx] - self.anchor[idx]) - p.ct * vel[idx, :2]
        norm = np.linalg.norm(ft, axis=1)
        lim = mu * fn
        slip = norm > lim
        if slip.any():
            scale = np.where(
                norm[slip] > 0, lim[slip] / np.where(norm[slip] > 0, norm[slip], 1.0), 0.0
            )
            ft[slip] *= scale[:, None]
            j = idx[slip]
            self.anchor[j] = pxy[j] + ft[slip] / p.kt
        f[idx, :2] = ft
        f[idx, 2] = fn
        return f
