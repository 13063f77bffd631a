"""The engine suite: every conformance check (`testing.conformance`) and cross-engine
property (`testing.properties`) as pytest tests over the ``plant_factory`` fixture, so
``--stridelab-backends`` chooses the engines — a plugin's included.

Give your engine the whole suite from your own tests::

    # tests/test_stridelab_suite.py
    from stridelab.testing.suite import *  # noqa: F401,F403

    $ pytest --stridelab-backends=myengine tests/test_stridelab_suite.py

A check that needs a capability the engine does not declare is skipped by capability; a
measured difference the engine declares (`stridelab_register_known_differences`) is checked
against its bound instead of the property's tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings

from ..core.errors import CapabilityMissing
from ..core.plant import GroundModel
from ..core.registry import host
from . import conformance
from .properties import PROPERTIES, known_difference

__all__ = ["test_conformance", "test_property"]


@pytest.mark.parametrize("ground", ["rigid", "soft"])
@pytest.mark.parametrize("check", sorted(conformance.CHECKS))
def test_conformance(plant_factory, stridelab_backend, check, ground):
    """One conformance check on one engine and ground model."""
    cls = host().backend(stridelab_backend)
    if ground == "soft" and "soft_contact" not in cls.capabilities:
        pytest.skip(f"{stridelab_backend} does not declare soft_contact")

    def make(**kw):
        return plant_factory(ground=GroundModel(ground), **kw)

    try:
        conformance.CHECKS[check](make)
    except CapabilityMissing as e:
        pytest.skip(str(e))


@pytest.mark.parametrize("name", sorted(PROPERTIES))
def test_property(plant_factory, stridelab_backend, name):
    """One cross-engine property on one engine, over hypothesis-generated examples."""
    prop = PROPERTIES[name]
    backend = stridelab_backend
    cls = host().backend(backend)
    if prop.capability and prop.capability not in cls.capabilities:
        pytest.skip(f"{backend} does not declare {prop.capability}")
    known = known_difference(name, backend)
    worst = []

    # derandomized and without shrinking: every example costs a simulation, and a failing
    # one is reported with the measured figure and its detail, which is what one debugs
    @settings(
        max_examples=prop.max_examples,
        deadline=None,
        derandomize=True,
        phases=[Phase.explicit, Phase.generate],
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    )
    @given(prop.strategy(plant_factory().robot))
    def check(example):
        m = prop.check(plant_factory, example)
        worst.append(m.discrepancy)
        if known is None:
            assert m.passed, (
                f"{name} on {backend}: {m.discrepancy:.3e} > {m.tolerance:.1e} "
                f"({prop.reason}): {m.detail}"
            )

    check()
    if known is not None:
        bound, why = known
        measured = float(np.max(worst))
        print(f"{name} on {backend}: measured {measured:.3g} (known difference: {why})")
        assert measured <= bound, f"{name} on {backend}: {measured:.3g} > {bound} ({why})"
