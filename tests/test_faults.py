"""Fault injection (issue 18): ``kill -9`` of real ``stridelab`` processes during a sweep and
during ``walk --out``. What is on disk afterwards is either absent or complete and loadable,
and a resumed sweep recomputes none of the records that were finished.

The kills are timed on the victim's own CPU time (read from /proc), not on the wall clock,
so that a loaded machine moves the moment of the kill later in wall time but not in the
run. Runtime in the default suite: about 25 s (a 3-point ideal Poincaré scan killed after
its first record and resumed; a 1-step walk, then a 20-step walk killed mid-run). The slow
test kills a 2-step walk at a grid of moments across its whole run, the save included.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from stridelab.analysis.sweep import read_records
from stridelab.core.trajectory import Trajectory

STRIDELAB = str(Path(sys.executable).with_name("stridelab"))
#: the victims' environment: one thread each, no Dask (every sweep here runs --jobs 1)
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a live process (its /proc stat), in seconds."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [STRIDELAB, *args], cwd=cwd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )


def _kill_when(proc: subprocess.Popen, ready, timeout: float = 300.0) -> None:
    """SIGKILL ``proc`` as soon as ``ready()`` holds (polled every 20 ms); fails if the
    process ended by itself first, or if ``ready`` never holds within ``timeout`` s."""
    t_end = time.monotonic() + timeout
    try:
        while time.monotonic() < t_end:
            if proc.poll() is not None:
                pytest.fail(
                    f"the process ended (status {proc.returncode}) before the kill: "
                    f"{proc.stderr.read().decode()[-500:]}"
                )
            if ready():
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=30)
                assert proc.returncode == -signal.SIGKILL
                return
            time.sleep(0.02)
        pytest.fail("the moment to kill never came")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()


def _complete_lines(path: Path) -> list[str]:
    if not path.exists():
        return []
    text = path.read_text()
    return text.split("\n")[:-1] if text else []  # the part after the last newline is cut


def test_kill_9_during_a_sweep_keeps_finished_records_and_resume_recomputes_none(tmp_path):
    """``poincare --scan`` (the ideal map, three values of M1(6,1); about 3 s per point here)
    killed -9 once its first record is on disk: every complete line is a whole record, and
    the resumed scan appends exactly the missing points, leaving the finished lines as
    they were."""
    out = tmp_path / "scan.jsonl"
    args = ["poincare", "--scan", "6=-2:2:3", "--jobs", "1", "--out", str(out)]
    victim = _start(args, tmp_path)
    _kill_when(victim, lambda: len(_complete_lines(out)) >= 1)
    kept = _complete_lines(out)
    assert 1 <= len(kept) <= 3
    recs = read_records(out)  # what is there loads; a cut last line would be left out
    assert [json.loads(ln) for ln in kept] == recs
    assert all("result" in r and "spectral_radius" in r["result"] for r in recs)
    finished = {json.dumps(r["point"], sort_keys=True) for r in recs}

    again = subprocess.run(
        [STRIDELAB, *args, "--json"],
        cwd=tmp_path,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert again.returncode == 0, again.stderr
    lines = _complete_lines(out)
    assert lines[: len(kept)] == kept  # the finished records untouched
    new = [json.loads(ln) for ln in lines[len(kept) :]]
    # none of the finished points computed again; exactly the missing ones
    assert len(new) == 3 - len(kept)
    assert not {json.dumps(r["point"], sort_keys=True) for r in new} & finished
    assert sorted(r["point"]["m1"][5] for r in read_records(out)) == [-2.0, 0.0, 2.0]
    results = json.loads(again.stdout)
    assert [r["m1"][5] for r in results] == [-2.0, 0.0, 2.0]


def test_kill_9_during_walk_out_leaves_the_previous_file_whole(tmp_path):
    """A finished ``walk --steps 1 --out x.npz``, then ``walk --steps 20 --out x.npz`` killed
    -9 mid-run (after 4 s of its CPU time, about 1 s into the simulation): x.npz is still
    the first run's trajectory, complete and loadable, and no other file is left."""
    x = tmp_path / "x.npz"
    first = subprocess.run(
        [STRIDELAB, "walk", "--steps", "1", "--out", str(x), "--json"],
        cwd=tmp_path,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert first.returncode == 0, first.stderr
    before = Trajectory.load(x)
    assert before.meta["reason"] == "steps" and json.loads(first.stdout)["steps_completed"] == 1
    victim = _start(["walk", "--steps", "20", "--out", str(x), "--json"], tmp_path)
    _kill_when(victim, lambda: _cpu_seconds(victim.pid) >= 4.0)
    after = Trajectory.load(x)
    assert len(after) == len(before) and after.meta == before.meta
    assert (after.states == before.states).all()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.npz"]


@pytest.mark.slow
def test_kill_9_at_any_moment_of_walk_out_leaves_nothing_or_the_whole_run(tmp_path):
    """``walk --steps 2 --out y.npz`` killed -9 at CPU times spread over its whole run (the
    save included): y.npz is absent, or it is the complete run (as many ticks as an
    undisturbed run, reason 'steps'). A kill during the save may leave the hidden
    temporary file ``.y.npz.<pid>.tmp`` beside it, never a y.npz that does not load.
    The kill times are fractions of the undisturbed run's own CPU time (a fixed grid of
    2-5.3 s stopped reaching the run's start once the walk took under 2 s). About 60 s."""
    import resource

    ref = tmp_path / "ref.npz"
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    full = subprocess.run(
        [STRIDELAB, "walk", "--steps", "2", "--out", str(ref)],
        cwd=tmp_path,
        env=ENV,
        capture_output=True,
        text=True,
        timeout=300,
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert full.returncode == 0, full.stderr
    cpu_full = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    n_full = len(Trajectory.load(ref))
    seen = {"absent": 0, "complete": 0}
    # from the imports, through the walk and the save, to well past the end (a run's CPU
    # time varies by some 10 % on a shared machine)
    fractions = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0, 1.1, 1.3, 1.6)
    for k, frac in enumerate(fractions):
        d = tmp_path / f"k{k}"
        d.mkdir()
        y = d / "y.npz"
        victim = _start(["walk", "--steps", "2", "--out", str(y)], d)
        t_kill = frac * cpu_full  # CPU seconds of the victim
        t_end = time.monotonic() + 300
        while (
            victim.poll() is None and _cpu_seconds(victim.pid) < t_kill and time.monotonic() < t_end
        ):
            time.sleep(0.01)
        if victim.poll() is None:
            victim.send_signal(signal.SIGKILL)
        victim.communicate(timeout=60)
        if y.exists():
            tr = Trajectory.load(y)
            assert len(tr) == n_full and tr.meta["reason"] == "steps"
            seen["complete"] += 1
        else:
            seen["absent"] += 1
        assert {p.name for p in d.iterdir()} <= {"y.npz", f".y.npz.{victim.pid}.tmp"}
    # the grid reaches both sides of the save (it would not test much otherwise)
    assert seen["absent"] and seen["complete"], seen
