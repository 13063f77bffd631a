"""`stridelab view`: the 3D viewer of recorded runs, served on 127.0.0.1 or exported."""

from __future__ import annotations

import os
import sys

import click

from ..core.errors import InvalidInput


@click.command("view")
@click.argument("runs", nargs=-1, type=click.Path(dir_okay=False))
@click.option(
    "--port",
    type=click.IntRange(1, 65535),
    default=8080,
    show_default=True,
    help="port to serve on",
)
@click.option(
    "--host",
    default="127.0.0.1",
    show_default=True,
    help="address to bind (0.0.0.0 serves the whole network)",
)
@click.option("--no-browser", is_flag=True, help="do not open a browser, only print the URL")
@click.option(
    "--export",
    "export",
    type=click.Path(dir_okay=False),
    default=None,
    help="write one self-contained HTML file replaying the runs, and exit",
)
@click.option(
    "--overlay",
    is_flag=True,
    help="draw the runs in one place, the later ones ghosted (default: side by side)",
)
@click.option("--no-follow", is_flag=True, help="a fixed camera (default: it follows run 1)")
@click.option("--paused", is_flag=True, help="start paused at t = 0")
@click.option(
    "--fps",
    type=float,
    default=None,
    help="frames per second of the playback and of --export (default 25)",
)
def view(runs, port, host, no_browser, export, overlay, no_follow, paused, fps):
    """Replay recorded runs (RUN.npz from `stridelab walk --out`) in a 3D browser viewer:
    the robot (the URDF every engine loads), the ground, the support polygon, ZMP (red) and
    ZMP_d (black), ground forces as arrows, footprints at impacts and the feet midpoints'
    path. Two or more runs are drawn side by side, or overlaid with --overlay."""
    from .app import DEFAULT_FPS, export_html, serve

    if not runs:
        raise InvalidInput("view: give at least one run file (.npz from `stridelab walk --out`)")
    layout = "overlay" if overlay else "side"
    fps = DEFAULT_FPS if fps is None else fps
    if export is not None:
        info = export_html(runs, export, fps=fps, layout=layout, follow=not no_follow)
        click.echo(
            f"wrote {info['file']} ({info['frames']} frames, {info['duration']:.2f} s, "
            f"{info['bytes'] / 1e6:.1f} MB); open it with: "
            f"python -m webbrowser {info['file']}"
        )
        return

    def ready(url: str) -> None:
        click.echo(f"stridelab view: {url} (Ctrl-C stops)")

    try:
        serve(
            runs,
            host,
            port,
            open_browser=not no_browser,
            layout=layout,
            follow=not no_follow,
            paused=paused,
            on_ready=ready,
        )
    except KeyboardInterrupt:
        click.echo("stridelab view: stopped", err=True)
    # the server is stopped and nothing is left to write; viser's worker threads are joined
    # at interpreter exit, and one still busy with a browser's last message kept a stopped
    # viewer alive for over 20 s once (machine under load): end the process here
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
