"""The 3D viewer (viewer/): what it draws, computed from a real walk; bad input as one line and
exit 2; and, in a real headless Chromium (skipped with the reason where there is none), the
served viewer and the exported file drawn and moved by their time sliders.

Set ``STRIDELAB_SCREENSHOT_DIR`` to keep the screenshots (the README's are made so)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.core.errors import InvalidInput
from stridelab.viewer import browser as br
from stridelab.viewer.scene import RUN_COLORS, RunData, _hull, load_run

STRIDELAB = str(Path(sys.executable).with_name("stridelab"))
NO_BROWSER = br.unavailable_reason()
needs_browser = pytest.mark.skipif(NO_BROWSER is not None, reason=f"browser tests: {NO_BROWSER}")

# the robot (orange, RUN_COLORS[0]) stands in the middle of the picture: the camera looks at
# the first robot's base (viewer.scene.RobotScene.set_camera); this box is the middle half in
# width and the top 90 % in height (the ground and the playback bar below)
ROBOT_BOX = (0.25, 0.0, 0.75, 0.9)
#: robot pixels expected in that box: measured at 960 × 640 12 000 for one run and 5 400 for
#: each of two side by side (the camera farther back); 2 000 is about a torso alone, and far
#: more than the footprints' and midpoints' outlines in the run's colour (under 500)
MIN_ROBOT_PIXELS = 2000
#: a picture "changed" when at least 1 % of its pixels moved by more than 30/255 in a channel
#: (the legs swinging, the ground sliding under a followed robot: 3–6 % measured); a paused
#: picture taken twice moves less than 0.5 % (the label and the antialiasing)
CHANGED = 0.01
STILL = 0.005


def _shot_dir() -> Path | None:
    d = os.environ.get("STRIDELAB_SCREENSHOT_DIR")
    if not d:
        return None
    p = Path(d)
    p.mkdir(parents=True, exist_ok=True)
    return p


@pytest.fixture(scope="module")
def walk_file(tmp_path_factory) -> Path:
    """Two steps of the paper's law on pinocchio from the §6.2 perturbation, recorded."""
    from stridelab.analysis.runspec import RunSpec, run

    w = run(RunSpec(backend="pinocchio", steps=2, perturb="paper"))
    assert w.metrics["steps_completed"] == 2
    return w.sim.trajectory.save(tmp_path_factory.mktemp("viewer") / "walk.npz")


@pytest.fixture(scope="module")
def pybullet_file(tmp_path_factory) -> Path:
    """The same walk on pybullet, to be drawn beside the first."""
    from stridelab.analysis.runspec import RunSpec, run

    w = run(RunSpec(backend="pybullet", steps=2, perturb="paper"))
    return w.sim.trajectory.save(tmp_path_factory.mktemp("viewer") / "walk_pybullet.npz")


@pytest.fixture(scope="module")
def run_data(walk_file) -> RunData:
    return RunData(load_run(walk_file), "walk")


# ---------------------------------------------------------------------------------- scene data
def test_footprints_are_the_landing_soles_on_the_ground(run_data):
    """One footprint at the start and one per touchdown; each is a sole (0.207 m × 0.08 m,
    `RobotParams`) lying on the ground (its corners within 1 mm of z = 0: a flat landing on
    rigid ground, the loop's flat check is 1.5 mm)."""
    touchdowns = [e for e in run_data.tr.events if e.get("kind") == "touchdown"]
    fp = run_data.footprints
    assert len(fp) == 1 + len(touchdowns) == 3
    r = run_data.robot
    for c in fp:
        assert np.abs(c[:, 2]).max() < 1e-3
        assert np.linalg.norm(c[0] - c[3]) == pytest.approx(r.foot_length, abs=1e-6)
        assert np.linalg.norm(c[0] - c[1]) == pytest.approx(r.foot_width, abs=1e-6)
    # the midpoints advance by about one step length (0.45 m) per step
    steps = np.diff(run_data.midpoints[:, 0])
    assert np.all((steps > 0.35) & (steps < 0.55))


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 1.0))
def test_zmp_inside_the_drawn_support_polygon(run_data, s):
    """The ZMP of the ground wrench lies in the convex hull of the loaded soles' corners (a
    fact of any unilateral contact): the drawn polygon must hold it, to 1 mm (the CoP of a
    tick whose corner forces are read after the step, against corners before it)."""
    i = int(s * (len(run_data.tr) - 1))
    f = run_data.frame(i)
    if f.zmp is None or len(f.polygon) < 3:
        return
    poly = f.polygon[:, :2]
    edges = np.roll(poly, -1, axis=0) - poly
    rel = f.zmp[:2] - poly
    cross = edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0]
    dist = cross / np.linalg.norm(edges, axis=1)  # > 0 inside a counter-clockwise hull
    assert dist.min() > -1e-3


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=3, max_size=16))
def test_hull_holds_every_point(pts):
    p = np.array(pts)
    h = _hull(p)
    if len(h) < 3:
        return
    edges = np.roll(h, -1, axis=0) - h
    for q in p:
        rel = q - h
        cross = edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0]
        assert cross.min() >= -1e-9


# ---------------------------------------------------------------------------------- bad input
def _cli(*args, timeout=60):
    return subprocess.run([STRIDELAB, *args], capture_output=True, text=True, timeout=timeout)


def _one_line_exit_2(r, needle):
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]


def test_missing_run_file(tmp_path):
    _one_line_exit_2(_cli("view", str(tmp_path / "none.npz"), "--no-browser"), "not found")


@settings(max_examples=5, deadline=None)
@given(st.binary(min_size=0, max_size=200))
def test_corrupted_run_file_is_invalid_input(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("bad") / "bad.npz"
    p.write_bytes(data)
    with pytest.raises(InvalidInput):
        load_run(p)


def test_corrupted_and_truncated_files_on_the_cli(tmp_path, walk_file):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip at all")
    _one_line_exit_2(_cli("view", str(bad), "--no-browser"), "not a stridelab trajectory")
    cut = tmp_path / "cut.npz"
    cut.write_bytes(walk_file.read_bytes()[:5000])  # a download cut short
    _one_line_exit_2(
        _cli("view", str(cut), "--export", str(tmp_path / "x.html")), "not a stridelab trajectory"
    )
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    _one_line_exit_2(_cli("view", str(other), "--no-browser"), "not a stridelab trajectory")
    _one_line_exit_2(
        _cli("view", str(walk_file), "--export", str(tmp_path / "x.png")), "must end in .html"
    )
    _one_line_exit_2(_cli("view", "--no-browser"), "at least one run file")
    (tmp_path / "afile").write_text("")
    _one_line_exit_2(
        _cli("view", str(walk_file), "--export", str(tmp_path / "afile" / "x.html")), "cannot write"
    )


def test_port_in_use(walk_file):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        _one_line_exit_2(
            _cli("view", str(walk_file), "--port", str(port), "--no-browser"),
            f"port {port} on 127.0.0.1 is not free",
        )


# ---------------------------------------------------------------------------------- browser
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _check_robot_drawn(img):
    inside = br.robot_pixel_count(img, ROBOT_BOX)
    total = br.robot_pixel_count(img)
    assert inside >= MIN_ROBOT_PIXELS, (inside, total)
    assert inside >= 0.7 * total, (inside, total)  # the robot is where the camera looks


@needs_browser
def test_served_viewer_draws_the_robot_and_its_slider_moves_it(walk_file, tmp_path):
    port = _free_port()
    out, err = tmp_path / "stdout", tmp_path / "stderr"
    # the server's output goes to files: a pipe nobody drains can fill and block it
    with open(out, "w") as fo, open(err, "w") as fe:
        proc = subprocess.Popen(
            [STRIDELAB, "view", str(walk_file), "--port", str(port), "--no-browser", "--paused"],
            stdout=fo,
            stderr=fe,
        )
    try:
        url = f"http://127.0.0.1:{port}"
        end = time.monotonic() + 120
        while url not in out.read_text() and proc.poll() is None and time.monotonic() < end:
            time.sleep(0.2)
        assert url in out.read_text(), (out.read_text(), err.read_text(), proc.poll())
        with br.browser_page() as page:
            page.goto(f"http://127.0.0.1:{port}")
            br.wait_for_scene(page)
            shots = _shot_dir()
            a = br.grab(page, shots / "viewer.png" if shots else None)
            _check_robot_drawn(a)
            assert br.settled(page, STILL) is not None  # paused: it stands still
            time_slider = page.get_by_role("slider").all()[-1]  # Speed, then Time (s)
            assert float(time_slider.get_attribute("aria-valuenow")) == 0.0
            time_slider.focus()
            page.keyboard.press("End")
            b = br.settled(page, STILL)
            assert b is not None
            t_end = float(time_slider.get_attribute("aria-valuenow"))
            assert t_end == pytest.approx(float(time_slider.get_attribute("aria-valuemax")))
            assert t_end > 1.0  # two steps take 1.5 s
            _check_robot_drawn(b)
            assert br.changed_fraction(a, b) > CHANGED
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            tail = err.read_text()[-2000:]
            raise AssertionError(f"the viewer did not stop on SIGINT: {tail}") from None
    assert rc == 0, err.read_text()[-2000:]


@pytest.mark.slow  # 24 s, most of it the browser drawing in software: the default suite
@needs_browser  # keeps the served viewer's browser test
def test_exported_file_opens_without_a_server(walk_file, pybullet_file, tmp_path):
    two = pybullet_file
    out = tmp_path / "run.html"
    r = _cli("view", str(walk_file), str(two), "--export", str(out), timeout=120)
    assert r.returncode == 0, r.stderr
    assert "python -m webbrowser" in r.stdout
    with br.browser_page() as page:
        page.goto(out.as_uri())
        br.wait_for_scene(page)
        page.keyboard.press("Space")  # pause the playback
        a = br.settled(page, STILL)
        assert a is not None, "the paused recording kept changing"
        shots = _shot_dir()
        if shots:
            br.grab(page, shots / "viewer_export.png")
        # both runs, side by side: the second (blue) to the first's (orange) side
        scene_rows = int(0.9 * a.shape[0])  # above the playback bar (blue, like run 2)
        orange = br.robot_mask(a[:scene_rows], RUN_COLORS[0])
        blue = br.robot_mask(a[:scene_rows], RUN_COLORS[1])
        assert orange.sum() >= MIN_ROBOT_PIXELS and blue.sum() >= MIN_ROBOT_PIXELS / 2
        assert abs(np.nonzero(orange)[1].mean() - np.nonzero(blue)[1].mean()) > 50
        bar = page.locator(".mantine-Slider-root").last.bounding_box()
        page.mouse.click(bar["x"] + 0.8 * bar["width"], bar["y"] + bar["height"] / 2)
        b = br.settled(page, STILL)
        assert b is not None
        assert float(page.locator("input").first.input_value()) > 1.0  # the time shown
        assert br.robot_mask(b, RUN_COLORS[0]).sum() >= MIN_ROBOT_PIXELS
        assert br.changed_fraction(a, b) > CHANGED


# ---------------------------------------------------------------------------------- fuzz
_FILES = st.sampled_from(["missing", "corrupt", "valid"])
_VIEW_OPTS = st.lists(
    st.sampled_from(
        [
            ("--port", "-1"),
            ("--port", "70000"),
            ("--port", "abc"),
            ("--port", "1"),
            ("--fps", "0"),
            ("--fps", "nan"),
            ("--fps", "1e9"),
            ("--fps", "-3"),
            ("--fps", "x"),
            ("--host", "999.1.1.1"),
            ("--overlay",),
            ("--no-follow",),
            ("--paused",),
            ("--export", "x.png"),
            ("--export", "x.html"),
            ("--export", "nodir/x.html"),
        ]
    ),
    max_size=4,
)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(_FILES, _VIEW_OPTS)
def test_view_bad_input_contract(walk_file, tmp_path_factory, which, opts):
    """Whatever the options, a bad input is one line and exit 2, a good export exit 0; never
    a traceback. (A valid file without --export would serve: not generated here.)"""
    from click.testing import CliRunner

    from stridelab.cli import main

    d = tmp_path_factory.mktemp("fuzz")
    f = {"missing": d / "none.npz", "corrupt": d / "bad.npz", "valid": walk_file}[which]
    if which == "corrupt":
        f.write_bytes(b"PK\x03\x04 truncated")
    args = [
        x.replace("x.", f"{d}/x.") if x.endswith((".png", ".html")) else x
        for kv in opts
        for x in kv
    ]
    if which == "valid" and "--export" not in args:
        args += ["--port", "-1"]  # rejected by click before anything is served
    r = CliRunner().invoke(main, ["view", str(f), *args])
    assert "Traceback" not in r.stderr + r.stdout, r.stderr
    assert r.exit_code in (0, 2), (args, r.exit_code, r.stderr, r.exception)
    if r.exit_code == 2:
        assert len([ln for ln in r.stderr.splitlines() if ln.strip()]) == 1, r.stderr
