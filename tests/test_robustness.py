"""The Monte Carlo robustness study (`analysis.robustness`)."""

from __future__ import annotations

import pytest

from stridelab.analysis import robustness as rb
from stridelab.analysis.runspec import RunSpec
from stridelab.core.errors import InvalidInput
from stridelab.core.robot import RobotParams


def test_samples_are_seeded_and_the_same_on_every_engine():
    s = rb.RobustnessSettings(("pinocchio", "dart"), samples=3, seed=4, scale=2.0,
                              friction=(0.5, 0.9), mass_error=0.1)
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


def test_settings_are_checked():
    with pytest.raises(InvalidInput, match="friction needs"):
        rb.RobustnessSettings(friction=(0.9, 0.5))
    with pytest.raises(InvalidInput, match="mass_error"):
        rb.RobustnessSettings(mass_error=1.5)
