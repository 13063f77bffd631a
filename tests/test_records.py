"""Result files (`analysis.records`, `analysis.sweep`): anything that is not a results file is
refused in one line and left untouched; records are appended whole under a lock, so two real
processes appending to one file lose nothing and never interleave.

Runtime: about 5 s (two pairs of child processes, each a Python start and 100 appends)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.analysis.records import RecordFile, append_line
from stridelab.analysis.sweep import append_record, read_records, run_sweep
from stridelab.core.errors import InvalidInput
from stridelab.testing.sweeps import square

#: files that are not results files: valid JSON that is no record, other text, binary
FOREIGN = {
    "object": '{"a": 1}\n',
    "list": "[1, 2]\n",
    "number": "5\n",
    "key_not_a_string": '{"key": 3, "point": 1, "result": {}}\n',
    "result_not_an_object": '{"key": "k", "point": {"x": 1}, "result": 5}\n',
    "toml": 'name = "x"\n',
    "toml_no_newline": 'name = "x"',
    "pretty_json": '{\n  "a": 1\n}\n',
}


@pytest.mark.parametrize("name", sorted(FOREIGN))
def test_a_sweep_refuses_a_foreign_file_before_computing_and_leaves_it(tmp_path, name):
    p = tmp_path / "r.jsonl"
    p.write_text(FOREIGN[name])
    seen = []
    with pytest.raises(InvalidInput, match=r"r\.jsonl:\d+ is not a sweep record") as e:
        run_sweep(square, [{"x": 1}], out=p, key="k", jobs=1, on_record=seen.append)
    assert "\n" not in str(e.value) and seen == []  # one line, nothing computed
    assert p.read_text() == FOREIGN[name]


def test_binary_files_are_refused_in_one_line(tmp_path):
    p = tmp_path / "r.jsonl"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InvalidInput, match="not UTF-8"):
        read_records(p)
    log = RecordFile(p, {"a": 1}, key=lambda r: r["k"])
    with pytest.raises(InvalidInput, match="not UTF-8"):
        log.open()
    assert p.read_bytes() == b"\xff\xfe\x00garbage"


@pytest.mark.parametrize("name", sorted(FOREIGN))
def test_a_record_file_refuses_a_foreign_file_and_leaves_it(tmp_path, name):
    p = tmp_path / "r.jsonl"
    p.write_text(FOREIGN[name])
    with pytest.raises(InvalidInput) as e:
        RecordFile(p, {"kind": "scan"}, key=lambda r: r["k"], what="scan").open()
    assert "\n" not in str(e.value) and "r.jsonl" in str(e.value)
    assert p.read_text() == FOREIGN[name]


@pytest.mark.parametrize(
    "bad",
    ["5", "[1]", '{"v": 1}', '{"k": [1], "v": 1}', '{"k": 1}', '{"k": 1, "v": true}', "not json"],
)
def test_records_after_the_right_header_are_checked(tmp_path, bad):
    """A record the key cannot be taken of, or without a declared field of its type, is one
    line naming the file and the line, not a KeyError/TypeError later."""
    p = tmp_path / "r.jsonl"
    text = f'{{"a": 1}}\n{{"k": 0, "v": 0.5}}\n{bad}\n{{"k": 2, "v": 1.0}}\n'
    p.write_text(text)
    log = RecordFile(p, {"a": 1}, key=lambda r: r["k"], what="scan", fields={"v": float})
    with pytest.raises(InvalidInput, match=r"r\.jsonl:3 holds no scan record"):
        log.open()
    assert p.read_text() == text


def test_a_cut_last_record_is_dropped_and_a_whole_one_kept(tmp_path):
    p = tmp_path / "r.jsonl"
    p.write_text('{"a": 1}\n{"k": 0}\n{"k": 1, "v"')  # killed mid-record
    assert sorted(RecordFile(p, {"a": 1}, key=lambda r: r["k"]).open()) == [0]
    assert p.read_text() == '{"a": 1}\n{"k": 0}\n'  # dropped, so the next one is whole
    p.write_text('{"a": 1}\n{"k": 0}')  # a whole record without its newline
    assert sorted(RecordFile(p, {"a": 1}, key=lambda r: r["k"]).open()) == [0]
    assert p.read_text() == '{"a": 1}\n{"k": 0}\n'
    p.write_text('{"a"')  # the header itself cut short: a new file
    assert RecordFile(p, {"a": 1}, key=lambda r: r["k"]).open() == {}
    assert p.read_text() == '{"a": 1}\n'


def test_append_drops_a_cut_line_and_completes_a_whole_one(tmp_path):
    p = tmp_path / "r.jsonl"
    p.write_text('{"key": "k", "point": {"x": 0}, "res')
    append_record(p, {"key": "k", "point": {"x": 1}, "result": {}})
    assert [r["point"]["x"] for r in read_records(p)] == [1]
    p.write_text('{"key": "k", "point": {"x": 0}, "result": {}}')
    append_record(p, {"key": "k", "point": {"x": 1}, "result": {}})
    assert [r["point"]["x"] for r in read_records(p)] == [0, 1]


def test_an_unwritable_results_file_is_refused_before_computing(tmp_path):
    seen = []
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(InvalidInput, match="cannot"):
        run_sweep(
            square, [{"x": 1}], out=blocker / "r.jsonl", key="k", jobs=1, on_record=seen.append
        )
    assert seen == []


# ------------------------------------------------------------------ two real processes
_WRITER = textwrap.dedent("""
    import json, sys
    from stridelab.analysis.records import RecordFile
    path, who, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    for i in range(n):
        if i % 4 == 0:  # opened again: it reads (and may heal) what the other appends to
            log = RecordFile(path, {"kind": "test"}, key=lambda r: (r["who"], r["i"]))
            log.open()
        # lines of up to 64 kB: many pages each, so that an unlocked writer could be cut
        log.append({"who": who, "i": i, "pad": "x" * (i * 1357 % 65_536)})
""")


def _run_pair(script: str, path, n: int) -> None:
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", script, str(path), who, str(n)], stderr=subprocess.PIPE
        )
        for who in ("a", "b")
    ]
    for pr in procs:
        _, err = pr.communicate(timeout=120)
        assert pr.returncode == 0, err.decode()[-2000:]


def test_two_processes_appending_to_one_record_file_lose_nothing(tmp_path):
    p = tmp_path / "shared.jsonl"
    n = 100
    _run_pair(_WRITER, p, n)
    lines = p.read_text().split("\n")
    assert lines[-1] == ""  # ends with a newline: no cut line
    recs = [json.loads(ln) for ln in lines[:-1]]  # every line whole JSON
    assert recs[0] == {"kind": "test"} and {"kind": "test"} not in recs[1:]  # one header
    got = sorted((r["who"], r["i"]) for r in recs[1:])
    assert got == sorted((w, i) for w in "ab" for i in range(n))  # nothing lost, no repeats
    assert all(len(r["pad"]) == r["i"] * 1357 % 65_536 for r in recs[1:])
    assert len(RecordFile(p, {"kind": "test"}, key=lambda r: (r["who"], r["i"])).open()) == 2 * n


_SWEEPER = textwrap.dedent("""
    import sys
    from stridelab.analysis.sweep import run_sweep
    from stridelab.testing.sweeps import square
    path, who, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    # each process its own points, some shared: a shared point is at most computed by both
    pts = [{"x": i, "pad": "y" * (i * 997 % 100_000)} for i in range(n)]
    if who == "b":
        pts = pts[::-1]
    run_sweep(square, pts, out=path, key="shared", jobs=1)
""")


def test_two_sweeps_on_one_results_file_keep_every_record_whole(tmp_path):
    p = tmp_path / "sweep.jsonl"
    n = 100
    _run_pair(_SWEEPER, p, n)
    text = p.read_text()
    assert text.endswith("\n")
    recs = [json.loads(ln) for ln in text.splitlines()]
    assert recs == read_records(p)
    assert {r["point"]["x"] for r in recs} == set(range(n))
    assert all(r["result"]["y"] == r["point"]["x"] ** 2 for r in recs)
    # a rerun finds every point done
    new = []
    run_sweep(
        square,
        [{"x": i, "pad": "y" * (i * 997 % 100_000)} for i in range(n)],
        out=p,
        key="shared",
        jobs=1,
        on_record=new.append,
    )
    assert new == []


def test_append_line_writes_a_whole_line(tmp_path):
    p = tmp_path / "sub" / "r.jsonl"
    append_line(p, json.dumps({"x": 1}))
    append_line(p, json.dumps({"x": 2}))
    assert p.read_text() == '{"x": 1}\n{"x": 2}\n'


_FULL_DISK = textwrap.dedent("""
    import resource, signal, sys
    from stridelab.analysis.records import append_line
    from stridelab.core.errors import InvalidInput
    path = sys.argv[1]
    append_line(path, '{"key": "a", "n": 1}')
    # the file may not grow past 100 bytes (as a full disk): the next record is cut short
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (100, 100))
    try:
        append_line(path, '{"key": "b", "pad": "' + "x" * 500 + '"}')
    except InvalidInput as e:
        print(e)
""")


def test_a_full_disk_is_one_line_and_the_cut_record_is_dropped_next_time(tmp_path):
    """A real write failure (the file size limit of a child process, EFBIG, standing in for
    a full disk) mid-record: one `InvalidInput` line; the records before it are kept and the
    cut one is dropped by the next writer."""
    p = tmp_path / "r.jsonl"
    r = subprocess.run(
        [sys.executable, "-c", _FULL_DISK, str(p)], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("cannot write results file") and r.stdout.count("\n") == 1
    assert p.read_text().startswith('{"key": "a", "n": 1}\n') and p.stat().st_size == 100
    append_line(p, '{"key": "c"}')
    assert p.read_text() == '{"key": "a", "n": 1}\n{"key": "c"}\n'


@pytest.mark.parametrize("special", ["/dev/zero", "/dev/full", "fifo", "dir"])
def test_results_files_that_are_not_regular_files_are_refused(tmp_path, special):
    """A FIFO would block the reader and /dev/zero never end: refused in one line."""
    if special == "fifo":
        special = tmp_path / "fifo"
        os.mkfifo(special)
    elif special == "dir":
        special = tmp_path
    with pytest.raises(InvalidInput, match="not a regular file"):
        run_sweep(square, [{"x": 1}], out=special, key="k", jobs=1)
    with pytest.raises(InvalidInput, match="not a regular file"):
        RecordFile(special, {"a": 1}, key=lambda r: r["k"]).open()


# ------------------------------------------------------------------ property: kills mid-write
_json = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.text(max_size=8)
    | st.floats(allow_nan=False, allow_infinity=False),
    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c, max_size=3),
    max_leaves=8,
)
_sweep_records = st.lists(
    st.builds(
        lambda p, r: {"key": "k", "point": p, "result": r},
        _json,
        st.dictionaries(st.text(max_size=4), _json, max_size=3),
    ),
    min_size=1,
    max_size=6,
)


@settings(max_examples=40, deadline=None)
@given(recs=_sweep_records, cut=st.floats(0.0, 1.0), more=_sweep_records)
def test_a_kill_anywhere_in_the_last_record_loses_only_that_record(
    tmp_path_factory, recs, cut, more
):
    """Records appended, then the next one's line cut at any byte (a kill mid-write): the
    file reads as the whole records, the cut one left out (kept if the cut left all of it
    but its newline); the next appends come after them, each on its own line."""
    p = tmp_path_factory.mktemp("sweep") / "r.jsonl"
    *whole, last = recs
    for r in whole:
        append_record(p, r)
    line = json.dumps(last)
    n = round(cut * len(line))
    with p.open("a") as f:
        f.write(line[:n])
    kept = whole + ([last] if n == len(line) else [])
    assert read_records(p) == kept
    for r in more:
        append_record(p, r)
    assert read_records(p) == kept + more
    assert p.read_text().endswith("\n")
    assert all(json.loads(ln) for ln in p.read_text().splitlines())


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 5), cut=st.floats(0.0, 1.0))
def test_a_record_file_cut_anywhere_in_its_last_line_resumes(tmp_path_factory, n, cut):
    p = tmp_path_factory.mktemp("rec") / "r.jsonl"
    header = {"kind": "test", "n": n}
    log = RecordFile(p, header, key=lambda r: r["i"])
    log.open()
    for i in range(n):
        log.append({"i": i, "v": "é" * i})
    text = p.read_text()
    lines = text.split("\n")[:-1]
    last = lines[-1]
    k = round(cut * len(last))
    p.write_text("\n".join(lines[:-1]) + "\n" + last[:k])  # the header and n - 1 whole
    stored = RecordFile(p, header, key=lambda r: r["i"]).open()
    whole = k == len(last)
    assert sorted(stored) == list(range(n if whole else n - 1))
    assert p.read_text() == (text if whole else "\n".join(lines[:-1]) + "\n")


def test_claims_exclude_each_other_and_are_cleaned_up(tmp_path):
    """Two holders (as two processes: flock locks belong to open file descriptions)."""
    from stridelab.analysis.records import Claims

    p = tmp_path / "r.jsonl"
    a, b = Claims(p), Claims(p)
    assert a.take("x") and a.take("x")  # taken, and taking it again is a no-op
    assert not b.take("x") and b.take("y")
    a.release("x")
    assert b.take("x")
    b.close()
    a.close()
    assert not (tmp_path / "r.jsonl.claims").exists()


def test_refresh_reads_what_another_writer_appended(tmp_path):
    p = tmp_path / "r.jsonl"
    mine = RecordFile(p, {"a": 1}, key=lambda r: r["k"], fields={"v": float})
    stored = mine.open()
    other = RecordFile(p, {"a": 1}, key=lambda r: r["k"], fields={"v": float})
    other.open()
    other.append({"k": 1, "v": 0.5})
    with p.open("a") as f:
        f.write('{"k": 2, "v"')  # another writer mid-line: not read yet
    assert mine.refresh() == 1 and stored == {1: {"k": 1, "v": 0.5}}
    with p.open("a") as f:
        f.write(": 1.5}\n")
    assert mine.refresh() == 1 and sorted(stored) == [1, 2]
    with p.open("a") as f:
        f.write('{"k": 3}\n')  # no v
    with pytest.raises(InvalidInput, match=r"r\.jsonl:4 holds no record \(no 'v'"):
        mine.refresh()


@pytest.mark.parametrize(
    "args",
    [
        ["poincare", "--m1", "6=1"],
        ["poincare", "--scan", "6=0:1:2", "--jobs", "1"],
        ["robustness", "--backends", "pinocchio", "--samples", "1", "--steps", "1", "--jobs", "1"],
        ["m1-search", "--steps", "1", "--popsize", "2", "--generations", "1"],
    ],
)
@pytest.mark.parametrize("content", ['{"a": 1}\n', "[1, 2]\n", "5\n", 'name = "x"\n'])
def test_cli_result_files_that_hold_no_records_are_one_line_exit_2(tmp_path, args, content):
    """The --out of every command that keeps records, given a file that holds other JSON or
    text: exit 2, one line naming the file, nothing computed, the file untouched."""
    from click.testing import CliRunner

    from stridelab.cli import main

    out = tmp_path / "res.jsonl"
    out.write_text(content)
    r = CliRunner().invoke(main, [*args, "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert r.stderr.count("\n") == 1 and "res.jsonl" in r.stderr and "Traceback" not in r.stderr
    assert r.stdout == "" and out.read_text() == content
