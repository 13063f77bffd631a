"""``stridelab gait ...`` commands (design, show, plot)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import click

from ...core.errors import InvalidInput


@click.group()
def gait() -> None:
    """The reference gait: design it, show its figures, plot it."""


def _parse_params(items: tuple[str, ...]) -> dict:
    from .params import GaitParams

    known = {f for f in GaitParams().to_dict()}
    out: dict = {}
    for it in items:
        if "=" not in it:
            raise InvalidInput(
                f"--param needs KEY=VALUE, got {it!r}; keys: {', '.join(sorted(known))}"
            )
        k, v = it.split("=", 1)
        if k not in known:
            raise InvalidInput(f"unknown gait parameter {k!r}; valid: {', '.join(sorted(known))}")
        try:
            out[k] = int(v) if k == "samples" else float(v)
        except ValueError:
            raise InvalidInput(f"--param {k} needs a number, got {v!r}") from None
    return out


@gait.command()
@click.option("--step-length", type=float, default=None, help="m (default 0.45; 0.2..0.65)")
@click.option("--speed", type=float, default=None, help="m/s (default 0.6; 0.25..1.0)")
@click.option("--step-width", type=float, default=None, help="m (default 0.19; 0.12..0.3)")
@click.option("--param", "extra", multiple=True, help="any other design parameter KEY=VALUE")
@click.option(
    "--out",
    type=click.Path(dir_okay=False),
    default="reference_gait.json",
    show_default=True,
    help="write the gait here",
)
@click.option("--starts", type=int, default=4, show_default=True, help="starting points")
@click.option("--seed", type=int, default=0, show_default=True, help="seed of starts 1..N-1")
@click.option(
    "--jobs",
    type=int,
    default=None,
    help="processes (starts run in parallel; same result) [default: every core, at most "
    "one per start]",
)
@click.option("--json", "as_json", is_flag=True, help="print the metrics as one JSON object")
def design(step_length, speed, step_width, extra, out, starts, seed, jobs, as_json) -> None:
    """Design the reference gait from scratch (SLSQP, several starts) and write it.

    Progress goes to stderr. The shipped gait is the defaults with 4 starts and seed 0:
    `stridelab gait design --out controllers/data/reference_gait.json` from the
    repository root regenerates it (the starts on every core).
    """
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from .design import design as run
    from .params import GaitParams

    kw = _parse_params(extra)
    for k, v in (("step_length", step_length), ("speed", speed), ("step_width", step_width)):
        if v is not None:
            kw[k] = v
    params = GaitParams(**kw)
    if jobs is None:
        jobs = max(1, min(os.cpu_count() or 1, starts))
    maxiter = 400
    console = Console(stderr=True)
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        console=console,
        transient=False,
    ) as prog:
        tasks = (
            [prog.add_task(f"start {i}", total=maxiter, info="waiting") for i in range(starts)]
            if 1 <= starts <= 32
            else []
        )

        def cb(ev: str, i: int, it: int, cost: float, viol: float) -> None:
            if not tasks:
                return
            if ev == "iter":
                prog.update(
                    tasks[i],
                    completed=it,
                    info=f"it {it:3d}  cost {cost:9.2f}  violation {viol:.1e}",
                )
            elif ev == "done":
                prog.update(
                    tasks[i],
                    completed=maxiter,
                    info=f"done: {it} it, cost {cost:.2f}, violation {viol:.1e}",
                )
            elif ev == "refine":
                prog.console.print(f"re-solving start {i} with twice the samples")

        g = run(params, starts=starts, seed=seed, jobs=jobs, maxiter=maxiter, progress=cb)
    path = g.save(out)
    m = g.metrics
    if as_json:
        click.echo(json.dumps(_summary(g, path)))
    else:
        click.echo(
            f"wrote {path}: cost {m['cost']:.2f} N²m·s/m, ZMP margin "
            f"{m['zmp_margin'] * 100:.2f} cm, friction ratio {m['friction_ratio']:.3f}, "
            f"clearance {m['swing_clearance'] * 100:.2f} cm, "
            f"{g.design['wall_time']:.1f} s"
        )


def _load(file: str | None):
    from ...controllers.reference_gait import ReferenceGait

    return ReferenceGait.load(file)


def _summary(g, path=None) -> dict:
    from .check import evaluate

    m = evaluate(g)
    out = {"file": str(path) if path is not None else None}
    out.update(m)
    out["theta_increasing"] = bool(m["theta_monotonic"] and g.direction > 0)
    out["design"] = {
        k: g.design.get(k)
        for k in ("solver", "starts", "seed", "chosen_start", "start_costs", "wall_time")
    }
    return out


_SHOW = (
    ("step_length", "m"),
    ("step_width", "m"),
    ("duration", "s"),
    ("speed", "m/s"),
    ("cost", "N² m s / m"),
    ("zmp_margin", "m"),
    ("friction_ratio", ""),
    ("stance_friction_ratio", ""),
    ("impulse_friction_ratio", ""),
    ("swing_clearance", "m"),
    ("swing_min_height", "m"),
    ("swing_apex", "m"),
    ("feet_gap_min", "m"),
    ("periodicity_residual", ""),
    ("released", ""),
    ("release_speed_min", "m/s"),
    ("theta_i", "rad"),
    ("theta_f", "rad"),
    ("theta_direction", ""),
    ("theta_monotonic", ""),
    ("theta_increasing", ""),
    ("theta_rate_min", "rad/s"),
    ("phase_slope_max", "rad/rad"),
    ("impulse_normal", "N s"),
    ("impulse_cop_margin", "m"),
    ("impact_energy_ratio", ""),
    ("impact_energy_loss", "J"),
    ("torque_peak", "N m"),
    ("torque_peak_joint", ""),
    ("torque_rms", "N m"),
    ("joint_speed_peak", "rad/s"),
    ("joint_limit_margin", "rad"),
    ("torso_tilt_max", "rad"),
    ("torso_yaw_max", "rad"),
    ("knee_min", "rad"),
    ("normal_force_min", "N"),
    ("stance_yaw_moment_max", "N m"),
    ("feasible", ""),
)


@gait.command()
@click.option("--file", "file", type=str, default=None, help="gait file (default: shipped)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def show(file: str | None, as_json: bool) -> None:
    """Print the gait's figures (SI units), re-evaluated on a dense grid."""
    from ...controllers.reference_gait import default_path

    g = _load(file)
    s = _summary(g, file or default_path())
    if as_json:
        click.echo(json.dumps(s))
        return
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"reference gait {s['file']}")
    t.add_column("figure")
    t.add_column("value", justify="right")
    t.add_column("unit")
    for k, unit in _SHOW:
        v = s[k]
        t.add_row(k, f"{v:.6g}" if isinstance(v, float) else str(v), unit)
    bad = [k for k, ok in s["checks"].items() if not ok]
    Console().print(t)
    click.echo("all constraints met" if not bad else f"FAILED: {', '.join(bad)}")


@gait.command()
@click.argument("out_dir", type=click.Path(file_okay=False))
@click.option("--file", "file", type=str, default=None, help="gait file (default: shipped)")
def plot(out_dir: str, file: str | None) -> None:
    """Write PNGs: joint paths vs θ, ZMP in the sole, stick figure, torques, swing foot."""
    from .plot import plot_all

    for p in plot_all(_load(file), Path(out_dir)):
        click.echo(str(p))
    sys.stdout.flush()
