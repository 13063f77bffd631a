"""One run described once: `RunSpec` round-trips as data, is validated where it is made, and
`run(spec)` is the walk it describes."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.analysis.runspec import PAPER_PERTURBATION, RunSpec, run
from stridelab.analysis.walking import initial_state, parse_perturbation, walk
from stridelab.cli import main
from stridelab.core.errors import InvalidInput, UnknownName
from stridelab.core.plant import Push
from stridelab.core.robot import RobotParams
from stridelab.core.stance import StanceChain

SPECS = st.builds(
    RunSpec,
    backend=st.sampled_from(["pinocchio", "pybullet", "dart"]),
    controller=st.sampled_from(["wang2012", "computed-torque"]),
    steps=st.integers(1, 40),
    duration=st.none() | st.floats(0.1, 100.0),
    perturb=st.dictionaries(
        st.sampled_from(["q1", "q2", "q14", "dq5", "dtheta"]), st.floats(-0.05, 0.05), max_size=3
    ),
    friction=st.none() | st.floats(0.1, 1.5),
    dt=st.none() | st.sampled_from([2.5e-4, 5e-4, 1e-3]),
    options=st.just({}),
    pushes=st.lists(
        st.builds(
            Push,
            body=st.sampled_from(["torso", "left_shin"]),
            force=st.tuples(*[st.floats(-100, 100)] * 3),
            torque=st.tuples(*[st.floats(-10, 10)] * 3),
            start=st.floats(0, 5),
            duration=st.floats(0.01, 1),
        ),
        max_size=2,
    ).map(tuple),
)


@settings(max_examples=40, deadline=None)
@given(spec=SPECS)
def test_a_spec_round_trips_through_json_and_toml(spec, tmp_path_factory):
    d = spec.to_dict()
    assert RunSpec.from_dict(json.loads(json.dumps(d))) == spec
    p = tmp_path_factory.mktemp("spec") / "run.toml"
    spec.save(p)
    assert RunSpec.load(p) == spec


@pytest.mark.parametrize(
    "kw,msg",
    [
        ({"backend": "nope"}, "unknown backend 'nope'; valid:"),
        ({"controller": "nope"}, "unknown controller 'nope'; valid:"),
        ({"steps": 0}, "steps must be an integer >= 1"),
        ({"steps": None}, "a run needs steps or a duration"),
        ({"duration": float("inf")}, "duration must be finite"),
        ({"dt": -1e-3}, "dt must be > 0"),
        ({"friction": float("nan")}, "friction must be finite"),
        ({"perturb": {"q9": 0.1}}, "unknown perturbation 'q9'"),
        ({"perturb": {"q2": float("inf")}}, "must be finite"),
        ({"pushes": ({"body": "head", "start": 0, "duration": 1},)}, "unknown body 'head'"),
        (
            {"pushes": ({"body": "torso", "force": [1, 2], "start": 0, "duration": 1},)},
            "push force needs 3 numbers",
        ),
        ({"pushes": ({"body": "torso", "start": 0},)}, "a push needs duration"),
    ],
)
def test_bad_specs_are_one_clear_error(kw, msg):
    with pytest.raises((InvalidInput, UnknownName), match=msg):
        RunSpec(**kw)


def test_unknown_fields_are_named():
    with pytest.raises(InvalidInput, match=r"unknown run-spec field\(s\) stepz; valid: .*steps"):
        RunSpec.from_dict({"stepz": 3})


def test_paper_perturbation_by_name():
    assert RunSpec(perturb="paper").perturb == PAPER_PERTURBATION


def test_any_paper_coordinate_can_be_perturbed():
    """q1 (stance ankle yaw) and q̇14 move as asked; the swing leg is then placed for double
    support, which is why q8..q13 are refused."""
    chain = StanceChain(RobotParams())
    from stridelab.controllers.reference_gait import ReferenceGait

    g = ReferenceGait.load()
    s0 = chain.coordinates(initial_state(chain, g), "right")
    s1 = chain.coordinates(initial_state(chain, g, parse_perturbation("q1=0.02,dq14=0.1")), "right")
    assert s1.q[0] - s0.q[0] == pytest.approx(0.02, abs=1e-12)
    assert s1.dq[13] - s0.dq[13] == pytest.approx(0.1, abs=1e-12)
    with pytest.raises(InvalidInput, match="unknown perturbation 'q10'"):
        parse_perturbation("q10=0.1")


def test_run_is_the_walk_it_describes():
    """run(spec) and walk() with the same settings give the same trajectory bit for bit, and
    the trajectory records the spec."""
    spec = RunSpec(steps=1, perturb="paper")
    a = run(spec)
    b = walk("pinocchio", "wang2012", 1, perturb=PAPER_PERTURBATION)
    assert np.array_equal(a.sim.trajectory.states, b.sim.trajectory.states)
    assert a.sim.trajectory.meta["spec"] == spec.to_dict()


def test_model_error_is_posed_by_two_robots():
    """A plant with a 10 % heavier torso than the controller's model (a mass error) walks
    another trajectory than the nominal plant; both robots are recorded."""
    r = RobotParams()
    heavy = dataclasses.replace(r, torso=dataclasses.replace(r.torso, mass=r.torso.mass * 1.1))
    nominal = run(RunSpec(steps=1))
    wrong = run(RunSpec(steps=1, robot=heavy.to_dict(), model=r.to_dict()))
    assert wrong.sim.trajectory.meta["model"] == r.to_dict()
    assert wrong.sim.trajectory.meta["robot"] == heavy.to_dict()
    n = min(len(nominal.sim.trajectory), len(wrong.sim.trajectory))
    assert not np.allclose(nominal.sim.trajectory.states[:n], wrong.sim.trajectory.states[:n])


def test_a_push_reaches_the_plant():
    """A 40 N lateral push on the torso for 0.1 s changes the torso's lateral velocity by
    about its impulse over the robot's mass (4 N s / 27.8 kg = 0.14 m/s; the stance foot's
    friction and the law take part of it: the change must be at least half of that)."""
    quiet = run(RunSpec(backend="pybullet", steps=1))
    pushed = run(
        RunSpec(
            backend="pybullet",
            steps=1,
            pushes=({"body": "torso", "force": [0, 40, 0], "start": 0.2, "duration": 0.1},),
        )
    )
    ta, tb = quiet.sim.trajectory, pushed.sim.trajectory
    i = int(np.searchsorted(ta.time, 0.3))
    dv = tb.states[i, 8] - ta.states[i, 8]  # base linear velocity y
    assert dv > 0.5 * 4.0 / RobotParams().total_mass


def test_walk_spec_file_and_save_spec(tmp_path):
    """``walk --save-spec`` writes what ``walk --spec`` runs again; --spec with run options is
    bad input."""
    f = tmp_path / "run.toml"
    r1 = CliRunner().invoke(main, ["walk", "--steps", "1", "--save-spec", str(f), "--json"])
    assert r1.exit_code == 0, r1.output
    r2 = CliRunner().invoke(main, ["walk", "--spec", str(f), "--json"])
    assert r2.exit_code == 0, r2.output
    a, b = (json.loads(r.output.strip().splitlines()[-1]) for r in (r1, r2))
    assert a["spec"] == b["spec"] and a["sections"] == b["sections"]
    r3 = CliRunner().invoke(main, ["walk", "--spec", str(f), "--steps", "2"])
    assert r3.exit_code == 2 and "do not also give --steps" in r3.output


def test_a_capability_the_engine_lacks_is_bad_input():
    r = CliRunner().invoke(main, ["walk", "--backend", "dart", "--ground", "soft"])
    assert r.exit_code == 2 and "lacks capability 'soft_contact'" in r.output
