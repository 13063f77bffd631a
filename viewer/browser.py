"""A real headless Chromium for the viewer's and the report's tests (and the README's
screenshots, which are made by the same code): Playwright for Python driving the system's
Chromium (Debian's ``chromium`` package), and the pixel checks the tests make.

WebGL in a headless browser without a GPU is SwiftShader's software renderer, which Chromium
enables only with ``--enable-unsafe-swiftshader``; viser then shows a "software WebGL"
notice, which `dismiss_notices` closes before a screenshot."""

from __future__ import annotations

import contextlib
import os
import shutil
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .scene import RUN_COLORS

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
CHROMIUM_ARGS = ("--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox",
                 "--disable-gpu-sandbox", "--disable-dev-shm-usage")
VIEWPORT = {"width": 960, "height": 640}
#: a screenshot of a live WebGL page waits for a frame: SwiftShader on a machine whose cores
#: are shared by several jobs took over 30 s (Playwright's default) for one (measured under a
#: load of 8 on 2 cores), so the page's timeouts are raised to this
TIMEOUT_MS = 180_000


def chromium_path() -> str | None:
    """The system Chromium's executable (``STRIDELAB_CHROMIUM`` overrides), or None."""
    env = os.environ.get("STRIDELAB_CHROMIUM")
    if env:
        return env if Path(env).exists() else None
    for n in CHROMIUM_NAMES:
        p = shutil.which(n)
        if p:
            return p
    return None


def unavailable_reason() -> str | None:
    """Why the browser tests cannot run here, or None when they can."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "Playwright for Python is not installed (pip install playwright)"
    if chromium_path() is None:
        return ("no Chromium on PATH (apt-get install -y chromium, or set STRIDELAB_CHROMIUM "
                "to its executable)")
    return None


@contextlib.contextmanager
def browser_page() -> Iterator:
    """A fresh page of a headless Chromium, closed (with the browser) on exit."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=chromium_path(), headless=True,
                               args=list(CHROMIUM_ARGS))
        try:
            page = b.new_page(viewport=VIEWPORT)
            page.set_default_timeout(TIMEOUT_MS)
            page.console_messages_seen = []
            page.on("console", lambda m: page.console_messages_seen.append(m.text))
            yield page
        finally:
            b.close()


def wait_for_scene(page, timeout_s: float = 60.0, settle_s: float = 2.0) -> None:
    """Wait for viser's canvas, then for the robot's colour to appear in it."""
    page.wait_for_selector("canvas", timeout=timeout_s * 1000)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if robot_pixel_count(grab(page)) > 0:
            break
        time.sleep(0.5)
    time.sleep(settle_s)
    dismiss_notices(page)


def dismiss_notices(page) -> None:
    """Hide viser's notifications (the software-WebGL notice) so they cover nothing."""
    page.add_style_tag(content=".mantine-Notifications-root{display:none !important}")
    time.sleep(0.3)


def grab(page, path: str | Path | None = None) -> np.ndarray:
    """A screenshot as an (H, W, 3) uint8 array (and saved to ``path`` when given)."""
    import io

    from PIL import Image

    png = page.screenshot(path=str(path) if path else None, timeout=TIMEOUT_MS)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def robot_mask(img: np.ndarray, rgb: tuple[int, int, int] = RUN_COLORS[0]) -> np.ndarray:
    """Pixels of a run's colour as the renderer shades it: the hue of ``rgb`` (orange for the
    first run) lit between 45 % and 130 % of its value. The ground (near grey, 235/235/228),
    the grid lines (grey) and the page (white) have channel spreads under 20, far from the
    orange's 204 (232 − 28)."""
    x = img.astype(float)
    ref = np.asarray(rgb, float)
    bright = x.max(axis=2)
    scale = bright / ref.max()
    ok = (scale > 0.45) & (scale < 1.3)
    target = ref[None, None, :] * scale[..., None]
    close = np.abs(x - target).max(axis=2) < 45
    spread = x.max(axis=2) - x.min(axis=2)
    return ok & close & (spread > 0.5 * (ref.max() - ref.min()) * np.minimum(scale, 1.0))


def robot_pixel_count(img: np.ndarray, box: tuple[float, float, float, float] | None = None,
                      rgb: tuple[int, int, int] = RUN_COLORS[0]) -> int:
    """Robot-coloured pixels in ``box`` = (x0, y0, x1, y1) as fractions of the image."""
    m = robot_mask(img, rgb)
    if box is not None:
        h, w = m.shape
        x0, y0, x1, y1 = box
        m = m[int(y0 * h):int(y1 * h), int(x0 * w):int(x1 * w)]
    return int(m.sum())


def changed_fraction(a: np.ndarray, b: np.ndarray, threshold: int = 30) -> float:
    """Fraction of pixels whose colour moved by more than ``threshold`` in some channel."""
    d = np.abs(a.astype(int) - b.astype(int)).max(axis=2)
    return float((d > threshold).mean())


def settled(page, still: float = 0.005, timeout_s: float = 60.0,
            interval_s: float = 0.7) -> np.ndarray | None:
    """Wait until two screenshots ``interval_s`` apart differ in less than ``still`` of their
    pixels (software WebGL draws a queued frame or two after a pause or a slider move); the
    last screenshot, or None when the picture never settles within ``timeout_s``."""
    prev = grab(page)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        time.sleep(interval_s)
        cur = grab(page)
        if changed_fraction(prev, cur) < still:
            return cur
        prev = cur
    return None
