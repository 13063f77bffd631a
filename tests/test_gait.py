"""The shipped reference gait (issue 7): every constraint re-checked independently of the
optimiser, and the `ReferenceGait` interface the controllers rely on.

The independent check reads the polynomial coefficients straight from the JSON file, evaluates
them with numpy's polynomial module, and uses only core code: `StanceChain.rnea` for torques
and the ground wrench, `StanceChain.to_state` + `FloatingModel` kinematics for the swing-sole
corners and the torso, `core.impact.impact_map` for the impact. Nothing from
`analysis.gait.problem` / `gait/impact.py` / `gait/check.py` is used there.
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
from click.testing import CliRunner
from numpy.polynomial import polynomial as P

from stridelab.controllers.reference_gait import ReferenceGait, default_path
from stridelab.core.errors import InvalidInput
from stridelab.core.impact import impact_map
from stridelab.core.robot import RobotParams
from stridelab.core.stance import (
    E_MATRIX,
    PAPER_FROM_CANONICAL,
    THETA_WEIGHTS,
    StanceChain,
    StanceCoordinates,
    theta,
)

DATA = json.loads(default_path().read_text())
ROBOT = RobotParams.from_dict(DATA["robot"])
CHAIN = StanceChain(ROBOT)
FLOAT = CHAIN.floating
PAR = DATA["params"]
GAIT = ReferenceGait.load()
#: fine grid of the independent check: 2001 samples (0.375 ms apart for a 0.75 s step), finer
#: than the optimiser's 25 and the design's 1201-point re-check
N_FINE = 2001


def _poly(s: np.ndarray, deriv: int = 0) -> np.ndarray:
    T = DATA["duration"]
    C = np.array(DATA["coefficients"])  # (14, 7), lowest power first
    out = np.empty((s.size, 14))
    for j in range(14):
        c = P.polyder(C[j], deriv) if deriv else C[j]
        out[:, j] = P.polyval(s, c)
    return out / T**deriv


S = np.linspace(0.0, 1.0, N_FINE)
Q, DQ, DDQ = _poly(S), _poly(S, 1), _poly(S, 2)


def _state(q, dq):
    return CHAIN.to_state(StanceCoordinates("right", q, dq, pin.SE3.Identity(), np.zeros(6)))


@pytest.fixture(scope="module")
def fine():
    """Torques, ground wrenches, swing corners, torso orientation at every fine sample."""
    G = np.empty((N_FINE, 14))
    W = np.empty((N_FINE, 6))
    corners = np.empty((N_FINE, 4, 3))
    stance = np.empty((N_FINE, 4, 3))
    R = np.empty((N_FINE, 3, 3))
    for k in range(N_FINE):
        G[k], W[k] = CHAIN.rnea(Q[k], DQ[k], DDQ[k])
        st = _state(Q[k], DQ[k])
        corners[k] = FLOAT.sole_corners(st, "left")
        stance[k] = FLOAT.sole_corners(st, "right")
        R[k] = st.rotation
    return {"G": G, "W": W, "corners": corners, "stance": stance, "R": R}


# ------------------------------------------------------------------ independent re-check
def test_zmp_inside_sole_with_margin(fine):
    W = fine["W"]
    assert W[:, 2].min() > 0, "normal force must stay positive"
    zx, zy = -W[:, 4] / W[:, 2], W[:, 3] / W[:, 2]
    margin = np.minimum(ROBOT.foot_length / 2 - np.abs(zx), ROBOT.foot_width / 2 - np.abs(zy))
    # the issue's threshold; 1e-9 m: round-off of the ratio of O(10) N m over O(300) N
    assert margin.min() >= 0.01 - 1e-9
    assert margin.min() >= PAR["zmp_margin"] - 1e-9


def test_friction_cone_during_step(fine):
    W = fine["W"]
    ratio = np.hypot(W[:, 0], W[:, 1]) / (PAR["mu"] * W[:, 2])
    assert ratio.max() <= 0.8 + 1e-12


def test_torque_and_joint_limits(fine):
    assert np.abs(fine["G"]).max() <= ROBOT.limits.effort
    lo, hi = ROBOT.joint_limits()
    lo, hi = lo[PAPER_FROM_CANONICAL], hi[PAPER_FROM_CANONICAL]
    assert np.all(Q >= lo) and np.all(Q <= hi)
    assert np.abs(DQ).max() <= ROBOT.limits.velocity


def test_theta_strictly_monotonic_and_hip_moves_forward():
    """θ (eq. 8, `core.stance.THETA_WEIGHTS`) is strictly monotonic along the step while the
    pelvis moves forward (checked on the positions). With θ = q3 + q4/2 of this repository's
    physical joint angles it *decreases*; `ReferenceGait.direction` says which."""
    rate = DQ @ THETA_WEIGHTS
    sign = np.sign(rate[N_FINE // 2])
    assert np.all(sign * rate >= PAR["theta_rate_min"])
    x = np.array([_state(Q[k], DQ[k]).base_pos[0] for k in range(0, N_FINE, 100)])
    assert np.all(np.diff(x) > 0), "the pelvis moves forward"
    assert GAIT.direction == sign
    assert (GAIT.theta_f - GAIT.theta_i) * sign > 0


def test_theta_is_a_usable_phase_every_reference_slope_bounded():
    """|∂h_d/∂θ| = |q̇_j|/|θ̇| <= phase_slope_max (2 rad/rad) on the fine grid: an impact that
    lands δθ from θ_i moves no joint reference by more than 2 δθ (the design's reason, in
    `GaitParams`). Checked on the data's polynomials and on `ReferenceGait.dh` alike."""
    rate = np.abs(DQ @ THETA_WEIGHTS)
    # 1e-6: the design check's own allowance (`gait/check.py`); the design aims 0.1 below the
    # bound (TIGHTEN["slope"]) and the shipped gait's steepest is 1.92
    assert (np.abs(DQ) / rate[:, None]).max() <= PAR["phase_slope_max"] + 1e-6
    th = GAIT.theta_i + (GAIT.theta_f - GAIT.theta_i) * np.linspace(0.0, 1.0, 401)
    assert np.abs(GAIT.path(th)[1]).max() <= PAR["phase_slope_max"] + 1e-6


def test_swing_sole_clear_and_lands_flat(fine):
    c = fine["corners"]
    low = c[:, :, 2].min(axis=1)
    inside = (S > 0) & (S < 1)
    assert low[inside].min() > 0, "a swing corner goes into the ground"
    mid = (S >= 0.2) & (S <= 0.8)
    assert low[mid].min() >= PAR["clearance"] - 1e-9
    assert low[mid].min() >= 0.01
    # landing: 6D pose of the left sole at the end, including yaw (straight mirrored gait)
    pose = FLOAT.sole_pose(_state(Q[-1], DQ[-1]), "left")
    np.testing.assert_allclose(
        pose.position, [PAR["step_length"], PAR["step_width"], 0.0], atol=1e-7
    )  # the optimiser's equality tolerance, scaled
    np.testing.assert_allclose(pose.rotation, np.eye(3), atol=1e-7)
    # and the start: the released sole flat on the ground half a period behind
    pose0 = FLOAT.sole_pose(_state(Q[0], DQ[0]), "left")
    np.testing.assert_allclose(
        pose0.position, [-PAR["step_length"], PAR["step_width"], 0.0], atol=1e-7
    )


def test_feet_do_not_collide(fine):
    gap = fine["corners"][:, :, 1].min(axis=1) - fine["stance"][:, :, 1].max(axis=1)
    assert gap.min() >= PAR["feet_gap"] - 1e-9 > 0


def test_torso_upright_and_knees_bent(fine):
    R = fine["R"]
    roll = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    pitch = np.arcsin(-R[:, 2, 0])
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    assert np.abs(roll).max() <= PAR["torso_tilt_max"] + 1e-9
    assert np.abs(pitch).max() <= PAR["torso_tilt_max"] + 1e-9
    assert np.abs(yaw).max() <= PAR["torso_yaw_max"] + 1e-9
    assert min(Q[:, 3].min(), Q[:, 10].min()) >= PAR["knee_min"] - 1e-9


def test_impact_periodic_released_and_inside_cone():
    pre = _state(Q[-1], DQ[-1])
    res = impact_map(FLOAT, pre, "left")
    post = CHAIN.coordinates(res.state, "left")
    # periodicity: the relabelled post-impact state is the step's initial state. Tolerance:
    # the KKT solve of a 26x26 system and the coordinate changes, round-off ~1e-12
    np.testing.assert_allclose(post.q, Q[0], atol=1e-10)
    np.testing.assert_allclose(post.q, E_MATRIX @ Q[-1], atol=1e-12)
    np.testing.assert_allclose(post.dq, DQ[0], atol=1e-8)
    assert res.released, "the old stance foot must leave the ground"
    assert np.all(res.old_corner_vz >= PAR["release_speed"] - 1e-9)
    lam = res.impulse
    assert lam[2] > 0
    assert res.friction_ratio <= 0.8 * PAR["mu"] + 1e-12
    assert res.inside_sole
    # the landing sole approaches the ground: its corners move down before the impact
    v = FLOAT.sole_twist(pre, "left")
    assert v[2] < 0


def test_cost_per_metre_matches_metrics(fine):
    """The stored cost is the integral of |Γ|² per metre (Simpson on the fine grid)."""
    T = DATA["duration"]
    y = np.einsum("ij,ij->i", fine["G"], fine["G"])
    h = T / (N_FINE - 1)
    integral = h / 3 * (y[0] + y[-1] + 4 * y[1:-1:2].sum() + 2 * y[2:-1:2].sum())
    cost = integral / PAR["step_length"]
    # the metric was computed on 1201 samples: Simpson's error there is < 1e-6 relative
    assert cost == pytest.approx(DATA["metrics"]["cost"], rel=1e-5)


# ------------------------------------------------------------------ the ReferenceGait API
def test_attributes():
    g = GAIT
    assert g.theta_i == pytest.approx(theta(Q[0]), abs=1e-14)
    assert g.theta_f == pytest.approx(theta(Q[-1]), abs=1e-14)
    assert g.duration == DATA["duration"]
    assert g.step_length == PAR["step_length"] and g.step_width == PAR["step_width"]
    assert g.speed == pytest.approx(g.step_length / g.duration)
    assert 0.4 <= g.step_length <= 0.5 and 0.5 <= g.speed <= 0.8
    for k in ("cost", "zmp_margin", "friction_ratio", "swing_clearance", "periodicity_residual"):
        assert k in g.metrics
    q_i, dq_i = g.initial_state()
    q_f, dq_f = g.final_state()
    np.testing.assert_allclose(q_i, Q[0], atol=1e-14)
    np.testing.assert_allclose(dq_f, DQ[-1], atol=1e-12)
    np.testing.assert_allclose(g.impact.post[0], q_i, atol=1e-10)
    np.testing.assert_allclose(g.impact.post[1], dq_i, atol=1e-8)
    np.testing.assert_allclose(g.impact.pre[0], q_f, atol=0)
    assert g.impact.released


def test_h_matches_time_polynomials():
    """h_d(θ(t)) = q_d(t) on the step: the inversion of θ(s) is solved to round-off."""
    t = np.linspace(0.0, GAIT.duration, 301)
    th = GAIT.theta_of_time(t)
    np.testing.assert_allclose(GAIT.h(th), GAIT.q_of_time(t), atol=1e-12)
    for tk in t[::30]:
        np.testing.assert_allclose(
            GAIT.h(float(GAIT.theta_of_time(tk))), GAIT.q_of_time(tk), atol=1e-12
        )
    np.testing.assert_allclose(GAIT.time_of_theta(th), t, atol=1e-12)
    np.testing.assert_allclose(GAIT.q_of_time(t), _poly(t / GAIT.duration), atol=1e-13)


def test_chain_rule_eq9():
    """q̇ = h' θ̇ and q̈ = h'' θ̇² + h' θ̈ along the step (eq. 9), to round-off."""
    t = np.linspace(0.0, GAIT.duration, 201)
    th = GAIT.theta_of_time(t)
    dq, ddq = GAIT.dq_of_time(t), GAIT.ddq_of_time(t)
    dth, ddth = dq @ THETA_WEIGHTS, ddq @ THETA_WEIGHTS
    q, h1, h2 = GAIT.path(th)
    scale = np.abs(ddq).max()
    np.testing.assert_allclose(h1 * dth[:, None], dq, atol=1e-11 * np.abs(dq).max())
    np.testing.assert_allclose(h2 * dth[:, None] ** 2 + h1 * ddth[:, None], ddq, atol=1e-10 * scale)


def test_derivatives_against_finite_differences():
    """dh against central differences of h, ddh against central differences of dh.

    A central difference with step d errs by M d^2 / 6 (truncation; M bounds the third
    derivative of the differenced function) plus noise / d. The noise of one evaluation of h
    is the polynomials' (eps sum|coefficients|) plus the inverted θ(s)'s, which moves h by
    |h'| eps sum|c_θ|; for dh = q'(s)/θ'(s) the same with q', h''. M3 = max|d3h/dθ3| and
    M4 = max|d4h/dθ4| are measured on this gait (differences of the analytic ddh on a fine
    grid; the swing leg makes h'' O(100) and M3 O(1e3)). Each tolerance is its bound x 10."""
    eps = np.finfo(float).eps
    span = GAIT.theta_f - GAIT.theta_i
    th = GAIT.theta_i + span * np.linspace(0.0, 1.0, 4001)
    q, h1, h2 = GAIT.path(th)
    h3 = np.gradient(h2, th, axis=0)
    M3, M4 = np.abs(h3).max(), np.abs(np.gradient(h3, th, axis=0)).max()
    s = np.linspace(0.0, 1.0, 1001)
    dth_min = np.abs(np.polynomial.polynomial.polyval(s, GAIT.cth1)).min()
    th_noise = eps * np.abs(GAIT.cth).sum()
    noise1 = eps * np.abs(GAIT.C).sum(axis=0).max() + np.abs(h1).max() * th_noise
    noise2 = eps * np.abs(GAIT.C1).sum(axis=0).max() / dth_min + np.abs(h2).max() * th_noise
    d = 1e-5
    tol1 = 10 * (M3 * d**2 / 6 + noise1 / d)
    tol2 = 10 * (M4 * d**2 / 6 + noise2 / d)
    assert tol1 < 1e-6 * np.abs(h1).max() and tol2 < 1e-4 * np.abs(h2).max()  # has teeth
    for t in GAIT.theta_i + span * np.linspace(0.02, 0.98, 17):
        np.testing.assert_allclose(
            GAIT.dh(t), (GAIT.h(t + d) - GAIT.h(t - d)) / (2 * d), rtol=0, atol=tol1
        )
        np.testing.assert_allclose(
            GAIT.ddh(t), (GAIT.dh(t + d) - GAIT.dh(t - d)) / (2 * d), rtol=0, atol=tol2
        )


def test_extrapolation_ramps_curvature_to_zero():
    """Past θ_f (and before θ_i), h'' ramps linearly to zero over RAMP rad and is zero
    beyond; h, h', h'' continuous at the end (the landing foot keeps moving down)."""
    from stridelab.controllers.reference_gait import RAMP

    span = GAIT.theta_f - GAIT.theta_i
    for end in (GAIT.theta_f, GAIT.theta_i):
        out = 1.0 if end == GAIT.theta_f else -1.0
        e = 1e-9 * np.sign(span) * out
        inside, outside = GAIT.path(end - e), GAIT.path(end + e)
        for a, b, tol in zip(inside, outside, (1e-8, 1e-6, 1e-4), strict=True):
            np.testing.assert_allclose(a, b, atol=tol)
        q0, h1, h2 = GAIT.path(end)
        half = end + 0.5 * RAMP * out
        np.testing.assert_allclose(GAIT.ddh(half), 0.5 * h2, atol=1e-9)
        far = end + 3 * RAMP * out
        np.testing.assert_allclose(GAIT.ddh(far), 0.0, atol=0)
        D = RAMP * out
        np.testing.assert_allclose(GAIT.dh(far), h1 + h2 * D / 2, atol=1e-12)
        x = far - end
        np.testing.assert_allclose(GAIT.h(far), q0 + h1 * x + h2 * D * (x / 2 - D / 6), atol=1e-12)
    # vectorised and scalar paths agree, also outside
    th = GAIT.theta_i + span * np.linspace(-0.1, 1.1, 25)
    vec = GAIT.path(th)
    for k, tk in enumerate(th):
        for a, b in zip(GAIT.path(float(tk)), vec, strict=True):
            np.testing.assert_allclose(a, b[k], atol=1e-11)


def test_zmp_reference_is_the_motion_zmp():
    """ZMP_d(θ) equals the ZMP of the reference motion (RNEA) at θ, up to the cubic-spline
    interpolation of its 1025-point table (error ~ h^4 max|z''''| / 384 with h = 1/1024:
    measured below 1e-10 m; tolerance 1e-8 m)."""
    for s in np.linspace(0.013, 0.987, 11):
        q, dq, ddq = (_poly(np.array([s]), d)[0] for d in range(3))
        _, w = CHAIN.rnea(q, dq, ddq)
        z = np.array([-w[4] / w[2], w[3] / w[2]])
        np.testing.assert_allclose(GAIT.zmp(theta(q)), z, atol=1e-8)
    assert GAIT.zmp(np.array([GAIT.theta_i, GAIT.theta_f])).shape == (2, 2)


def test_time_functions_outside_the_step_follow_theta():
    T = GAIT.duration
    t = T + 0.02
    th = GAIT.theta_of_time(t)
    rate = GAIT.dtheta_of_time(T)
    assert th == pytest.approx(GAIT.theta_f + rate * 0.02)
    np.testing.assert_allclose(GAIT.q_of_time(t), GAIT.h(th), atol=1e-14)
    np.testing.assert_allclose(GAIT.dq_of_time(t), GAIT.dh(th) * rate, atol=1e-14)
    assert GAIT.time_of_theta(th) == pytest.approx(t)


def test_save_load_round_trip(tmp_path):
    p = GAIT.save(tmp_path / "g.json")
    g = ReferenceGait.load(p)
    np.testing.assert_array_equal(g.C, GAIT.C)
    assert g.params == GAIT.params and g.metrics == GAIT.metrics
    th = 0.3 * GAIT.theta_i + 0.7 * GAIT.theta_f
    np.testing.assert_array_equal(g.h(th), GAIT.h(th))


def test_load_errors_are_invalid_input(tmp_path):
    with pytest.raises(InvalidInput, match="not found"):
        ReferenceGait.load(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    with pytest.raises(InvalidInput, match="format"):
        ReferenceGait.load(bad)
    with pytest.raises(InvalidInput, match="coefficients"):
        ReferenceGait(np.zeros((3, 3)), 1.0)


def test_design_parameters_name_their_ranges():
    from stridelab.analysis.gait.params import GaitParams

    with pytest.raises(InvalidInput, match=r"step_length=2.0 out of range: valid 0.2\.\.0.65"):
        GaitParams(step_length=2.0)
    with pytest.raises(InvalidInput, match="unknown gait parameter"):
        GaitParams.from_dict({"stepp": 1})
    assert GaitParams.from_dict(PAR) == GaitParams(**PAR)


# ------------------------------------------------------------------ the optimiser's pieces
def test_paper_impact_map_agrees_with_core():
    """The optimiser's own impact map (paper coordinates) equals core.impact.impact_map."""
    from stridelab.analysis.gait.impact import impact_map_paper

    rng = np.random.default_rng(1)
    for _ in range(5):
        q, dq = rng.uniform(-0.3, 0.3, 14), rng.uniform(-1, 1, 14)
        res = impact_map(FLOAT, _state(q, dq), "left")
        im = impact_map_paper(CHAIN, q)
        np.testing.assert_allclose(
            im.relabel @ dq, CHAIN.coordinates(res.state, "left").dq, atol=1e-10
        )
        np.testing.assert_allclose(im.impulse @ dq, res.impulse, atol=1e-10)
        np.testing.assert_allclose(im.corner_vz(dq), res.old_corner_vz, atol=1e-10)


def test_transcription_reproduces_the_shipped_gait():
    """The shipped variables, put through the optimiser's transcription, give the shipped
    coefficients and satisfy its sampled constraints (the design's end point)."""
    from stridelab.analysis.gait.params import GaitParams
    from stridelab.analysis.gait.problem import GaitProblem

    pr = GaitProblem(GaitParams(**PAR), ROBOT, CHAIN)
    x = np.array(DATA["variables"])
    np.testing.assert_allclose(pr.coefficients(x).T, DATA["coefficients"], atol=1e-15)
    ev = pr.evaluate(x)
    assert ev.violation <= 1e-6  # SLSQP's feasibility tolerance (scaled units)


# ------------------------------------------------------------------ CLI
def test_cli_show_json_meets_the_issue():
    from stridelab.cli import main

    r = CliRunner().invoke(main, ["gait", "show", "--json"])
    assert r.exit_code == 0, r.output
    m = json.loads(r.output)
    assert m["periodicity_residual"] < 1e-8
    assert m["zmp_margin"] >= 0.01
    assert m["friction_ratio"] <= 0.8
    assert m["released"] is True
    assert m["theta_monotonic"] is True
    assert m["feasible"] is True and all(m["checks"].values())
    for k in ("step_length", "duration", "speed", "cost", "swing_clearance"):
        assert isinstance(m[k], float)


def test_cli_plot_writes_pngs(tmp_path):
    from stridelab.cli import main

    r = CliRunner().invoke(main, ["gait", "plot", str(tmp_path / "figs")])
    assert r.exit_code == 0, r.output
    files = sorted(p.name for p in (tmp_path / "figs").glob("*.png"))
    assert {"joint_paths.png", "zmp.png", "stick_figure.png"} <= set(files)
    for f in (tmp_path / "figs").glob("*.png"):
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_errors_are_one_line_exit_2(tmp_path):
    from stridelab.cli import main

    r = CliRunner().invoke(main, ["gait", "design", "--step-length", "3"])
    assert r.exit_code == 2
    assert "valid 0.2..0.65 m" in r.output
    r = CliRunner().invoke(main, ["gait", "show", "--file", str(tmp_path / "x.json")])
    assert r.exit_code == 2 and "not found" in r.output
    r = CliRunner().invoke(main, ["gait", "design", "--param", "bogus=1"])
    assert r.exit_code == 2 and "valid:" in r.output


def test_design_reports_failure_and_progress():
    """A design stopped after two SLSQP iterations is infeasible: `SolverFailure` naming the
    way out, progress events along the way (the full design runs in the benchmark only)."""
    from stridelab.analysis.gait.design import design
    from stridelab.analysis.gait.params import GaitParams
    from stridelab.core.errors import SolverFailure

    events = []
    with pytest.raises(SolverFailure, match="--starts"):
        design(
            GaitParams(**PAR), ROBOT, starts=1, maxiter=2, progress=lambda *e: events.append(e[0])
        )
    assert "iter" in events and events[-1] == "done"
    with pytest.raises(InvalidInput, match="valid 1..32"):
        design(starts=0)


def test_odd_samples_rejected():
    from stridelab.analysis.gait.params import GaitParams

    with pytest.raises(InvalidInput, match="even"):
        GaitParams(samples=25)


def test_at_is_h_dh_ddh_and_zmp_in_one_call_and_read_only():
    """`ReferenceGait.at` (the walking law's per-tick query) gives exactly what h, dh, ddh and
    zmp give, inside the step and on both continuations, and its memo arrays cannot be
    written (they are shared with every later query of the same θ)."""
    span = GAIT.theta_f - GAIT.theta_i
    for th in np.concatenate(
        [GAIT.theta_i + span * np.linspace(0.0, 1.0, 9), [GAIT.theta_i - 0.01, GAIT.theta_f + 0.01]]
    ):
        th = float(th)
        h, dh, ddh, zx, zy = GAIT.at(th)
        np.testing.assert_array_equal(h, GAIT.h(th))
        np.testing.assert_array_equal(dh, GAIT.dh(th))
        np.testing.assert_array_equal(ddh, GAIT.ddh(th))
        np.testing.assert_array_equal([zx, zy], GAIT.zmp(th))
        with pytest.raises(ValueError):
            h[0] = 0.0
    assert GAIT.h(0.0).flags.writeable  # the copying accessors still hand out own arrays
