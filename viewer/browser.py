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
CHROMIUM_ARGS = (
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-sandbox",
    "--disable-gpu-sandbox",
    "--disable-dev-shm-usage",
)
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
        return (
            "no Chromium on PATH (apt-get install -y chromium, or set STRIDELAB_CHROMIUM "
            "to its executable)"
        )
    return None


@contextlib.contextmanager
def browser_page() -> Iterator:
    """A fresh page of a headless Chromium, closed (with the browser) on exit."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(
            executable_path=chromium_path(), headless=True, args=list(CHROMIUM_ARGS)
        )
        try:
            page = b.new_page(viewport=VIEWPORT)
            page.set_default_timeout(TIMEOUT_MS)
            page.console_messages_seen = []
            page.on("console", lambda m: page.console_messages_seen.append(m.text))
            yield page
        finally:
            b.close()


def wait_for_scene(page, timeout_s: float = 60.0, settle_s: float = 1.0) -> None:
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


def _hsv(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hue (degrees), saturation and value (0..1) of RGB values in 0..255."""
    x = x.astype(float) / 255.0
    mx, mn = x.max(axis=-1), x.min(axis=-1)
    d = np.where(mx > mn, mx - mn, 1.0)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    h = (
        np.where(
            mx == r, (g - b) / d % 6.0, np.where(mx == g, (b - r) / d + 2.0, (r - g) / d + 4.0)
        )
        * 60.0
    )
    s = np.where(mx > 0, (mx - mn) / np.where(mx > 0, mx, 1.0), 0.0)
    return h, s, mx


def robot_mask(img: np.ndarray, rgb: tuple[int, int, int] = RUN_COLORS[0]) -> np.ndarray:
    """Pixels of a run's colour as the renderer shades it: its hue within 12° (orange 26°,
    blue 217°; the ZMP's red is 0° and the support polygon's teal 174°), a saturation of at
    least 0.25 (a face turned to the light pales the orange to about 0.4) and a value of at
    least 0.3. The ground (235/235/228: saturation 0.03), the grid lines and the page are
    grey or white, and the labels black."""
    h, s, v = _hsv(img)
    h0, _, _ = _hsv(np.asarray(rgb, float))
    dh = np.abs((h - float(h0) + 180.0) % 360.0 - 180.0)
    return (dh < 12.0) & (s > 0.25) & (v > 0.3)


def robot_pixel_count(
    img: np.ndarray,
    box: tuple[float, float, float, float] | None = None,
    rgb: tuple[int, int, int] = RUN_COLORS[0],
) -> int:
    """Robot-coloured pixels in ``box`` = (x0, y0, x1, y1) as fractions of the image."""
    m = robot_mask(img, rgb)
    if box is not None:
        h, w = m.shape
        x0, y0, x1, y1 = box
        m = m[int(y0 * h) : int(y1 * h), int(x0 * w) : int(x1 * w)]
    return int(m.sum())


def changed_fraction(a: np.ndarray, b: np.ndarray, threshold: int = 30) -> float:
    """Fraction of pixels whose colour moved by more than ``threshold`` in some channel."""
    d = np.abs(a.astype(int) - b.astype(int)).max(axis=2)
    return float((d > threshold).mean())


def settled(
    page, still: float = 0.005, timeout_s: float = 60.0, interval_s: float = 0.5
) -> np.ndarray | None:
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
