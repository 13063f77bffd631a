"""The conformance suite on every selected backend (``--stridelab-backends``, default all),
rigid and (where declared) soft ground, through the ``plant_factory`` fixture: the tests are
`stridelab.testing.suite`'s, which a plugin engine's own suite imports the same way.

A backend that fails to load fails here (all three engines are dependencies of stridelab);
a check needing a capability the backend does not declare is skipped with that reason.
"""

from __future__ import annotations

import pytest

from stridelab.core.plant import FootContact, PlantSettings
from stridelab.core.registry import host, make_plant
from stridelab.core.robot import RobotParams
from stridelab.testing import conformance
from stridelab.testing.suite import test_conformance  # noqa: F401 - collected here


def _edge_only_factory():
    """A Pinocchio plant that reports only the two front-most contact points of each sole:
    an engine that leaves a flat sole standing on an edge."""
    cls = host().backend("pinocchio")

    class EdgeOnly(cls):
        name = "edge-only"

        def foot_contacts(self):
            out = {}
            for side, c in super().foot_contacts().items():
                pts = tuple(sorted(c.points, key=lambda p: -p.position[0]))[:2]
                out[side] = FootContact.from_points(side, c.origin, pts) if pts else c
            return out

    return lambda **kw: EdgeOnly(RobotParams(), PlantSettings(**kw))


def test_walk_grade_catches_a_sole_reported_on_an_edge():
    with pytest.raises(AssertionError, match="contact points"):
        conformance.check_walk_grade(_edge_only_factory())


def test_walk_grade_on_the_reference_engine():
    """Measured: the landing is flat within 1 tick, and the loaded sole keeps at least 3
    points (an LCP vertex: 3 of 4 corners carry a resting sole; pybullet and dart report 4)."""
    r = conformance.check_walk_grade(
        lambda **kw: make_plant("pinocchio", settings=PlantSettings(**kw)))
    assert r["ticks_to_flat"] <= 1 and r["fewest_points"] >= 3
