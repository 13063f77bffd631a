"""pytest plugin (entry point ``pytest11: stridelab``): a ``plant`` fixture over backends.

A test that asks for ``plant`` runs once per selected backend::

    def test_weight_is_carried(plant):
        ...

Options: ``--stridelab-backends=pybullet,dart`` (default: every registered backend).
Marker: ``@pytest.mark.stridelab_requires("soft_contact")`` skips backends lacking it.
Fixtures: ``plant`` (a fresh plant, closed after the test), ``plant_factory`` (a callable
``make(**settings)``), ``reference_plant`` (the Pinocchio backend).
"""

from __future__ import annotations

import pytest


def pytest_addoption(parser):
    group = parser.getgroup("stridelab")
    group.addoption(
        "--stridelab-backends",
        default=None,
        help="comma-separated backends for the 'plant' fixture (default: all registered)",
    )


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "stridelab_requires(*capabilities): run only on backends that declare them"
    )
    if config.getoption("--stridelab-backends"):
        _selected(config)  # an unknown name is a usage error before collection


def _selected(config) -> list[str]:
    from stridelab.core.errors import UnknownName
    from stridelab.core.registry import available_backends

    avail = available_backends()
    opt = config.getoption("--stridelab-backends")
    if not opt:
        return avail
    chosen = [b.strip() for b in opt.split(",") if b.strip()]
    for b in chosen:
        if b not in avail:
            raise pytest.UsageError(str(UnknownName("backend", b, avail)))
    return chosen


def pytest_generate_tests(metafunc):
    if {"plant", "plant_factory"} & set(metafunc.fixturenames):
        metafunc.parametrize("stridelab_backend", _selected(metafunc.config), scope="function")


@pytest.fixture
def plant_factory(request, stridelab_backend):
    from stridelab.core.plant import PlantSettings
    from stridelab.core.registry import host, make_plant

    cls = host().backend(stridelab_backend)
    marker = request.node.get_closest_marker("stridelab_requires")
    if marker is not None:
        missing = [c for c in marker.args if c not in cls.capabilities]
        if missing:
            pytest.skip(f"{stridelab_backend} lacks {', '.join(missing)}")
    made = []

    def make(**settings):
        p = make_plant(stridelab_backend, settings=PlantSettings(**settings))
        made.append(p)
        return p

    yield make
    for p in made:
        p.close()


@pytest.fixture
def plant(plant_factory):
    return plant_factory()


@pytest.fixture
def reference_plant():
    from stridelab.core.registry import make_plant

    p = make_plant("pinocchio")
    yield p
    p.close()
