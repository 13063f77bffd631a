"""The compiled reference-gait query (controllers/_gait_kernel.pyx) against its Python path:
the same double operations in the same order, so the same bits."""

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
