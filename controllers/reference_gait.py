"""`ReferenceGait`: the designed periodic step as h_d(θ), ZMP_d(θ) and q_d(t) (§3, eq. 8-9).

The data file (default: the shipped ``controllers/data/reference_gait.json``) holds one step in
right stance as 14 degree-6 polynomials in s = t/T (paper coordinates q1..q14, stance sole at
the identity), with the design parameters, the robot it was designed for, the design's
variables and its metrics. Everything else is derived on load:

* θ(s) = cᵀ q(s) with c = `core.stance.THETA_WEIGHTS`, θ = −(q3 + q4/2) on our joint axes
  (eq. 8 with the paper's axes; see `core.stance`), is a polynomial too; the step runs from
  ``theta_i = θ(0)`` to ``theta_f = θ(1)`` and θ increases during forward walking
  (``theta_f > theta_i``, ``direction = +1``: the shipped gait has θ_i = −0.287,
  θ_f = 0.272). ``direction`` is the sign of θ_f − θ_i and `phase` maps θ to the increasing s
  in [0, 1]; nothing here assumes the sign.
* h_d(θ) = q(s(θ)) with s(θ) the inverse of the monotonic θ(s) (table lookup, then Newton on
  the polynomial to round-off), dh = q'(s)/θ'(s), ddh = (q''(s) - dh θ''(s)) / θ'(s)²: exact
  derivatives of the time polynomials, so eq. (9) holds to round-off along the step.
* Outside the step's θ range h_d continues from the nearer end with h'' ramping linearly to
  zero over `RAMP` = 0.02 rad and zero beyond (h, h', h'' continuous, so an integrator that
  steps across θ_f loses no order): a controller that sees θ past θ_f before touchdown keeps
  the swing foot moving with about its landing velocity, down onto the ground. A quadratic
  continuation
  (h'' held at its end value, up to 190 for the swing leg) decelerates the landing foot
  until it rises again: measured on the Pinocchio backend, a swing sole 0.9 mm short of the
  ground at θ_f (after a lateral q2 error of 0.017 rad) climbed back to 3 mm and the run
  diverged.
* ZMP_d(θ) is the ZMP of the reference motion itself (stance-chain RNEA along the step),
  tabulated at 2049 values of s on first use and interpolated by a cubic spline in s (error
  below 1e-8 m, largest in the end intervals, `tests/test_gait.py`); outside the step it
  holds the end value.
* Time functions: on [0, T] they are the polynomials; outside, θ continues at its end rate
  (θ̈ = 0) and q = h_d(θ(t)).
* ``impact``: the flat-foot impact at the end of the step computed by `core.impact.impact_map`
  on the floating state; its relabelled post-impact state is `initial_state()` (the
  periodicity residual measures how exactly).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np

from ..core.errors import InvalidInput
from ..core.files import read_small_file
from ..core.stance import THETA_WEIGHTS

try:  # the compiled scalar query (controllers/_gait_kernel.pyx); Python otherwise
    from . import _gait_kernel
except ImportError:  # pragma: no cover - not built (no C compiler)
    _gait_kernel = None
if getattr(_gait_kernel, "API", None) != 1:  # not built, or a stale build
    _gait_kernel = None

FORMAT = "stridelab.reference_gait/1"
DEGREE = 6
_NTAB = 2049


def default_path() -> Path:
    """The shipped gait file."""
    try:
        return Path(str(resources.files("stridelab.controllers") / "data" / "reference_gait.json"))
    except (ModuleNotFoundError, TypeError):  # pragma: no cover - not installed as a package
        return Path(__file__).parent / "data" / "reference_gait.json"


@dataclass(frozen=True)
class GaitImpact:
    """The impact at the end of the step (right stance -> left stance, eq. 7).

    ``pre``: (q_f, q̇_f); ``post``: relabelled post-impact (q, q̇) from `core.impact.impact_map`;
    ``impulse``: [force, moment about the landing sole centre] of the ground on the landing
    foot, world axes (N s, N m s); ``cop``: its centre of pressure relative to the landing sole
    centre (x, y); ``friction_ratio``: |Λ_t| / Λ_n; ``released``: every corner of the released
    sole moves up; ``old_corner_vz``: their vertical velocities (m/s).
    """

    pre: tuple[np.ndarray, np.ndarray]
    post: tuple[np.ndarray, np.ndarray]
    impulse: np.ndarray
    cop: np.ndarray
    friction_ratio: float
    released: bool
    old_corner_vz: np.ndarray


class ReferenceGait:
    """One step of the periodic reference gait, in right-stance paper coordinates."""

    def __init__(
        self,
        coefficients,
        duration: float,
        params: dict | None = None,
        metrics: dict | None = None,
        robot: dict | None = None,
        variables=None,
        design: dict | None = None,
    ) -> None:
        C = np.array(coefficients, dtype=float)
        if C.shape == (14, DEGREE + 1):
            C = C.T
        if C.shape != (DEGREE + 1, 14):
            raise InvalidInput(
                f"reference gait needs 14 polynomials of degree {DEGREE} "
                f"(coefficients shape (14, 7)), got {np.shape(coefficients)}"
            )
        if not (math.isfinite(duration) and duration > 0):
            raise InvalidInput(f"reference gait duration must be positive, got {duration!r}")
        self.C = C  # (7, 14), lowest power first, in s = t/T
        self.duration = float(duration)
        self.params = dict(params or {})
        self.metrics = dict(metrics or {})
        self.robot_dict = dict(robot or {})
        self.variables = None if variables is None else np.asarray(variables, float)
        self.design = dict(design or {})
        j = np.arange(DEGREE + 1, dtype=float)
        self.C1 = C[1:] * j[1:, None]  # d/ds, (6, 14)
        self.C2 = self.C1[1:] * j[1:-1, None]  # d²/ds², (5, 14)
        self.cth = C @ THETA_WEIGHTS  # θ(s) coefficients (7,)
        self.cth1 = self.C1 @ THETA_WEIGHTS
        self.cth2 = self.C2 @ THETA_WEIGHTS
        self._cth_l = [float(c) for c in self.cth[::-1]]  # Horner, highest first
        self._cth1_l = [float(c) for c in self.cth1[::-1]]
        # one matrix product gives h, h', h'' from 28 weighted powers of s (see _path_at_s)
        Kb = np.zeros((28, 42))
        Kb[0:7, 0:14] = C
        Kb[7:13, 14:28] = self.C1
        Kb[14:20, 28:42] = self.C1
        Kb[21:26, 28:42] = self.C2
        self._Kb = Kb
        self._cth2_l = [float(c) for c in self.cth2[::-1]]
        self.theta_i = self._th(0.0)
        self.theta_f = self._th(1.0)
        self.direction = 1.0 if self.theta_f > self.theta_i else -1.0
        s = np.linspace(0.0, 1.0, _NTAB)
        dth = np.polyval(self.cth1[::-1], s)
        if not np.all(self.direction * dth > 0):
            raise InvalidInput("reference gait: θ(s) is not strictly monotonic over the step")
        self._lo, self._hi = min(self.theta_i, self.theta_f), max(self.theta_i, self.theta_f)
        # s at a uniform grid of θ (Newton to round-off): the start of every scalar inversion
        th_u = np.linspace(self._lo, self._hi, _NTAB)
        th_s = np.polyval(self.cth[::-1], s)
        order = np.argsort(th_s)
        s_u = np.interp(th_u, th_s[order], s[order])
        for _ in range(4):
            s_u = np.clip(
                s_u - (np.polyval(self.cth[::-1], s_u) - th_u) / np.polyval(self.cth1[::-1], s_u),
                0.0,
                1.0,
            )
        self._s_u = [float(v) for v in s_u]
        self._s_u_arr = s_u
        self._th_u = th_u
        self._inv_dth_u = (_NTAB - 1) / (self._hi - self._lo)
        self._last: tuple[float, float] | None = None
        self._memo: tuple | None = None
        #: the compiled s(θ) and weights of `_path_at_s` (None: the Python loops below)
        self._weights = np.zeros(28)
        self._bind_query()
        # ends for the quadratic continuation: (θ_end, h, h', h'') at s = 0 and s = 1
        self._ends = {e: (self._th(e), *(a.copy() for a in self._path_at_s(e))) for e in (0.0, 1.0)}
        self._dth_end = {e: self._dth(e) / self.duration for e in (0.0, 1.0)}

    def _bind_query(self, compiled: bool = True) -> None:
        """The compiled query on this gait's table and weights buffer (None where the kernel
        is not built, or with ``compiled=False``: the Python loops). `__init__` calls it, and
        `__setstate__` after a copy or unpickling (the query holds memoryviews of the arrays:
        it cannot be pickled, and a copied one would write the original's weights)."""
        self._query = None
        if compiled and _gait_kernel is not None:
            self._query = _gait_kernel.Query(
                self._s_u_arr,
                np.array(self._cth_l),
                np.array(self._cth1_l),
                np.array(self._cth2_l),
                self._lo,
                self._hi,
                self._inv_dth_u,
                self._weights,
            )

    def __getstate__(self) -> dict:
        """Everything but the compiled query (rebound by `__setstate__`; whether it was in use
        is kept) and the memo of the last θ (views handed out uncopied: a cache)."""
        state = self.__dict__.copy()
        state["_query_compiled"] = state.pop("_query", None) is not None
        state["_last"] = state["_memo"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        state = dict(state)
        compiled = state.pop("_query_compiled", True)
        self.__dict__.update(state)
        self._bind_query(compiled)

    # ------------------------------------------------------------------ file
    @classmethod
    def load(cls, path: str | Path | None = None) -> ReferenceGait:
        p = default_path() if path is None else Path(path)
        try:
            d = json.loads(read_small_file(p, "reference gait file"))
        except FileNotFoundError:
            raise InvalidInput(f"reference gait file not found: {p}") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise InvalidInput(f"reference gait file unreadable: {p}: {e}") from None
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise InvalidInput(f"{p} is not a reference gait file (format {FORMAT!r})")
        try:
            return cls.from_dict(d)
        except (KeyError, TypeError, ValueError) as e:
            raise InvalidInput(f"reference gait file {p} is malformed: {e}") from None

    @classmethod
    def from_dict(cls, d: dict) -> ReferenceGait:
        """The gait of a `to_dict` (what a file holds); raises KeyError, TypeError or
        ValueError on a malformed one (`load` turns them into one-line errors)."""
        return cls(
            d["coefficients"],
            float(d["duration"]),
            d.get("params"),
            d.get("metrics"),
            d.get("robot"),
            d.get("variables"),
            d.get("design"),
        )

    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "description": "one step in right stance: q1..q14(s), s = t/duration, power basis "
            "lowest first (paper coordinates, stance sole at the identity)",
            "duration": self.duration,
            "coefficients": self.C.T.tolist(),
            "params": self.params,
            "metrics": self.metrics,
            "robot": self.robot_dict,
            "variables": None if self.variables is None else self.variables.tolist(),
            "design": self.design,
        }

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(_jsonable(self.to_dict()), indent=1) + "\n")
        return p

    # ------------------------------------------------------------------ figures
    @property
    def step_length(self) -> float:
        return float(self.params.get("step_length", self.metrics.get("step_length", np.nan)))

    @property
    def step_width(self) -> float:
        return float(self.params.get("step_width", self.metrics.get("step_width", np.nan)))

    @property
    def speed(self) -> float:
        return self.step_length / self.duration

    @cached_property
    def robot(self):
        from ..core.robot import RobotParams

        return RobotParams.from_dict(self.robot_dict) if self.robot_dict else RobotParams()

    @cached_property
    def chain(self):
        from ..core.stance import StanceChain

        return StanceChain(self.robot)

    # ------------------------------------------------------------------ polynomials in s
    def _th(self, s: float) -> float:
        v = 0.0
        for c in self._cth_l:
            v = v * s + c
        return v

    def _dth(self, s: float) -> float:
        v = 0.0
        for c in self._cth1_l:
            v = v * s + c
        return v

    def _path_at_s(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(h, h', h'') at one s inside the step (read-only views into one fresh array).

        h = p·C, h' = (p/θ')·C', h'' = (p/θ'²)·C'' - (p θ''/θ'³)·C' with p = [1, s, .., s^6]:
        the weights are scalars, so one product with the stacked coefficients gives all
        three (numpy's per-call overhead, not arithmetic, is the cost at this size). The
        compiled query forms the same weights."""
        if self._query is not None:
            self._query.weights(s)
            r = np.dot(self._weights, self._Kb)
            r.flags.writeable = False
            return r[:14], r[14:28], r[28:]
        t1 = 0.0
        for c in self._cth1_l:
            t1 = t1 * s + c
        t2 = 0.0
        for c in self._cth2_l:
            t2 = t2 * s + c
        a = 1.0 / t1
        c = a * a
        b = -t2 * c * a
        s2 = s * s
        s3 = s2 * s
        s4 = s3 * s
        s5 = s4 * s
        r = np.dot(
            np.array(
                (
                    1.0,
                    s,
                    s2,
                    s3,
                    s4,
                    s5,
                    s5 * s,
                    a,
                    a * s,
                    a * s2,
                    a * s3,
                    a * s4,
                    a * s5,
                    0.0,
                    b,
                    b * s,
                    b * s2,
                    b * s3,
                    b * s4,
                    b * s5,
                    0.0,
                    c,
                    c * s,
                    c * s2,
                    c * s3,
                    c * s4,
                    0.0,
                    0.0,
                )
            ),
            self._Kb,
        )
        r.flags.writeable = False
        return r[:14], r[14:28], r[28:]

    def _s_scalar(self, th: float) -> float:
        last = self._last
        if last is not None and last[0] == th:
            return last[1]
        if self._query is not None:  # the same arithmetic, compiled
            s = self._query.s(th)
            self._last = (th, s)
            return s
        S = self._s_u
        if th <= self._lo or th >= self._hi:  # at or past an end: the end's s
            s = S[0] if th <= self._lo else S[-1]
            self._last = (th, s)
            return s
        u = (th - self._lo) * self._inv_dth_u
        i = int(u)
        if i > _NTAB - 2:
            i = _NTAB - 2
        s = S[i] + (u - i) * (S[i + 1] - S[i])
        c = self._cth_l
        for _ in range(2):  # Newton from a < 1e-8 start: round-off after the second step
            v, d = c[0], 0.0
            for ck in c[1:]:
                d = d * s + v
                v = v * s + ck
            s -= (v - th) / d
        s = 1.0 if s > 1.0 else (0.0 if s < 0.0 else s)
        self._last = (th, s)
        return s

    def _s_array(self, th: np.ndarray) -> np.ndarray:
        s = np.interp(th, self._th_u, self._s_u_arr)  # holds the end values outside
        inside = (th > self._lo) & (th < self._hi)
        for _ in range(2):
            step = (np.polyval(self.cth[::-1], s) - th) / np.polyval(self.cth1[::-1], s)
            s = np.where(inside, s - step, s)
        return np.clip(s, 0.0, 1.0)

    def phase(self, theta) -> float | np.ndarray:
        """s(θ) in [0, 1] (clipped): the fraction of the step at θ, increasing along it."""
        if np.ndim(theta) == 0:
            return self._s_scalar(float(theta))
        return self._s_array(np.asarray(theta, float))

    # ------------------------------------------------------------------ h_d(θ) and ZMP_d(θ)
    def _scalar(self, th: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(h, h', h'') at one θ, memoised for the last θ (callers must not modify)."""
        m = self._memo
        if m is not None and m[0] == th:
            return m[1]
        if th < self._lo or th > self._hi:
            end = 1.0 if (th - self.theta_f) * self.direction > 0 else 0.0
            t0, q, dh, ddh = self._ends[end]
            out = _continue(q, dh, ddh, th - t0)
            for a in out:  # shared by every caller of this θ (`at` hands them out uncopied)
                a.setflags(write=False)
        else:
            out = self._path_at_s(self._s_scalar(th))  # read-only views already
        self._memo = (th, out)
        return out

    def path(self, theta) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(h_d, ∂h_d/∂θ, ∂²h_d/∂θ²) at θ: (14,) each, or (n, 14) for an array of θ."""
        if np.ndim(theta) == 0:
            q, dh, ddh = self._scalar(float(theta))
            return q.copy(), dh.copy(), ddh.copy()
        th = np.asarray(theta, float).reshape(-1)
        s = self._s_array(th)
        P = s[:, None] ** np.arange(DEGREE + 1)
        q = P @ self.C
        d1 = P[:, :-1] @ self.C1
        d2 = P[:, :-2] @ self.C2
        t1 = P[:, :-1] @ self.cth1
        t2 = P[:, :-2] @ self.cth2
        dh = d1 / t1[:, None]
        ddh = (d2 - dh * t2[:, None]) / (t1 * t1)[:, None]
        for end, mask in (
            (0.0, (th - self.theta_i) * self.direction < 0),
            (1.0, (th - self.theta_f) * self.direction > 0),
        ):
            if mask.any():
                t0, qe, dhe, ddhe = self._ends[end]
                for k in np.flatnonzero(mask):
                    q[k], dh[k], ddh[k] = _continue(qe, dhe, ddhe, float(th[k] - t0))
        return q, dh, ddh

    def h(self, theta) -> np.ndarray:
        """q_d = h_d(θ), (14,) (or (n, 14))."""
        if isinstance(theta, float):
            return self._scalar(theta)[0].copy()
        return self.path(theta)[0]

    def dh(self, theta) -> np.ndarray:
        """∂h_d/∂θ."""
        if isinstance(theta, float):
            return self._scalar(theta)[1].copy()
        return self.path(theta)[1]

    def ddh(self, theta) -> np.ndarray:
        """∂²h_d/∂θ²."""
        if isinstance(theta, float):
            return self._scalar(theta)[2].copy()
        return self.path(theta)[2]

    @cached_property
    def _zmp_tab(self) -> tuple[np.ndarray, np.ndarray, list]:
        """Cubic spline of ZMP(s) on a uniform grid: knots, coefficients (4, n-1, 2) and the
        same per interval as tuples (the scalar path)."""
        from scipy.interpolate import CubicSpline

        s = np.linspace(0.0, 1.0, _NTAB)
        q, dq, ddq = self.state_at_s(s)
        z = np.empty((s.size, 2))
        for k in range(s.size):
            _, w = self.chain.rnea(q[k], dq[k], ddq[k])
            z[k] = (-w[4] / w[2], w[3] / w[2])
        c = CubicSpline(s, z, axis=0, bc_type="not-a-knot").c
        rows = [tuple(float(v) for v in c[:, i, :].T.ravel()) for i in range(s.size - 1)]
        return s, c, rows

    def _zmp_scalar(self, theta: float) -> tuple[float, float]:
        s_tab, _, rows = self._zmp_tab
        n = s_tab.size - 1
        s = self._s_scalar(theta)
        i = int(s * n)
        if i > n - 1:
            i = n - 1
        u = s - i / n
        a0, b0, c0, d0, a1, b1, c1, d1 = rows[i]
        return ((a0 * u + b0) * u + c0) * u + d0, ((a1 * u + b1) * u + c1) * u + d1

    def at(self, theta: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        """(h_d, h_d', h_d'', ZMP_d x, ZMP_d y) at one θ: the walking law's query of every
        tick, in one call and without copies — the arrays are the memo's, read them only."""
        th = float(theta)
        h, dh, ddh = self._scalar(th)
        zx, zy = self._zmp_scalar(th)
        return h, dh, ddh, zx, zy

    def zmp(self, theta) -> np.ndarray:
        """ZMP_d(θ), (2,) (or (n, 2)): x forward, y left, in the stance sole frame relative to
        the sole centre (m). Holds the end value outside the step."""
        s_tab, c, rows = self._zmp_tab
        n = s_tab.size - 1
        if np.ndim(theta) == 0:
            return np.array(self._zmp_scalar(float(theta)))
        s = self.phase(theta)
        i = np.minimum((s * n).astype(int), n - 1)
        u = (s - s_tab[i])[:, None]
        return ((c[0, i] * u + c[1, i]) * u + c[2, i]) * u + c[3, i]

    # ------------------------------------------------------------------ time
    def state_at_s(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q̇, q̈) of the step polynomials at s = t/T (vectorised, no continuation)."""
        s = np.asarray(s, float)
        P = s[..., None] ** np.arange(DEGREE + 1)
        T = self.duration
        return P @ self.C, (P[..., :-1] @ self.C1) / T, (P[..., :-2] @ self.C2) / (T * T)

    def theta_of_time(self, t):
        """θ(t); linear at the end rates outside [0, T]."""
        T = self.duration
        t = np.asarray(t, float)
        s = np.clip(t / T, 0.0, 1.0)
        th = np.polyval(self.cth[::-1], s)
        th = np.where(t > T, self.theta_f + self._dth_end[1.0] * (t - T), th)
        th = np.where(t < 0, self.theta_i + self._dth_end[0.0] * t, th)
        return float(th) if th.ndim == 0 else th

    def dtheta_of_time(self, t):
        """θ̇(t) (rad/s); the end rates outside [0, T]."""
        T = self.duration
        if isinstance(t, float):  # one instant: np.polyval's Horner, in floats
            s = t / T
            return float(self._dth(0.0 if s < 0.0 else (1.0 if s > 1.0 else s)) / T)
        s = np.clip(np.asarray(t, float) / T, 0.0, 1.0)
        v = np.polyval(self.cth1[::-1], s) / T
        return float(v) if v.ndim == 0 else v

    def time_of_theta(self, theta):
        """t(θ): the inverse of `theta_of_time` (linear continuation outside the step)."""
        T = self.duration
        if isinstance(theta, float):  # one θ: the array path's arithmetic without arrays
            th = float(theta)
            if (th - self.theta_i) * self.direction < 0:
                return (th - self.theta_i) / self._dth_end[0.0]
            if (th - self.theta_f) * self.direction > 0:
                return T + (th - self.theta_f) / self._dth_end[1.0]
            return self._s_scalar(th) * T
        th = np.asarray(theta, float)
        t = np.asarray(self.phase(th), float) * T
        past = (th - self.theta_f) * self.direction > 0
        before = (th - self.theta_i) * self.direction < 0
        t = np.where(past, T + (th - self.theta_f) / self._dth_end[1.0], t)
        t = np.where(before, (th - self.theta_i) / self._dth_end[0.0], t)
        return float(t) if t.ndim == 0 else t

    def _time(self, t, which: int):
        T = self.duration
        if isinstance(t, float) and 0.0 <= t <= T:  # one instant of the step: one product
            P = (t / T) ** np.arange(DEGREE + 1)
            if which == 0:
                return P @ self.C
            return (P[:-1] @ self.C1) / T if which == 1 else (P[:-2] @ self.C2) / (T * T)
        t_arr = np.asarray(t, float)
        inside = (t_arr >= 0) & (t_arr <= T)
        out = self.state_at_s(np.clip(t_arr / T, 0.0, 1.0))[which]
        if not np.all(inside):
            th = self.theta_of_time(t_arr)
            rate = np.where(t_arr > T, self._dth_end[1.0], self._dth_end[0.0])
            q, dh, ddh = self.path(np.atleast_1d(th))
            ext = (q, dh * np.atleast_1d(rate)[:, None], ddh * (np.atleast_1d(rate) ** 2)[:, None])[
                which
            ]
            if t_arr.ndim == 0:
                return ext[0]
            out = np.where(inside[:, None], out, ext)
        return out

    def q_of_time(self, t) -> np.ndarray:
        """q_d(t), (14,) or (n, 14)."""
        return self._time(t, 0)

    def dq_of_time(self, t) -> np.ndarray:
        return self._time(t, 1)

    def ddq_of_time(self, t) -> np.ndarray:
        return self._time(t, 2)

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q_i, q̇_i): the step's start, equal to the relabelled post-impact state."""
        return self.C[0].copy(), self.C1[0] / self.duration

    def final_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q_f, q̇_f): just before the impact."""
        return self.C.sum(axis=0), self.C1.sum(axis=0) / self.duration

    @cached_property
    def impact(self) -> GaitImpact:
        """The impact at the end of the step, by `core.impact.impact_map`."""
        import pinocchio as pin

        from ..core.impact import impact_map
        from ..core.stance import StanceCoordinates

        ch = self.chain
        q_f, dq_f = self.final_state()
        pre = ch.to_state(StanceCoordinates("right", q_f, dq_f, pin.SE3.Identity(), np.zeros(6)))
        r = impact_map(ch.floating, pre, "left")
        c = ch.coordinates(r.state, "left")
        sole = ch.floating.sole_pose(pre, "left")
        lam = r.impulse
        cop = np.full(2, np.nan)
        if lam[2] > 0:
            local = sole.rotation.T @ (r.impulse_cop - sole.position)
            cop = local[:2]
        return GaitImpact(
            (q_f, dq_f), (c.q, c.dq), lam, cop, r.friction_ratio, r.released, r.old_corner_vz
        )

    def __repr__(self) -> str:
        return (
            f"ReferenceGait(step_length={self.step_length:.3f} m, "
            f"duration={self.duration:.3f} s, theta {self.theta_i:.4f} -> "
            f"{self.theta_f:.4f} rad)"
        )


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    return o


#: length (rad) over which h'' ramps to zero outside the step (see the module docstring)
RAMP = 0.02


def _continue(h0: np.ndarray, h1: np.ndarray, h2: np.ndarray, x: float):
    """(h, h', h'') at a distance x past an end of the step: h'' = h2 (1 - x/D) for |x| <= D,
    0 beyond, D = RAMP with the sign of x; h and h' integrate it (C² at the end)."""
    D = RAMP if x >= 0 else -RAMP
    if abs(x) <= RAMP:
        return (
            h0 + h1 * x + h2 * (x * x / 2 - x**3 / (6 * D)),
            h1 + h2 * (x - x * x / (2 * D)),
            h2 * (1 - x / D),
        )
    return h0 + h1 * x + h2 * D * (x / 2 - D / 6), h1 + h2 * D / 2, np.zeros_like(h2)
