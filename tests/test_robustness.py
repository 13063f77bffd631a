"""The Monte Carlo robustness study (`analysis.robustness`)."""

from __future__ import annotations

import pytest

from stridelab.analysis import robustness as rb
from stridelab.analysis.runspec import RunSpec
from stridelab.core.errors import InvalidInput
from stridelab.core.robot import RobotParams


def test_samples_are_seeded_and_the_same_on_every_engine():
    s = rb.RobustnessSettings(
        ("pinocchio", "dart"), samples=3, seed=4, scale=2.0, friction=(0.5, 0.9), mass_error=0.1
    )
    a, b = rb.samples(s), rb.samples(s)
    assert a == b
    pin, dart = a[:3], a[3:]
    for p, d in zip(pin, dart, strict=True):
        assert p["spec"]["perturb"] == d["spec"]["perturb"]
        assert p["spec"]["friction"] == d["spec"]["friction"]
        assert abs(p["spec"]["perturb"]["q2"]) <= 0.02  # ±2 x the paper's 0.01
        assert 0.5 <= p["spec"]["friction"] <= 0.9
        RunSpec.from_dict(p["spec"])  # valid specs


def test_the_mass_error_scales_the_plant_not_the_model():
    s = rb.RobustnessSettings(("pinocchio",), samples=1, seed=1, mass_error=0.2)
    p = rb.samples(s)[0]
    plant = RobotParams.from_dict(p["spec"]["robot"])
    assert plant.total_mass == pytest.approx(RobotParams().total_mass * p["mass_factor"])
    assert RobotParams.from_dict(p["spec"]["model"]) == RobotParams()


def test_wilson_interval():
    lo, hi = rb.wilson(18, 20)  # textbook value: 0.699-0.972
    assert lo == pytest.approx(0.699, abs=1e-3) and hi == pytest.approx(0.972, abs=1e-3)
    assert rb.wilson(0, 10)[0] == 0.0 and rb.wilson(10, 10)[1] == 1.0


def test_a_tiny_study_runs_and_summarises():
    s = rb.RobustnessSettings(("pinocchio",), samples=1, steps=1, scale=1.0)
    from stridelab.analysis.sweep import run_sweep

    recs = run_sweep(rb.run_point, rb.samples(s), jobs=1)
    out = rb.summarise(s, recs)["engines"]["pinocchio"]
    assert out["samples"] == 1 and out["walked"] == 1 and out["errors"] == 0
    # the record says what the run asked of the actuators: one step from a start within the
    # paper's perturbation stays within the 150 N m limit (the nominal walks ask at most
    # 110 N m over 20 steps, README Walking), and asks something
    res = recs[0]["result"]
    assert res["saturated_ticks"] == 0 and 0 < res["max_torque_over_limit"] < 1


def test_settings_are_checked():
    with pytest.raises(InvalidInput, match="friction needs"):
        rb.RobustnessSettings(friction=(0.9, 0.5))
    with pytest.raises(InvalidInput, match="mass_error"):
        rb.RobustnessSettings(mass_error=1.5)


def test_the_case_table_poses_every_case_on_every_engine_and_law():
    pts = rb.table_points(("pinocchio", "dart"), ("robust", "paper"), steps=20)
    n = len(rb.case_table())
    assert len(pts) == 2 * 2 * n
    for p in pts:
        RunSpec.from_dict(p["spec"])  # valid specs
    robust = [p for p in pts if p["law"] == "robust"]
    paper = [p for p in pts if p["law"] == "paper"]
    assert all(p["spec"]["params"].get("velocity") == "projected" for p in robust)
    # the paper's law gets no parameter but a case's own (sensor noise)
    assert all(set(p["spec"]["params"]) <= {"joint_noise", "rate_noise"} for p in paper)
    # the plant differs from the model in the model-error cases; the model stays nominal
    heavy = next(p for p in pts if p["label"] == "mass +10 %")
    assert RobotParams.from_dict(heavy["spec"]["robot"]).total_mass == pytest.approx(
        1.1 * RobotParams().total_mass
    )
    assert RobotParams.from_dict(heavy["spec"]["model"]) == RobotParams()
    nominal = next(p for p in pts if p["label"] == "the gait's own start")
    assert nominal["spec"]["robot"] is None and nominal["spec"]["model"] is None
    with pytest.raises(InvalidInput, match="unknown law 'fast'; valid: paper, robust"):
        rb.table_points(laws=("fast",))


def test_a_table_point_runs_and_the_table_is_written():
    pt = next(
        p
        for p in rb.table_points(("pinocchio",), ("robust",), steps=1)
        if p["label"] == "mass +10 %"
    )
    res = rb.run_table_point(pt)
    assert res["walked"] and res["steps_completed"] == 1
    assert res["saturated_ticks"] == 0 and res["max_torque"] < RobotParams().limits.effort
    summary = rb.summarise_table([{"point": pt, "result": res}])
    md = rb.table_markdown(summary, steps=1)
    assert "| mass +10 % | 1" in md and "**1 / 1**" in md


def test_the_table_command_refuses_bad_input_in_one_line():
    from click.testing import CliRunner

    cmd = rb.commands[0]
    for args, msg in (
        (["--laws", "fast"], "unknown law 'fast'; valid: paper, robust"),
        (["--backends", "nope"], "unknown backend 'nope'; valid: "),
        (["--steps", "0"], "--steps must be >= 1"),
    ):
        r = CliRunner().invoke(cmd, args)
        assert isinstance(r.exception, InvalidInput), (args, r.output)
        assert msg in str(r.exception) and "\n" not in str(r.exception)
