"""`stridelab report` (report/): bad input as one line and exit 2; experiments run for real
and judged by the claims' rules; and (slow) a whole ``--quick`` report opened in a real
headless Chromium: every figure loads, every linked viewer export exists and draws the robot,
and a rerun with nothing changed reuses every result.

Set ``STRIDELAB_SCREENSHOT_DIR`` to keep the page's screenshot (the README's is made so)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from stridelab.report.build import plan
from stridelab.report.experiments import evaluate
from stridelab.report.html import CLAIMS, ZMP_FRACTION, _zmp
from stridelab.viewer import browser as br

STRIDELAB = str(Path(sys.executable).with_name("stridelab"))
NO_BROWSER = br.unavailable_reason()


def _cli(*args, timeout=60):
    return subprocess.run([STRIDELAB, *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize(
    "backends, needle",
    [
        ("pinocchio,mud", "unknown backend(s) mud; valid:"),
        (",", "--backends is empty"),
        ("dart,dart", "names an engine twice"),
    ],
)
def test_bad_backends_are_one_line_and_exit_2(tmp_path, backends, needle):
    r = _cli("report", "--backends", backends, "--out", str(tmp_path / "r"))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr


def test_quick_plan_covers_every_claim_for_every_engine(tmp_path):
    """Every claim that --quick runs has a point per engine (the soft-ground ones where the
    engine has a compliant ground), so no engine column is silently empty."""
    p = plan(("pinocchio", "pybullet", "dart"), True, str(tmp_path))
    ids = {pt["id"] for pt in p.points}
    for b in p.backends:
        for suffix in ("wang2012_perturbed", "computed_torque_perturbed", "m1_zero", "m1_paper"):
            assert f"{b}_{suffix}" in ids
    assert "pinocchio_soft_wang2012_perturbed" in ids and "dart_soft_wang2012_perturbed" not in ids
    assert {"ideal_zero", "ideal_paper", "ideal_default"} <= ids
    full = plan(("pinocchio",), False, str(tmp_path))
    assert len(full.points) > len(plan(("pinocchio",), True, str(tmp_path)).points)


def test_computed_torque_from_the_perturbation_is_judged_from_its_run(tmp_path):
    """A real run (computed torque, §6.2 perturbation, pinocchio: it falls within ms) kept with
    its decimated trajectory and viewer export, and the §6.2 (eq. 38) claim judged from it."""
    point = {
        "kind": "walk",
        "id": "ct",
        "backend": "pinocchio",
        "controller": "computed-torque",
        "perturb": "paper",
        "m1": "default",
        "steps": 2,
        "ground": "rigid",
        "dir": str(tmp_path),
    }
    res = evaluate(point)
    assert res["fell"] and res["steps_completed"] == 0
    assert (tmp_path / res["npz"]).exists() and (tmp_path / res["html"]).exists()
    claim = next(c for c in CLAIMS if c.figure.startswith("§6.2, eq. (38)"))
    cells = claim.cells(
        {"pinocchio_computed_torque_perturbed": {"point": point, "result": res}},
        ["pinocchio", "dart"],
    )
    assert cells["pinocchio"].verdict == "reproduced"
    assert cells["pinocchio"].link == f"runs/{res['html']}"
    assert cells["dart"].verdict == "n/a"  # not run: never a verdict


def test_zmp_verdict_follows_its_rule():
    base = {"max_zmp_error_settled": 0.004, "fell": False, "steps_completed": 10, "reason": "steps"}
    assert _zmp({**base, "zmp_settled_within_5mm": ZMP_FRACTION}).verdict == "reproduced"
    assert _zmp({**base, "zmp_settled_within_5mm": ZMP_FRACTION - 1e-3}).verdict == "differs"
    assert _zmp({**base, "zmp_settled_within_5mm": 1.0, "fell": True}).verdict == "differs"


@pytest.mark.slow
@pytest.mark.skipif(NO_BROWSER is not None, reason=f"browser tests: {NO_BROWSER}")
def test_quick_report_in_a_browser(tmp_path):
    out = tmp_path / "report"
    r = _cli("report", "--quick", "--out", str(out), "--json", timeout=1800)
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads(r.stdout)
    assert s["run"] == s["experiments"] and not s["errors"]
    index = out / "index.html"
    with br.browser_page() as page:
        page.goto(index.as_uri())
        page.wait_for_load_state("load")
        imgs = page.evaluate(
            "Array.from(document.images).map(i => "
            "[i.getAttribute('src'), i.complete, i.naturalWidth])"
        )
        figures = sorted(p.name for p in out.glob("*.png"))
        assert sorted(src for src, _, _ in imgs) == figures and len(figures) >= 5
        assert all(ok and w > 0 for _, ok, w in imgs), imgs
        rows = page.locator("table tr").count()
        assert rows == 1 + len(CLAIMS)
        links = page.evaluate(
            "Array.from(document.querySelectorAll('a')).map(a => a.getAttribute('href'))"
        )
        assert links and all((out / h).exists() for h in links), links
        shots = os.environ.get("STRIDELAB_SCREENSHOT_DIR")
        if shots:
            Path(shots).mkdir(parents=True, exist_ok=True)
            page.set_viewport_size({"width": 1200, "height": 1100})  # the table and a figure
            page.screenshot(path=str(Path(shots) / "report.png"), full_page=False)
        page.goto((out / "runs" / "pinocchio_wang2012_perturbed.html").as_uri())
        br.wait_for_scene(page)
        assert br.robot_pixel_count(br.grab(page)) > 2000  # viewer export: the robot drawn
    again = _cli("report", "--quick", "--out", str(out), "--json", timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    s2 = json.loads(again.stdout)
    assert s2["reused"] == s2["experiments"] == s["experiments"] and s2["run"] == 0
