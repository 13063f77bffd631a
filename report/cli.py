"""`stridelab report`."""

from __future__ import annotations

import json
import sys

import click


@click.command("report")
@click.option(
    "--backends",
    default="pinocchio,pybullet,dart",
    show_default=True,
    help="engines, comma-separated",
)
@click.option(
    "--out",
    "out",
    type=click.Path(file_okay=False),
    default="report",
    show_default=True,
    help="directory of index.html, figures, runs and results",
)
@click.option(
    "--quick",
    is_flag=True,
    help="a reduced set (10-step walks, the ideal map at 3 M1, one steering task)",
)
@click.option(
    "--jobs",
    type=click.IntRange(1, 256),
    default=None,
    help="worker processes (default: every core)",
)
@click.option("--scheduler", default=None, help="an existing Dask scheduler, tcp://HOST:PORT")
@click.option("--json", "as_json", is_flag=True, help="print the summary as one JSON object")
def report(backends, out, quick, jobs, scheduler, as_json):
    """Run the paper's experiments (Fig. 5, the walks of §6.2 and §6.3 with both laws, the
    steering of §7) and write OUT/index.html: per claim the paper's figure, what it reports,
    each engine's figure and a verdict computed from it, the figures, and each run's viewer
    export. A rerun with no source file changed reuses every result."""
    from .build import run_report

    names = tuple(b.strip() for b in backends.split(",") if b.strip())

    def progress(done: int, total: int) -> None:
        if not as_json:
            print(f"\rreport: {done}/{total} experiments", end="", file=sys.stderr, flush=True)

    s = run_report(names, out, quick=quick, jobs=jobs, scheduler=scheduler, progress=progress)
    if not as_json:
        print(file=sys.stderr)
    if as_json:
        click.echo(json.dumps(s))
    else:
        click.echo(
            f"wrote {s['index']}: {s['experiments']} experiments ({s['reused']} reused, "
            f"{s['run']} run), {s['wall_time']:.0f} s"
        )
        for i, e in s["errors"].items():
            click.echo(f"  {i}: {e}", err=True)
