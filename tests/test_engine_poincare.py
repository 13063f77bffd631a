"""The restricted Poincaré map measured on the engines (`analysis.engine_poincare`).

Every engine here is the real one, driven step by step; nothing is mocked. The fake plant
plugin below wraps the real pinocchio plant and forwards only the public `Plant` methods.

Costs (measured on the 2-core machine, one process): one engine map step 2 s on pinocchio
and pybullet, 4 s on dart. Tests over about 20 s are marked ``slow`` (run them with
``-m slow``; the marker is registered in pyproject.toml, see the module's footnote).
"""

from __future__ import annotations

import numpy as np
import pytest

from stridelab.analysis.engine_poincare import (
    PAPER_DIRECTION,
    EnginePoincareMap,
    EngineRunFailed,
    bisect_scale,
)
from stridelab.analysis.records import RecordFile
from stridelab.controllers.reference_gait import ReferenceGait
from stridelab.core.hookspecs import hookimpl
from stridelab.core.plant import Plant
from stridelab.core.registry import host, make_plant

GAIT = ReferenceGait.load()


# ---------------------------------------------------------------------- a third-party plant
class ForwardingPlant(Plant):
    """A plugin engine that is pinocchio seen through the public interface only: it forwards
    reset, step, state, foot_contacts, time and close, declares no optional capability,
    and counts the calls. Anything else the map asked of it would raise AttributeError
    (there is no __getattr__) or CapabilityMissing (the base class's optional methods)."""

    name = "forwarding-pinocchio"
    capabilities = frozenset({"rigid_contact"})
    default_options: dict = {}
    walk_defaults = dict(host().backend("pinocchio").walk_defaults)

    def __init__(self, robot, settings, **options) -> None:
        super().__init__(robot, settings, **options)
        self._inner = make_plant("pinocchio", robot, settings)
        self.calls: dict[str, int] = {}

    def _count(self, k: str) -> None:
        self.calls[k] = self.calls.get(k, 0) + 1

    def reset(self, state) -> None:
        self._count("reset")
        self._inner.reset(state)

    def step(self, torques) -> None:
        self._count("step")
        self._inner.step(torques)

    def state(self):
        self._count("state")
        return self._inner.state()

    def foot_contacts(self):
        self._count("foot_contacts")
        return self._inner.foot_contacts()

    @property
    def time(self) -> float:
        return self._inner.time

    def close(self) -> None:
        self._inner.close()


class _ForwardingPlugin:
    @hookimpl
    def stridelab_register_backends(self, register):
        register("forwarding-pinocchio", ForwardingPlant)


@pytest.fixture
def forwarding_backend():
    name = host().register(_ForwardingPlugin(), name="test-forwarding-plant")
    try:
        yield "forwarding-pinocchio"
    finally:
        host().unregister(name)


def test_map_uses_only_the_public_plant_interface(forwarding_backend):
    """P_e through a plugin that forwards only the public methods gives the same bits as
    the pinocchio backend itself (the engine is deterministic after `reset`: measured, two
    runs from x* agree exactly), so the map needs nothing else of a plant; the walk
    defaults come from the plugin's own `walk_defaults`."""
    with EnginePoincareMap(forwarding_backend) as fm, EnginePoincareMap("pinocchio") as pm:
        assert (fm.dt, fm.sink) == (pm.dt, pm.sink)
        y_plugin = fm(fm.x_star)
        y_direct = pm(pm.x_star)
        calls = fm.plant.calls
    assert np.array_equal(y_plugin, y_direct)
    # one reset, then a step per tick of the ~0.75 s run, with state and contacts each tick
    assert calls["reset"] == 1
    assert calls["step"] > 0.5 * GAIT.duration / fm.dt
    assert calls["state"] >= calls["step"] and calls["foot_contacts"] >= calls["step"]


# ---------------------------------------------------------------------- the map itself
def test_section_state_is_placed_flat_on_the_ground_and_returns_paper_coordinates():
    """The start is the ideal map's state on Z ∩ S_θ (so its x is the given x, exactly)
    with the stance sole flat at the engine's walk-default sink; the run's next sections
    are read in the paper's coordinates of each stance side (the 2nd section is in left
    stance, mirrored), and they stay near x*: the gait is periodic on the engine to
    within the tick noise (|P_e(x*) − x*| <= 0.012 measured on pinocchio over 8 tick
    phases; the bound 0.03 is the paper's perturbation's first-section q2 error)."""
    from stridelab.core.stance import THETA_WEIGHTS

    with EnginePoincareMap("pybullet") as em:
        x = em.x_star + np.array([0.002, -0.003, 0.004])
        s0 = em.initial_state(x)
        c = em.chain.coordinates(s0, "right")
        assert (c.q[1], c.dq[1], THETA_WEIGHTS @ c.dq) == pytest.approx(tuple(x), abs=1e-12)
        assert c.theta == pytest.approx(em.theta_star, abs=1e-12)
        # the stance sole is flat, its centre at −sink (pybullet's walk default 0.1 mm)
        assert np.allclose(c.sole_pose.rotation, np.eye(3), atol=1e-12)
        assert c.sole_pose.translation[2] == pytest.approx(-em.sink, abs=1e-12)
        assert em.sink == 1e-4
        xs = em.steps(em.x_star, 2)
    assert xs.shape == (2, 3)
    assert np.abs(xs - em.x_star).max() < 0.03


def test_a_run_that_falls_reports_where():
    """M1 = 0 is unstable on the ideal map (ρ 3.18); from the paper's perturbation scaled
    by 3 at the section the engine falls within a few steps: the n-step map raises
    `EngineRunFailed` carrying the run, its reason and time, rather than returning fewer
    sections silently."""
    with EnginePoincareMap("pybullet", m1=None) as em, pytest.raises(EngineRunFailed) as e:
        em.steps(em.x_star + 3 * PAPER_DIRECTION, 6)
    r = e.value.run
    assert r.sections < 6 and r.reason in ("fell", "diverged", "error")
    assert r.sim_time > 0 and "after" in r.where()


# ---------------------------------------------------------------------- pinocchio vs ideal
@pytest.mark.slow
def test_pinocchio_fixed_point_and_eigenvalues_are_the_ideal_maps():
    """On the reference engine (rigid LCP, impact resolved in one tick) at the default M1
    the measured map is the model's: A_z by central differences about x* (step 0.01, each
    map value the mean of 2 tick phases, 14 engine steps, 62 s on the loaded 2-core
    machine) and the fixed point one Newton step from x* with it.

    Tolerances, each from a measurement:
    - fixed point: the residual P_e(x*) − x* carries the 2-phase map's noise, measured at
      x* as σ = (2.9e-4, 1.1e-3, 1.1e-3) (`phase_noise`, 8 phases), and the Newton step
      multiplies it by (I − A)⁻¹ (ρ 0.9: about 10 in θ̇): its std is (1.0e-3, 2.9e-3,
      1.2e-2). The shift must be within 3 std; measured (5e-4, −2.5e-3, 9.0e-3), and
      (5e-4, −1.3e-3, 6.1e-3) with 4 phases. PyBullet's, for contrast, is +0.015 to +0.037
      in θ̇ (it walks 3 % faster).
    - ρ and the 3rd eigenvalue: measured 0.905 and 0.220 here against the ideal 0.889 and
      0.202; with 4 phases at steps 0.01 and 0.005, 0.897/0.903 and 0.211/0.214. The
      largest of these deviations is 0.018, so 0.05.
    - the 2nd eigenvalue: measured −0.69 here, −0.76 and −0.81 with 4 phases, −0.76 from
      a 20-step walk (least squares), against the ideal −0.61: the engine's is more
      negative beyond its noise (about 0.08 per entry of A_z), a difference of its impact
      from eq. (7), up to 0.20; 0.3 bounds it.
    """
    with EnginePoincareMap("pinocchio") as em:
        r = em.linearize(em.x_star, 0.01, phases=2)
        ideal = em.ideal.linearize()
    Minv = np.linalg.inv(np.eye(3) - r.A)
    shift = Minv @ r.residual
    std = np.sqrt(np.diag(Minv @ np.diag(np.square([2.9e-4, 1.14e-3, 1.13e-3])) @ Minv.T))
    assert np.all(np.abs(shift) <= 3 * std), (shift, std)

    def by_size(e):
        e = np.asarray(e)
        return e[np.argsort(-np.abs(e))]

    le, li = by_size(r.eigenvalues), by_size(ideal.eigenvalues)
    assert np.all(np.abs(le.imag) < 1e-12) and np.all(np.abs(li.imag) < 1e-12)
    assert abs(r.spectral_radius - ideal.spectral_radius) <= 0.05
    assert abs(le[2] - li[2]) <= 0.05
    assert abs(le[1] - li[1]) <= 0.3
    assert r.stable == ideal.stable


# ---------------------------------------------------------------------- linearity
@pytest.mark.parametrize("backend", ["pinocchio", "pybullet", "dart"])
def test_halving_a_perturbation_near_x_star_halves_the_section_error(backend):
    """Near x* the engine's return map is linear: the section error e(δ) = P_e(x* + δ) −
    P_e(x*) of δ along the paper's direction, |δ| = 1e-8 per entry, is twice that of δ/2.

    Measured |e(δ) − 2 e(δ/2)| / |e(δ)|: pinocchio 1.8e-5, pybullet 1.3e-3, dart 1.6e-6;
    at 1e-9 per entry it is 1e-3 and 4e-4 on pinocchio and pybullet (the engines' solver
    tolerances and the section interpolation's round-off, ~1e-12 on a 1e-9 signal), so
    5e-3 bounds it. The scale is what "near" means on an engine: P_e is piecewise smooth,
    with a jump each time the touchdown moves by one tick (`phase_noise`: the sawtooth has
    a period of 1.5e-3 rad/s in θ̇ on pinocchio and a std of 2e-3 in q̇2 over the tick
    phases); within one tick the engine is deterministic and smooth. Over ±0.01, the
    paper's scale, no such test can hold to better than ~50 %: the ideal map's own
    halving defect is 24 % there (2 % at a fifth of it), and the tick noise of a 4-phase
    mean is 8e-4 against section errors of 1e-2 (measured)."""
    with EnginePoincareMap(backend) as em:
        d = 1e-8 * PAPER_DIRECTION / 0.01
        p0 = em(em.x_star)
        e1 = em(em.x_star + d) - p0
        e2 = em(em.x_star + d / 2) - p0
    assert np.linalg.norm(e1) > 1e-8  # the map responds (|e1| / |δ| ~ 1.7 here)
    assert np.linalg.norm(e1 - 2 * e2) <= 5e-3 * np.linalg.norm(e1)


# ---------------------------------------------------------------------- helpers
def test_bisect_scale_finds_the_edge_and_records_every_run():
    """Bisection on a known edge (pure logic, no engine): the largest passing scale is
    within rtol of the edge, every call is recorded, and ok(0) false gives a basin 0."""
    edge = 2.7
    res = bisect_scale(lambda s: (s <= edge, {}), start=1.0, rtol=0.01)
    assert res["lower"] <= edge < res["upper"] and res["upper"] - res["lower"] <= 0.01 * 5.4
    assert [r["scale"] for r in res["runs"]][:4] == [0.0, 1.0, 2.0, 4.0]
    none = bisect_scale(lambda s: (False, {}))
    assert none["scale"] == 0.0 and len(none["runs"]) == 1


def test_record_file_resumes_and_refuses_other_settings(tmp_path):
    """Records are appended as they finish; a rerun with the same header gets them back, a
    cut-off last line is dropped, another header is refused."""
    from stridelab.core.errors import InvalidInput

    p = tmp_path / "r.jsonl"
    log = RecordFile(p, {"a": 1}, key=lambda r: r["k"])
    assert log.open() == {}
    log.append({"k": 1, "v": 2.0})
    log.append({"k": 2, "v": 3.0})
    with p.open("a") as f:
        f.write('{"k": 3, "v"')  # a stop mid-write
    again = RecordFile(p, {"a": 1}, key=lambda r: r["k"]).open()
    assert sorted(again) == [1, 2] and again[2]["v"] == 3.0
    assert p.read_text().count("\n") == 3
    with pytest.raises(InvalidInput, match="other settings"):
        RecordFile(p, {"a": 2}, key=lambda r: r["k"]).open()


def test_scan_command_writes_each_point_and_resumes(tmp_path):
    """`stridelab poincare-scan` on the ideal map alone (no engine; 7 ideal-map steps): the
    point is a JSON line as it finishes, the figure is written, and a rerun computes
    nothing (same records, 'stored' on stderr)."""
    import json

    from click.testing import CliRunner

    from stridelab.analysis.engine_poincare_cli import poincare_scan

    out = tmp_path / "scan.jsonl"
    args = [
        "--scan",
        "6=-1:-1:1",
        "--backends",
        "ideal",
        "--jobs",
        "1",
        "--out",
        str(out),
        "--plot",
        str(tmp_path),
        "--json",
    ]
    r1 = CliRunner().invoke(poincare_scan, args)
    assert r1.exit_code == 0, r1.output
    recs = json.loads(r1.stdout)
    lines = out.read_text().splitlines()
    assert len(recs) == 1 and len(lines) == 2  # header + 1 point
    assert recs[0]["m1"][5] == -1.0
    # the ideal map's ρ at M1(6,1) = -1 (README: 0.94)
    assert all(0.9 < r["spectral_radius"] < 1.0 for r in recs)
    assert (tmp_path / "fig5_engines.png").stat().st_size > 0
    r2 = CliRunner().invoke(poincare_scan, args)
    assert r2.exit_code == 0 and "1 of 1 points stored" in r2.stderr
    assert json.loads(r2.stdout) == recs
    assert out.read_text().splitlines() == lines


def test_the_heading_is_carried_along_the_sections():
    """The extended map's q0 (§7.1) on the engine: from x* on the straight gait the heading at
    the sections alternates about the walking direction by the swing foot's yaw, ±q0* =
    ±ψ*/2 = ±0.018 rad (`controllers.steering`); to 5e-3 rad (the tick's sawtooth and the
    engine's landing)."""
    from stridelab.analysis.engine_poincare import EnginePoincareMap
    from stridelab.analysis.steering import ExtendedPoincareMap

    q0s = ExtendedPoincareMap(ReferenceGait.load()).x_star[3]
    with EnginePoincareMap("pinocchio") as em:
        r = em.run(em.x_star, steps=2)
    assert r.q0.shape == (3,)
    assert abs(r.q0[0] - q0s) < 5e-3  # the start, on the section, right stance
    assert abs(r.q0[1] + q0s) < 5e-3 and abs(r.q0[2] - q0s) < 5e-3
