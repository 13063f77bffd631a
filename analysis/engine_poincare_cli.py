"""``stridelab poincare-engine``, ``stridelab poincare-scan`` and ``stridelab basin``: the
restricted Poincaré map of §5 measured on an engine (`analysis.engine_poincare`)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click
import numpy as np

from ..core.errors import InvalidInput


def _m1(text: str | None, option: str = "--m1"):
    """'default' (WALKING_M1), '0' (M1 = 0) or 'ROW=VALUE,...' -> 10 entries."""
    from ..controllers.wang2012 import parse_m1

    if text is None or text.strip() == "default":
        return parse_m1("default")
    from ..cli import _parse_m1

    m = _parse_m1(text, option)
    return np.zeros(10) if m is None else m


def _options(items: tuple[str, ...]) -> dict:
    from ..cli import _parse_options

    return _parse_options(items)


def _fmt_eigs(eigs) -> str:
    return ", ".join(f"{complex(a, b):.4g}" if abs(b) > 1e-12 else f"{a:.4g}" for a, b in eigs)


def _ring(x: float) -> str:
    return f"{x:.4g}"


def _vec(v) -> str:
    return "[" + ", ".join(f"{float(a):.2g}" for a in v) + "]"


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)


@click.command("poincare-engine")
@click.option("--backend", default="pinocchio", show_default=True, help="engine")
@click.option(
    "--m1",
    default="default",
    show_default=True,
    help="'default' (WALKING_M1), '0', or entries '6=5,7=-1' (paper indexing)",
)
@click.option("--dt", type=float, default=None, help="time step (s) [walk default]")
@click.option("--sink", type=float, default=None, help="initial sink (m) [walk default]")
@click.option("--option", "option", multiple=True, help="engine option KEY=VALUE")
@click.option("--ground", default="rigid", show_default=True, help="rigid or soft")
@click.option(
    "--fit-steps",
    type=int,
    default=20,
    show_default=True,
    help="steps of the perturbed walk A_z is fitted to (0: no fit)",
)
@click.option(
    "--phases",
    type=int,
    default=2,
    show_default=True,
    help="tick phases each map evaluation averages (1: the plain map; 4: 0.7x "
    "the noise of 2 at twice the cost)",
)
@click.option(
    "--noise-phases",
    type=int,
    default=8,
    show_default=True,
    help="tick phases at which P_e's noise is measured",
)
@click.option("--gait", "gait_file", type=str, default=None, help="reference gait file")
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def poincare_engine(
    backend, m1, dt, sink, option, ground, fit_steps, phases, noise_phases, gait_file, as_json
) -> None:
    """The engine's Poincaré map beside the ideal one: P_e's noise, the fixed point
    (Broyden from the ideal x*), A_z by central differences at two steps, A_z fitted to a
    perturbed walk, eigenvalues, spectral radius and transient gain."""
    from ..controllers.reference_gait import ReferenceGait
    from .engine_poincare import EnginePoincareMap

    gait = ReferenceGait.load(gait_file) if gait_file else None
    with EnginePoincareMap(
        backend, m1=_m1(m1), gait=gait, dt=dt, sink=sink, options=_options(option), ground=ground
    ) as em:
        if not as_json:
            click.echo(
                f"{backend}: dt {em.dt:g} s, sink {em.sink:g} m, options "
                f"{em.options or '{}'}; measuring (about 20 engine steps)...",
                err=True,
            )
        try:
            rec = em.analyse(phases=phases, noise_phases=noise_phases)
        except Exception as e:
            from .engine_poincare import EngineRunFailed

            if isinstance(e, EngineRunFailed):
                rec = {
                    **em.settings(),
                    "fell": True,
                    "where": e.run.where(),
                    "x_from": e.run.x0.tolist(),
                }
                if as_json:
                    click.echo(json.dumps(rec, default=_json_default))
                else:
                    click.echo(f"the engine run fell: {rec['where']} (from x = {rec['x_from']})")
                sys.exit(1)
            raise
        if fit_steps > 0:
            rec["fit"] = em.fit_from_walk(rec["fixed_point"]["x"], steps=fit_steps)
        rec["fell"] = False
    if as_json:
        click.echo(json.dumps(rec, default=_json_default))
        return
    _print_engine(rec)


def _print_engine(rec: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    fp = rec["fixed_point"]
    nz = rec["noise"]
    con = Console(width=150)
    con.print(f"[bold]{rec['backend']}[/], M1 = {np.round(rec['m1'], 4).tolist()}")
    con.print(
        f"noise of P_e at x* (std over {nz['phases']} tick phases): "
        f"{_vec(nz['sigma'])}; of the "
        f"{rec['phases']}-phase mean used below: {rec['noise_level']:.2g}"
    )
    con.print(
        f"central differences at step {rec['step']:g} and {rec['step2']:g}: entries "
        f"differ by up to {rec['A_step_difference']:.3g} (noise alone: about "
        f"{rec['A_step_difference_expected']:.2g}; each entry ± {rec['A_noise']:.2g})"
        + (
            ""
            if rec.get("A_consistent", True)
            else " [bold red]— more than the noise at x* allows: A_z is not resolved[/]"
        )
    )
    con.print(
        f"fixed point: x* + {_vec(fp['shift'])} "
        f"(|P_e(x) − x| = {fp['residual']:.2g} after {fp['updates']} Broyden updates, "
        f"{'at' if fp['converged'] else 'NOT at'} the noise, tol {fp['tol']:.2g}); "
        f"one Newton step with the A_z below: x* + {_vec(rec['newton_shift'])} ± "
        f"{_vec(rec.get('newton_shift_std', [np.nan] * 3))} (the noise of P_e(x))"
    )
    t = Table(title="A_z eigenvalues")
    for c in ("map", "eigenvalues", "ρ", "transient gain"):
        t.add_column(c)
    rows = [("ideal model", rec["ideal"])]
    if "ideal_same_step" in rec:
        rows.append((f"ideal model, step {rec['step']:g}", rec["ideal_same_step"]))
    rows += [
        (f"engine, step {rec['step']:g}", rec["engine"]),
        (f"engine, step {rec['step2']:g}", rec["engine_step2"]),
    ]
    for name, r in rows:
        t.add_row(
            name,
            _fmt_eigs(r["eigenvalues"]),
            _ring(r["spectral_radius"]),
            _ring(r["transient_gain"]) if r["stable"] else "- (ρ >= 1)",
        )
    f = rec.get("fit")
    if f and "A" in f:
        t.add_row(
            f"engine, least squares over {f['sections']} sections",
            _fmt_eigs(f["eigenvalues"]),
            _ring(f["spectral_radius"]),
            "",
        )
    con.print(t)
    if f and not f.get("completed", True):
        con.print(
            f"the fit's walk fell: {f['run']['reason']} at {f['run']['sim_time']:.3f} s "
            f"({f['run']['detail']})"
        )
    con.print(
        f"A_z wall time {rec['az_wall_time']:.1f} s; all {rec['wall_time']:.1f} s, "
        f"{rec['evaluations']} engine runs"
    )


def _parse_scan(items: tuple[str, ...]) -> list[tuple[int, np.ndarray]]:
    out = []
    for it in items:
        try:
            row, rng = it.split("=", 1)
            a, b, n = rng.split(":")
            row_i, vals = int(row), np.linspace(float(a), float(b), int(n))
        except ValueError:
            raise InvalidInput(
                f"--scan needs ROW=START:STOP:N (ROW in 1..10), got {it!r}"
            ) from None
        if not 1 <= row_i <= 10:
            raise InvalidInput(f"--scan row must be in 1..10, got {row_i}")
        out.append((row_i, vals))
    return out


@click.command("poincare-scan")
@click.option(
    "--scan",
    "scans",
    multiple=True,
    default=("6=-2:10:13", "7=-2:10:13"),
    show_default=True,
    help="one M1 entry scanned, others zero: ROW=START:STOP:N (repeat for several)",
)
@click.option(
    "--backends",
    default="ideal,pinocchio,pybullet,dart",
    show_default=True,
    help="comma-separated; 'ideal' is the ideal model's map",
)
@click.option(
    "--step",
    "steps",
    multiple=True,
    help="central-difference step per backend BACKEND=H [0.01, SCAN_STEP]",
)
@click.option(
    "--phases",
    type=int,
    default=2,
    show_default=True,
    help="tick phases per engine map value (1: half the cost, 1.4x the noise)",
)
@click.option("--jobs", type=int, default=2, show_default=True, help="worker processes")
@click.option("--gait", "gait_file", type=str, default=None, help="reference gait file")
@click.option(
    "--out",
    type=click.Path(dir_okay=False),
    default=None,
    help="JSON lines, one per finished point; a rerun resumes from it",
)
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="write fig5_engines.png here",
)
@click.option("--json", "as_json", is_flag=True, help="print the records as one JSON list")
def poincare_scan(scans, backends, steps, phases, jobs, gait_file, out, plot_dir, as_json) -> None:
    """The paper's Fig. 5 on every engine: max|λ(A_z)| against one M1 entry (others zero) on
    the ideal map and on each engine; points whose engine run falls are recorded and drawn
    as such."""
    from .engine_poincare import plot_scan, scan

    if jobs < 1:
        raise InvalidInput(f"--jobs must be >= 1, got {jobs}")
    names = [b.strip() for b in backends.split(",") if b.strip()]
    if not names:
        raise InvalidInput("--backends needs at least one name")
    from ..core.registry import available_backends

    valid = set(available_backends()) | {"ideal"}
    bad = [b for b in names if b not in valid]
    if bad:
        raise InvalidInput(
            f"unknown backend(s) {', '.join(bad)}; valid: {', '.join(sorted(valid))}"
        )
    st = {}
    for it in steps:
        if "=" not in it:
            raise InvalidInput(f"--step needs BACKEND=H, got {it!r}")
        k, v = it.split("=", 1)
        st[k] = float(v)
    rows = _parse_scan(scans)
    points = []
    for row, vals in rows:
        for v in vals:
            m = np.zeros(10)
            m[row - 1] = v
            for b in names:
                points.append((b, m))

    def prog(done, total, rec) -> None:
        if rec is None:
            click.echo(f"{done} of {total} points stored", err=True)
            return
        nz = {i + 1: round(v, 4) for i, v in enumerate(rec["m1"]) if v}
        what = (
            f"falls: {rec['where']}"
            if rec.get("fell")
            else f"rho {rec['spectral_radius']:.4g}"
            if "spectral_radius" in rec
            else f"failed: {rec.get('error')}"
        )
        click.echo(
            f"[{done}/{total}] {rec['backend']} M1 {nz or '{}'}: {what} ({rec['wall_time']:.1f} s)",
            err=True,
        )

    if phases < 1:
        raise InvalidInput(f"--phases must be >= 1, got {phases}")
    recs = scan(points, out, jobs, gait_file, st, prog, phases)
    if plot_dir:
        Path(plot_dir).mkdir(parents=True, exist_ok=True)
        p = plot_scan(
            recs, rows=tuple(r for r, _ in rows), path=Path(plot_dir) / "fig5_engines.png"
        )
        click.echo(f"wrote {p}", err=True)
    if as_json:
        click.echo(json.dumps(recs, default=_json_default))


@click.command("basin")
@click.option("--backend", default="pinocchio", show_default=True, help="engine")
@click.option(
    "--m1",
    default="default",
    show_default=True,
    help="'default' (WALKING_M1), '0', or entries '6=5,7=-1'",
)
@click.option(
    "--directions",
    type=int,
    default=0,
    show_default=True,
    help="random directions besides the paper's (q2, dq2, dtheta all +0.01)",
)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option(
    "--steps", type=int, default=20, show_default=True, help="steps that count as walking"
)
@click.option(
    "--origin",
    type=click.Choice(["engine", "ideal"]),
    default="engine",
    show_default=True,
    help="about the engine's fixed point or the ideal x*",
)
@click.option(
    "--ideal/--no-ideal",
    default=True,
    show_default=True,
    help="also the ideal model's prediction along each direction",
)
@click.option(
    "--rtol",
    type=float,
    default=0.1,
    show_default=True,
    help="relative width at which the bisection stops",
)
@click.option("--jobs", type=int, default=2, show_default=True, help="worker processes")
@click.option(
    "--out",
    type=click.Path(dir_okay=False),
    default=None,
    help="JSON lines, one per finished direction; a rerun resumes from it",
)
@click.option(
    "--plot",
    "plot_dir",
    type=click.Path(file_okay=False),
    default=None,
    help="write basin_<backend>.png here",
)
@click.option("--json", "as_json", is_flag=True, help="print one JSON object")
def basin(
    backend, m1, directions, seed, steps, origin, ideal, rtol, jobs, out, plot_dir, as_json
) -> None:
    """The basin of attraction along directions in x = [q2, q̇2, θ̇]: the largest scale
    of each that still walks ``--steps`` steps (bisection), beside the ideal model's."""
    from .engine_poincare import basin_scan, plot_basin

    if jobs < 1:
        raise InvalidInput(f"--jobs must be >= 1, got {jobs}")

    def prog(rec) -> None:
        if not as_json:
            b = rec["engine"]
            click.echo(
                f"direction {np.round(rec['direction'], 4).tolist()}: scale "
                f"{b['scale']:.3g} (fails at {b['upper']}), ideal "
                f"{rec['ideal']['scale'] if rec.get('ideal') else '-'}",
                err=True,
            )

    res = basin_scan(
        backend,
        _m1(m1),
        directions,
        seed,
        steps,
        origin,
        ideal,
        jobs,
        out,
        progress=prog,
        rtol=rtol,
    )
    if plot_dir:
        Path(plot_dir).mkdir(parents=True, exist_ok=True)
        p = plot_basin(res, Path(plot_dir) / f"basin_{backend}.png")
        click.echo(f"wrote {p}", err=True)
    if as_json:
        click.echo(json.dumps(res, default=_json_default))
        return
    from rich.console import Console
    from rich.table import Table

    t = Table(
        title=f"basin on {backend} ({steps} steps), about x_e = "
        f"{np.round(res['x_fixed'], 5).tolist()}"
    )
    for c in (
        "direction (per unit scale)",
        "engine: largest scale",
        "first failing scale",
        "how it fails",
        "ideal model",
        "linear ideal map: peak |q2 err| per scale",
    ):
        t.add_column(c)
    for r in res["directions"]:
        b = r["engine"]
        fail = [x for x in b["runs"] if not x["walks"]]
        how = (
            f"{fail[-1]['reason']} after {fail[-1]['sections']} sections "
            f"({fail[-1]['sim_time']:.2f} s)"
            if fail
            else "-"
        )
        t.add_row(
            str(np.round(r["direction"], 4).tolist()),
            f"{b['scale']:.3g}",
            "-" if b["upper"] is None else f"{b['upper']:.3g}",
            how,
            f"{r['ideal']['scale']:.3g}" if r.get("ideal") else "-",
            f"{r['linear']['peak_q2_per_scale']:.3g}",
        )
    Console(width=160).print(t)


commands = (poincare_engine, poincare_scan, basin)
