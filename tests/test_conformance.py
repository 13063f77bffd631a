"""The conformance suite run on every built-in backend, rigid and (where declared) soft ground.

A backend that fails to load fails here (all three engines are dependencies of stridelab);
a check needing a capability the backend does not declare is skipped with that reason.
"""

from __future__ import annotations

import pytest

from stridelab.core.errors import CapabilityMissing
from stridelab.core.plant import GroundModel, PlantSettings
from stridelab.core.registry import host, make_plant
from stridelab.testing import conformance

BACKENDS = ("pybullet", "dart", "pinocchio")


def _variants():
    for b in BACKENDS:
        yield pytest.param((b, "rigid"), id=f"{b}-rigid")
        yield pytest.param((b, "soft"), id=f"{b}-soft")


@pytest.fixture(params=list(_variants()))
def factory(request):
    backend, ground = request.param
    cls = host().backend(backend)
    if ground == "soft" and "soft_contact" not in cls.capabilities:
        pytest.skip(f"{backend} does not declare soft_contact")

    def make(**kw):
        return make_plant(backend, settings=PlantSettings(ground=GroundModel(ground), **kw))

    return make


@pytest.mark.parametrize("check", sorted(conformance.CHECKS))
def test_conformance(factory, check):
    try:
        conformance.CHECKS[check](factory)
    except CapabilityMissing as e:
        pytest.skip(str(e))
