"""The ``stridelab`` command line.

Errors are one line on stderr; exit status 2 for bad input, 1 for a run that failed
(fell, diverged, engine error).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

import click
import numpy as np

from .core.errors import InvalidInput, StridelabError

os.environ.setdefault("OMP_NUM_THREADS", "1")


class _Group(click.Group):
    """Turns stridelab errors into one line on stderr with the documented exit status."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except InvalidInput as e:
            click.echo(f"stridelab: error: {e}", err=True)
            ctx.exit(2)
        except StridelabError as e:
            click.echo(f"stridelab: run failed: {e}", err=True)
            ctx.exit(1)


def _bad(msg: str) -> None:
    raise InvalidInput(msg)


def _load_robot(params: str | None):
    from .core.robot import RobotParams

    return RobotParams() if params is None else RobotParams.load_toml(params)


def _parse_options(items: tuple[str, ...]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for it in items:
        if "=" not in it:
            _bad(f"--option needs KEY=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="stridelab")
def main() -> None:
    """stridelab: one walking-control stack for a 14-joint 3D biped on several engines."""


@main.command()
def backends() -> None:
    """List the registered physics backends and their capabilities."""
    from .core.registry import host

    h = host()
    for name in h.names("backend"):
        cls = h.backend(name)
        click.echo(f"{name:12s} {', '.join(sorted(cls.capabilities))}")
    for plugin, err in sorted(h.failures.items()):
        click.echo(f"{plugin:12s} FAILED TO LOAD: {err}", err=True)


@main.command()
def controllers() -> None:
    """List the registered controllers."""
    from .core.registry import host

    h = host()
    for name in h.names("controller"):
        f = h.controller(name)
        doc = (f.__doc__ or "").strip().splitlines()
        click.echo(f"{name:16s} {doc[0] if doc else ''}")


@main.command()
@click.option("--params", type=str, default=None, help="robot-parameter TOML file")
@click.option("--out", type=click.Path(dir_okay=False), default=None, help="write here")
def urdf(params: str | None, out: str | None) -> None:
    """Print (or write) the URDF generated from the robot parameters."""
    text = _load_robot(params).urdf()
    if out:
        Path(out).write_text(text)
    else:
        click.echo(text, nl=False)


@main.command()
@click.option("--backend", default="pybullet", show_default=True, help="physics engine")
@click.option("--controller", default="stand", show_default=True, help="control law")
@click.option("--duration", type=float, default=2.0, show_default=True, help="seconds")
@click.option("--dt", type=float, default=1e-3, show_default=True, help="time step (s)")
@click.option("--ground", default="rigid", show_default=True, help="ground model")
@click.option("--params", type=str, default=None, help="robot-parameter TOML file")
@click.option("--option", "options", multiple=True, help="backend option KEY=VALUE")
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="save the trajectory (.npz)")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def simulate(backend, controller, duration, dt, ground, params, options, out, as_json) -> None:
    """Run a controller on a backend and print the summary."""
    from .core.plant import PlantSettings
    from .core.registry import make_controller, make_ground, make_plant
    from .core.simulation import simulate as run
    from .core.state import RobotState

    if not duration > 0:
        _bad(f"--duration must be positive, got {duration}")
    robot = _load_robot(params)
    settings = PlantSettings(dt=dt, ground=make_ground(ground))
    ctrl = make_controller(controller, robot)
    plant = make_plant(backend, robot, settings, **_parse_options(options))
    with plant:
        initial = RobotState.standing(robot)
        res = run(plant, ctrl, initial, "right", duration, progress=_progress(duration))
    if out:
        res.trajectory.save(out)
    summary = res.summary()
    summary.update({"backend": backend, "controller": controller, "ground": ground})
    if res.trajectory.zmp.size:
        last = res.trajectory
        mg = robot.total_mass * settings.gravity
        summary["final_normal_force"] = float(last.wrenches[-1, :, 2].sum())
        summary["weight"] = mg
    if as_json:
        click.echo(json.dumps(summary, default=float))
    else:
        _print_summary(summary)
    if res.reason in ("fell", "diverged", "error"):
        click.echo(f"stridelab: run failed: {res.reason}: {res.detail}", err=True)
        sys.exit(1)


def _progress(duration: float):
    """A progress bar on stderr for runs longer than a few seconds."""
    if duration < 3.0 or not sys.stderr.isatty():
        return None
    from rich.console import Console
    from rich.progress import Progress

    prog = Progress(transient=True, console=Console(stderr=True))
    task = prog.add_task("simulating", total=duration)
    prog.start()

    def update(t: float) -> None:
        prog.update(task, completed=t)
        if t >= duration - 1e-9:
            prog.stop()

    return update


def _print_summary(s: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title="stridelab simulate", show_header=False)
    for k in ("backend", "controller", "ground", "reason", "detail", "fell", "sim_time",
              "wall_time", "realtime_factor", "steps_completed", "final_normal_force",
              "weight"):
        if k in s:
            v = s[k]
            t.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    end = s["end_state"]
    t.add_row("torso position", np.array2string(np.array(end["base_pos"]), precision=4))
    Console().print(t)


def _attach_subcommands() -> None:
    from .analysis.gait_cli import gait

    main.add_command(gait)


_attach_subcommands()

if __name__ == "__main__":
    main()
