"""Copies of the controllers and of the reference gait: a pickle round trip and a deepcopy
give an object that computes the original's numbers bit for bit, on its own Pinocchio data
and buffers (the compiled `_wang2012_kernel.Law` and `_gait_kernel.Query` hold memoryviews
of them: they are dropped and bound again to the copy's, `_bind_law` and `_bind_query`)."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pinocchio as pin
import pytest

from stridelab.analysis.steering import default_design
from stridelab.controllers import reference_gait as RG
from stridelab.controllers import wang2012 as W2012
from stridelab.controllers.reference_gait import ReferenceGait
from stridelab.controllers.wang2012 import parse_m1
from stridelab.core.registry import make_controller
from stridelab.core.robot import RobotParams
from stridelab.core.stance import StanceChain, StanceCoordinates

ROBOT = RobotParams()
ROUND_TRIPS = {
    "pickle": lambda o: pickle.loads(pickle.dumps(o)),
    "deepcopy": copy.deepcopy,
}
#: s along the step of the states the laws are run on (the first one resets the law); the
#: step's rates are perturbed so that the impact corrections are in force
PHASES = (0.02, 0.2, 0.45, 0.6, 0.8, 0.97)


def _states(gait: ReferenceGait):
    chain = StanceChain(ROBOT)
    out = []
    for k, s in enumerate(PHASES):
        q, dq, _ = (np.array(a, float) for a in gait.state_at_s(s))
        dq[1] += 0.05 * (-1) ** k
        c = StanceCoordinates("right", q, dq, pin.SE3.Identity(), np.zeros(6))
        out.append((chain.to_state(c), q, dq, s * gait.duration))
    return out


GAIT = ReferenceGait.load()
STATES = _states(GAIT)


def _wang2012(law: str):
    ctrl = make_controller(
        "wang2012", ROBOT, reference=ReferenceGait.load(), m1=parse_m1("default").tolist()
    )
    if law == "numpy":
        ctrl._law = ctrl._numpy_law
    return ctrl


def _projected():
    return make_controller("wang2012", ROBOT, reference=ReferenceGait.load(), **W2012.ROBUST_LAW)


def _steering():
    return make_controller(
        "wang2012-steer", ROBOT, reference=ReferenceGait.load(), gain=default_design().gain()
    )


def _computed_torque():
    return make_controller("computed-torque", ROBOT, reference=ReferenceGait.load())


needs_row_kernel = pytest.mark.skipif(
    W2012._kernel is None, reason="controllers/_wang2012_kernel is not built"
)
needs_gait_kernel = pytest.mark.skipif(
    RG._gait_kernel is None, reason="controllers/_gait_kernel is not built"
)
CONTROLLERS = [
    pytest.param(lambda: _wang2012("compiled"), id="wang2012-compiled", marks=needs_row_kernel),
    pytest.param(lambda: _wang2012("numpy"), id="wang2012-numpy"),
    pytest.param(_projected, id="wang2012-robust"),
    pytest.param(_steering, id="wang2012-steer"),
    pytest.param(_computed_torque, id="computed-torque"),
]


def _run(ctrl) -> list:
    """Torques, the law's q̈ and the diagnostics at each state past the first."""
    out = []
    for state, q, dq, t in STATES[1:]:
        tau = ctrl.torques(state, None, t)
        ddq = ctrl.accelerations(q, dq)
        ddq = ddq[0] if isinstance(ddq, tuple) else ddq
        diag = {k: np.array(v, copy=True) for k, v in ctrl.diagnostics().items()}
        out.append((tau.copy(), ddq.copy(), diag))
    return out


def _poison(ctrl) -> None:
    """NaN into every Pinocchio array and buffer a law reads (a law still bound to them after
    a copy would give NaN or stale numbers)."""
    datas = [ctrl.chain.data] + ([ctrl._data_d] if hasattr(ctrl, "_data_d") else [])
    for d in datas:
        for a in (d.M, d.nle, d.J, d.tau):
            a[...] = np.nan
    for k in ("_A", "_B", "_xi", "_qp", "_vp", "_qpd", "_vpd", "_apd", "_ap", "_a0"):
        if hasattr(ctrl, k):
            getattr(ctrl, k)[...] = np.nan
    ctrl.ref._weights[...] = np.nan


def _assert_same(a: list, b: list) -> None:
    assert len(a) == len(b)
    for (ta, da, ga), (tb, db, gb) in zip(a, b, strict=True):
        assert np.array_equal(ta, tb)
        assert np.array_equal(da, db)
        assert ga.keys() == gb.keys()
        for k in ga:
            assert np.array_equal(ga[k], gb[k]), k


@pytest.mark.parametrize("make", CONTROLLERS)
@pytest.mark.parametrize("trip", list(ROUND_TRIPS))
@pytest.mark.parametrize("first", ["original", "copy"])
def test_copied_controller_computes_the_originals_numbers_on_its_own_data(make, trip, first):
    orig = make()
    state0, *_ = STATES[0]
    orig.reset(state0, "right")
    orig.torques(state0, None, STATES[0][3])  # a law in the middle of a step, with a tick
    dup = ROUND_TRIPS[trip](orig)
    assert type(dup) is type(orig)
    assert dup.chain.data is not orig.chain.data and dup.ref is not orig.ref
    a, b = (orig, dup) if first == "original" else (dup, orig)
    ra = _run(a)
    _poison(a)  # the other one's numbers must not move
    rb = _run(b)
    _assert_same(ra, rb)
    assert np.all(np.isfinite(rb[-1][0]))


@pytest.mark.parametrize("law", [pytest.param("compiled", marks=needs_row_kernel), "numpy"])
@pytest.mark.parametrize("trip", list(ROUND_TRIPS))
def test_copied_wang2012_binds_its_law_to_its_own_pinocchio_data(law, trip):
    orig = _wang2012(law)
    dup = ROUND_TRIPS[trip](orig)
    assert dup._law is (dup._compiled_law if law == "compiled" else dup._numpy_law)
    assert (dup._compiled_law is None) == (W2012._kernel is None)
    n, d, dd = dup._numpy_law, dup.chain.data, dup._data_d
    for own, other, theirs in (
        (n.M, d.M, orig.chain.data.M),
        (n.nle, d.nle, orig.chain.data.nle),
        (n.J, d.J, orig.chain.data.J),
        (n.Jd, dd.J, orig._data_d.J),
        (n.A, dup._A, orig._A),
        (n.qp, dup._qp, orig._qp),
        (dup._M, d.M, orig.chain.data.M),
    ):
        assert np.shares_memory(own, other)
        assert not np.shares_memory(own, theirs)
    assert dup._ref_at.__self__ is dup.ref
    # the numpy path of a deepcopy raised "A is singular" (its M, nle, J, R detached)
    q, dq = STATES[2][1:3]
    assert np.array_equal(dup.rows(q, dq, compiled=False).A, orig.rows(q, dq, compiled=False).A)
    assert np.array_equal(dup.accelerations(q, dq)[0], orig.accelerations(q, dq)[0])


THETAS = [
    GAIT.theta_i - 0.03,
    GAIT.theta_i,
    *np.linspace(GAIT.theta_i, GAIT.theta_f, 9)[1:-1],
    GAIT.theta_f,
    GAIT.theta_f + 0.01,
]


def _gait_values(g: ReferenceGait) -> list:
    out = []
    for th in THETAS:
        h, dh, ddh, zx, zy = g.at(float(th))
        out.append((h.copy(), dh.copy(), ddh.copy(), zx, zy, g.h(float(th)), g.phase(th)))
    out.append(tuple(g.path(np.array(THETAS))))
    return out


@pytest.mark.parametrize("compiled", [pytest.param(True, marks=needs_gait_kernel), False])
@pytest.mark.parametrize("trip", list(ROUND_TRIPS))
@pytest.mark.parametrize("first", ["original", "copy"])
def test_copied_gait_answers_the_originals_queries_on_its_own_buffers(
    compiled, trip, first, monkeypatch
):
    if not compiled:
        monkeypatch.setattr(RG, "_gait_kernel", None)
    orig = ReferenceGait.load()
    orig.at(0.01)  # a memo and the ZMP table in place
    dup = ROUND_TRIPS[trip](orig)
    assert (dup._query is not None) == compiled
    assert not np.shares_memory(dup._weights, orig._weights)
    a, b = (orig, dup) if first == "original" else (dup, orig)
    ra = _gait_values(a)
    a._weights[...] = np.nan
    if a._query is not None:
        a._query.weights(0.5)  # writes a's buffer only
    rb = _gait_values(b)
    for x, y in zip(ra, rb, strict=True):
        for u, v in zip(x, y, strict=True):
            assert np.array_equal(u, v)


@needs_gait_kernel
def test_unpickled_gait_keeps_the_query_it_was_pickled_with(monkeypatch):
    """Pickled off the compiled query (kernel patched out), loaded with it: it stays on the Python
    path (the same bits either way, tests/test_perf_ctrl_gait_kernel.py); pickled on the
    compiled query, it is on the compiled query again."""
    monkeypatch.setattr(RG, "_gait_kernel", None)
    blob = pickle.dumps(ReferenceGait.load())
    monkeypatch.undo()
    assert pickle.loads(blob)._query is None
    assert pickle.loads(pickle.dumps(ReferenceGait.load()))._query is not None
