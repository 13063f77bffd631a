"""The report page: one row per claim of the paper, verdicts computed from the records, the
figures drawn from them, each run's viewer export linked."""

from __future__ import annotations

import html
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: the ZMP tolerance: 5 mm, 6 % of the 8 cm sole's width (the paper's Fig. 6 shows the ZMP on
#: ZMP_d to the eye); DART's contact set changes from tick to tick (README, Walking), so the
#: verdict asks 95 % of the ticks, 5 ms after each impact on, within it
ZMP_TOL = 5e-3
ZMP_FRACTION = 0.95
#: a stance corner this high is a rotated foot: the walking loop's own fall threshold
#: (`LoopSettings.max_stance_lift`, a 0.02 rad tilt across the 8 cm sole)
FLAT_TOL = 1.5e-3
#: "converges": the largest |q2 error| over the last three sections at most half the first
#: section's (the paper's Fig. 10 decays by far more; half already separates growth)
CONVERGE_RATIO = 0.5
#: Figs. 21-22: the heading within 5° of the commanded 180° (the saturation Q_sat is 9°)
HEADING_TOL_DEG = 5.0
#: Fig. 24: through the door to 5 cm (the sole is 8 cm wide)
DOOR_TOL = 0.05


@dataclass
class Cell:
    text: str
    verdict: str  # "reproduced", "differs", "n/a", "error"
    link: str | None = None


@dataclass
class Claim:
    figure: str
    paper: str
    how: str
    cells: Callable[[dict, list[str]], dict[str, Cell]]


def _res(recs: dict, rid: str) -> dict | None:
    r = recs.get(rid)
    if r is None:
        return None
    if "error" in r:
        return {"__error__": r["error"]}
    return r["result"]


def _cell(recs, rid, fn) -> Cell:
    r = _res(recs, rid)
    if r is None:
        return Cell("not run", "n/a")
    if "__error__" in r:
        return Cell(f"error: {r['__error__'][:120]}", "error")
    c = fn(r)
    if c.link is None and r.get("html"):
        c.link = f"runs/{r['html']}"
    return c


def _n_steps(n: int) -> str:
    return f"{n} step" if n == 1 else f"{n} steps"


def _steps(r) -> str:
    n = _n_steps(r["steps_completed"])
    return f"{n} completed" if r["reason"] == "steps" else f"{n}, {r['reason']}"


def _engines(fn_id: str, fn, backends, recs, need: str | None = None) -> dict[str, Cell]:
    out = {}
    for b in backends:
        rid = fn_id.format(b=b)
        if need and rid not in recs:
            out[b] = Cell(need, "n/a")
        else:
            out[b] = _cell(recs, rid, fn)
    return out


def _m1_claim(tag: str, expect_stable: bool, walk_id: str | None):
    def cells(recs, backends):
        out = {}

        def ideal(r):
            rho = r["spectral_radius"]
            ok = (rho < 1) == expect_stable
            return Cell(f"ρ = {rho:.2f}", "reproduced" if ok else "differs")

        out["ideal"] = _cell(recs, f"ideal_{tag}", ideal)
        if walk_id:

            def eng(r):
                walked = not r["fell"] and r["reason"] == "steps"
                ok = walked == expect_stable
                return Cell(
                    _steps(r) + (f" at {r['fall_time']:.2f} s" if r.get("fall_time") else ""),
                    "reproduced" if ok else "differs",
                )

            out.update(_engines(walk_id, eng, backends, recs))
        return out

    return cells


def _zmp(r) -> Cell:
    frac = r.get("zmp_settled_within_5mm")
    mx = r.get("max_zmp_error_settled")
    if frac is None or mx is None:
        return Cell(_steps(r), "differs")
    ok = frac >= ZMP_FRACTION and not r["fell"]
    return Cell(
        f"max {mx * 1e3:.1f} mm; {100 * frac:.1f} % of ticks ≤ 5 mm",
        "reproduced" if ok else "differs",
    )


def _flat(r) -> Cell:
    h = r.get("max_stance_corner_height")
    ok = h is not None and h < FLAT_TOL and not r["fell"]
    return Cell(
        f"highest stance corner {h * 1e6:.1f} µm; {_steps(r)}", "reproduced" if ok else "differs"
    )


def _q2(r) -> Cell:
    e = [abs(v) for v in (r.get("q2_error_at_sections") or [])]
    if len(e) < 4:
        return Cell(f"{len(e)} sections; {_steps(r)}", "differs")
    tail = max(e[-3:])
    ok = e[0] > 0.01 and tail <= CONVERGE_RATIO * e[0] and not r["fell"]
    return Cell(
        f"{e[0]:.4f} at the 1st section, ≤ {tail:.4f} over the last 3",
        "reproduced" if ok else "differs",
    )


def _force(r) -> Cell:
    f = r.get("min_normal_force_single_support")
    if f is None:
        return Cell("no single support", "differs")
    return Cell(
        f"least normal force in single support {f:.0f} N",
        "reproduced" if f > 0 and not r["fell"] else "differs",
    )


def _ct_falls(r) -> Cell:
    failed = r["reason"] in ("fell", "diverged", "error")
    t = r.get("fall_time")
    return Cell(
        f"{r['reason']} after {_n_steps(r['steps_completed'])}"
        + (f" at {t * 1e3:.1f} ms" if t is not None else "")
        + f" ({r['detail'][:90]})",
        "reproduced" if failed else "differs",
    )


def _walks(r) -> Cell:
    ok = not r["fell"] and r["reason"] == "steps"
    return Cell(_steps(r), "reproduced" if ok else "differs")


def _goal(r) -> Cell:
    d = r.get("goal_distance")
    ok = r.get("reason") == "done" and d is not None and d <= 0.2
    return Cell(
        f"{_steps(r)}, closest {d:.3f} m" if d is not None else _steps(r),
        "reproduced" if ok else "differs",
    )


def _turn(r) -> Cell:
    h = r.get("final_heading_deg")
    if h is None:
        return Cell(_steps(r), "differs")
    err = abs((h - 180.0 + 180.0) % 360.0 - 180.0)
    ok = err <= HEADING_TOL_DEG and not r["fell"]
    return Cell(f"{_steps(r)}, final heading {h:.1f}°", "reproduced" if ok else "differs")


def _door(r) -> Cell:
    e = r.get("lateral_error")
    ok = e is not None and abs(e) <= DOOR_TOL and not r["fell"]
    return Cell(
        _steps(r) + (f", y − y_d = {e:+.3f} m" if e is not None else ""),
        "reproduced" if ok else "differs",
    )


def _soft_cells(fn, suffix):
    def cells(recs, backends):
        return _engines(
            "{b}_soft_" + suffix, fn, backends, recs, need="no compliant ground in this engine"
        )

    return cells


CLAIMS = [
    Claim(
        "Fig. 5 (§5)",
        "M1 = 0: the restricted Poincaré map is unstable and the robot falls",
        "ideal map: ρ > 1; engines: a 6-step walk from the §6.2 perturbation with M1 = 0 falls",
        _m1_claim("zero", False, "{b}_m1_zero"),
    ),
    Claim(
        "Fig. 5 (§5), §6.1",
        "M1(6,1) = 5 makes the gait stable",
        "ideal map: ρ < 1; engines: the 6-step walk with M1(6,1) = 5 completes",
        _m1_claim("paper", True, "{b}_m1_paper"),
    ),
    Claim(
        "Fig. 5 (§5)",
        "a stabilising M1 exists (ours: the default WALKING_M1)",
        "ideal map: ρ < 1; engines: the §6.2 walk completes",
        _m1_claim("default", True, "{b}_wang2012_perturbed"),
    ),
    Claim(
        "Fig. 6 (§6.2)",
        "the ZMP follows ZMP_d inside the sole",
        f"|ZMP − ZMP_d| ≤ {ZMP_TOL * 1e3:.0f} mm on ≥ {100 * ZMP_FRACTION:.0f} % of the ticks "
        "from 5 ms after each impact",
        lambda recs, bs: _engines("{b}_wang2012_perturbed", _zmp, bs, recs),
    ),
    Claim(
        "Figs. 7–8 (§6.2)",
        "the stance foot stays flat: its corners P1..P4 stay on the ground",
        f"highest stance-sole corner < {FLAT_TOL * 1e3:.1f} mm (the loop's fall threshold)",
        lambda recs, bs: _engines("{b}_wang2012_perturbed", _flat, bs, recs),
    ),
    Claim(
        "Fig. 10 (§6.2)",
        "after the perturbation the q2 error first grows, then converges step by step",
        f"|q2 error| at the 1st section > 0.01 (the initial error) and over "
        f"the last 3 sections ≤ {CONVERGE_RATIO:g} × the 1st",
        lambda recs, bs: _engines("{b}_wang2012_perturbed", _q2, bs, recs),
    ),
    Claim(
        "Figs. 11–12 (§6.2)",
        "the ground's normal force stays positive",
        "least total normal force over the single-support ticks > 0",
        lambda recs, bs: _engines("{b}_wang2012_perturbed", _force, bs, recs),
    ),
    Claim(
        "§6.2, eq. (38)",
        "computed torque from the same perturbation: the stance foot rotates and the robot falls",
        "the computed-torque walk fails (fell or diverged)",
        lambda recs, bs: _engines("{b}_computed_torque_perturbed", _ct_falls, bs, recs),
    ),
    Claim(
        "§6.3",
        "on a soft ground the paper's law still walks",
        "the §6.2 walk on the default soft ground completes",
        _soft_cells(_walks, "wang2012_perturbed"),
    ),
    Claim(
        "§6.3",
        "on a soft ground computed torque fails",
        "the computed-torque walk on the default soft ground fails",
        _soft_cells(_ct_falls, "computed_torque_perturbed"),
    ),
    Claim(
        "Fig. 26 (§7.3)",
        "the steering law walks to a goal",
        "goal (6, 1) reached within 0.2 m from the §6.2 perturbation",
        lambda recs, bs: _engines("{b}_steer_goal", _goal, bs, recs, need="not in --quick"),
    ),
    Claim(
        "Figs. 21–22 (§7.3)",
        "the steering law turns the robot round",
        f"heading command 180°: the final heading within {HEADING_TOL_DEG:g}°",
        lambda recs, bs: _engines("{b}_steer_turn", _turn, bs, recs, need="not in --quick"),
    ),
    Claim(
        "Figs. 24–25 (§7.3)",
        "the steering law passes a door",
        f"door at y = −0.5 m: |y − y_d| ≤ {DOOR_TOL * 100:.0f} cm after 40 steps",
        lambda recs, bs: _engines("{b}_steer_door", _door, bs, recs, need="not in --quick"),
    ),
]


# ---------------------------------------------------------------------------------- figures
def _figures(out: Path, plan, recs: dict) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: list[tuple[str, str]] = []
    colors = {"pinocchio": "C0", "pybullet": "C1", "dart": "C2"}

    def save(fig, name, caption):
        fig.tight_layout()
        fig.savefig(out / name, dpi=90)
        plt.close(fig)
        figs.append((name, caption))

    # Fig. 5: ρ against M1(6,1), the ideal map
    pts = [
        (p["m1"][5], _res(recs, p["id"]))
        for p in plan.points
        if p["kind"] == "poincare" and all(v == 0 for i, v in enumerate(p["m1"]) if i != 5)
    ]
    pts = sorted((v, r["spectral_radius"]) for v, r in pts if r and "__error__" not in r)
    if pts:
        fig, ax = plt.subplots(figsize=(6, 3.4))
        ax.semilogy(
            [p[0] for p in pts], [p[1] for p in pts], "o-", label="ideal map, other entries 0"
        )
        d = _res(recs, "ideal_default")
        if d and "__error__" not in d:
            ax.axhline(
                d["spectral_radius"],
                color="C2",
                ls="--",
                label=f"default WALKING_M1: ρ = {d['spectral_radius']:.2f}",
            )
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xlabel("M1(6,1)")
        ax.set_ylabel("spectral radius ρ of A_z")
        ax.legend(fontsize=8)
        save(
            fig,
            "fig5_rho.png",
            "Fig. 5: spectral radius of the restricted Poincaré map "
            "against M1(6,1) (ideal model; the paper's M1(6,1) = 5)",
        )

    def traces(suffix, key, ykey, ylabel, name, caption, scale=1.0, soft=False):
        fig, ax = plt.subplots(figsize=(6, 3.4))
        drawn = False
        for b in plan.backends:
            r = _res(recs, f"{b}_{suffix}")
            if not r or "__error__" in r or key not in r:
                continue
            tr = r[key]
            y = np.array(
                [np.nan if v is None else v for v in np.asarray(tr[ykey], dtype=object)],
                dtype=float,
            )
            if y.ndim == 2:
                y = y.max(axis=1)
            ax.plot(tr["t"], y * scale, color=colors.get(b), lw=0.8, label=b)
            drawn = True
        if drawn:
            ax.set_xlabel("t (s)")
            ax.set_ylabel(ylabel)
            ax.legend(fontsize=8)
            save(fig, name, caption)
        else:
            plt.close(fig)

    traces(
        "wang2012_perturbed",
        "zmp_error_trace",
        "e",
        "|ZMP − ZMP_d| (mm)",
        "fig6_zmp.png",
        "Fig. 6: distance of the ZMP from ZMP_d, §6.2 perturbation, every engine",
        1e3,
    )
    traces(
        "wang2012_perturbed",
        "stance_corners_trace",
        "z",
        "highest stance-sole corner (mm)",
        "fig7_corners.png",
        "Figs. 7–8: height of the highest stance-sole corner (P1..P4), §6.2",
        1e3,
    )
    traces(
        "wang2012_perturbed",
        "normal_force_trace",
        "fz",
        "total normal force (N)",
        "fig11_force.png",
        "Figs. 11–12: total normal ground force, §6.2",
    )

    fig, ax = plt.subplots(figsize=(6, 3.4))
    drawn = False
    for b in plan.backends:
        for suffix, ls, lab in (
            ("wang2012_perturbed", "-", "rigid"),
            ("soft_wang2012_perturbed", "--", "soft"),
        ):
            r = _res(recs, f"{b}_{suffix}")
            if r and "__error__" not in r and r.get("q2_error_at_sections"):
                e = np.abs(r["q2_error_at_sections"])
                ax.semilogy(
                    np.arange(1, len(e) + 1),
                    e,
                    ls,
                    marker="o",
                    ms=3,
                    color=colors.get(b),
                    label=f"{b}, {lab}",
                )
                drawn = True
    if drawn:
        ax.set_xlabel("section (step)")
        ax.set_ylabel("|q2 error| (rad)")
        ax.legend(fontsize=7)
        save(
            fig,
            "fig10_q2.png",
            "Fig. 10: |q2 error| at each Poincaré section, §6.2 "
            "perturbation, rigid and the default soft ground",
        )
    else:
        plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.4))
    drawn = False
    for b in plan.backends:
        for task, ls in (("goal", "-"), ("door", "--"), ("turn", ":")):
            r = _res(recs, f"{b}_steer_{task}")
            if r and "__error__" not in r and r.get("midpoints"):
                m = np.array(r["midpoints"])
                ax.plot(m[:, 0], m[:, 1], ls, marker=".", color=colors.get(b), label=f"{b}, {task}")
                drawn = True
    if drawn:
        ax.plot([6.0], [1.0], "r*", ms=12, label="goal (6, 1)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(fontsize=7)
        save(
            fig,
            "fig26_steer.png",
            "Figs. 21, 24, 26: the feet's midpoints at each impact under the steering law",
        )
    else:
        plt.close(fig)
    return figs


# ---------------------------------------------------------------------------------- page
_CSS = """
body{font-family:system-ui,sans-serif;margin:24px;max-width:1300px;color:#222}
table{border-collapse:collapse;width:100%;font-size:14px}
th,td{border:1px solid #ccc;padding:6px 8px;vertical-align:top;text-align:left}
th{background:#f0f0f0} td.reproduced{background:#e3f4e1} td.differs{background:#fbe3e0}
td.na{background:#f4f4f4;color:#777} td.error{background:#fff0c0}
.v{font-weight:600;display:block} .fig{display:inline-block;margin:8px;vertical-align:top;
max-width:620px} .fig img{max-width:600px;border:1px solid #ddd} small{color:#666}
"""


def write_page(out: Path, plan, recs: dict, summary: dict) -> Path:
    figs = _figures(out, plan, recs)
    cols = ["ideal", *plan.backends]
    rows = []
    counts = {"reproduced": 0, "differs": 0}
    for c in CLAIMS:
        cells = c.cells(recs, list(plan.backends))
        tds = []
        for col in cols:
            cell = cells.get(col)
            if cell is None:
                tds.append("<td class='na'>–</td>")
                continue
            if cell.verdict in counts:
                counts[cell.verdict] += 1
            cls = {"n/a": "na"}.get(cell.verdict, cell.verdict)
            body = html.escape(cell.text)
            if cell.link:
                body += f" <a href='{html.escape(cell.link)}'>view</a>"
            tds.append(f"<td class='{cls}'><span class='v'>{cell.verdict}</span>{body}</td>")
        rows.append(
            f"<tr><td>{html.escape(c.figure)}</td><td>{html.escape(c.paper)}</td>"
            f"<td><small>{html.escape(c.how)}</small></td>{''.join(tds)}</tr>"
        )
    runs = []
    for p in plan.points:
        r = _res(recs, p["id"])
        if r and r.get("html"):
            runs.append(
                f"<li><a href='runs/{html.escape(r['html'])}'>{html.escape(p['id'])}"
                f"</a> <small>(trajectory: runs/{html.escape(r.get('npz', ''))}; "
                f"<code>stridelab view runs/{html.escape(r.get('npz', ''))}</code>)"
                "</small></li>"
            )
    errors = "".join(
        f"<li>{html.escape(i)}: {html.escape(e[:300])}</li>" for i, e in summary["errors"].items()
    )
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    figs_html = "".join(
        f"<div class='fig'><img src='{html.escape(n)}' alt='{html.escape(n)}'>"
        f"<br><small>{html.escape(cap)}</small></div>"
        for n, cap in figs
    )
    mode = "--quick (10-step walks, one steering task)" if plan.quick else "full"
    page = f"""<!doctype html><html><head><meta charset="utf-8">
<title>stridelab report: Wang, Chevallereau &amp; Rengifo 2012</title><style>{_CSS}</style>
</head><body>
<h1>stridelab report</h1>
<p>The experiments of Wang, Chevallereau &amp; Rengifo (2012) on {", ".join(plan.backends)}
({mode}). {summary["experiments"]} experiments, {summary["reused"]} reused from
<code>results.jsonl</code>, {summary["run"]} run; {summary["cpu_time"]:.0f} s of CPU in the
experiments, {summary["wall_time"]:.0f} s of wall time. Verdicts: {counts["reproduced"]}
reproduced, {counts["differs"]} differ. The verdict of each cell is computed from the
measured figure with the rule in the third column.</p>
<table><tr><th>paper</th><th>what the paper reports</th><th>rule</th>{head}</tr>
{"".join(rows)}</table>
<h2>Figures</h2>{figs_html}
<h2>Runs (3D viewer exports)</h2><ul>{"".join(runs)}</ul>
{"<h2>Errors</h2><ul>" + errors + "</ul>" if errors else ""}
<p><small>Soft ground: the default <code>soft</code> ground (3.4e5 N/m, 949 N s/m per
contact point); DART has no compliant ground. Records: <code>results.jsonl</code>
(reused while no source file changes).</small></p>
<script>window.STRIDELAB_REPORT = {json.dumps({"counts": counts, "figures": [n for n, _ in figs]})};
</script></body></html>"""
    path = out / "index.html"
    tmp = out / f".index.html.{os.getpid()}.tmp"
    tmp.write_text(page)
    os.replace(tmp, path)
    return path
