"""The M1 search by simulation (`analysis.m1_search`): scores, the record file, and resuming.

Runtime ~15 s on one core: one generation of two candidates, each an ideal Poincaré map
(~3 s) and a 1-step walk from 1.5 times the paper's perturbation on Pinocchio (~2 s), plus
one recomputed candidate after a cut-off record.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from stridelab.analysis.m1_search import SearchSettings, score, search
from stridelab.controllers.wang2012 import WALKING_M1, parse_m1
from stridelab.core.errors import InvalidInput, InvalidParameter

TINY = SearchSettings(steps=1, popsize=2, generations=1, sigma=0.05)


def test_score_of_the_default_walks_and_names_its_parts():
    r = score(parse_m1(WALKING_M1), TINY)
    assert r["steps"] == 1 and r["reason"] == "steps"
    # WALKING_M1's ideal map (README): ρ 0.8889, transient gain 1.3675 as measured by
    # `stridelab poincare`; the tolerances allow for the central differences of A_z (1e-4
    # steps) and would catch any other M1 of the searches (the nearest had ρ 0.894)
    assert r["rho"] == pytest.approx(0.8889, abs=2e-3)
    assert r["gain"] == pytest.approx(1.368, abs=1e-2)
    # -(1 step) - 3 (all walked) + the penalties + the section error terms, all >= 0
    penalty = 4.0 * (r["rho"] - 0.85) + 0.3 * np.log(r["gain"])
    assert r["cost"] >= -4.0 + penalty - 1e-12
    assert len(r["q2_error_at_sections"]) == 1


def test_an_unstable_m1_is_not_walked():
    r = score(np.zeros(10), TINY)  # M1 = 0: ρ 3.18 > rho_walk_max 1.1
    assert r["steps"] is None and r["rho"] > 3.0 and r["cost"] > 50.0


def test_search_writes_as_it_goes_and_a_rerun_replays_it(tmp_path):
    out = tmp_path / "s.jsonl"
    x0 = parse_m1(WALKING_M1)
    best = search(x0, TINY, out)
    lines = out.read_text().splitlines()
    assert len(lines) == 1 + TINY.popsize  # the header, then one record per candidate
    header = json.loads(lines[0])
    assert header["settings"]["steps"] == 1 and header["x0"] == x0.tolist()
    assert len(header["gait_sha256"]) == 64 and header["score_version"] == 1
    recs = [json.loads(ln) for ln in lines[1:]]
    assert best["cost"] == min(r["cost"] for r in recs)
    # the same settings again: every candidate is found in the file, nothing is recomputed
    again = search(x0, TINY, out)
    assert out.read_text().splitlines() == lines
    assert again["m1"] == best["m1"] and again["cost"] == best["cost"]
    # a record cut short by a stop is dropped and recomputed
    out.write_text("\n".join(lines[:-1]) + "\n" + lines[-1][: len(lines[-1]) // 2])
    third = search(x0, TINY, out)
    assert out.read_text().splitlines() == lines and third["cost"] == best["cost"]
    # other settings on the same file are refused, not mixed in
    with pytest.raises(InvalidInput, match="other settings"):
        search(x0, SearchSettings(steps=2, popsize=2, generations=1), out)
    # ...and so is a file that is not a search's
    other = tmp_path / "other.jsonl"
    other.write_text(json.dumps({"m1": [0.0] * 10, "cost": 1.0}) + "\n")
    with pytest.raises(InvalidInput, match="not an m1-search file"):
        search(x0, TINY, other)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"popsize": 1}, "popsize"),
        ({"steps": 0}, "steps"),
        ({"steps": 10**9}, "steps"),
        ({"steps": True}, "steps"),
        ({"generations": 0}, "generations"),
        ({"sigma": float("inf")}, "sigma"),
        ({"sigma": 0.0}, "sigma"),
        ({"rho_target": float("nan")}, "rho_target"),
        ({"rho_weight": -1.0}, "rho_weight"),
        ({"gain_weight": float("inf")}, "gain_weight"),
        ({"rho_walk_max": 0.0}, "rho_walk_max"),
        # cma seeds 0 from the clock: such a search could never be resumed
        ({"seed": 0}, "seed"),
        ({"seed": -1}, "seed"),
        ({"seed": 2**32}, "seed"),
        ({"perturb": {"q2": float("nan")}}, "perturb.q2"),
        ({"perturb": 5}, "perturb"),
    ],
)
def test_settings_are_checked_where_they_are_made(change, field):
    with pytest.raises(InvalidParameter) as e:
        SearchSettings(**change)
    assert e.value.field == field and "must be" in str(e.value)


def test_settings_are_checked():
    with pytest.raises(InvalidInput, match="popsize"):
        SearchSettings(popsize=1)
    with pytest.raises(InvalidInput, match="10 M1 entries"):
        search(np.zeros(3), TINY)


def test_a_missing_gait_or_a_foreign_record_is_one_line_and_exit_2(tmp_path):
    """`m1-search --gait /no/such.json`, and an --out that holds JSON that is no m1-search
    file: one line, exit 2, before any candidate is scored (records after the right header
    are checked by tests/test_records.py)."""
    from click.testing import CliRunner

    from stridelab.cli import main

    with pytest.raises(InvalidInput, match="gait file not found: /no/such.json"):
        search(parse_m1(WALKING_M1), TINY, gait_path="/no/such.json")
    args = ["m1-search", "--steps", "1", "--popsize", "2", "--generations", "1"]
    r = CliRunner().invoke(main, [*args, "--gait", "/no/such.json"])
    assert r.exit_code == 2 and r.stderr.count("\n") == 1 and "/no/such.json" in r.stderr
    out = tmp_path / "s.jsonl"
    out.write_text(json.dumps({"m1": [0.0] * 10, "cost": 1.0}) + "\n")
    r = CliRunner().invoke(main, [*args, "--out", str(out)])
    assert r.exit_code == 2 and "not an m1-search file" in r.stderr


@pytest.mark.slow
def test_a_search_on_local_workers_scores_as_one_in_process(tmp_path):
    """jobs=2 (the sweep's local process pool, no Dask) writes the same candidates with the
    same scores as jobs=1, and finds the same best: each score is one deterministic walk."""
    x0 = parse_m1(WALKING_M1)
    runs = {}
    for jobs in (1, 2):
        out = tmp_path / f"s{jobs}.jsonl"
        best = search(x0, TINY, out, jobs=jobs)
        recs = [json.loads(ln) for ln in out.read_text().splitlines()[1:]]
        runs[jobs] = best, {tuple(r["m1"]): (r["cost"], r["steps"]) for r in recs}
    assert runs[1][1] == runs[2][1] and len(runs[1][1]) == TINY.popsize
    assert runs[1][0]["m1"] == runs[2][0]["m1"] and runs[1][0]["cost"] == runs[2][0]["cost"]


_SEARCHER = """
import json, sys
import numpy as np
from stridelab.analysis.m1_search import SearchSettings, search
from stridelab.controllers.wang2012 import WALKING_M1, parse_m1
best = search(parse_m1(WALKING_M1), SearchSettings(steps=1, popsize=4, generations=1,
                                                   sigma=0.05), sys.argv[1])
print(json.dumps(best))
"""


@pytest.mark.slow
def test_two_searches_on_one_out_score_each_candidate_once(tmp_path):
    """Two real `search` processes with the same settings on one --out (one generation of
    4 candidates, each an ideal map and a 1-step walk, ~5 s): each candidate is scored by
    one of them (the file holds 4 records, not 8) and both report the same best. ~30 s."""
    import subprocess
    import sys

    out = tmp_path / "s.jsonl"
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _SEARCHER, str(out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    bests = []
    for pr in procs:
        so, se = pr.communicate(timeout=600)
        assert pr.returncode == 0, se[-2000:]
        bests.append(json.loads(so))
    lines = out.read_text().splitlines()
    assert len(lines) == 1 + 4  # the header, then each candidate once
    assert len({tuple(json.loads(ln)["m1"]) for ln in lines[1:]}) == 4
    assert bests[0]["m1"] == bests[1]["m1"] and bests[0]["cost"] == bests[1]["cost"]
    assert not (tmp_path / "s.jsonl.claims").exists()
