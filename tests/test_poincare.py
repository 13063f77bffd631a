"""The restricted Poincaré map of the HZD on the ideal model (§5)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.analysis.poincare import PoincareResult, RestrictedPoincareMap
from stridelab.controllers.reference_gait import ReferenceGait
from stridelab.core.stance import THETA_WEIGHTS

GAIT = ReferenceGait.load()


@pytest.fixture(scope="module")
def pmap():
    return RestrictedPoincareMap(GAIT)


def test_section_state_at_fixed_point_is_the_gait(pmap):
    """On Z at x*, eq. (32)-(35) rebuild the gait's own state at θ* (round-off of the
    Newton solve on ξ_xy and of the gait's polynomial evaluation)."""
    q, dq = pmap.state_on_section(pmap.x_star)
    th = pmap.theta_star
    np.testing.assert_allclose(q, GAIT.h(th), atol=1e-12)
    np.testing.assert_allclose(dq, GAIT.dq_of_time(GAIT.time_of_theta(th)), atol=1e-10)


def test_section_state_is_on_z_for_a_perturbed_x(pmap):
    """Off the fixed point the rebuilt state still satisfies the outputs: u = u_d(θ*),
    ξ_xy = 0, ξ̇_xy = 0 and θ = θ* (eq. 25 with the corrections zero past mid-step)."""
    x = pmap.x_star + np.array([0.01, 0.01, 0.01])
    q, dq = pmap.state_on_section(x)
    th = pmap.theta_star
    S = pmap.ctrl.S_u
    np.testing.assert_allclose(S @ q, S @ GAIT.h(th), atol=1e-12)
    np.testing.assert_allclose(S @ dq, S @ GAIT.dh(th) * x[2], atol=1e-12)
    xi, dxi = pmap.ctrl._ankle_error(q, dq, GAIT.h(th), GAIT.dh(th) * x[2])
    assert np.abs(xi).max() < 1e-12 and np.abs(dxi).max() < 1e-10
    assert THETA_WEIGHTS @ q == pytest.approx(th, abs=1e-14)
    assert (q[1], dq[1], THETA_WEIGHTS @ dq) == pytest.approx(tuple(x), abs=1e-14)


def test_gait_is_a_fixed_point_and_m1_zero_is_unstable(pmap):
    """The designed gait is periodic under the law: P(x*) = x* to the RK4 integration and
    event-location error (1 ms steps, bisection to 1e-12 s): 1e-6 is three orders above the
    measured 2.6e-9. With M1 = 0 the map is unstable, as the paper finds for its gait
    (measured spectral radius 3.18 for ours)."""
    res = pmap.linearize()
    assert np.abs(res.residual).max() < 1e-6
    assert res.spectral_radius > 1.0
    assert not res.stable


def test_transient_gain_measures_growth_before_decay():
    """A non-normal A with ρ < 1 can grow an error before it decays: the gain is
    max_k ‖A^k‖₂, which is ‖A‖ for a normal A (never above 1 when ρ < 1)."""

    def result(A):
        A = np.asarray(A, float)
        return PoincareResult(np.zeros(10), np.zeros(3), A, np.linalg.eigvals(A), np.zeros(3))

    normal = result(np.diag([0.5, -0.8, 0.3]))
    assert normal.transient_gain() == pytest.approx(0.8) and normal.stable
    shear = result([[0.5, 10.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.1]])
    assert shear.stable and shear.spectral_radius == pytest.approx(0.5)
    # ‖A^k‖ ≈ 10 k 0.5^(k-1) peaks at k = 1..2 (10.0 and 10.0 + the diagonal)
    assert shear.transient_gain() > 10.0
    assert shear.transient_gain(1) == pytest.approx(np.linalg.norm(shear.A, 2))
    with pytest.raises(ValueError):
        shear.transient_gain(0)


def test_contact_demands_at_the_fixed_point_are_the_gaits():
    """Over the map's step from x* the law asks exactly the gait's ground wrench: its least
    normal force, |F_t|/F_n and largest yaw moment (`gait/check.py` metrics, on a 2001-sample
    grid; here at every 1 ms RK4 step: they agree within the grids' resolution)."""
    from stridelab.analysis.gait.check import evaluate
    from stridelab.controllers.wang2012 import WALKING_M1

    m = evaluate(GAIT)
    pm = RestrictedPoincareMap(GAIT, m1=WALKING_M1)
    d = pm.contact_demands(pm.x_star, mu=0.7)
    assert d["min_normal_force"] == pytest.approx(m["normal_force_min"], abs=0.5)
    assert d["max_yaw_moment"] == pytest.approx(m["stance_yaw_moment_max"], abs=0.05)
    mu = GAIT.params["mu"]
    assert d["max_friction_ratio"] == pytest.approx(m["stance_friction_ratio"] * mu, rel=0.01)
    assert d["within_friction"] and np.allclose(d["x_next"], pm.x_star, atol=1e-6)


class _PlainBisection(RestrictedPoincareMap):
    """The map with every event also located by the plain 40-step bisection (every midpoint
    integrated), asserting that `_event`'s shortcut gives the same state, bit for bit."""

    events = 0
    #: RK4 integrations each shortcut event made (the plain bisection makes 40 or 41)
    integrations: list[int] = []

    def _event(self, y, y_end, g, g0, g1):
        calls, rk4 = [0], self._rk4

        def counted(*args, **kwargs):
            calls[0] += 1
            return rk4(*args, **kwargs)

        self._rk4 = counted
        try:
            fast = super()._event(y, y_end, g, g0, g1)
        finally:
            del self._rk4
        type(self).integrations.append(calls[0])
        lo, hi = 0.0, self.h
        for _ in range(self.BISECTIONS):
            mid = 0.5 * (lo + hi)
            if g(self._rk4(y, mid)) > 0:
                lo = mid
            else:
                hi = mid
        np.testing.assert_array_equal(fast, self._rk4(y, hi))
        type(self).events += 1
        return fast


@settings(max_examples=4, deadline=None, derandomize=True)
@given(
    m16=st.floats(-2.0, 10.0),
    dx=st.tuples(*[st.floats(-0.02, 0.02)] * 3),
)
def test_event_location_is_the_plain_bisection_bit_for_bit(m16, dx):
    """The touchdown and the section are located by replaying the 40-step bisection on the
    RK4 step length, integrating only the midpoints whose sign is not known from a bracket
    about the crossing: over the Fig. 5 range of M1(6,1) and section errors up to 0.02 (twice
    the paper's perturbation), each event's state equals the plain bisection's exactly, so
    P(x) and A_z are unchanged by it."""
    m1 = np.zeros(10)
    m1[5] = m16
    pm = _PlainBisection(GAIT, m1=m1)
    before = _PlainBisection.events
    pm(pm.x_star + np.asarray(dx))
    assert _PlainBisection.events == before + 2  # the touchdown and the next section
    # ... and the shortcut did decide them (the regula falsi settled, the checks held)
    assert max(_PlainBisection.integrations[-2:]) <= 20, _PlainBisection.integrations[-2:]
