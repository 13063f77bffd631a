"""The impact transient of `wang2012` (issue 20, item 2): what the law asks, tick by tick,
around a landing, and why.

`replay` runs a fresh controller, built as the run built it (its declared parameters and
its model, from ``meta["spec"]``), through the recorded states, sole wrenches and
touchdowns of a trajectory. The law is a function of what it reads and of the corrections
fixed at the touchdowns, so the replay gives the recorded torques bit for bit (checked on every
tick; a difference raises) and can say, per tick, what the run does not record:

* ``cond``: the 2-norm condition number of A (eq. 30);
* ``from_zmp``, ``from_ankle``, ``from_joints``: max |q̈| of −A⁻¹ B with B kept on the 2 ZMP
  rows, the 2 swing-ankle rows or the 10 partial-joint rows only (they add up to q̈);
* ``ddu_c``: max |ü_c| of the impact correction (eq. 26–27), u_c'' θ̇² + u_c' θ̈ with θ̈ = 0;
  ``duc``: max |u_c'|, the slope that enters A through the joint rows (S − (S h' + u_c') cᵀ);
* ``sole_speed``: the stance sole's corner-speed bound |v| + |ω| r (m/s), and ``dtheta``
  as the law sees it (``velocity="projected"``: after the projection).

`cases` runs the issue's cases under both laws; `plot` draws docs/impact_transient.png;
`impact_transient` (a click command) does both.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core.errors import InvalidInput, SimulationFailed

#: the cases of the figure: (label, run-spec fields); each run under both laws
CASES = (
    (
        "pybullet, θ̇ − 0.05 rad/s at the start",
        {"backend": "pybullet", "perturb": {"dtheta": -0.05}},
    ),
    (
        "pinocchio, 50 N lateral push on the trunk at 1.2 s for 0.1 s",
        {
            "backend": "pinocchio",
            "pushes": [{"body": "torso", "force": [0.0, 50.0, 0.0], "start": 1.2, "duration": 0.1}],
        },
    ),
)

#: the two laws compared: the paper's (measured joint rates) and the projected one
LAWS = (("paper", {"velocity": "measured"}), ("projected", {"velocity": "projected"}))


def controller_of(tr) -> Any:
    """A fresh controller as the run built it: name, declared parameters, model, gait."""
    from ..controllers.reference_gait import ReferenceGait
    from ..core.registry import make_controller
    from ..core.robot import RobotParams

    spec = tr.meta.get("spec")
    if spec is None:
        raise InvalidInput(
            "this trajectory has no run spec (meta['spec']): replay needs one "
            "(runs made by analysis.runspec.run or `stridelab walk` have it)"
        )
    model = spec.get("model") or spec.get("robot")
    robot = RobotParams.from_dict(model) if model else RobotParams()
    params = dict(spec.get("params") or {})
    params["m1"] = tr.meta.get("m1", params.get("m1"))
    params["reference"] = (
        ReferenceGait.load(spec["gait"]) if spec.get("gait") else ReferenceGait.load()
    )
    return make_controller(spec["controller"], robot, **params)


def replay(tr, window: tuple[float, float] | None = None) -> dict[str, np.ndarray]:
    """Per-tick figures of the law (module docstring) over ``window`` = (t0, t1) s (default:
    the whole run). Raises `SimulationFailed` if a replayed torque differs from the
    recorded one."""
    from ..core.controller import StepEvent
    from ..core.plant import FootContact
    from ..core.stance import THETA_WEIGHTS, theta

    c = controller_of(tr)
    c.reset(tr.state(0), "right")
    td = {float(e["time"]): e for e in tr.events if e["kind"] == "touchdown"}
    t0, t1 = window if window is not None else (-np.inf, np.inf)
    keys = (
        "time",
        "stance",
        "theta",
        "dtheta",
        "tau",
        "cond",
        "from_zmp",
        "from_ankle",
        "from_joints",
        "ddu_c",
        "duc",
        "sole_speed",
        "theta_start",
    )
    out: dict[str, list] = {k: [] for k in keys}
    r_sole = float(np.hypot(0.5 * c.robot.foot_length, 0.5 * c.robot.foot_width))
    for i in range(len(tr)):
        t = float(tr.time[i])
        if t > t1:
            break
        s = tr.state(i)
        if t in td:
            e = td[t]
            c.on_touchdown(StepEvent(t, int(e["step"]), e["new_stance"], s))
        # the recorded sole wrenches as the law read them (no points: the law reads none)
        contacts = {
            side: FootContact(side, bool(tr.in_contact[i, k]), tr.wrenches[i, k], np.zeros(3))
            for k, side in enumerate(("right", "left"))
        }
        tau = c.torques(s, contacts, t)
        if not np.array_equal(tau, tr.torques[i]):
            raise SimulationFailed(
                f"replay differs from the recording at t = {t:.4f} s "
                f"(max |Δτ| {np.abs(tau - tr.torques[i]).max():.3g} N m)"
            )
        if t < t0:
            continue
        A, B = c._A.copy(), c._B.copy()
        _, q, _r, ddq = c._tick
        co = c.chain.coordinates(s, c.stance)
        dq = c._fit_velocity(co)
        th, dth = theta(q), float(THETA_WEIGHTS @ dq)
        Ai = np.linalg.inv(A)
        parts = []
        for sl in (slice(0, 2), slice(2, 4), slice(4, 14)):
            Bk = np.zeros(14)
            Bk[sl] = B[sl]
            parts.append(float(np.abs(Ai @ Bk).max()))
        uc = c.mem.u_c(th)
        v = co.sole_twist
        out["time"].append(t)
        out["stance"].append(c.stance)
        out["theta"].append(th)
        out["dtheta"].append(dth)
        out["tau"].append(float(np.abs(tau).max()))
        out["cond"].append(float(np.linalg.cond(A)))
        out["from_zmp"].append(parts[0])
        out["from_ankle"].append(parts[1])
        out["from_joints"].append(parts[2])
        out["ddu_c"].append(float(np.abs(uc[2] * dth * dth).max()))
        out["duc"].append(float(np.abs(uc[1]).max()))
        out["sole_speed"].append(float(np.linalg.norm(v[:3]) + np.linalg.norm(v[3:]) * r_sole))
        out["theta_start"].append(float(c.mem.theta_start))
    return {k: np.asarray(v) for k, v in out.items()}


def worst_impact(tr, limit: float = 150.0) -> float | None:
    """Time of the touchdown after which the law first asks more than ``limit`` N m within
    50 ms (None: never)."""
    tau = np.abs(tr.torques).max(axis=1)
    for e in tr.events:
        if e["kind"] != "touchdown":
            continue
        k = (tr.time >= e["time"] - 5e-3) & (tr.time <= e["time"] + 0.05)
        if np.any(tau[k] > limit):
            return float(e["time"])
    return None


def run_case(fields: dict[str, Any], law: dict[str, Any], steps: int = 20):
    """One case under one law: the `analysis.walking.WalkResult`."""
    from .runspec import RunSpec, run

    return run(
        RunSpec.from_dict({**fields, "steps": steps, "params": {**fields.get("params", {}), **law}})
    )


def cases(steps: int = 20, progress=None) -> list[dict[str, Any]]:
    """Every case of `CASES` under both `LAWS`: outcome, the largest torque asked, and the
    per-tick replay around the paper law's worst impact (40 ms before to 40 ms after)."""
    rows = []
    for label, fields in CASES:
        runs = {}
        for name, law in LAWS:
            if progress:
                progress(f"{label} / {name}")
            runs[name] = run_case(fields, law, steps)
        paper_tr = runs["paper"].sim.trajectory
        t_imp = worst_impact(paper_tr)
        if t_imp is None:  # no impact beyond the limit: the last touchdown
            tds = [e["time"] for e in paper_tr.events if e["kind"] == "touchdown"]
            t_imp = float(tds[-1]) if tds else float(paper_tr.time[-1])
        win = (t_imp - 0.04, t_imp + 0.04)
        row: dict[str, Any] = {"case": label, "impact_time": t_imp, "laws": {}}
        for name, r in runs.items():
            m, tr = r.metrics, r.sim.trajectory
            rep = replay(tr, win)
            row["laws"][name] = {
                "steps": m["steps_completed"],
                "reason": m["reason"],
                "detail": m["detail"],
                "max_torque": float(np.abs(tr.torques).max()),
                "max_cond_near_impact": float(rep["cond"].max()) if len(rep["cond"]) else None,
                "replay": {k: v.tolist() for k, v in rep.items()},
            }
        rows.append(row)
    return rows


def plot(rows: list[dict[str, Any]], path) -> Any:
    """docs/impact_transient.png: per case, around the paper law's worst impact, the largest
    torque asked, cond(A), θ̇ as the law reads it and the stance sole's speed, both laws."""
    from ._figures import pyplot, save

    plt = pyplot()
    fig, axes = plt.subplots(
        4, len(rows), figsize=(5.2 * len(rows), 9), sharex="col", squeeze=False
    )
    colors = {"paper": "#c0392b", "projected": "#2471a3"}
    for j, row in enumerate(rows):
        t_imp = row["impact_time"]
        for name, law in row["laws"].items():
            rp = law["replay"]
            t = 1e3 * (np.asarray(rp["time"]) - t_imp)
            lab = f"{name}: {law['steps']} steps, {law['reason']}"
            axes[0, j].semilogy(t, rp["tau"], ".-", ms=3, color=colors[name], label=lab)
            axes[1, j].semilogy(t, rp["cond"], ".-", ms=3, color=colors[name])
            axes[2, j].plot(t, rp["dtheta"], ".-", ms=3, color=colors[name])
            axes[3, j].semilogy(
                t, np.maximum(rp["sole_speed"], 1e-6), ".-", ms=3, color=colors[name]
            )
        axes[0, j].axhline(150.0, color="k", lw=0.8, ls="--")
        axes[0, j].set_title(row["case"], fontsize=9)
        axes[0, j].legend(fontsize=7)
        axes[3, j].axhline(0.02, color="k", lw=0.8, ls=":")
        axes[3, j].set_xlabel("time from the paper law's worst touchdown (ms)")
    for ax, lab in zip(
        axes[:, 0],
        (
            "max |τ| asked (N m)\n(-- effort limit)",
            "cond(A), eq. 30",
            "θ̇ the law reads (rad/s)",
            "stance-sole corner speed\n(m/s; ·· rest_speed)",
        ),
        strict=True,
    ):
        ax.set_ylabel(lab, fontsize=8)
    fig.tight_layout()
    return save(fig, path, 120)


def _command():
    import json

    import click

    @click.command("impact-transient")
    @click.option("--steps", type=int, default=20, show_default=True)
    @click.option(
        "--plot",
        "plot_path",
        type=click.Path(dir_okay=False),
        default="docs/impact_transient.png",
        show_default=True,
    )
    @click.option("--json", "as_json", is_flag=True, help="print one JSON object")
    def impact_transient(steps, plot_path, as_json) -> None:
        """The torques, cond(A) and θ̇ of wang2012 around its worst landing, for the issue's
        cases, under the paper's law and the projected one (figure)."""
        if steps < 1:
            raise InvalidInput(f"--steps must be >= 1, got {steps}")
        from pathlib import Path

        from ..analysis.records import check_writable

        check_writable(Path(plot_path))  # refused in one line before any run
        rows = cases(
            steps, progress=None if as_json else (lambda s: click.echo(f"running {s}", err=True))
        )
        plot(rows, plot_path)
        if as_json:
            click.echo(
                json.dumps(
                    [
                        {
                            **r,
                            "laws": {
                                k: {kk: vv for kk, vv in v.items() if kk != "replay"}
                                for k, v in r["laws"].items()
                            },
                        }
                        for r in rows
                    ]
                )
            )
            return
        for r in rows:
            click.echo(r["case"])
            for name, law in r["laws"].items():
                click.echo(
                    f"  {name:9s} {law['steps']:2d} steps, {law['reason']:8s} "
                    f"max |τ| {law['max_torque']:10.1f} N m, cond(A) near the impact "
                    f"<= {law['max_cond_near_impact']:.0f}  ({law['detail']})"
                )

    return impact_transient


#: the click command (`stridelab impact-transient` once cli.py attaches it)
commands = [_command()]
