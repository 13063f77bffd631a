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

from .core.errors import CapabilityMissing, InvalidInput, StridelabError

os.environ.setdefault("OMP_NUM_THREADS", "1")


class _Group(click.Group):
    """The one error boundary: every command ends with exit 0 (done), 1 (the run failed: its
    reason), 2 (bad input or a capability the engine lacks: one line naming the valid
    options) or 130 (interrupted: what was kept); no traceback reaches the user unless
    ``STRIDELAB_DEBUG=1``."""

    def invoke(self, ctx: click.Context) -> Any:
        from .analysis.sweep import SweepInterrupted

        debug = os.environ.get("STRIDELAB_DEBUG") == "1"
        try:
            return super().invoke(ctx)
        except (InvalidInput, CapabilityMissing) as e:  # bad input, or a capability asked of
            # an engine that lacks it: the user's choice, not a run that failed
            click.echo(f"stridelab: error: {e}", err=True)
            ctx.exit(2)
        except SweepInterrupted as e:
            click.echo(f"stridelab: {e}", err=True)
            ctx.exit(130)
        except KeyboardInterrupt:
            click.echo("stridelab: interrupted", err=True)
            ctx.exit(130)
        except StridelabError as e:
            click.echo(f"stridelab: run failed: {e}", err=True)
            ctx.exit(1)
        except click.UsageError as e:  # click's own (a bad type, a missing value): one line
            where = f"{e.ctx.command_path}: " if e.ctx is not None else ""
            click.echo(f"stridelab: error: {where}{e.format_message()}", err=True)
            ctx.exit(2)
        except (click.exceptions.Exit, click.ClickException, click.Abort, SystemExit):
            raise
        except Exception as e:  # noqa: BLE001 - a bug of ours or a plugin's: one line
            if debug:
                raise
            click.echo(
                f"stridelab: internal error: {type(e).__name__}: {e} (run with "
                f"STRIDELAB_DEBUG=1 for the traceback)",
                err=True,
            )
            ctx.exit(1)


def _bad(msg: str) -> None:
    raise InvalidInput(msg)


def _load_robot(params: str | None):
    from .core.robot import RobotParams

    return RobotParams() if params is None else RobotParams.load_toml(params)


def _parse_options(items: tuple[str, ...], flag: str = "--option") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for it in items:
        if "=" not in it:
            _bad(f"{flag} needs KEY=VALUE, got {it!r}")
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
@click.option(
    "--options",
    "show_options",
    is_flag=True,
    help="also list each backend's own options (--option KEY=VALUE)",
)
def backends(show_options) -> None:
    """List the registered physics backends and their capabilities."""
    from .core.registry import host

    h = host()
    for name in h.names("backend"):
        cls = h.backend(name)
        click.echo(f"{name:12s} {', '.join(sorted(cls.capabilities))}")
        if show_options:
            for spec in getattr(cls, "option_specs", ()) or ():
                click.echo(
                    f"{'':12s}   {spec.name}={spec.default!r}: {spec.help} ({spec.requirement()})"
                )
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
        declared = getattr(f, "default_params", None)
        if declared:
            click.echo(
                f"{'':16s} parameters (--param KEY=VALUE): "
                + ", ".join(f"{k}={v!r}" for k, v in declared.items())
            )
    for plugin, err in sorted(h.failures.items()):
        click.echo(f"{plugin:16s} FAILED TO LOAD: {err}", err=True)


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
@click.option(
    "--param",
    "param_items",
    multiple=True,
    help="controller parameter KEY=VALUE (JSON values), as the controller declares",
)
@click.option(
    "--out", type=click.Path(dir_okay=False), default=None, help="save the trajectory (.npz)"
)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def simulate(
    backend, controller, duration, dt, ground, params, options, param_items, out, as_json
) -> None:
    """Run a controller on a backend and print the summary."""
    from .core.plant import PlantSettings
    from .core.registry import make_controller, make_ground, make_plant
    from .core.simulation import simulate as run
    from .core.state import RobotState

    if not (duration > 0 and np.isfinite(duration) and duration <= 3600):
        _bad(f"--duration must be positive and at most 3600 s, got {duration}")
    robot = _load_robot(params)
    settings = PlantSettings(dt=dt, ground=make_ground(ground))
    ctrl = make_controller(controller, robot, **_parse_options(param_items, "--param"))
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


#: the walk options that describe the run (a `RunSpec`): not given together with --spec
_RUN_OPTIONS = (
    "backend",
    "controller",
    "steps",
    "duration",
    "ground",
    "stiffness",
    "damping",
    "m1",
    "eps",
    "eps_yaw",
    "sink",
    "perturb",
    "dt",
    "params",
    "model_params",
    "gait_file",
    "options",
    "param_items",
    "friction",
    "pushes",
)


@main.command()
@click.option(
    "--spec",
    "spec_file",
    type=str,
    default=None,
    help="run the RunSpec in this TOML/JSON file (instead of the options below)",
)
@click.option("--backend", default="pinocchio", show_default=True, help="physics engine")
@click.option(
    "--controller",
    default="wang2012",
    show_default=True,
    help="a walking controller: wang2012, wang2012-steer, computed-torque or a plugin's",
)
@click.option("--steps", type=int, default=20, show_default=True, help="steps to walk")
@click.option(
    "--duration",
    type=float,
    default=None,
    help="bound the run (s) [default: 1.6 gait steps per step, plus 0.5 s]",
)
@click.option("--ground", default="rigid", show_default=True, help="rigid or soft")
@click.option(
    "--stiffness",
    type=float,
    default=None,
    help="soft ground: spring per contact point, N/m [default: 3.4e5, `core.grounds`; "
    "the robot sinks 0.1 mm standing, 0.2 mm on one sole]",
)
@click.option(
    "--damping",
    type=float,
    default=None,
    help="soft ground: damper per contact point, N s/m [default: 949]",
)
@click.option(
    "--friction",
    type=float,
    default=None,
    help="Coulomb friction coefficient of the ground [default: 0.7]",
)
@click.option(
    "--m1",
    default=None,
    help="M1 entries, paper indexing: '1=2' or '6=5,7=-1' ('0' for none) [default: "
    "wang2012.WALKING_M1, found by simulating the paper's perturbation; on the "
    "ideal Poincaré map: spectral radius 0.89, transient gain 1.37]",
)
@click.option(
    "--eps",
    type=float,
    default=0.03,
    show_default=True,
    help="time scale ε of the output dynamics (eq. 16, 21), s",
)
@click.option(
    "--eps-yaw",
    type=float,
    default=0.2,
    show_default=True,
    help="time scale of the stance-ankle-yaw row (the sole resists it by friction "
    "only); 0 for the paper's single ε",
)
@click.option(
    "--sink",
    type=float,
    default=None,
    help="start the soles this deep in the ground (m) so that engines that detect "
    "contact only after overlap have it on the first tick [default: the "
    "backend's walk default]",
)
@click.option(
    "--perturb",
    default=None,
    help="initial error of paper coordinates: 'q2=0.01,dq2=0.01,dtheta=0.01' "
    "(keys q1-q7, q14, dq1-dq14, dtheta) or 'paper'",
)
@click.option(
    "--dt", type=float, default=None, help="time step (s) [default: the backend's walk default]"
)
@click.option("--params", type=str, default=None, help="robot-parameter TOML file (the plant)")
@click.option(
    "--model-params",
    type=str,
    default=None,
    help="robot-parameter TOML file of the controller's model [default: the plant's]",
)
@click.option("--gait", "gait_file", type=str, default=None, help="reference gait file")
@click.option(
    "--option",
    "options",
    multiple=True,
    help="backend option KEY=VALUE (merged over the backend's walk options)",
)
@click.option(
    "--param",
    "param_items",
    multiple=True,
    help="controller parameter KEY=VALUE (JSON values), as the controller declares "
    "them (`stridelab controllers` lists them)",
)
@click.option(
    "--push",
    "pushes",
    multiple=True,
    help="external wrench 'BODY:FX,FY,FZ[,TX,TY,TZ]@START+DURATION' (N, N m, s, "
    "world axes), e.g. 'torso:0,50,0@1.2+0.1'",
)
@click.option(
    "--save-spec",
    type=click.Path(dir_okay=False),
    default=None,
    help="write this run's RunSpec here (TOML or JSON by suffix)",
)
@click.option("--seed", type=int, default=None, help="unused by deterministic engines; recorded")
@click.option(
    "--out", type=click.Path(dir_okay=False), default=None, help="save the trajectory (.npz)"
)
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="write the paper's figures (PNG) here",
)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
@click.pass_context
def walk(
    ctx,
    spec_file,
    backend,
    controller,
    steps,
    duration,
    ground,
    stiffness,
    damping,
    friction,
    m1,
    eps,
    eps_yaw,
    sink,
    perturb,
    dt,
    params,
    model_params,
    gait_file,
    options,
    param_items,
    pushes,
    save_spec,
    seed,
    out,
    plot_dir,
    as_json,
) -> None:
    """Walk the robot with a walking controller and report the paper's figures."""
    from .analysis.runspec import RunSpec, run

    if spec_file:
        given = [
            k
            for k in _RUN_OPTIONS
            if ctx.get_parameter_source(k) is click.core.ParameterSource.COMMANDLINE
        ]
        if given:
            _bad(
                f"--spec describes the whole run; do not also give "
                f"{', '.join('--' + k.replace('_', '-') for k in given)}"
            )
        spec = RunSpec.load(spec_file)
    else:
        spec = _walk_spec(
            backend,
            controller,
            steps,
            duration,
            ground,
            stiffness,
            damping,
            friction,
            m1,
            eps,
            eps_yaw,
            sink,
            perturb,
            dt,
            params,
            model_params,
            gait_file,
            options,
            param_items,
            pushes,
        )
    if save_spec:
        _write_output("--save-spec", lambda: spec.save(save_spec))
    est = (spec.steps or 0) * 0.8 or (spec.duration or 0.0)
    from .core.simulation import RunInterrupted

    try:
        res = run(spec, progress=_progress(est))
    except RunInterrupted as e:  # Ctrl-C: keep the run so far, say where, exit 130
        sim = e.result
        kept = "nothing kept (no --out)"
        if out:
            _write_output("--out", lambda: sim.trajectory.save(out))
            if "--out" not in _WRITE_FAILED:
                kept = f"the trajectory so far ({len(sim.trajectory)} ticks) is in {out}"
        click.echo(
            f"stridelab: interrupted at t={sim.sim_time:.3f} s after "
            f"{sim.steps_completed} steps; {kept}",
            err=True,
        )
        sys.exit(130)
    metrics = dict(res.metrics)
    prm = dict(spec.params)
    m1v = prm.pop("m1", None)
    g = res.sim.trajectory.meta.get("settings", {}).get("ground", {})
    metrics.update(
        {
            "backend": spec.backend,
            "controller": spec.controller,
            "ground": spec.ground,
            "ground_params": (
                {"stiffness": g.get("stiffness"), "damping": g.get("damping")}
                if spec.ground == "soft"
                else None
            ),
            "m1": m1v,
            "seed": seed,
            "eps": prm.pop("eps", None),
            "eps_yaw": prm.pop("eps_yaw", None),
            "params": prm,
            "spec": spec.to_dict(),
        }
    )
    # results first: the summary, then the files, each failure to write one said in a line
    if as_json:
        click.echo(json.dumps(metrics, default=float))
    else:
        _print_walk(metrics)
    if out:
        _write_output("--out", lambda: res.sim.trajectory.save(out))
    if plot_dir:
        from .analysis.plots import plot_walk
        from .analysis.steering_plots import plot_feet

        def plots():
            ps = [str(p) for p in plot_walk(res.sim.trajectory, plot_dir, res.controller.robot)]
            ps.append(
                str(
                    plot_feet(
                        metrics,
                        Path(plot_dir) / "feet_at_impacts.png",
                        f"{spec.controller} on {spec.backend}: feet at impacts",
                    )
                )
            )
            if not as_json:
                for p in ps:
                    click.echo(f"plot: {p}")

        _write_output("--plot", plots)
    if res.sim.reason in ("fell", "diverged", "error"):
        click.echo(f"stridelab: run failed: {res.sim.reason}: {res.sim.detail}", err=True)
        sys.exit(1)
    if _WRITE_FAILED:
        sys.exit(2)


#: outputs that could not be written in this command (results first: reported, not fatal)
_WRITE_FAILED: list[str] = []


def _write_output(option: str, write) -> None:
    """Write one optional output; a failure is one line on stderr and the others go on."""
    try:
        write()
    except OSError as e:
        _WRITE_FAILED.append(option)
        where = f" ({e.filename})" if e.filename else ""
        click.echo(
            f"stridelab: error: {option}: could not write: {e.strerror or e}{where}", err=True
        )


def _walk_spec(
    backend,
    controller,
    steps,
    duration,
    ground,
    stiffness,
    damping,
    friction,
    m1,
    eps,
    eps_yaw,
    sink,
    perturb,
    dt,
    params,
    model_params,
    gait_file,
    options,
    param_items,
    pushes,
):
    """The `RunSpec` of `stridelab walk`'s options."""
    from .analysis.runspec import RunSpec
    from .analysis.walking import parse_perturbation
    from .core.registry import host

    declared = getattr(host().controller(controller), "default_params", None) or {}
    takes_m1 = "m1" in declared
    m1v = _parse_m1(m1)
    if m1v is not None and not takes_m1:
        _bad(
            f"--m1 applies to controllers with an M1 (wang2012, wang2012-steer), not {controller!r}"
        )
    params_ = _parse_options(param_items, "--param")
    if takes_m1 and "m1" not in params_:
        params_["m1"] = "default" if m1 is None else (None if m1v is None else m1v.tolist())
    # the law's time scales, for the controllers that declare them
    for k, v in (("eps", eps), ("eps_yaw", eps_yaw)):
        if k in declared and k not in params_:
            params_[k] = v
    soft_params = {
        k: v for k, v in (("stiffness", stiffness), ("damping", damping)) if v is not None
    }
    if soft_params and ground != "soft":
        _bad(f"--stiffness and --damping apply to --ground soft only, not {ground!r}")
    robot = None if params is None else _load_robot(params).to_dict()
    model = None if model_params is None else _load_robot(model_params).to_dict()
    try:
        return RunSpec(
            backend=backend,
            controller=controller,
            params=params_,
            steps=steps,
            duration=duration,
            perturb=parse_perturbation(perturb),
            gait=gait_file,
            ground=ground,
            ground_params=soft_params,
            friction=friction,
            dt=dt,
            sink=sink,
            options=_parse_options(options),
            robot=robot,
            model=model,
            pushes=tuple(_parse_push(p) for p in pushes),
        )
    except StridelabError as e:
        raise InvalidInput(str(e)) from None


def _parse_push(text: str) -> dict:
    """'BODY:FX,FY,FZ[,TX,TY,TZ]@START+DURATION' -> a push record."""
    form = "--push needs BODY:FX,FY,FZ[,TX,TY,TZ]@START+DURATION, e.g. 'torso:0,50,0@1.2+0.1'"
    try:
        body, rest = text.split(":", 1)
        vec, when = rest.split("@", 1)
        start, dur = when.split("+", 1)
        v = [float(x) for x in vec.split(",")]
        if len(v) not in (3, 6):
            raise ValueError
        return {
            "body": body.strip(),
            "force": v[:3],
            "torque": (v[3:] or [0.0, 0.0, 0.0]),
            "start": float(start),
            "duration": float(dur),
        }
    except ValueError:
        _bad(f"{form}; got {text!r}")


def _parse_m1(text: str | None, option: str = "--m1"):
    """'ROW=VALUE,...' -> the 10 entries; None for no text or '0' (M1 = 0)."""
    if not text or text.strip() == "0":
        return None
    from .controllers.wang2012 import parse_m1

    entries = {}
    for item in text.split(","):
        if "=" not in item:
            _bad(f"{option} needs ROW=VALUE items (rows 1..10), got {item!r}")
        k, v = item.split("=", 1)
        try:
            entries[int(k)] = float(v)
        except ValueError:
            _bad(f"{option} item {item!r}: ROW must be an integer 1..10 and VALUE a number")
    try:
        return parse_m1(entries)
    except StridelabError as e:
        raise InvalidInput(str(e)) from None


def _print_walk(m: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title="stridelab walk", show_header=False)
    for k in (
        "backend",
        "controller",
        "ground",
        "ground_params",
        "dt",
        "sink",
        "m1",
        "steps_completed",
        "fell",
        "reason",
        "detail",
        "max_zmp_error",
        "max_zmp_error_settled",
        "max_stance_corner_height",
        "mean_speed",
        "gait_speed",
        "lateral_offset",
        "realtime_factor",
    ):
        if k in m and m[k] is not None:
            v = m[k]
            t.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    sat = m.get("saturation") or {}
    if sat.get("max_torque_over_limit") is not None:
        per = ", ".join(f"{k} {v}" for k, v in sat["per_joint"].items()) or "none"
        t.add_row(
            "torque saturation",
            f"{sat['ticks']} ticks (per joint: {per}); max "
            f"|commanded|/limit {sat['max_torque_over_limit']:.3g}",
        )
    q2 = m.get("q2_error_at_sections") or []
    if q2:
        t.add_row("q2 error at sections (rad)", " ".join(f"{e:+.2e}" for e in q2))
    for p in m.get("plots", []):
        t.add_row("plot", p)
    Console().print(t)


@main.command()
@click.option(
    "--backends",
    "backends_",
    default=None,
    help="comma-separated backends (default: all registered)",
)
@click.option("--checks", default=None, help="comma-separated checks (default: all)")
@click.option(
    "--examples", type=int, default=None, help="examples per check (default: each check's own)"
)
@click.option("--seed", type=int, default=0, show_default=True, help="hypothesis seed")
@click.option(
    "--option",
    "options",
    multiple=True,
    help="engine option KEY=VALUE for every chosen backend, or BACKEND:KEY=VALUE for one",
)
@click.option(
    "--walk-options",
    is_flag=True,
    help="start from each backend's walk-default options (what `walk` runs with)",
)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def validate(backends_, checks, examples, seed, options, walk_options, as_json) -> None:
    """Run the cross-engine checks and print where the engines agree and by how much."""
    from .core.registry import available_backends
    from .testing.properties import PROPERTIES, run_property

    avail = available_backends()
    chosen = [b.strip() for b in backends_.split(",")] if backends_ else avail
    from .core.registry import host as _h

    for b in chosen:
        if b not in avail:
            _h().backend(b)  # a plugin that failed to load is named as such, else unknown
    names = [c.strip() for c in checks.split(",")] if checks else list(PROPERTIES)
    for c in names:
        if c not in PROPERTIES:
            _bad(f"unknown check {c!r}; valid: {', '.join(PROPERTIES)}")
    if examples is not None and examples < 1:
        _bad(f"--examples must be >= 1, got {examples}")
    from .core.registry import host

    per: dict[str, dict[str, Any]] = {
        b: dict((getattr(host().backend(b), "walk_defaults", {}) or {}).get("options", {}))
        if walk_options
        else {}
        for b in chosen
    }
    for it in options:
        head, _, rest = it.partition("=")
        target, sep, key = head.rpartition(":")
        if sep and target not in chosen:
            _bad(f"--option {it!r}: backend {target!r} is not among {', '.join(chosen)}")
        for b, v in _parse_options((f"{key}={rest}",) if "=" in it else (it,)).items():
            for name in [target] if sep else chosen:
                per[name][b] = v
    for b in chosen:  # unknown options are bad input now, not an error per example
        bad = set(per[b]) - set(host().backend(b).default_options)
        if bad:
            _bad(
                f"unknown option(s) {', '.join(sorted(bad))} for backend {b!r}; valid: "
                f"{', '.join(sorted(host().backend(b).default_options)) or '(none)'}"
            )
    reports = []
    for c in names:
        for b in chosen:
            reports.append(run_property(PROPERTIES[c], b, examples, seed, options=per[b]))
            if not as_json:
                r = reports[-1]
                click.echo(f"{c:16s} {b:10s} {r.verdict}", err=True)
    failed = [r for r in reports if r.verdict == "FAIL"]
    if as_json:
        click.echo(
            json.dumps(
                {
                    "seed": seed,
                    "passed": not failed,
                    "options": per,
                    "checks": [r.as_dict() for r in reports],
                },
                default=float,
            )
        )
    else:
        from rich.console import Console
        from rich.table import Table

        t = Table(title=f"stridelab validate (seed {seed})")
        for col in (
            "check",
            "backend",
            "worst",
            "tolerance",
            "verdict",
            "examples",
            "worst example",
        ):
            t.add_column(col)
        for r in reports:
            t.add_row(
                r.check,
                r.backend,
                "" if r.skipped else f"{r.worst:.3g}",
                "" if r.skipped else f"{r.tolerance:.3g}",
                r.verdict,
                str(r.examples),
                (r.skipped or r.worst_example)[:70],
            )
        Console(width=160).print(t)
    if failed:
        sys.exit(1)


@main.command()
@click.option(
    "--m1",
    default=None,
    help="M1 entries, paper indexing: '1=2' or '6=5,7=-1' [default: '0', M1 = 0]",
)
@click.option(
    "--scan",
    default=None,
    help="scan one entry, others as --m1: 'ROW=START:STOP:N' e.g. '6=-2:10:13'",
)
@click.option("--gait", "gait_file", type=str, default=None, help="reference gait file")
@click.option(
    "--out",
    type=click.Path(dir_okay=False),
    default=None,
    help="append results here as JSON lines (a scan resumes from it)",
)
@click.option(
    "--yaw",
    is_flag=True,
    help="the extended map of §7 with the heading: A_e, F, the DLQR gain K and the "
    "closed-loop eigenvalues (default M1 unless --m1)",
)
@click.option(
    "--r", "r", type=float, default=5.0, show_default=True, help="--yaw: DLQR weight of δβ'δβ"
)
@click.option(
    "--jobs",
    type=int,
    default=None,
    help="local worker processes [default: every core for a scan, 1 for one M1]",
)
@click.option(
    "--scheduler", default=None, help="address of an existing Dask scheduler to run the points on"
)
@click.option("--json", "as_json", is_flag=True, help="print JSON")
def poincare(m1, scan, gait_file, out, yaw, r, jobs, scheduler, as_json) -> None:
    """Restricted Poincaré map of the HZD on the ideal model: A_z, eigenvalues, stability."""
    from .controllers.reference_gait import ReferenceGait

    gait = ReferenceGait.load(gait_file) if gait_file else ReferenceGait.load()
    if yaw:
        if scan:
            _bad("--yaw and --scan do not go together")
        _poincare_yaw(gait, "default" if m1 is None else _parse_m1(m1), r, as_json)
        return
    base = _parse_m1(m1)
    base = np.zeros(10) if base is None else base
    runs: list[np.ndarray] = []
    if scan:
        try:
            row, rng = scan.split("=", 1)
            a, b, n = rng.split(":")
            row_i, values = int(row), np.linspace(float(a), float(b), int(n))
        except ValueError:
            _bad(f"--scan needs ROW=START:STOP:N (ROW in 1..10), got {scan!r}")
        if not 1 <= row_i <= 10:
            _bad(f"--scan row must be in 1..10, got {row_i}")
        for v in values:
            m = base.copy()
            m[row_i - 1] = v
            runs.append(m)
    else:
        runs.append(base)
    if jobs is not None and jobs < 1:
        _bad(f"--jobs must be >= 1, got {jobs}")
    from .analysis.poincare import linearize_point
    from .analysis.sweep import progress_bar, run_sweep

    digest = _file_digest(gait_file)
    bar, stop = progress_bar("poincare", len(runs)) if not as_json else (None, lambda: None)
    try:
        recs = run_sweep(
            linearize_point,
            [{"m1": m.tolist(), "gait": gait_file} for m in runs],
            out=out,
            key={"study": "poincare-ideal", "gait_sha256": digest, "version": 1},
            jobs=jobs if jobs is not None else (1 if len(runs) == 1 else None),
            scheduler=scheduler,
            progress=bar,
            label="poincare",
        )
    finally:
        stop()
    results = []
    for r in recs:
        m = np.asarray(r["point"]["m1"])
        rec = r.get("result") or {"m1": m.tolist(), "error": r["error"]}
        results.append(rec)
        if not as_json:
            nz = {i + 1: float(v) for i, v in enumerate(m) if v != 0}
            msg = (
                f"rho={rec['spectral_radius']:.4f} {'stable' if rec['stable'] else 'unstable'}"
                f", transient gain max_k |A^k| = {rec['transient_gain']:.3g}"
                if "error" not in rec
                else f"failed: {rec['error']}"
            )
            click.echo(f"M1 {nz or '{}'}: {msg}")
    if as_json:
        click.echo(json.dumps(results[0] if len(results) == 1 and not scan else results))
    if not scan and "error" in results[0]:
        sys.exit(1)


def _file_digest(path: str | None) -> str:
    """SHA-256 of a gait file (the shipped one for None): what a stored result was made for."""
    import hashlib

    from .controllers.reference_gait import default_path
    from .core.files import read_small_bytes

    p = Path(path) if path else default_path()
    try:
        return hashlib.sha256(read_small_bytes(p, "gait file")).hexdigest()
    except OSError as e:
        raise InvalidInput(f"cannot read gait file {str(p)!r}: {e.strerror}") from None


def _poincare_yaw(gait, m1, r: float, as_json: bool) -> None:
    from .analysis.steering import PAPER_CLOSED_LOOP, default_design

    if not (np.isfinite(r) and r > 0):
        _bad(f"--r must be a positive number, got {r}")
    d = default_design(gait, m1=m1)
    K = d.gain(r)
    ev = d.closed_loop_eigenvalues(r)
    pf = d.paper_form(r)

    def cplx(v):
        return [[complex(e).real, complex(e).imag] for e in v]

    rec = {
        "x_star": d.x_star.tolist(),
        "A_e": d.A_e.tolist(),
        "F": d.F.tolist(),
        "A_m": d.A_m.tolist(),
        "K": K.tolist(),
        "r": r,
        "open_loop_eigenvalues": cplx(np.linalg.eigvals(d.A_e)),
        "closed_loop_eigenvalues": cplx(ev),
        "paper_form_eigenvalues": cplx(pf["eigenvalues"]),
        "paper_form_mirrored_loop_eigenvalues": cplx(pf["mirrored_loop_eigenvalues"]),
        "paper_closed_loop_eigenvalues": list(PAPER_CLOSED_LOOP),
    }
    if as_json:
        click.echo(json.dumps(rec))
        return
    with np.printoptions(precision=4, suppress=True, linewidth=130):
        click.echo(f"x_e* = [q2, dq2, dtheta, q0] = {d.x_star}")
        click.echo(f"A_e (world heading, one right-stance step; eq. 42):\n{d.A_e}")
        click.echo(f"F = dP/dbeta:\n{d.F}")
        click.echo(f"K (DLQR, r = {r:g}, on the mirrored per-step map D A_e, D F):\n{K}")
        click.echo(
            "open-loop |eig(A_e)|: " + " ".join(f"{abs(e):.4f}" for e in np.linalg.eigvals(d.A_e))
        )
        click.echo("closed-loop eig(A_m - F_m K): " + " ".join(f"{complex(e):.4f}" for e in ev))
        click.echo(
            "paper's form, eig(A_e - F K_p): "
            + " ".join(f"{complex(e):.4f}" for e in pf["eigenvalues"])
        )
        click.echo(
            "the paper's eq. (48), for its robot and gait: "
            + " ".join(f"{e:g}" for e in PAPER_CLOSED_LOOP)
        )


@main.command("m1-search")
@click.option(
    "--start",
    default="default",
    help="the first mean: 'default' (WALKING_M1), '0', or entries '1=2,7=-1'",
)
@click.option(
    "--backend", default="pinocchio", show_default=True, help="engine the candidates walk on"
)
@click.option("--steps", type=int, default=6, show_default=True, help="steps per candidate")
@click.option(
    "--perturb",
    default="q2=0.015,dq2=0.015,dtheta=0.015",
    show_default=True,
    help="initial error of every candidate (as walk --perturb; 1.5x 'paper')",
)
@click.option("--generations", type=int, default=25, show_default=True)
@click.option("--popsize", type=int, default=10, show_default=True)
@click.option(
    "--sigma", type=float, default=0.3, show_default=True, help="CMA-ES initial step in every entry"
)
@click.option("--seed", type=int, default=2, show_default=True)
@click.option(
    "--rho-target",
    type=float,
    default=0.85,
    show_default=True,
    help="ideal-map spectral radius above which the score is penalised",
)
@click.option(
    "--jobs",
    type=int,
    default=None,
    help="local worker processes (1: in this process) [default: every core]",
)
@click.option(
    "--scheduler",
    default=None,
    help="address of an existing Dask scheduler to score the candidates on",
)
@click.option("--gait", "gait_file", type=str, default=None, help="reference gait file")
@click.option(
    "--out",
    type=click.Path(dir_okay=False),
    default=None,
    help="append every evaluation here (JSON lines); a rerun resumes from it",
)
@click.option("--json", "as_json", is_flag=True, help="print the best record as JSON")
def m1_search(
    start,
    backend,
    steps,
    perturb,
    generations,
    popsize,
    sigma,
    seed,
    rho_target,
    jobs,
    scheduler,
    gait_file,
    out,
    as_json,
) -> None:
    """Choose M1 by simulation: CMA-ES over the 10 entries, each candidate walked from the
    perturbation and scored with the ideal Poincaré map (analysis/m1_search.py)."""
    from .analysis.m1_search import SearchSettings, search
    from .analysis.walking import parse_perturbation
    from .controllers.wang2012 import parse_m1

    if start == "default":
        x0 = parse_m1("default")
    else:
        x0 = _parse_m1(start, "--start")
        x0 = np.zeros(10) if x0 is None else x0
    if jobs is not None and jobs < 1:
        _bad(f"--jobs must be >= 1, got {jobs}")
    settings = SearchSettings(
        backend=backend,
        steps=steps,
        perturb=parse_perturbation(perturb),
        rho_target=rho_target,
        sigma=sigma,
        popsize=popsize,
        generations=generations,
        seed=seed,
    )

    def _f(v) -> str:
        return "-" if v is None else f"{v:.3g}"

    def prog(gen: int, best: dict) -> None:
        if not as_json:
            click.echo(
                f"generation {gen + 1}/{generations}: best cost {best['cost']:.3f}, "
                f"rho {_f(best.get('rho'))}, steps {best.get('steps')}",
                err=True,
            )

    best = search(x0, settings, out, jobs, gait_file, prog, scheduler=scheduler)
    if as_json:
        click.echo(json.dumps(best))
    else:
        m = ", ".join(f"{i + 1}: {v:.4f}" for i, v in enumerate(best["m1"]))
        click.echo(
            f"best M1 {{{m}}}\ncost {best['cost']:.3f}, rho {_f(best.get('rho'))}, "
            f"transient gain {_f(best.get('gain'))}, steps {best.get('steps')} "
            f"(generation {best['generation'] + 1} of this output; 'generation' "
            f"{best['generation']} in --out, counted from 0)"
        )


@main.command()
@click.option(
    "--task", default="direction", show_default=True, help="direction, door, goal or path"
)
@click.option(
    "--heading",
    type=float,
    default=0.0,
    show_default=True,
    help="direction: the wanted walking direction (degrees from +x)",
)
@click.option("--x", "gx", type=float, default=6.0, show_default=True, help="goal: x (m)")
@click.option(
    "--y",
    "gy",
    type=float,
    default=None,
    help="door: y_d of the door (m) [default -0.5]; goal: y (m) [default 1]",
)
@click.option(
    "--k1",
    type=float,
    default=0.8,
    show_default=True,
    help="door: gain of C_k = k1 (y_d - y_k), rad/m",
)
@click.option("--waypoints", default=None, help="path: 'x,y;x,y;...' (m)")
@click.option(
    "--radius",
    type=float,
    default=0.2,
    show_default=True,
    help="goal/path: a goal is reached once passed or this close (m)",
)
@click.option("--backend", default="pinocchio", show_default=True, help="physics engine")
@click.option("--steps", type=int, default=40, show_default=True, help="steps to walk at most")
@click.option(
    "--r", "r", type=float, default=5.0, show_default=True, help="DLQR weight of δβ'δβ (eq. 47)"
)
@click.option(
    "--qsat",
    type=float,
    default=9.0,
    show_default=True,
    help="saturation of the heading error, degrees (eq. 51)",
)
@click.option(
    "--perturb", default=None, help="initial error: 'q2=0.01,dq2=0.01,dtheta=0.01' or 'paper'"
)
@click.option(
    "--dt", type=float, default=None, help="time step (s) [default: the backend's walk default]"
)
@click.option("--option", "options", multiple=True, help="backend option KEY=VALUE")
@click.option(
    "--out", type=click.Path(dir_okay=False), default=None, help="save the trajectory (.npz)"
)
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="write the feet at impacts and the headings (PNG) here",
)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def steer(
    task,
    heading,
    gx,
    gy,
    k1,
    waypoints,
    radius,
    backend,
    steps,
    r,
    qsat,
    perturb,
    dt,
    options,
    out,
    plot_dir,
    as_json,
) -> None:
    """Steer with the event-based DLQR law of §7 (wang2012-steer): walk in a direction,
    pass a door, reach a goal or follow waypoints."""
    from .analysis.steering import default_design
    from .analysis.steering import steer as run_steer
    from .analysis.walking import parse_perturbation
    from .controllers import steering as st

    if task not in st.TASKS:
        _bad(f"unknown task {task!r}; valid: {', '.join(st.TASKS)}")
    if not (np.isfinite(r) and r > 0):
        _bad(f"--r must be a positive number, got {r}")
    if not (np.isfinite(qsat) and qsat > 0):
        _bad(f"--qsat must be a positive number of degrees, got {qsat}")
    if steps < 1:
        _bad(f"--steps must be >= 1, got {steps}")
    if dt is not None and not dt > 0:
        _bad(f"--dt must be positive, got {dt}")
    try:
        if task == "direction":
            t = st.DirectionTask(heading)
        elif task == "door":
            t = st.DoorTask(-0.5 if gy is None else gy, k1)
        elif task == "goal":
            t = st.GoalTask(gx, 1.0 if gy is None else gy, radius)
        else:
            if not waypoints:
                _bad("--task path needs --waypoints 'x,y;x,y;...'")
            try:
                pts = [[float(v) for v in p.split(",")] for p in waypoints.split(";") if p.strip()]
            except ValueError:
                pts = []
            if not pts or any(len(p) != 2 for p in pts):
                _bad(f"--waypoints needs 'x,y;x,y;...' (metres), got {waypoints!r}")
            t = st.PathTask(pts, radius)
    except StridelabError as e:
        raise InvalidInput(str(e)) from None
    design = default_design(progress=None)
    res = run_steer(
        t,
        backend,
        steps,
        r,
        qsat,
        perturb=parse_perturbation(perturb),
        design_=design,
        dt=dt,
        options=_parse_options(options),
        progress=_progress(steps * 0.8),
    )
    m = dict(res.metrics)
    m["backend"] = backend
    m["closed_loop_eigenvalues"] = [[v.real, v.imag] for v in m["closed_loop_eigenvalues"]]
    if out:
        res.walk.sim.trajectory.save(out)
    if plot_dir:
        from .analysis.steering_plots import plot_steer

        m["plots"] = [
            str(p)
            for p in plot_steer(res, plot_dir, res.walk.controller.robot, f"{task} on {backend}")
        ]
    if as_json:
        click.echo(json.dumps(m, default=float))
    else:
        _print_steer(m)
    if m["reason"] in ("fell", "diverged", "error"):
        click.echo(f"stridelab: run failed: {m['reason']}: {m['detail']}", err=True)
        sys.exit(1)


def _print_steer(m: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title="stridelab steer", show_header=False)
    for k in (
        "backend",
        "task",
        "steps_completed",
        "reason",
        "detail",
        "final_heading_deg",
        "final_command_deg",
        "final_heading_error_deg",
        "lateral_error",
        "goal_distance",
        "max_cross_track_error",
        "max_abs_beta",
    ):
        if m.get(k) is not None:
            v = m[k]
            t.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    t.add_row("heading at sections (deg)", " ".join(f"{h:.1f}" for h in m["heading_deg"]))
    t.add_row(
        "closed-loop eigenvalues",
        " ".join(f"{complex(a, b):.4f}" for a, b in m["closed_loop_eigenvalues"]),
    )
    for p in m.get("plots", []):
        t.add_row("plot", p)
    Console().print(t)


@main.command()
@click.option(
    "--backends",
    "backends_",
    default="pinocchio,pybullet,dart",
    show_default=True,
    help="comma-separated engines",
)
@click.option("--samples", type=int, default=20, show_default=True, help="samples per engine")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--steps", type=int, default=20, show_default=True, help="steps each must walk")
@click.option(
    "--scale",
    type=float,
    default=2.0,
    show_default=True,
    help="initial (q2, dq2, dtheta) errors uniform in ±scale x the paper's 0.01",
)
@click.option("--friction", default=None, help="draw the ground friction in LO:HI")
@click.option(
    "--mass-error",
    type=float,
    default=0.0,
    show_default=True,
    help="plant masses and inertias x (1 ± this), the controller's model nominal",
)
@click.option("--jobs", type=int, default=None, help="local workers [default: every core]")
@click.option("--scheduler", default=None, help="address of an existing Dask scheduler")
@click.option(
    "--out",
    type=click.Path(dir_okay=False),
    default=None,
    help="results file (JSON lines, one per run, written as each ends; resumes)",
)
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="write the fractions with their intervals (PNG) here",
)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def robustness(
    backends_,
    samples,
    seed,
    steps,
    scale,
    friction,
    mass_error,
    jobs,
    scheduler,
    out,
    plot_dir,
    as_json,
) -> None:
    """Monte Carlo robustness: the fraction of seeded perturbed starts (and grounds, and
    mass errors) that walk all the steps, per engine, with a 95 % interval."""
    from .analysis import robustness as rb
    from .analysis.sweep import progress_bar, run_sweep
    from .core.registry import available_backends

    chosen = tuple(b.strip() for b in backends_.split(",") if b.strip())
    for b in chosen:
        if b not in available_backends():
            _bad(f"unknown backend {b!r}; valid: {', '.join(available_backends())}")
    fr = None
    if friction:
        try:
            lo, hi = (float(v) for v in friction.split(":"))
            fr = (lo, hi)
        except ValueError:
            _bad(f"--friction needs LO:HI, got {friction!r}")
    s = rb.RobustnessSettings(chosen, samples, seed, steps, scale, fr, mass_error)
    pts = rb.samples(s)
    bar, stop = progress_bar("robustness", len(pts)) if not as_json else (None, lambda: None)
    try:
        recs = run_sweep(
            rb.run_point,
            pts,
            out=out,
            key={"study": "robustness", "gait_sha256": _file_digest(None), "version": 1},
            jobs=jobs,
            scheduler=scheduler,
            progress=bar,
            label="robustness",
        )
    finally:
        stop()
    summary = rb.summarise(s, recs)
    if as_json:
        click.echo(json.dumps(summary))
    else:
        for b, e in summary["engines"].items():
            click.echo(
                f"{b:10s} {e['walked']:3d}/{e['samples']:<3d} walk {steps} steps: "
                f"{100 * e['fraction']:.0f} % (95 % CI {100 * e['ci95'][0]:.0f}-"
                f"{100 * e['ci95'][1]:.0f} %)"
            )
    if plot_dir:
        Path(plot_dir).mkdir(parents=True, exist_ok=True)
        _write_output("--plot", lambda: rb.plot(summary, Path(plot_dir) / "robustness.png"))
    if _WRITE_FAILED:
        sys.exit(2)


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
    for k in (
        "backend",
        "controller",
        "ground",
        "reason",
        "detail",
        "fell",
        "sim_time",
        "wall_time",
        "realtime_factor",
        "steps_completed",
        "final_normal_force",
        "weight",
    ):
        if k in s:
            v = s[k]
            t.add_row(k, f"{v:.4g}" if isinstance(v, float) else str(v))
    end = s["end_state"]
    t.add_row("torso position", np.array2string(np.array(end["base_pos"]), precision=4))
    Console().print(t)


def _attach_subcommands() -> None:
    from .analysis.engine_poincare_cli import commands as engine_poincare_commands
    from .analysis.gait.cli import gait

    main.add_command(gait)
    for command in engine_poincare_commands:
        main.add_command(command)
    from .analysis.impact_transient import commands as impact_transient_commands
    from .analysis.robustness import commands as robustness_table_commands
    from .report.cli import report
    from .viewer.cli import view

    for command in (*impact_transient_commands, *robustness_table_commands):
        main.add_command(command)

    main.add_command(view)
    main.add_command(report)


_attach_subcommands()

if __name__ == "__main__":
    main()
