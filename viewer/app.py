"""The live viewer (`serve`) and the static export (`export_html`)."""

from __future__ import annotations

import contextlib
import errno
import io
import os
import socket
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..core.errors import InvalidInput
from .scene import RUN_COLORS, RobotScene, RunData, load_run

#: frames per second of an exported recording and of the live playback loop: 25 fps is
#: smooth to the eye, and a 20-step walk (15 s) is 375 frames, a ~3 MB file
DEFAULT_FPS = 25.0


def _runs(paths: Sequence[str | Path]) -> list[RunData]:
    if not paths:
        raise InvalidInput("give at least one run file (.npz from `stridelab walk --out`)")
    return [RunData(load_run(p), name=Path(p).name) for p in paths]


@contextlib.contextmanager
def _quiet():
    """viser prints its banners with rich to stdout; keep them out of ours."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        yield buf


def _new_server(host: str, port: int):
    import viser

    with _quiet():
        return viser.ViserServer(host=host, port=port, verbose=False)


def _stop(server) -> None:
    with _quiet():
        server.stop()
        # the server thread prints "Server stopped" as it ends: let it, while muted
        t = getattr(getattr(server, "_websock_server", None), "_thread", None)
        if isinstance(t, threading.Thread):
            t.join(timeout=5.0)


def export_html(
    paths: Sequence[str | Path],
    out: str | Path,
    *,
    fps: float = DEFAULT_FPS,
    layout: str = "side",
    follow: bool = True,
) -> dict:
    """Write one self-contained HTML file replaying the runs (viser's client with the scene
    recording embedded: it opens from disk, with no server). Returns what was written."""
    if not (np.isfinite(fps) and 1.0 <= fps <= 120.0):
        raise InvalidInput(f"--fps must be in [1, 120], got {fps}")
    runs = _runs(paths)
    out = Path(out)
    if out.suffix.lower() not in (".html", ".htm"):
        raise InvalidInput(f"export file must end in .html: {out}")
    server = _new_server("127.0.0.1", 0)  # an ephemeral port, never served to anyone
    try:
        scene = RobotScene(server, runs, layout=layout, follow=follow, camera=False)
        ser = server.get_scene_serializer()
        scene.set_camera()  # the initial camera is a client message: record it
        n = int(np.floor(scene.duration * fps)) + 1
        for j in range(n):
            scene.show(j / fps)
            ser.insert_sleep(1.0 / fps)
        html = ser.as_html()
    finally:
        _stop(server)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(html)
        os.replace(tmp, out)
    except OSError as e:
        raise InvalidInput(f"cannot write {out}: {e.strerror or e}") from None
    finally:
        with contextlib.suppress(OSError):
            if tmp.exists():
                tmp.unlink()
    return {"file": str(out), "frames": n, "duration": scene.duration, "bytes": len(html)}


def check_port_free(host: str, port: int) -> None:
    """`InvalidInput` when ``port`` cannot be bound on ``host`` (viser itself would silently
    move to the next port, and the printed URL would not be the one asked for)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                raise InvalidInput(
                    f"port {port} on {host} is not free (in use); choose another with --port"
                ) from None
            raise InvalidInput(
                f"cannot serve on {host}:{port} ({e.strerror or e}); choose "
                "another --host or --port"
            ) from None


class LiveViewer:
    """A viser server replaying the runs, with play/pause, speed and a time slider."""

    def __init__(
        self,
        paths: Sequence[str | Path],
        host: str = "127.0.0.1",
        port: int = 8080,
        *,
        layout: str = "side",
        follow: bool = True,
        paused: bool = False,
        fps: float = DEFAULT_FPS,
    ) -> None:
        runs = _runs(paths)
        check_port_free(host, port)
        self.server = _new_server(host, port)
        if self.server.get_port() != port:  # lost a race for the port
            _stop(self.server)
            raise InvalidInput(f"port {port} on {host} is not free; choose another with --port")
        self.host, self.port, self.fps = host, port, fps
        self.scene = RobotScene(self.server, runs, layout=layout, follow=follow)
        gui = self.server.gui
        gui.configure_theme(control_width="medium")
        lines = [
            f"<span style='color:rgb{RUN_COLORS[k % len(RUN_COLORS)]}'>■</span> {r.name}: {r.label}"
            for k, r in enumerate(runs)
        ]
        gui.add_markdown("**Runs**  \n" + "  \n".join(lines))
        self.play = gui.add_checkbox("Play", initial_value=not paused)
        self.speed = gui.add_slider("Speed", min=0.1, max=4.0, step=0.1, initial_value=1.0)
        step = max(1e-3, round(1.0 / fps, 3))
        self.slider = gui.add_slider(
            "Time (s)", min=0.0, max=max(step, self.scene.duration), step=step, initial_value=0.0
        )
        gui.add_markdown(
            "ZMP: red · ZMP_d: black · support polygon: teal · arrows: ground "
            "force (1 m per kN) · outlines: footprints at impacts · line: feet "
            "midpoints"
        )
        self._t = 0.0
        self._lock = threading.Lock()
        self._stop_event = threading.Event()

        @self.slider.on_update
        def _(event) -> None:
            if event.client is None:  # our own playback loop moved it, and drew the frame
                return
            self.play.value = False  # the user moved it: stop there
            with self._lock:
                self._t = float(self.slider.value)
                self.scene.show(self._t)

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def run(self, on_ready: Callable[[str], None] | None = None) -> None:
        """Play until `stop` (or Ctrl-C in the caller)."""
        if on_ready is not None:
            on_ready(self.url)
        dt = 1.0 / self.fps
        while not self._stop_event.wait(dt):
            if not self.play.value:
                continue
            t = self._t + float(self.speed.value) * dt
            if t > self.scene.duration:
                t = 0.0
            with self._lock:
                self._t = t
                self.scene.show(t)
            self.slider.value = round(t, 3)

    def stop(self) -> None:
        self._stop_event.set()
        _stop(self.server)


def serve(
    paths: Sequence[str | Path],
    host: str = "127.0.0.1",
    port: int = 8080,
    *,
    open_browser: bool = True,
    layout: str = "side",
    follow: bool = True,
    paused: bool = False,
    on_ready: Callable[[str], None] | None = None,
) -> None:
    """Serve the viewer until interrupted."""
    viewer = LiveViewer(paths, host, port, layout=layout, follow=follow, paused=paused)
    try:
        if open_browser:
            import webbrowser

            threading.Timer(0.5, webbrowser.open, args=(viewer.url,)).start()
        viewer.run(on_ready)
    finally:
        viewer.stop()
        time.sleep(0)  # let the server thread finish its last print while muted
