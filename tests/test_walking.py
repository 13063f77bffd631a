"""Walking runs (issue 8): the §6.2 initial state, the Poincaré crossings, the M1 and
perturbation parsers, the walk metrics, and a short closed-loop walk of `wang2012` on the
Pinocchio backend (the engine whose impacts are one-tick and whose contact is exact).

Runtime on one core: the 3-step walk (shared by a module fixture) ~5 s; each 20-step walk at
the engine's walk defaults ~15 s (pinocchio and pybullet, 0.5 ms) and ~30 s (dart, 0.25 ms),
from the gait's start and from the paper's perturbation; the runs that fall end within 2 s
of simulated time.
"""

from __future__ import annotations

import numpy as np
import pytest

from stridelab.analysis.walking import initial_state, parse_perturbation, poincare_crossings, walk
from stridelab.controllers.reference_gait import ReferenceGait
from stridelab.controllers.wang2012 import WALKING_M1, Wang2012Gains, parse_m1
from stridelab.core.errors import InvalidInput, InvalidParameter
from stridelab.core.models import FloatingModel
from stridelab.core.robot import SIDES, RobotParams
from stridelab.core.stance import THETA_WEIGHTS, StanceChain, theta
from stridelab.core.trajectory import Trajectory

ROBOT = RobotParams()
PAPER = {"q2": 0.01, "dq2": 0.01, "dtheta": 0.01}


@pytest.fixture(scope="module")
def gait():
    return ReferenceGait.load()


@pytest.fixture(scope="module")
def chain():
    return StanceChain(ROBOT)


def _corner_heights(state) -> np.ndarray:
    fm = FloatingModel(ROBOT)
    fm.update(state)
    sc = ROBOT.sole_corners_in_foot()
    out = []
    for side in SIDES:
        M = fm.data.oMf[fm.foot_frame[side]]
        out.append(((M.rotation @ sc.T).T + M.translation)[:, 2])
    return np.array(out)


# --------------------------------------------------------------------------- initial state
@pytest.mark.parametrize("perturb", [None, PAPER], ids=["nominal", "paper"])
def test_initial_state_is_double_support_with_flat_soles(chain, gait, perturb):
    s = initial_state(chain, gait, perturb)
    # all 8 corners of both soles on the ground: the swing sole placed exactly (Newton to
    # 1e-12 on the 6D pose), the stance sole at the origin
    np.testing.assert_allclose(_corner_heights(s), 0.0, atol=1e-9)


def test_initial_state_carries_the_paper_perturbation(chain, gait):
    s0 = initial_state(chain, gait)
    s1 = initial_state(chain, gait, PAPER)
    c0, c1 = chain.coordinates(s0, "right"), chain.coordinates(s1, "right")
    assert c1.q[1] - c0.q[1] == pytest.approx(0.01, abs=1e-12)
    assert c1.dq[1] - c0.dq[1] == pytest.approx(0.01, abs=1e-12)
    # θ̇ = cᵀ q̇ increases by δθ̇ (θ increases forward on our axes)
    assert THETA_WEIGHTS @ (c1.dq - c0.dq) == pytest.approx(0.01, abs=1e-12)
    # only q2 and the swing-leg joints q8..q13 move; θ is unchanged
    moved = np.flatnonzero(np.abs(c1.q - c0.q) > 1e-12)
    assert set(moved) <= {1, 7, 8, 9, 10, 11, 12}
    assert theta(c1.q) == pytest.approx(theta(c0.q), abs=1e-12)


def test_sink_lowers_the_robot(chain, gait):
    s = initial_state(chain, gait, sink=2e-4)
    np.testing.assert_allclose(_corner_heights(s), -2e-4, atol=1e-9)


# --------------------------------------------------------------------------- parsers
def test_parse_m1():
    np.testing.assert_array_equal(parse_m1(None), np.zeros(10))
    m = parse_m1({6: 5, "7": -1.5})
    assert m[5] == 5 and m[6] == -1.5 and np.count_nonzero(m) == 2
    np.testing.assert_array_equal(parse_m1(np.arange(10.0)), np.arange(10.0))
    with pytest.raises(InvalidParameter):
        parse_m1({11: 1.0})
    with pytest.raises(InvalidParameter):
        parse_m1({0: 1.0})
    with pytest.raises(InvalidParameter):
        parse_m1(np.zeros(9))


def test_walk_m1_names_its_options():
    with pytest.raises(InvalidInput, match="'default'"):
        walk("pinocchio", "wang2012", steps=1, m1="paper")


def test_parse_perturbation():
    assert parse_perturbation(None) == {}
    assert parse_perturbation("paper") == PAPER
    assert parse_perturbation("q2=0.02, dtheta=-0.01") == {"q2": 0.02, "dtheta": -0.01}
    assert parse_perturbation("q3=0.1,dq14=-0.2") == {"q3": 0.1, "dq14": -0.2}
    for bad in ("q9=0.1", "q2", "q2=abc", "q2=nan"):
        with pytest.raises(InvalidInput):
            parse_perturbation(bad)


# --------------------------------------------------------------------------- Poincaré crossings
def _synthetic_trajectory(chain, gait, thetas, steps):
    """Ticks whose states have θ = thetas (q3 moved), everything else the gait's initial q."""
    q0, dq0 = (np.array(x, float) for x in gait.initial_state())
    states = []
    for k, th in enumerate(thetas):
        q = q0.copy()
        q[2] -= th - theta(q0)  # θ = −q3 − q4/2
        q[1] = 0.001 * k  # q2 ramps so the interpolation is visible
        dq = dq0.copy()
        dq[1] = 0.1 * k
        import pinocchio as pin

        from stridelab.core.stance import StanceCoordinates

        c = StanceCoordinates("right", q, dq, pin.SE3.Identity(), np.zeros(6))
        states.append(chain.to_state(c).as_vector())
    n = len(thetas)
    return Trajectory(
        time=np.arange(n) * 1e-3,
        states=np.array(states),
        torques=np.zeros((n, 14)),
        wrenches=np.zeros((n, 2, 6)),
        in_contact=np.ones((n, 2), bool),
        zmp=np.zeros((n, 3)),
        sole_corners=np.zeros((n, 2, 4, 3)),
        stance=np.zeros(n, np.int8),
        step_index=np.array(steps, np.int32),
    )


def test_poincare_crossing_interpolates_between_ticks(chain, gait):
    th = [0.0, 0.1, 0.2, 0.3]
    tr = _synthetic_trajectory(chain, gait, th, [0, 0, 0, 0])
    out = poincare_crossings(tr, chain, 0.125)
    assert len(out) == 1
    w = 0.25  # 0.125 is a quarter of the way from 0.1 to 0.2
    assert out[0]["time"] == pytest.approx(1e-3 * (1 + w))
    assert out[0]["x"][0] == pytest.approx(0.001 * (1 + w), abs=1e-9)
    assert out[0]["x"][1] == pytest.approx(0.1 * (1 + w), abs=1e-9)


def test_poincare_crossing_once_per_step_and_not_across_a_touchdown(chain, gait):
    # step 0 crosses 0.15 upwards once (then again after dipping: ignored); the jump at the
    # step change (0.3 -> 0.1 with a new step index) is no crossing, step 1 crosses again
    th = [0.0, 0.2, 0.1, 0.3, 0.1, 0.2]
    tr = _synthetic_trajectory(chain, gait, th, [0, 0, 0, 0, 1, 1])
    out = poincare_crossings(tr, chain, 0.15)
    assert [o["step"] for o in out] == [0, 1]


# --------------------------------------------------------------------------- a short walk
@pytest.fixture(scope="module")
def short_walk():
    return walk("pinocchio", "wang2012", steps=3)


def test_walk_metrics_fields(short_walk):
    m = short_walk.metrics
    for k in (
        "steps_completed",
        "fell",
        "reason",
        "fall_time",
        "max_zmp_error",
        "max_stance_corner_height",
        "q2_error_at_sections",
        "sections",
        "mean_speed",
        "realtime_factor",
        "theta_section",
        "section_fixed_point",
    ):
        assert k in m, k
    assert len(m["section_fixed_point"]) == 3


def test_plot_walk_writes_the_papers_figures(short_walk, tmp_path):
    from stridelab.analysis.plots import plot_walk

    paths = plot_walk(short_walk.sim.trajectory, tmp_path, ROBOT)
    assert [p.name for p in paths] == [
        "zmp.png",
        "foot_heights.png",
        "q2_error.png",
        "ground_force.png",
        "stick_figure.png",
    ]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", p  # a PNG file was written


def test_wang2012_walks_three_steps_on_pinocchio(short_walk, gait):
    m = short_walk.metrics
    assert not m["fell"] and m["reason"] == "steps", m["detail"]
    assert m["steps_completed"] == 3
    # the paper's claims for the law (§6.2, Figs. 6-7): the ZMP tracks ZMP_d in single
    # support and the stance sole stays flat. The ticks of an impact are not single support
    # (the impulse of the landing foot is still acting: 2615 N on one tick, 21.6 mm of ZMP
    # error measured there, and the double-support start, 5.6 mm on the first tick), so the
    # check starts 3 ms after each touchdown, where the law's assumption holds again.
    tr = short_walk.sim.trajectory
    idx = np.arange(len(tr))
    st = tr.stance.astype(int)
    ss = tr.in_contact[idx, st] & ~tr.in_contact[idx, 1 - st]
    starts = np.array([0.0] + [e["time"] for e in tr.events if e["kind"] == "touchdown"])
    since = tr.time - starts[np.searchsorted(starts, tr.time, side="right") - 1]
    ok = ss & (since >= 3e-3)
    err = np.linalg.norm(tr.zmp[ok, :2] - tr.extras["zmp_d_world"][ok, :2], axis=1)
    assert ok.sum() > 0.8 * len(tr) and err.max() < 5e-3
    assert m["max_stance_corner_height"] < 1e-3
    # one Poincaré crossing per completed step (steps 0..2), near the gait's fixed point
    assert [s["step"] for s in m["sections"]] == [0, 1, 2]
    assert all(abs(e) < 0.02 for e in m["q2_error_at_sections"])
    assert m["mean_speed"] == pytest.approx(gait.speed, rel=0.25)
    tds = [e for e in short_walk.sim.trajectory.events if e["kind"] == "touchdown"]
    assert len(tds) == 3 and all(e["flat"] for e in tds)
    # each step lasts about the gait's duration
    times = np.array([0.0] + [e["time"] for e in tds])
    assert np.all(np.abs(np.diff(times) - gait.duration) < 0.3 * gait.duration)


# --------------------------------------------------------------------------- 20 steps (issue 8)
#: The default M1 of `stridelab walk` (`controllers.wang2012.WALKING_M1`: spectral radius
#: 0.89 and transient gain 1.37 on the ideal restricted Poincaré map of the shipped gait;
#: M1 = 0 gives 3.18, unstable), found by simulating the paper's perturbation (README.md).
STABLE_M1 = WALKING_M1


#: The law's parameters per engine for the 20-step walks. Every plant applies the robot's
#: 150 N m actuator limit; on DART the paper's law asks up to 357 N m on the stance hip roll
#: on the tick after DART reports the resting stance sole on 2 corners with no load (57 ticks
#: in 20 steps without the limit), and with the limit it saturates and the stance foot
#: rotates (`test_the_papers_law_on_dart_saturates_and_falls`). With the joint rates
#: projected onto the resting sole (``velocity="projected"``, the impact-transient fix of
#: issue 20) it walks both starts with nothing saturated (at most 0.25-0.28 of the limit).
LAW = {"pinocchio": {}, "pybullet": {}, "dart": {"velocity": "projected"}}


@pytest.fixture(scope="module", params=["pinocchio", "pybullet", "dart"])
def long_walk(request):
    """20 steps with the default M1 and gains from the gait's start on each engine, at the
    engine's walk defaults (`Plant.walk_defaults`: dt, initial sink, options, each with its
    measured reason)."""
    return request.param, walk(
        request.param, "wang2012", steps=20, m1=STABLE_M1, controller_params=LAW[request.param]
    )


@pytest.fixture(scope="module", params=["pinocchio", "pybullet", "dart"])
def perturbed_walk(request):
    """The same from the paper's perturbation (§6.2: 0.01 rad on q2, 0.01 rad/s on q̇2, θ̇)."""
    return request.param, walk(
        request.param,
        "wang2012",
        steps=20,
        m1=STABLE_M1,
        perturb=PAPER,
        controller_params=LAW[request.param],
    )


@pytest.mark.slow
def test_the_papers_law_on_dart_saturates_and_falls():
    """The paper's law (measured joint rates) on DART with the robot's 150 N m limit, from
    the paper's perturbation: the saturation is recorded, and the run ends as a fall with the
    stance foot rotated (measured: after 7 steps, 41 ticks saturated, the command up to 133
    times the limit once the foot turns). A fact of this engine's contact reports, not hidden
    by lifting the limit."""
    run = walk("dart", "wang2012", steps=20, m1=STABLE_M1, perturb=PAPER)
    m = run.metrics
    assert m["reason"] == "fell" and "stance foot rotated" in m["detail"]
    assert m["steps_completed"] < 20
    sat = m["saturation"]
    assert sat["ticks"] > 0 and sat["max_torque_over_limit"] > 1.0
    assert run.sim.trajectory.saturated.any(axis=1).sum() == sat["ticks"]


def _check_twenty_steps(backend, run, gait):
    m = run.metrics
    assert m["reason"] == "steps" and m["steps_completed"] == 20, m["detail"]
    assert len(m["sections"]) == 20
    # within the actuators: measured at most 110 N m (pinocchio), 61 (pybullet), 42 (dart)
    # against the 150 N m limit, so no tick saturated
    assert m["saturation"]["ticks"] == 0
    # Figs. 6-7: the stance sole stays flat (issue 8: corners within 1 mm of the ground)
    assert m["max_stance_corner_height"] < 1e-3
    # ...and the ZMP tracks ZMP_d within 5 mm (issue 8) once an impact is over
    # (ZMP_SETTLE_TIME after each touchdown): measured at most 0.5 mm (pinocchio) and
    # 3.1 mm (pybullet; 4.2 mm from q2 - 0.001; pybullet's walk parts from round-off, and
    # 13 of 14 runs from round-off-equivalent starts gave 2.4-3.7 mm, one 5.3 mm on one
    # tick 9 ms after a touchdown: README). DART's contact set changes from tick
    # to tick (resting corners dropped and found again: ~2 % of the ticks carry under
    # half the weight, and ticks carrying most of it on 2 corners put the ZMP up to 12 cm
    # off): 95.8-96.0 % of its ticks are within 5 mm, and 0.9 bounds that rate
    if backend == "dart":
        assert m["zmp_settled_within_5mm"] > 0.9
    else:
        assert m["max_zmp_error_settled"] < 5e-3 and m["unloaded_tick_fraction"] == 0.0
    assert m["mean_speed"] == pytest.approx(gait.speed, rel=0.25)
    tds = [e for e in run.sim.trajectory.events if e["kind"] == "touchdown"]
    assert len(tds) == 20
    return np.abs(m["q2_error_at_sections"])


@pytest.mark.slow  # the default suite walks 20 steps on every engine from the perturbation
def test_wang2012_walks_twenty_steps_with_stabilising_m1(long_walk, gait):
    backend, run = long_walk
    q2 = _check_twenty_steps(backend, run, gait)
    # the HZD is stable (ρ = 0.89) but the engines' impacts keep kicking q2: measured
    # max |q2 error| at the sections 0.0014-0.0021 rad; 0.015 rad is where runs that fell
    # had gone (0.016 at the last section before a fall)
    assert q2.max() < 0.015


def test_wang2012_walks_twenty_steps_from_the_papers_perturbation(perturbed_walk, gait):
    """§6.2, Fig. 10: the q2 error first grows (the ZMP is held, q2 is free: 0.0276-0.0278
    rad at the first section), then decays step by step."""
    backend, run = perturbed_walk
    q2 = _check_twenty_steps(backend, run, gait)
    # grown from the 0.01 it starts with (the ZMP is held, q2 is free): measured 0.0276-0.0278;
    # the bounds say "it grew, by less than the 0.04 of 1.5 times the perturbation"
    assert 0.015 < q2[0] < 0.035
    # decayed: the last five sections are below a third of the first (measured: below
    # 0.0019 rad, a fourteenth of it, on every engine)
    assert q2[-5:].max() < q2[0] / 3


def test_walk_uses_the_backend_walk_defaults_unless_told():
    from stridelab.analysis.walking import walk_settings
    from stridelab.backends.dart import DartPlant
    from stridelab.backends.pybullet import PyBulletPlant

    dt, sink, opts = walk_settings("pybullet")
    assert (dt, sink) == (PyBulletPlant.walk_defaults["dt"], PyBulletPlant.walk_defaults["sink"])
    assert opts == PyBulletPlant.walk_defaults["options"]
    assert walk_settings("dart")[:2] == (
        DartPlant.walk_defaults["dt"],
        DartPlant.walk_defaults["sink"],
    )
    # given values win; options merge over the defaults
    dt, sink, opts = walk_settings("pybullet", dt=1e-3, sink=0.0, options={"contact_slop": 0.0})
    assert (dt, sink) == (1e-3, 0.0)
    assert opts == {**PyBulletPlant.walk_defaults["options"], "contact_slop": 0.0}
    with pytest.raises(InvalidInput, match="dt must be positive"):
        walk_settings("pinocchio", dt=0.0)
    with pytest.raises(InvalidInput, match="sink must be >= 0"):
        walk_settings("pinocchio", sink=-1e-3)


def test_computed_torque_with_the_paper_perturbation_rotates_the_stance_foot():
    """§6.2: under the same initial errors the classical law does not control the ZMP, the
    ZMP reaches the edge of the sole along y and the stance foot rotates about it. Measured on
    the Pinocchio backend (dt = 0.5 ms): the first tick's torques (45 N m; the gait's peak
    is 36 N m) put the ZMP at the sole's lateral edge (4.0 cm from the centre of a 4 cm
    half-width sole, ZMP_d at 0.1 mm); the torques then grow (633 N m) and a corner is
    15 mm up at 1.5 ms."""
    r = walk("pinocchio", "computed-torque", steps=2, perturb=PAPER)
    m = r.metrics
    assert m["fell"] and "stance foot rotated" in m["detail"], m["detail"]
    assert m["fall_time"] < 0.05
    tr = r.sim.trajectory
    half_width = 0.5 * ROBOT.foot_width
    st = tr.stance.astype(int)
    idx = np.arange(len(tr))
    centre_y = tr.sole_corners[idx, st, :, 1].mean(axis=1)
    # the ticks whose ground force comes from torques in the gait's range (its peak is
    # 36 N m): row i holds the contact of the step that applied the torques of row i - 1
    calm = np.zeros(len(tr), bool)
    calm[1:] = np.isfinite(tr.zmp[1:, 1]) & (np.abs(tr.torques[:-1]).max(axis=1) < 62.0)
    assert calm.any()
    y = np.abs(tr.zmp[calm, 1] - centre_y[calm])
    assert y.max() > 0.9 * half_width  # at the edge (a point contact's ZMP is at a corner)
    zd = np.abs(tr.extras["zmp_d_world"][calm, 1] - centre_y[calm])
    assert zd.max() < 0.75 * half_width  # where the reference wanted it: inside


def test_wang2012_under_the_paper_perturbation_reports_q2_at_sections():
    """The paper's perturbation with M1 = 0: the run ends (ours is not stable there: ρ = 3.18)
    and every section crossed before the end is reported, with the fall's reason."""
    r = walk("pinocchio", "wang2012", steps=3, perturb=PAPER, m1=None)
    m = r.metrics
    assert m["steps_completed"] < 3 and m["reason"] in ("fell", "diverged")
    assert m["fall_state"]["q"] and len(m["q2_error_at_sections"]) == len(m["sections"])
    # the error grows from the 0.01 rad it starts with (the ZMP is held, q2 is free)
    assert abs(m["q2_error_at_sections"][0]) > 0.01


def test_eps_yaw_only_changes_the_first_joint_row():
    kd, kp = Wang2012Gains(eps=0.03, eps_yaw=0.2).joint_gains()
    assert kd[0] == pytest.approx(2.0 / 0.2) and kp[0] == pytest.approx(1.0 / 0.04)
    np.testing.assert_allclose(kd[1:], 2.0 / 0.03)
    np.testing.assert_allclose(kp[1:], 1.0 / 0.03**2)
    kd0, kp0 = Wang2012Gains(eps=0.03, eps_yaw=None).joint_gains()
    np.testing.assert_allclose(kd0, 2.0 / 0.03)
    with pytest.raises(InvalidParameter):
        Wang2012Gains(eps_yaw=0.0)


def test_transition_option_is_validated():
    from stridelab.controllers.wang2012 import Wang2012Controller

    with pytest.raises(InvalidParameter):
        Wang2012Controller(ROBOT, transition="instant")
    with pytest.raises(InvalidParameter):
        Wang2012Controller(ROBOT, rest_speed=0.0)
