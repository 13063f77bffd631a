"""A fuzz test of the command line: hypothesis builds argument lists for the subcommands from
their declared options — valid values, invalid ones, non-finite numbers, unwritable paths,
garbage files — and the exit-status contract must hold: 0, 1 (a run that failed), 2 (bad
input: at most one line on stderr) or 130, and never a traceback.

Runs are kept cheap (one step, a short duration, one example per check) so that each
example is a second or two; the default suite runs a few dozen, the slow one more."""

from __future__ import annotations

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stridelab.cli import main

NUMBERS = st.sampled_from(["0", "-1", "1e300", "nan", "inf", "-inf", "abc", "", "0.5", "2"])
GARBAGE = st.sampled_from(
    ["/nonexistent/file", "/", "/dev/null", "README.md", "controllers/data/reference_gait.json"]
)


def _opts(pairs):
    return st.lists(st.sampled_from(pairs), max_size=3, unique_by=lambda p: p[0]).flatmap(
        lambda chosen: (
            st.tuples(*[st.tuples(st.just(k), v) for k, v in chosen]) if chosen else st.just(())
        )
    )


WALK = _opts(
    [
        ("--backend", st.sampled_from(["pinocchio", "nope"])),
        ("--m1", st.sampled_from(["1=2", "6=nan", "11=1", "x", "0"])),
        ("--eps", NUMBERS),
        ("--eps-yaw", NUMBERS),
        ("--sink", NUMBERS),
        ("--dt", NUMBERS),
        ("--friction", NUMBERS),
        ("--perturb", st.sampled_from(["paper", "q2=inf", "q9=1", "q2", "q1=0.01"])),
        ("--ground", st.sampled_from(["rigid", "soft", "mud"])),
        ("--stiffness", NUMBERS),
        ("--params", GARBAGE),
        ("--gait", GARBAGE),
        ("--spec", GARBAGE),
        ("--push", st.sampled_from(["torso:0,1,0@0+0.1", "x", "head:1,2,3@0+1"])),
        ("--param", st.sampled_from(["eps=0.05", "nope=1", "m1=[1]"])),
        ("--out", st.sampled_from(["/nonexistent/dir/x.npz", "/"])),
        ("--controller", st.sampled_from(["wang2012", "stand", "computed-torque", "nope"])),
    ]
)
SIMULATE = _opts(
    [
        ("--backend", st.sampled_from(["pybullet", "nope"])),
        ("--duration", NUMBERS.map(lambda v: v if v not in ("2", "0.5") else "0.02")),
        ("--dt", NUMBERS),
        ("--ground", st.sampled_from(["rigid", "soft", "mud"])),
        ("--params", GARBAGE),
        ("--option", st.sampled_from(["erp=0.2", "nope=1", "x"])),
        ("--param", st.sampled_from(["omega=10", "nope=1"])),
    ]
)
POINCARE = _opts(
    [
        ("--m1", st.sampled_from(["6=nan", "11=1", "x"])),
        ("--scan", st.sampled_from(["6=a:b", "11=0:1:2", "6=0:1"])),
        ("--gait", GARBAGE),
        ("--r", NUMBERS),
        ("--jobs", NUMBERS),
    ]
)
STEER = _opts(
    [
        ("--task", st.sampled_from(["spin", "path", "goal"])),
        ("--waypoints", st.sampled_from(["1,2;3", "a", ""])),
        ("--r", NUMBERS),
        ("--qsat", NUMBERS),
        ("--heading", NUMBERS),
        ("--backend", st.sampled_from(["nope"])),
    ]
)
VALIDATE = _opts(
    [
        ("--backends", st.sampled_from(["nope", "pybullet"])),
        ("--checks", st.sampled_from(["nope", "kinematics"])),
        ("--examples", NUMBERS),
        ("--option", st.sampled_from(["nope=1", "x", "dart:nope=1"])),
    ]
)

COMMANDS = st.one_of(
    WALK.map(lambda o: ("walk", "--steps", "1", *[x for kv in o for x in kv])),
    SIMULATE.map(lambda o: ("simulate", "--duration", "0.02", *[x for kv in o for x in kv])),
    POINCARE.map(lambda o: ("poincare", *[x for kv in o for x in kv])),
    STEER.map(lambda o: ("steer", "--steps", "1", *[x for kv in o for x in kv])),
    VALIDATE.map(
        lambda o: (
            "validate",
            "--examples",
            "1",
            "--checks",
            "kinematics",
            *[x for kv in o for x in kv],
        )
    ),
)


def _check(args) -> None:
    # a poincare call without a bad option would compute an ideal map or a scan (seconds
    # per M1): keep the fuzz to the fast paths of each command
    if args[0] == "poincare" and len(args) == 1:
        return
    r = CliRunner().invoke(main, list(args))
    err = r.stderr
    assert "Traceback" not in err and "Traceback" not in r.stdout, (args, err)
    assert r.exit_code in (0, 1, 2, 130), (args, r.exit_code, err, r.exception)
    if r.exit_code == 2:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1, (args, err)
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        raise AssertionError((args, repr(r.exception)))


@settings(
    max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(COMMANDS)
def test_the_exit_status_contract_holds(args):
    _check(args)


@pytest.mark.slow
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(COMMANDS)
def test_the_exit_status_contract_holds_more(args):
    _check(args)
