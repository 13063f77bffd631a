"""A plant that is not the controller's model (issue 20, item 3): the plant variants, the
measured mass ratio and the event-based speed correction of wang2012, on real engines."""

from __future__ import annotations

import numpy as np
import pytest

from stridelab.analysis import model_error as me
from stridelab.analysis.runspec import RunSpec, run
from stridelab.controllers.wang2012 import ROBUST_LAW
from stridelab.core.errors import InvalidInput
from stridelab.core.robot import RobotParams

NOMINAL = RobotParams()


def test_payload_moves_mass_and_centre_of_the_trunk():
    r = RobotParams.from_dict(me.payload_robot(3.0, (0.1, 0.0, 0.2)))
    t0 = NOMINAL.torso
    assert r.total_mass == pytest.approx(NOMINAL.total_mass + 3.0)
    assert r.torso.com[0] == pytest.approx((t0.mass * t0.com[0] + 3.0 * 0.1) / (t0.mass + 3.0))
    # parallel axis: the payload 0.1 m off in x adds to I_yy and I_zz, not to I_xx
    c = r.torso.com[0]
    assert r.torso.inertia[0] == pytest.approx(t0.inertia[0])
    assert r.torso.inertia[1] == pytest.approx(
        t0.inertia[1] + t0.mass * c**2 + 3.0 * (0.1 - c) ** 2
    )
    # at the trunk's own centre nothing but the mass changes
    r2 = RobotParams.from_dict(me.payload_robot(3.0))
    assert r2.torso.com == t0.com and r2.torso.inertia == t0.inertia


def test_scaled_inertia_and_com_variants():
    s = RobotParams.from_dict(me.scaled_robot(1.1))
    assert s.total_mass == pytest.approx(1.1 * NOMINAL.total_mass)
    i = RobotParams.from_dict(me.inertia_robot(0.7))
    assert i.total_mass == pytest.approx(NOMINAL.total_mass)
    assert i.thigh.inertia[0] == pytest.approx(0.7 * NOMINAL.thigh.inertia[0])
    c = RobotParams.from_dict(me.com_offset_robot((0.0, 0.02, 0.0)))
    assert c.torso.com[1] == pytest.approx(NOMINAL.torso.com[1] + 0.02)
    with pytest.raises(InvalidInput, match="payload needs a mass"):
        me.payload_robot(-1.0)
    with pytest.raises(InvalidInput, match="positive"):
        me.scaled_robot(0.0)


def _walk(robot, law, steps, backend="pinocchio"):
    return run(
        RunSpec(backend=backend, steps=steps, robot=robot, model=NOMINAL.to_dict(), params=law)
    )


def test_the_measured_mass_ratio_and_the_speed_hold_on_a_heavier_plant():
    """Plant 10 % heavier than the model, 6 steps on pinocchio. The paper's law walks 9 %
    short of the torque it needs and its θ̇ at the section drifts down step after step
    (−0.078 rad/s by the 5th section, measured; −0.28 by the 13th, where it falls). The
    robust law's measured mass ratio converges to the plant's 1.10 and θ̇ stays at the gait's."""
    r = _walk(me.scaled_robot(1.1), ROBUST_LAW, 6)
    m = r.metrics
    assert m["reason"] == "steps"
    a = r.sim.trajectory.extras["mass_ratio"][:, 0]
    # the ratio of low-passed forces: the plant's 1.1 to within the dynamic part the 0.1 s
    # filter leaves (vertical CoM accelerations of ~0.3 m/s² against g: ~3e-3)
    assert a[-1] == pytest.approx(1.1, abs=3e-3)
    errs = [abs(s["dtheta_error"]) for s in m["sections"]]
    # the gait's own start has 0.006 rad/s of section error on pinocchio; the paper's law
    # here is 0.048 off at the 3rd section and 0.078 at the 5th
    assert max(errs[2:]) < 0.02


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["pinocchio", "pybullet", "dart"])
@pytest.mark.parametrize("case", ["mass +10 %", "mass −10 %", "3 kg payload at the trunk's centre"])
def test_model_error_cases_walk_twenty_steps(backend, case):
    """Issue 20's model-error cases walk 20 steps on every engine with the robust law, at the
    gait's speed (0.60 m/s) to within 3 % (the engines' own nominal spread is 0.60-0.62),
    without asking more than the actuators' limit."""
    robot = dict(me.cases())[case]
    r = _walk(robot, ROBUST_LAW, 20, backend)
    m = r.metrics
    assert m["reason"] == "steps", m["detail"]
    assert m["mean_speed"] == pytest.approx(0.60, rel=0.03)
    tr = r.sim.trajectory
    assert not tr.saturated.any()
    assert np.abs(tr.torques).max() < NOMINAL.limits.effort
