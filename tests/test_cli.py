"""The command line: exit statuses, one-line errors, JSON output."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from stridelab.core.trajectory import Trajectory


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "stridelab.cli", *args], capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("simulate", "--backend", "nope"), "valid: dart, pinocchio, pybullet"),
        (("simulate", "--controller", "nope"), "valid: computed-torque, stand, wang2012"),
        (("simulate", "--duration", "-1"), "--duration must be positive"),
        (("simulate", "--params", "/nonexistent.toml"), "not found"),
        (("simulate", "--ground", "mud"), "valid: rigid, soft"),
        (("walk", "--m1", "11=1"), "M1(11,1)"),
        (("walk", "--perturb", "q9=1"), "unknown perturbation 'q9'; valid: q1,"),
        (("walk", "--perturb", "q2=inf"), "must be finite"),
        (("walk", "--stiffness", "1e5"), "apply to --ground soft only"),
        (("walk", "--ground", "soft", "--damping", "-1"), "ground.damping"),
        (("validate", "--checks", "nope"), "valid: mass_matrix"),
        (("poincare", "--scan", "6=a:b"), "ROW=START:STOP:N"),
        # devices are refused before they are read (/dev/zero never ends) or written to
        (("walk", "--steps", "1", "--gait", "/dev/zero"), "/dev/zero is not a regular file"),
        (("walk", "--spec", "/dev/zero"), "run spec /dev/zero is not a regular file"),
        (("poincare", "--gait", "/dev/zero"), "/dev/zero is not a regular file"),
        (("simulate", "--duration", "0.01", "--out", "/dev/full"), "/dev/full: not a regular file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, needle):
    r = run(*args)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr


def test_simulate_json_and_trajectory_file(tmp_path):
    out = tmp_path / "run.npz"
    r = run("simulate", "--backend", "pinocchio", "--duration", "0.3", "--json", "--out", str(out))
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)  # stdout is one JSON object (engine banners go to stderr)
    for k in ("fell", "reason", "sim_time", "wall_time", "realtime_factor"):
        assert k in d
    assert d["fell"] is False and d["reason"] == "duration"
    assert abs(d["sim_time"] - 0.3) < 1e-9
    tr = Trajectory.load(out)
    assert len(tr) == 300 and tr.meta["backend"] == "pinocchio"
    # the robot stands: the feet carry the weight at the end (1 % for the settling PD)
    assert abs(tr.wrenches[-1, :, 2].sum() - d["weight"]) < 0.01 * d["weight"]


def test_lists():
    r = run("backends")
    assert r.returncode == 0 and "pybullet" in r.stdout and "kinematics" in r.stdout
    r = run("controllers")
    assert r.returncode == 0 and "wang2012" in r.stdout


def test_urdf_is_the_robot(tmp_path):
    r = run("urdf", "--out", str(tmp_path / "r.urdf"))
    assert r.returncode == 0
    assert "<robot" in (tmp_path / "r.urdf").read_text()


def test_validate_passes_engine_options():
    """``--option`` reaches the engine (recorded per backend), ``BACKEND:KEY=VALUE`` only that
    one, ``--walk-options`` starts from the walk defaults; an unknown option is bad input."""
    import json as _json

    from click.testing import CliRunner

    from stridelab.cli import main

    r = CliRunner().invoke(
        main,
        [
            "validate",
            "--backends",
            "pybullet,dart",
            "--checks",
            "kinematics",
            "--examples",
            "1",
            "--walk-options",
            "--option",
            "dart:lcp_solver=pgs",
            "--json",
        ],
    )
    assert r.exit_code == 0, r.output
    d = _json.loads(r.output.strip().splitlines()[-1])
    assert d["options"] == {"pybullet": {"contact_erp": 0.01}, "dart": {"lcp_solver": "pgs"}}
    bad = CliRunner().invoke(main, ["validate", "--backends", "pybullet", "--option", "nope=1"])
    assert bad.exit_code == 2 and "unknown option(s) nope for backend 'pybullet'" in bad.output


@pytest.mark.parametrize(
    "args,needle",
    [
        (("walk", "--m1", "6=nan"), "M1(6,1)=nan: must be finite"),
        (("walk", "--eps", "inf"), "eps=inf: must be positive and finite"),
        (("walk", "--sink", "inf"), "sink must be finite"),
        (("walk", "--ground", "soft", "--stiffness", "inf"), "stiffness must be finite"),
        (("walk", "--duration", "1e300"), "at most 3600 s"),
        (("simulate", "--duration", "inf"), "at most 3600 s"),
        (("poincare", "--m1", "6=nan"), "must be finite"),
        (("walk", "--push", "torso:1,2@0+1"), "--push needs BODY:FX,FY,FZ"),
        (("walk", "--backend", "dart", "--ground", "soft"), "lacks capability 'soft_contact'"),
    ],
)
def test_numbers_are_checked_where_they_are_parsed(args, needle):
    """Non-finite or unbounded numbers are bad input (exit 2, one line), not a run."""
    r = run(*args)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr


@pytest.mark.slow
def test_a_killed_walk_leaves_no_partial_trajectory(tmp_path):
    """kill -9 of `walk --out` at several moments: the file is either absent or a complete,
    loadable trajectory (it is written to a temporary file and renamed)."""
    import signal
    import time

    out = tmp_path / "run.npz"
    for delay in (1.0, 4.0, 8.0):
        p = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "stridelab.cli",
                "walk",
                "--steps",
                "2",
                "--out",
                str(out),
                "--json",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(delay)
        p.send_signal(signal.SIGKILL)
        p.wait()
        if out.exists():
            assert len(Trajectory.load(out)) > 0


def test_ctrl_c_during_a_walk_keeps_the_trajectory_so_far_and_exits_130(tmp_path):
    """SIGINT (what Ctrl-C sends) once the walk has started ticking: exit 130, one line on
    stderr saying when and where the run so far was kept, and that file loads."""
    import signal
    import time

    out = tmp_path / "run.npz"
    p = subprocess.Popen(
        [sys.executable, "-m", "stridelab.cli", "walk", "--steps", "20", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # the progress bar (stderr) is drawn from the first tick on; wait for it instead of
        # a fixed sleep so a loaded machine only makes the test slower
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.5)
            if _ticking(p):
                break
        time.sleep(1.0)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    lines = [ln for ln in err.splitlines() if ln.startswith("stridelab:")]
    assert p.returncode == 130, err
    assert len(lines) == 1 and "interrupted at t=" in lines[0] and str(out) in lines[0]
    tr = Trajectory.load(out)
    assert len(tr) > 0 and tr.events[-1]["reason"] == "interrupted"


def _ticking(p) -> bool:
    """Whether the walk's child has spent a few CPU seconds (imports and setup take about
    two): read from /proc, Linux only; False elsewhere, and the caller waits longer."""
    try:
        with open(f"/proc/{p.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / 100.0 > 6.0
    except (OSError, IndexError, ValueError):
        return False


def test_a_save_removes_the_temporaries_of_killed_saves_only(tmp_path):
    """A kill -9 mid-save leaves ``.NAME.PID.tmp``; the next save to that name removes it
    when PID no longer runs, and leaves a live process's temporary alone."""
    import os

    from stridelab.core.trajectory import Recorder

    tr = Recorder(1).freeze({})
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".run.npz.{dead.pid}.tmp"
    live = tmp_path / f".run.npz.{os.getppid()}.tmp"
    stale.write_bytes(b"cut")
    live.write_bytes(b"in progress")
    tr.save(tmp_path / "run.npz")
    assert not stale.exists() and live.exists()
    assert len(Trajectory.load(tmp_path / "run.npz")) == 0


def test_backends_lists_each_engines_options_from_its_table():
    """`backends --options`: every declared option row of every built-in engine, with its
    default and what is valid (the table `Plant.__init__` checks against)."""
    import stridelab as sl

    r = run("backends", "--options")
    assert r.returncode == 0, r.stderr
    for name in ("pinocchio", "pybullet", "dart"):
        for spec in sl.core.registry.host().backend(name).option_specs:
            assert f"{spec.name}={spec.default!r}: " in r.stdout


def test_walk_help_states_the_soft_ground_it_builds():
    """`walk --help` gives the soft ground's defaults that ``--ground soft`` really builds
    (`core.grounds`: 10x the first soft ground), not GroundModel's own 3.4e4 N/m."""
    import re

    from click.testing import CliRunner

    from stridelab.cli import main
    from stridelab.core.grounds import SOFT_DAMPING, SOFT_STIFFNESS
    from stridelab.core.registry import make_ground

    text = " ".join(CliRunner().invoke(main, ["walk", "--help"]).output.split())
    k = float(re.search(r"--stiffness FLOAT .*?\[default: ([0-9.e+]+)", text).group(1))
    c = float(re.search(r"--damping FLOAT .*?\[default: ([0-9.e+]+)\]", text).group(1))
    g = make_ground("soft")
    assert (k, c) == (SOFT_STIFFNESS, SOFT_DAMPING) == (g.stiffness, g.damping)
