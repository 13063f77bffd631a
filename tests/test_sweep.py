"""The sweep runner (`analysis.sweep`): results kept as they finish, resumed, never mixed
across keys; faults cost a point, not the sweep; in-process and Dask give the same records."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from stridelab.analysis.sweep import (
    append_record,
    key_hash,
    read_records,
    run_sweep,
    sweep_client,
)
from stridelab.core.errors import InvalidInput
from stridelab.testing.sweeps import die_once, exit_on, fail_on, square

POINTS = [{"x": i} for i in range(6)]


def test_records_in_point_order_and_written_as_they_finish(tmp_path):
    out = tmp_path / "r.jsonl"
    seen = []
    recs = run_sweep(square, POINTS, out=out, key={"v": 1}, jobs=1, on_record=seen.append)
    assert [r["result"]["y"] for r in recs] == [i * i for i in range(6)]
    assert len(seen) == 6 and len(out.read_text().splitlines()) == 6


def test_a_rerun_evaluates_only_missing_points_and_drops_a_cut_record(tmp_path):
    out = tmp_path / "r.jsonl"
    run_sweep(square, POINTS[:4], out=out, key="k", jobs=1)
    lines = out.read_text().splitlines()
    out.write_text("\n".join(lines[:3]) + "\n" + lines[3][:10])  # killed mid-record
    new = []
    recs = run_sweep(square, POINTS, out=out, key="k", jobs=1, on_record=new.append)
    assert sorted(r["point"]["x"] for r in new) == [3, 4, 5]  # the cut one and the new ones
    assert [r["result"]["y"] for r in recs] == [i * i for i in range(6)]
    assert len(read_records(out)) == 6  # the cut line is not a record


def test_records_of_another_key_are_never_reused(tmp_path):
    out = tmp_path / "r.jsonl"
    run_sweep(square, POINTS, out=out, key={"gait_sha256": "a"}, jobs=1)
    new = []
    run_sweep(square, POINTS, out=out, key={"gait_sha256": "b"}, jobs=1, on_record=new.append)
    assert len(new) == 6
    assert key_hash({"gait_sha256": "a"}) != key_hash({"gait_sha256": "b"})


def test_an_evaluation_that_raises_is_recorded_and_the_sweep_goes_on(tmp_path):
    recs = run_sweep(fail_on, [{"x": i, "bad": 2} for i in range(4)], jobs=1)
    assert "ValueError: bad point x=2" in recs[2]["error"]
    assert [r["result"]["y"] for i, r in enumerate(recs) if i != 2] == [0, 1, 9]


def test_appends_from_several_writers_stay_whole_lines(tmp_path):
    out = tmp_path / "r.jsonl"
    out.write_text('{"key": "k", "point": {"x": 0}, "res')  # a cut last line
    append_record(out, {"key": "k", "point": {"x": 1}, "result": {}})
    assert [r["point"]["x"] for r in read_records(out)] == [1]


@pytest.mark.parametrize("jobs", [0, -1, 10**6, 2.5, True])
def test_jobs_out_of_range_are_refused_before_any_worker_starts(jobs, tmp_path):
    with pytest.raises(InvalidInput, match="jobs must be an integer from 1 to"):
        run_sweep(square, POINTS, jobs=jobs)
    with pytest.raises(InvalidInput, match="jobs must be an integer"):
        sweep_client(jobs)


def _killed_worker_sweep(tmp_path, **where) -> list[dict]:
    """die_once on 6 points, the 4th killing its worker (SIGKILL, by the evaluation itself)
    the first time it is computed; checks that it did and that the file holds 6 whole
    records."""
    marker = tmp_path / "killed"
    pts = [{"x": i, "victim": 3, "marker": str(marker)} for i in range(6)]
    out = tmp_path / "k.jsonl"
    recs = run_sweep(die_once, pts, out=out, **where)
    assert marker.exists()  # a worker did die
    assert len(read_records(out)) == 6
    assert all(json.loads(ln) for ln in out.read_text().splitlines())
    return recs


def test_local_workers_give_the_in_process_records_and_survive_a_killed_worker(tmp_path):
    """2 local worker processes (jobs=2, no scheduler): the same records as jobs=1; a worker
    killed mid-point is replaced and costs that point a retry, and every point has its
    result, computed by more than one process."""
    a = run_sweep(square, POINTS, jobs=1)
    b = run_sweep(square, POINTS, jobs=2)
    assert [r["result"] for r in a] == [r["result"] for r in b]
    recs = _killed_worker_sweep(tmp_path, jobs=2)
    assert [r["result"]["y"] for r in recs] == [i * i for i in range(6)]
    assert len({r["result"]["pid"] for r in recs}) >= 2


def test_a_point_whose_worker_dies_past_its_retries_is_recorded_as_an_error(tmp_path):
    """retries=0: the point whose worker died is recorded with a KilledWorker error naming
    the signal, and the sweep goes on on a new worker (the other 5 points have results)."""
    recs = _killed_worker_sweep(tmp_path, jobs=2, retries=0)
    assert "KilledWorker" in recs[3]["error"] and "SIGKILL" in recs[3]["error"]
    assert [r["result"]["y"] for i, r in enumerate(recs) if i != 3] == [0, 1, 4, 16, 25]


@pytest.mark.slow
def test_dask_gives_the_in_process_records_and_survives_a_killed_worker(tmp_path):
    """A 2-worker Dask LocalCluster (`sweep_client`, as a study of many sweeps uses it): the
    same records as jobs=1; a killed worker costs its point a retry (the scheduler's), and
    every point has its result."""
    a = run_sweep(square, POINTS, jobs=1)
    with sweep_client(2) as client:
        b = run_sweep(square, POINTS, client=client)
        assert [r["result"] for r in a] == [r["result"] for r in b]
        recs = _killed_worker_sweep(tmp_path, client=client)
    assert [r["result"]["y"] for r in recs] == [i * i for i in range(6)]


_INTERRUPTED = """
import sys
from stridelab.analysis.sweep import run_sweep, SweepInterrupted
from stridelab.testing.sweeps import busy
try:
    run_sweep(busy, [{"x": i, "seconds": 0.3} for i in range(40)], out=sys.argv[1], jobs=2)
except SweepInterrupted as e:
    print(e)
    sys.exit(130)
"""


def test_ctrl_c_ends_the_local_workers_and_keeps_the_finished_points(tmp_path):
    """SIGINT to the whole process group (what Ctrl-C in a terminal sends) once 2 points are
    kept: the sweep stops with SweepInterrupted, the file holds whole records only, and no
    process of the group (workers, forkserver) is left behind."""
    out = tmp_path / "i.jsonl"
    p = subprocess.Popen(
        [sys.executable, "-c", _INTERRUPTED, str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    t_end = time.monotonic() + 120
    while (not out.exists() or len(read_records(out)) < 2) and time.monotonic() < t_end:
        time.sleep(0.02)
    os.killpg(p.pid, signal.SIGINT)
    so, se = p.communicate(timeout=60)
    assert p.returncode == 130, se[-2000:]
    kept = len(read_records(out))
    assert 2 <= kept < 40 and f"{kept} of 40 points finished" in so
    assert len(out.read_text().splitlines()) == kept  # whole lines, each a record
    t_end = time.monotonic() + 10
    while time.monotonic() < t_end:
        try:
            os.killpg(p.pid, 0)  # anyone left in the group?
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        raise AssertionError("a worker process outlived the interrupted sweep")


_ORPHANED = """
import sys
from stridelab.analysis.sweep import run_sweep
from stridelab.testing.sweeps import waits
if __name__ == "__main__":
    run_sweep(waits, [{"x": i, "seconds": 60} for i in range(4)], jobs=2)
"""


def _group(pgid: int) -> list[int]:
    """The processes of process group ``pgid`` (Linux /proc)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = open(f"/proc/{d}/stat").read()
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2 :].split()
            if fields[0] != "Z" and int(fields[2]) == pgid:  # state, ppid, pgrp
                out.append(int(d))
    return out


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads the process table in /proc")
def test_a_sweep_killed_9_leaves_no_worker_computing(tmp_path):
    """kill -9 of the sweep's process, while its 2 workers are 60 s into their points: the
    workers end within seconds (they watch the sweep's process), not at the end of their
    point, and the forkserver with them; no process of the group is left. Checked before
    the killed process is reaped (a zombie, as under a supervisor that waits later)."""
    script = tmp_path / "orphaned.py"
    script.write_text(_ORPHANED)
    p = subprocess.Popen([sys.executable, str(script)], start_new_session=True)
    t_end = time.monotonic() + 120
    while len(_group(p.pid)) < 4 and time.monotonic() < t_end:  # sweep, forkserver, 2 workers
        time.sleep(0.05)
    assert len(_group(p.pid)) >= 4, "the workers did not start"
    time.sleep(0.5)  # the points are being computed
    os.kill(p.pid, signal.SIGKILL)
    t_end = time.monotonic() + 15  # 60 s if the workers computed to the end of their point
    while _group(p.pid) and time.monotonic() < t_end:  # the zombie sweep is not counted
        time.sleep(0.05)
    left = _group(p.pid)
    p.wait(timeout=30)
    for pid in left:  # do not leave them to the rest of the suite
        os.kill(pid, signal.SIGKILL)
    assert not left, f"{len(left)} processes outlived the killed sweep"


_SHARER = """
import json, sys
from stridelab.analysis.sweep import run_sweep
from stridelab.testing.sweeps import busy, waits
if __name__ == "__main__":
    path, n, jobs = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    fn, pts = (busy, [{"x": i, "seconds": 0.15} for i in range(n)]) if jobs == 1 else (
        waits, [{"x": i, "seconds": 0.3} for i in range(n)])
    mine = []
    recs = run_sweep(fn, pts, out=path, key="share", jobs=jobs, on_record=mine.append)
    print(json.dumps({"computed": [r["point"]["x"] for r in mine],
                      "results": [r["result"]["y"] for r in recs]}))
"""


def _sharers(path, n: int, count: int = 2, jobs: int = 1) -> list[subprocess.Popen]:
    return [
        subprocess.Popen(
            [sys.executable, "-c", _SHARER, str(path), str(n), str(jobs)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(count)
    ]


@pytest.mark.parametrize("jobs, n", [(1, 8), (2, 24)])
def test_processes_on_one_results_file_share_the_points(tmp_path, jobs, n):
    """Two real processes run the same sweep on one file at once, in process (8 points of
    0.15 s of CPU) or with 2 local workers each (24 points of 0.3 s of wall time): every
    point is computed by exactly one of them (its claim, `records.Claims`, taken as it is
    sent to a worker, not for a whole batch up front), both return all results, and the
    file holds each point once. With the pools the process started second computes some
    too (it starts within ~2 s; the first alone would need 3.6 s)."""
    out = tmp_path / "shared.jsonl"
    got = []
    for pr in _sharers(out, n, jobs=jobs):
        so, se = pr.communicate(timeout=300)
        assert pr.returncode == 0, se[-2000:]
        got.append(json.loads(so))
    computed = sorted(x for g in got for x in g["computed"])
    assert computed == list(range(n))  # nothing twice, nothing left out
    if jobs > 1:
        assert all(g["computed"] for g in got), [len(g["computed"]) for g in got]
    assert all(g["results"] == [i * i for i in range(n)] for g in got)
    assert sorted(r["point"]["x"] for r in read_records(out)) == list(range(n))
    assert not (tmp_path / "shared.jsonl.claims").exists()  # cleaned up


def test_a_local_worker_that_dies_while_idle_is_replaced(tmp_path):
    """A pool worker killed -9 between two batches of a sweep (as while a sharing process
    waits for its neighbours' points): the next batch replaces it and computes every point,
    none recorded as failed."""
    from stridelab.analysis.sweep import _LocalPool
    from stridelab.testing.sweeps import waits

    got: list = []
    with _LocalPool(waits, 2, "test") as pool:
        pool.run(['{"seconds":0.05,"x":1}', '{"seconds":0.05,"x":2}'], _keep(got), 1)
        victim = pool.workers[0][0]
        os.kill(victim.pid, signal.SIGKILL)
        victim.join(timeout=10)
        pool.run(['{"seconds":0.05,"x":3}', '{"seconds":0.05,"x":4}'], _keep(got), 1)
        assert victim not in [p for p, _ in pool.workers] and len(pool.workers) == 2
    assert sorted(json.loads(pc)["x"] for pc, _ in got) == [1, 2, 3, 4]
    assert all(r["result"]["y"] == json.loads(pc)["x"] ** 2 for pc, r in got), got


def _keep(into: list):
    return lambda pc, res: into.append((pc, res))


def test_a_killed_sharer_leaves_its_points_to_the_other(tmp_path):
    """One of two sharers killed -9 mid-sweep: its claim dies with it, and the other
    computes every point the killed one did not finish."""
    out, n = tmp_path / "shared.jsonl", 8
    a, b = _sharers(out, n)
    t_end = time.monotonic() + 120
    while len(read_records(out)) < 2 and time.monotonic() < t_end:
        time.sleep(0.02)
    a.send_signal(signal.SIGKILL)
    a.communicate(timeout=60)
    so, se = b.communicate(timeout=300)
    assert b.returncode == 0, se[-2000:]
    res = json.loads(so)
    assert res["results"] == [i * i for i in range(n)]
    by_a = {r["point"]["x"] for r in read_records(out)} - set(res["computed"])
    # each point computed once: by the killed process before the kill, or by the other
    assert sorted(by_a | set(res["computed"])) == list(range(n))
    assert not by_a & set(res["computed"])
    assert len(read_records(out)) == n


@pytest.mark.parametrize("jobs", [1, 2])
def test_an_evaluation_that_exits_is_recorded_not_retried(jobs):
    """``sys.exit`` inside fn is the point's error, in this process and on local workers
    alike (on a worker it had ended the process: retried, then recorded as a dead
    worker's); the other points are computed."""
    recs = run_sweep(exit_on, [{"x": i, "bad": 2} for i in range(4)], jobs=jobs)
    assert recs[2]["error"] == "SystemExit: 3"
    assert [r["result"]["y"] for i, r in enumerate(recs) if i != 2] == [0.0, 1.0, 9.0]


def test_a_function_the_workers_cannot_import_is_refused_in_one_line():
    """Local workers get ``fn`` by reference (pickle): a lambda or a nested function is
    refused before any worker starts, in one line naming what works; jobs=1 runs it."""

    def twice(p):
        return 2 * p["x"]

    for fn in (lambda p: 2 * p["x"], twice):
        with pytest.raises(InvalidInput, match="top level of an importable module") as e:
            run_sweep(fn, [{"x": 1}, {"x": 2}], jobs=2)
        assert "\n" not in str(e.value)
        assert [r["result"] for r in run_sweep(fn, [{"x": 1}, {"x": 2}], jobs=1)] == [2, 4]


def test_a_script_without_a_main_guard_is_refused_in_one_line(tmp_path):
    """Worker processes import the main module (multiprocessing's rule): a script that runs
    a sweep at import time makes each worker end as it starts. The sweep stops with one
    line saying so, instead of recording every point as a dead worker's."""
    script = tmp_path / "unguarded.py"
    script.write_text(
        "from stridelab.analysis.sweep import run_sweep\n"
        "from stridelab.testing.sweeps import square\n"
        "run_sweep(square, [{'x': i} for i in range(4)], jobs=2)\n"
    )
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert p.returncode != 0
    assert 'needs its code under `if __name__ == "__main__":`' in p.stderr.splitlines()[-1]
