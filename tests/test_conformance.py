"""The conformance suite on every selected backend (``--stridelab-backends``, default all),
rigid and (where declared) soft ground, through the ``plant_factory`` fixture: the tests are
`stridelab.testing.suite`'s, which a plugin engine's own suite imports the same way.

A backend that fails to load fails here (all three engines are dependencies of stridelab);
a check needing a capability the backend does not declare is skipped with that reason.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.core.errors import InvalidParameter
from stridelab.core.plant import FootContact, OptionSpec, PlantSettings, resolve_torque_limit
from stridelab.core.registry import host, make_plant
from stridelab.core.robot import RobotParams
from stridelab.core.state import RobotState
from stridelab.testing import conformance
from stridelab.testing import strategies as sls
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
        lambda **kw: make_plant("pinocchio", settings=PlantSettings(**kw))
    )
    assert r["ticks_to_flat"] <= 1 and r["fewest_points"] >= 3


# ---------------------------------------------------------------------- torque limits
def test_torque_limit_catches_an_engine_that_clips_on_its_own():
    """An engine that applies its own tighter limit (here 100 N m, as an engine honouring a
    URDF effort of its own would) is caught by the acceleration it produces."""
    cls = host().backend("pinocchio")

    class OwnClip(cls):
        name = "own-clip"

        def _step(self, torques):
            super()._step(np.clip(torques, -100.0, 100.0))

    with pytest.raises(AssertionError, match="joint accelerations differ"):
        conformance.check_torque_limit(lambda **kw: OwnClip(RobotParams(), PlantSettings(**kw)))


@pytest.mark.parametrize(
    "bad",
    [
        "robots",
        "",
        -1.0,
        0.0,
        float("nan"),
        float("inf"),
        True,
        (150.0,) * 13,
        (150.0,) * 13 + (-1.0,),
        "150",
        [1, "a"] * 7,
    ],
)
def test_torque_limit_setting_is_validated_in_one_line(bad):
    with pytest.raises(InvalidParameter) as e:
        PlantSettings(torque_limit=bad)
    msg = str(e.value)
    assert "\n" not in msg and 'valid: "robot"' in msg and '"none"' in msg


def test_torque_limit_setting_forms():
    robot = RobotParams()
    assert PlantSettings().torque_limit == "robot"
    assert np.array_equal(resolve_torque_limit("robot", robot), np.full(14, robot.limits.effort))
    assert np.all(np.isinf(resolve_torque_limit("none", robot)))
    assert PlantSettings(torque_limit=80).torque_limit == 80.0
    per = PlantSettings(torque_limit=np.arange(1.0, 15.0)).torque_limit
    assert per == tuple(np.arange(1.0, 15.0)) and hash(PlantSettings(torque_limit=per))


def test_a_plugin_engine_overriding_step_is_limited_too():
    """A plugin written against the interface before `_step` (it overrides `step` itself)
    still has every command saturated by the base class."""
    from stridelab.core.plant import Plant

    inner = make_plant("pinocchio")
    got = []

    class Legacy(Plant):
        name = "legacy"

        def reset(self, state):
            inner.reset(state)

        def step(self, torques):
            got.append(np.array(torques))
            inner.step(torques)

        def state(self):
            return inner.state()

        def foot_contacts(self):
            return inner.foot_contacts()

        @property
        def time(self):
            return inner.time

    p = Legacy(RobotParams(), PlantSettings())
    cmd = np.zeros(14)
    cmd[3] = 400.0
    p.step(cmd)
    assert got[0][3] == 150.0 and p.saturated[3] and p.saturated.sum() == 1
    assert p.applied_torques[3] == 150.0
    inner.close()


@pytest.fixture(scope="module")
def limited_plants():
    """One in-the-air Pinocchio plant per limit setting (made on first use, closed after)."""
    made: dict = {}

    def get(setting):
        if setting not in made:
            made[setting] = make_plant("pinocchio", settings=PlantSettings(torque_limit=setting))
        return made[setting]

    yield get
    for p in made.values():
        p.close()


@settings(max_examples=40, deadline=None)
@given(setting=sls.torque_limits(), cmd=sls.torques(450.0))
def test_step_applies_the_clip_and_records_it(limited_plants, setting, cmd):
    """For any limit setting and command, `step` applies exactly sign(τ) min(|τ|, limit),
    reports it, and flags exactly the joints commanded beyond their limit; a command within
    the limits reaches the engine unchanged (bit for bit)."""
    p = limited_plants(setting)
    p.reset(RobotState.standing(p.robot, base_pos=(0.0, 0.0, 2.0)))
    lim = resolve_torque_limit(setting, p.robot)
    p.step(cmd)
    assert np.array_equal(p.applied_torques, np.sign(cmd) * np.minimum(np.abs(cmd), lim))
    assert np.array_equal(p.saturated, np.abs(cmd) > lim)
    if not p.saturated.any():
        assert np.array_equal(p.applied_torques, cmd)
    assert not p.applied_torques.flags.writeable and not p.saturated.flags.writeable


# ---------------------------------------------------------------------- the options table
@settings(max_examples=60, deadline=None)
@given(
    low=st.floats(-1e3, 1e3),
    width=st.floats(0.0, 1e3),
    value=st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(-2000, 2000),
        st.booleans(),
        st.text(max_size=3),
        st.none(),
    ),
)
def test_option_spec_accepts_exactly_its_range(low, width, value):
    """A "float" row accepts a finite real number (not a bool) in [low, high], and None only
    when nullable; anything else is one line naming the option and the range."""
    high = low + width
    for nullable in (False, True):
        spec = OptionSpec("knob", "float", low, "a knob", low=low, high=high, nullable=nullable)
        ok = (value is None and nullable) or (
            isinstance(value, int | float)
            and not isinstance(value, bool)
            and np.isfinite(value)
            and low <= value <= high
        )
        if ok:
            spec.check(value)
        else:
            with pytest.raises(InvalidParameter) as e:
                spec.check(value)
            msg = str(e.value)
            assert "options.knob" in msg and "\n" not in msg and f"{low:g}" in msg


def test_option_spec_choices_and_bools():
    c = OptionSpec("mode", "choice", "a", "a mode", choices=("a", "b"))
    c.check("b")
    with pytest.raises(InvalidParameter, match="options.mode=.*valid: a, b"):
        c.check("c")
    b = OptionSpec("flag", "bool", True, "a flag")
    b.check(False)
    for bad in (1, "True", None):
        with pytest.raises(InvalidParameter, match="options.flag.*True or False"):
            b.check(bad)
    with pytest.raises(ValueError):
        OptionSpec("x", "vector", None, "no such kind")
