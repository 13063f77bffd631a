"""The reference gait's per-tick queries: the compiled query (controllers/_gait_kernel.pyx)
against its Python path, and the scalar time law against the array formulas: the same double
operations in the same order, so the same bits."""

from __future__ import annotations

import os

import numpy as np
import pytest

from stridelab.controllers import reference_gait as RG

#: machines without a C compiler run the Python path only (as for the other kernels)
_ALLOW_PYTHON = os.environ.get("STRIDELAB_ALLOW_NUMPY_LEMKE") == "1"
needs_kernel = pytest.mark.skipif(
    RG._gait_kernel is None and _ALLOW_PYTHON,
    reason="controllers/_gait_kernel is not built and STRIDELAB_ALLOW_NUMPY_LEMKE=1 accepts it",
)


@needs_kernel
def test_gait_kernel_is_built_and_in_use():
    assert RG._gait_kernel is not None, (
        "stridelab.controllers._gait_kernel is not importable: the extension was not built "
        "(pip install -e . compiles it; set STRIDELAB_ALLOW_NUMPY_LEMKE=1 to accept Python)"
    )
    assert RG.ReferenceGait.load()._query is not None


@needs_kernel
def test_compiled_query_is_the_python_path_bit_for_bit(monkeypatch):
    compiled = RG.ReferenceGait.load()
    monkeypatch.setattr(RG, "_gait_kernel", None)
    python = RG.ReferenceGait.load()  # the Python loops, from its construction on
    assert python._query is None
    lo, hi = compiled._lo, compiled._hi
    rng = np.random.default_rng(3)
    thetas = np.concatenate(
        [
            rng.uniform(lo - 0.02, hi + 0.02, 3000),  # inside and both continuations
            np.linspace(lo, hi, 2049),  # the grid's own knots
            [lo, hi, np.nextafter(lo, hi), np.nextafter(hi, lo)],
        ]
    )
    for th in thetas:
        th = float(th)
        a, b = compiled.at(th), python.at(th)
        for x, y in zip(a[:3], b[:3], strict=True):
            assert np.array_equal(x, y), th
        assert a[3:] == b[3:], th
        assert compiled.phase(th) == python.phase(th), th


def test_time_law_at_one_instant_is_the_array_formula_bit_for_bit():
    """t(θ), θ̇(t) and q̈(t) at one float take a path without arrays: the arithmetic of the
    0-d array formulas they replace (written out here), to the last bit."""
    g = RG.ReferenceGait.load()
    T = g.duration
    rng = np.random.default_rng(5)
    for t in [0.0, T, *rng.uniform(-0.1 * T, 1.1 * T, 400)]:
        t = float(t)
        s = np.clip(np.asarray(t) / T, 0.0, 1.0)
        assert g.dtheta_of_time(t) == float(np.polyval(g.cth1[::-1], s) / T)
        if 0.0 <= t <= T:
            P = s[..., None] ** np.arange(RG.DEGREE + 1)
            assert np.array_equal(g.ddq_of_time(t), (P[..., :-2] @ g.C2) / (T * T))
            assert np.array_equal(g.dq_of_time(t), (P[..., :-1] @ g.C1) / T)
            assert np.array_equal(g.q_of_time(t), P @ g.C)
    for th in [g.theta_i, g.theta_f, *rng.uniform(g._lo - 0.05, g._hi + 0.05, 400)]:
        th = float(th)
        want = np.asarray(g.phase(np.asarray(th)), float) * T
        want = np.where(
            (th - g.theta_f) * g.direction > 0, T + (th - g.theta_f) / g._dth_end[1.0], want
        )
        want = np.where(
            (th - g.theta_i) * g.direction < 0, (th - g.theta_i) / g._dth_end[0.0], want
        )
        assert g.time_of_theta(th) == float(want)
