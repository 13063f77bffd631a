"""The paper's control law: closed-form rows equal the unit-acceleration construction
(eq. 4–5, B.3–B.4), and the solved accelerations achieve every output equation."""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.controllers import wang2012 as W2012
from stridelab.controllers.reference import Correction
from stridelab.controllers.wang2012 import Wang2012Controller, parse_m1
from stridelab.core.errors import InvalidParameter
from stridelab.core.robot import RobotParams
from stridelab.core.stance import THETA_WEIGHTS, theta

ROBOT = RobotParams()
#: machines without a C compiler run the numpy assembly only (as for the Lemke kernel)
_ALLOW_NUMPY = os.environ.get("STRIDELAB_ALLOW_NUMPY_LEMKE") == "1"


class SmoothPath:
    """A smooth joint path and ZMP path in θ (test input, not a gait): every joint moves."""

    theta_i, theta_f = -0.25, 0.25

    def __init__(self):
        rng = np.random.default_rng(7)
        self.a = rng.uniform(-0.2, 0.2, 14)
        self.b = rng.uniform(-0.5, 0.5, 14)
        self.w = rng.uniform(1.0, 4.0, 14)
        self.a[2], self.a[3] = 0.0, 0.4  # stance ankle pitch and knee near a bent stance

    def h(self, th):
        return self.a + self.b * np.sin(self.w * th)

    def dh(self, th):
        return self.b * self.w * np.cos(self.w * th)

    def ddh(self, th):
        return -self.b * self.w**2 * np.sin(self.w * th)

    def zmp(self, th):
        return np.array([0.3 * th, 0.01 * np.cos(th)])


def _controller(m1=None):
    c = Wang2012Controller(ROBOT, reference=SmoothPath(), m1=m1)
    return c


joint = st.floats(-0.4, 0.4)
rate = st.floats(-1.5, 1.5)
vec14 = st.lists(joint, min_size=14, max_size=14).map(np.array)
rvec14 = st.lists(rate, min_size=14, max_size=14).map(np.array)


def _unit_construction(ctrl, q, dq):
    """The paper's way: evaluate each output equation at q̈ = 0 and at q̈ = e_i."""
    ch, m = ctrl.chain, ctrl.chain.model
    d = m.createData()
    g = ctrl.gains
    th = theta(q)
    dth = THETA_WEIGHTS @ dq
    ref = ctrl.ref
    p = ref.zmp(th)
    xi_c, dxi_c, ddxi_c = ctrl.mem.xi_c(th)
    uc, duc, dduc = ctrl.mem.u_c(th)
    jid = ctrl._ankle

    def frame13(qq, vv, aa):
        pin.forwardKinematics(
            m, d, ch.pin_configuration(qq), ch.pin_velocity(vv), np.concatenate([np.zeros(6), aa])
        )
        R = d.oMi[jid].rotation.copy()  # the data is reused for the desired frame
        return R, R @ d.v[jid].angular, R @ d.a[jid].angular

    def f(ddq):
        _, wrench = ch.rnea(q, dq, ddq)
        F, Mo = wrench[:3], wrench[3:]
        zmp_rows = np.array([Mo[0] - p[1] * F[2], Mo[1] + p[0] * F[2]])
        ddth = THETA_WEIGHTS @ ddq
        qd, dqd = ref.h(th), ref.dh(th) * dth
        ddqd = ref.ddh(th) * dth**2 + ref.dh(th) * ddth
        R, w, dw = frame13(q, dq, ddq)
        Rd, wd, dwd = frame13(qd, dqd, ddqd)
        xi = 0.5 * sum(np.cross(R[:, k], Rd[:, k]) for k in range(3))[:2]
        dxi, ddxi = (wd - w)[:2], (dwd - dw)[:2]
        ankle = (
            ddxi
            - (ddxi_c * dth**2 + dxi_c * ddth)
            + g.K1 / g.eps * (dxi - dxi_c * dth)
            + g.K2 / g.eps**2 * (xi - xi_c)
        )
        S = ctrl.S_u
        y = S @ (q - qd) - uc
        dy = S @ (dq - dqd) - duc * dth
        ddy = S @ (ddq - ddqd) - (dduc * dth**2 + duc * ddth)
        kd, kp = g.joint_gains()  # per row: the first (stance ankle yaw) uses eps_yaw
        joints = ddy + kd * dy + kp * y
        return zmp_rows, ankle, joints

    H = f(np.zeros(14))
    cols = [f(e) for e in np.eye(14)]
    W = [np.array([c[k] - H[k] for c in cols]).T for k in range(3)]
    return W, H


def _correct(ctrl, q, seed: int) -> None:
    """Put random impact corrections u_c, ξ_xyc in force, started just before θ(q)."""
    rng = np.random.default_rng(seed)
    th = theta(q)
    ctrl.mem.u_c = Correction(th - 0.05, th + 0.2, rng.normal(0, 0.02, 10), rng.normal(0, 0.1, 10))
    ctrl.mem.xi_c = Correction(th - 0.05, th + 0.2, rng.normal(0, 0.02, 2), rng.normal(0, 0.1, 2))


#: the kernel may be missing only where the environment says a C compiler is absent
#: (STRIDELAB_ALLOW_NUMPY_LEMKE=1); then the compiled variants are skipped, everywhere else a
#: missing kernel fails `test_compiled_row_kernel_is_built_and_in_use`
NO_KERNEL_ALLOWED = W2012._kernel is None and _ALLOW_NUMPY
NO_KERNEL_REASON = (
    "controllers/_wang2012_kernel is not built and STRIDELAB_ALLOW_NUMPY_LEMKE=1 "
    "accepts the numpy assembly"
)
needs_row_kernel = pytest.mark.skipif(NO_KERNEL_ALLOWED, reason=NO_KERNEL_REASON)


@needs_row_kernel
def test_compiled_row_kernel_is_built_and_in_use(monkeypatch):
    assert W2012._kernel is not None, (
        "stridelab.controllers._wang2012_kernel is not importable: the extension was not built "
        "(pip install -e . compiles it; set STRIDELAB_ALLOW_NUMPY_LEMKE=1 to accept numpy)"
    )
    ctrl = _controller()
    assert ctrl._law is ctrl._compiled_law is not None
    calls = []
    real = ctrl._law

    class Recording:  # the kernel's Law, counting the calls rows() and accelerations() make
        def __getattr__(self, name):
            calls.append(name)
            return getattr(real, name)

    monkeypatch.setattr(ctrl, "_law", Recording())
    ctrl.accelerations(np.zeros(14), np.full(14, 0.1))
    # the kernel writes the configurations, assembles and solves by default
    assert calls == ["state", "desired", "assemble", "solve"]


ASSEMBLIES = [
    pytest.param(False, id="numpy"),
    pytest.param(True, id="compiled", marks=needs_row_kernel),
]


@pytest.mark.parametrize("compiled", ASSEMBLIES)
@settings(max_examples=25, deadline=None)
@given(q=vec14, dq=rvec14, corrected=st.booleans())
def test_closed_form_rows_equal_unit_acceleration_construction(compiled, q, dq, corrected):
    ctrl = _controller(m1={6: 5.0})
    if corrected:  # an impact correction in force, as at the start of a step
        _correct(ctrl, q, seed=1)
    r = ctrl.rows(q, dq, compiled=compiled)
    (W, Ws, Wj), (H, Hs, Hj) = _unit_construction(ctrl, q, dq)
    # tolerance: both evaluate the same rigid-body terms; the unit construction subtracts
    # two O(100 N m) evaluations, losing ~1e-13 relative; 1e-8 absolute is far below any
    # modelling error (a wrong sign or frame is O(1))
    for a, b in ((r.W, W), (r.H, H), (r.Ws, Ws), (r.Hs, Hs), (r.Wj, Wj), (r.Hj, Hj)):
        np.testing.assert_allclose(a, b, atol=1e-8 * (1 + np.abs(b).max()))


@settings(max_examples=15, deadline=None)
@given(vec14, rvec14)
def test_solution_puts_zmp_at_desired_and_torques_are_inverse_dynamics(q, dq):
    ctrl = _controller()
    tau, r, ddq = ctrl.paper_torques(q, dq)
    tau_rnea, wrench = ctrl.chain.rnea(q, dq, ddq)
    # eq. (1): the torques are the stance-chain inverse dynamics of the solved q̈
    np.testing.assert_allclose(tau, tau_rnea, atol=1e-8 * (1 + np.abs(tau).max()))
    # eq. (11): the ZMP of the resulting ground wrench is ZMP_d(θ) (if the foot is loaded)
    if wrench[2] > 1.0:
        zmp = np.array([-wrench[4] / wrench[2], wrench[3] / wrench[2]])
        np.testing.assert_allclose(zmp, ctrl.ref.zmp(theta(q)), atol=1e-9)


@needs_row_kernel
@settings(max_examples=25, deadline=None)
@given(vec14, rvec14, st.booleans())
def test_compiled_and_numpy_assemblies_agree_to_round_off(q, dq, corrected):
    ctrl = _controller(m1={1: 2.0, 6: 5.0})
    if corrected:
        _correct(ctrl, q, seed=2)
    a = ctrl.rows(q, dq, compiled=True)
    A, B, xi = a.A.copy(), a.B.copy(), a.xi.copy()
    b = ctrl.rows(q, dq, compiled=False)
    # the same sums in another order: round-off of the O(100) terms only
    np.testing.assert_allclose(A, b.A, rtol=0, atol=1e-12 * (1 + np.abs(b.A).max()))
    np.testing.assert_allclose(B, b.B, rtol=0, atol=1e-12 * (1 + np.abs(b.B).max()))
    np.testing.assert_allclose(xi, b.xi, rtol=0, atol=1e-15)


@needs_row_kernel
@settings(max_examples=25, deadline=None)
@given(vec14, rvec14)
def test_compiled_solve_is_scipys_dgesv_bit_for_bit(q, dq):
    """The kernel hands LAPACK's dgesv the same column-major A and B as scipy's wrapper (the
    numpy path's solve), so q̈ is the same to the last bit."""
    ctrl = _controller(m1={1: 2.0, 6: 5.0})
    ddq, r = ctrl.accelerations(q, dq)
    _, _, x, info = W2012._dgesv(r.A, r.B)
    assert info == 0
    assert np.array_equal(ddq, -x)


def test_m1_parsing_names_the_entry():
    assert parse_m1({6: 5})[5] == 5.0
    with pytest.raises(InvalidParameter, match=r"M1\(11,1\)"):
        parse_m1({11: 1.0})
    with pytest.raises(InvalidParameter, match="10 entries"):
        parse_m1([1, 2, 3])


def test_correction_polynomial_meets_eq27():
    c = Correction(0.1, 0.5, np.array([0.2]), np.array([-0.3]))
    p, dp, _ = c(0.1)
    assert p[0] == pytest.approx(0.2) and dp[0] == pytest.approx(-0.3)
    for th in (0.5, 0.7):
        assert all(np.all(x == 0) for x in c(th))
    # continuity of value, slope and curvature at the midpoint (footnote 1)
    p, dp, ddp = c(0.5 - 1e-6)
    assert abs(p[0]) < 1e-15 and abs(dp[0]) < 1e-10 and abs(ddp[0]) < 1e-4


def test_an_eps_whose_gains_overflow_is_bad_input():
    """ε and ε_yaw must give finite gains K/ε, K/ε² (eq. 16, 21, 29): 1e-160 made Kp/ε²
    infinite, 1e-200 divided by zero and 1e200 overflowed ε²; each is now a one-line error
    naming the parameter, while 1e-100 (gains up to 1e200, finite) is still accepted."""
    from stridelab.controllers.wang2012 import Wang2012Gains
    from stridelab.core.errors import InvalidParameter

    for name in ("eps", "eps_yaw"):
        for e in (1e-160, 1e-200, 1e200):
            with pytest.raises(InvalidParameter, match=f"{name}=.*out of range") as err:
                Wang2012Gains(**{name: e})
            assert "\n" not in str(err.value)
    kd, kp = Wang2012Gains(eps=1e-100).joint_gains()
    assert np.all(np.isfinite(kd)) and np.all(np.isfinite(kp)) and kp.max() == pytest.approx(1e200)
