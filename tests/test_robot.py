"""Robot parameters: validation, TOML round trip, and the URDF's mass properties."""

from __future__ import annotations

import copy
import dataclasses
import json
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.core.errors import InvalidInput, InvalidParameter
from stridelab.core.models import FloatingModel
from stridelab.core.robot import JOINT_NAMES, Body, RobotParams


def test_paper_lengths():
    r = RobotParams()
    assert (r.thigh_length, r.shin_length, r.hip_width) == (0.392, 0.392, 0.190)
    assert (r.ankle_height, r.foot_length, r.foot_width) == (0.05925, 0.207, 0.08)


def test_urdf_mass_and_inertia_equal_parameters():
    r = RobotParams()
    root = ET.fromstring(r.urdf())
    links = {ln.get("name"): ln for ln in root.findall("link")}
    expect = {
        "torso": r.torso,
        "right_thigh": r.thigh,
        "left_shin": r.shin,
        "left_foot": r.foot,
        "right_hip_roll_link": r.housing,
    }
    for name, body in expect.items():
        inert = links[name].find("inertial")
        assert float(inert.find("mass").get("value")) == body.mass
        i = inert.find("inertia")
        assert (float(i.get("ixx")), float(i.get("iyy")), float(i.get("izz"))) == body.inertia
        com = [float(x) for x in inert.find("origin").get("xyz").split()]
        assert tuple(com) == body.com
    # the model Pinocchio builds from the URDF carries the same numbers (exact: parsed floats
    # are written with repr, which round-trips)
    fm = FloatingModel(r)
    assert fm.mass == pytest.approx(r.total_mass, rel=1e-15)
    thigh = fm.model.inertias[fm.model.getJointId("right_hip_pitch")]
    assert thigh.mass == r.thigh.mass
    np.testing.assert_array_equal(thigh.lever, r.thigh.com)
    np.testing.assert_array_equal(np.diag(thigh.inertia), r.thigh.inertia)


def test_urdf_has_canonical_joints_and_sole_collision_boxes():
    r = RobotParams()
    root = ET.fromstring(r.urdf())
    names = [j.get("name") for j in root.findall("joint")]
    assert tuple(names) == JOINT_NAMES
    for side in ("right", "left"):
        foot = [ln for ln in root.findall("link") if ln.get("name") == f"{side}_foot"][0]
        box = foot.find("collision/geometry/box").get("size").split()
        assert [float(b) for b in box] == [r.foot_length, r.foot_width, r.sole_thickness]
    # legs have no other collision geometry (the torso does, for fall detection)
    colliders = {ln.get("name") for ln in root.findall("link") if ln.find("collision") is not None}
    assert colliders == {"torso", "right_foot", "left_foot"}


def test_zero_posture_soles_flat_on_ground():
    r = RobotParams()
    fm = FloatingModel(r)
    from stridelab.core.state import RobotState

    s = RobotState.standing(r)
    for side, y in (("right", -r.hip_width / 2), ("left", r.hip_width / 2)):
        c = fm.sole_corners(s, side)
        np.testing.assert_allclose(c[:, 2], 0.0, atol=1e-15)  # round-off of a 0.84 m sum
        np.testing.assert_allclose(c.mean(axis=0)[:2], [0.0, y], atol=1e-15)


def test_toml_round_trip(tmp_path):
    r = dataclasses.replace(RobotParams(), thigh=Body(3.5, (0.0, 0.0, -0.16), (0.05, 0.05, 0.004)))
    p = tmp_path / "robot.toml"
    r.save_toml(p)
    assert RobotParams.load_toml(p) == r


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"thigh_length": 0.0}, "thigh_length"),
        ({"shin_length": -0.1}, "shin_length"),
        ({"foot_width": -0.01}, "foot_width"),
        ({"torso": Body(0.0, (0, 0, 0), (1, 1, 1))}, "torso.mass"),
        ({"shin": Body(1.0, (0, 0, 0), (0.1, 0.1, 0.3))}, "shin.inertia"),
        ({"foot": Body(1.0, (0, 0, 0), (0.1, -0.1, 0.1))}, "foot.inertia[1]"),
        ({"thigh_length": True}, "thigh_length"),
        ({"name": 'x"/><robot name="y'}, "name"),
    ],
)
def test_invalid_parameters_name_the_field(change, field):
    with pytest.raises(InvalidParameter) as e:
        dataclasses.replace(RobotParams(), **change)
    assert e.value.field == field
    assert field in str(e.value)


def test_unknown_toml_field_lists_valid(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("thigh_lenght = 0.4\n")
    with pytest.raises(InvalidInput, match="thigh_lenght.*valid:.*thigh_length"):
        RobotParams.load_toml(p)


def test_unreadable_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("this is = not [toml\n")
    with pytest.raises(InvalidInput, match="not valid TOML"):
        RobotParams.load_toml(p)


def test_total_mass_is_a_few_tens_of_kg():
    assert 20.0 <= RobotParams().total_mass <= 60.0
    assert pin.__version__  # the model builder is Pinocchio's


# ---------------------------------------------------------------- robot TOML by type and value
#: hostile parameter files (issue 18) and the field each must be refused for
HOSTILE_TOML = [
    ("limits = 5\n", "limits"),
    ('[limits]\neffort = "abc"\n', "limits.effort"),
    ("[limits]\neffort = nan\n", "limits.effort"),
    ("[limits]\nvelocity = -inf\n", "limits.velocity"),
    ("[limits]\nknee = [0.1]\n", "limits.knee"),
    ("[limits]\nknee = [0.1, true]\n", "limits.knee[1]"),
    ("[limits]\nknee = [2.0, 1.0]\n", "limits.knee"),
    ("[limits]\nkneee = [0.0, 1.0]\n", "limits.kneee"),
    ("thigh_length = true\n", "thigh_length"),
    ('thigh_length = "0.4"\n', "thigh_length"),
    ("thigh_length = [0.4]\n", "thigh_length"),
    ("thigh_length = 1e300\n", "thigh_length"),
    ("ankle_to_sole_x = nan\n", "ankle_to_sole_x"),
    ("thigh = 3.2\n", "thigh"),
    ("[thigh]\nmass = 3.2\ncom = [0, 0]\ninertia = [0.04, 0.04, 0.004]\n", "thigh.com"),
    ("[thigh]\nmass = 3.2\ncom = [0, 0, -0.17]\n", "thigh"),
    ("[thigh]\nmass = false\ncom = [0, 0, -0.17]\ninertia = [0.04, 0.04, 0.004]\n", "thigh.mass"),
    (
        "[thigh]\nmass = 3.2\ncom = [0, 0, -0.17]\ninertia = [0.04, 0.04, 0.004]\ncolor = 1\n",
        "thigh.color",
    ),
    ('name = "a<b"\n', "name"),
    ('name = "x\\" foo=\\"y"\n', "name"),
    ("name = 7\n", "name"),
    ('"a\\nb" = 1\n', "'a\\nb'"),
    ('name = ""\n', "name"),
]


@pytest.mark.parametrize(("text", "field"), HOSTILE_TOML)
def test_hostile_toml_is_one_line_naming_the_field(tmp_path, text, field):
    p = tmp_path / "robot.toml"
    p.write_text(text)
    with pytest.raises(InvalidParameter) as e:
        RobotParams.load_toml(p)
    assert e.value.field == field
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"invalid parameter {field}=")
    assert "must" in msg or "valid:" in msg or "needs" in msg  # says what is valid


def test_unknown_field_names_the_valid_ones():
    with pytest.raises(InvalidParameter, match=r"limits\.efort=.*valid: .*effort, hip_pitch"):
        RobotParams.from_dict({"limits": {"efort": 1.0}})


def test_a_partial_limits_table_keeps_the_other_defaults():
    r = RobotParams.from_dict({"limits": {"effort": 80, "knee": [0.0, 2.0]}})
    assert r.limits.effort == 80.0 and r.limits.knee == (0.0, 2.0)
    assert r.limits.hip_yaw == RobotParams().limits.hip_yaw


def test_default_robot_round_trips_through_its_dict():
    assert RobotParams.from_dict(json.loads(json.dumps(RobotParams().to_dict()))) == RobotParams()


# Property tests: any TOML-able table either loads or is refused with InvalidParameter, and
# every robot that loads gives a URDF that XML and Pinocchio's URDF parser both read, with
# the robot's mass.
_DEFAULT = json.loads(json.dumps(RobotParams().to_dict()))
_KEYS = sorted(set(_DEFAULT) | {"mass", "com", "inertia", "effort", "velocity", "knee"})
_toml_scalar = st.one_of(
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.floats(),
    st.text(max_size=12),
    st.sampled_from([0.0, 1.0, -1.0, 1e-3, 0.5]),
)
_toml_value = st.recursive(
    _toml_scalar,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(st.sampled_from(_KEYS) | st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)


def _leaves(d, path=()):
    """Every path into the default table (its dicts' keys and its lists' indices)."""
    yield path
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _leaves(v, (*path, i))


_PATHS = [p for p in _leaves(_DEFAULT) if p]


@st.composite
def robot_tables(draw):
    """The default robot's table with a few of its entries replaced (by any TOML value, or a
    number near the old one), removed, or joined by a new key; or any table at all."""
    if draw(st.integers(0, 4)) == 0:
        return draw(
            st.dictionaries(st.sampled_from(_KEYS) | st.text(max_size=6), _toml_value, max_size=5)
        )
    d = copy.deepcopy(_DEFAULT)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(_PATHS))
        node = d
        try:
            for k in path[:-1]:
                node = node[k]
            old = node[path[-1]]
        except (KeyError, IndexError, TypeError):  # an earlier change removed the way there
            continue
        how = draw(st.sampled_from(["value", "scale", "delete", "add"]))
        if how == "value":
            node[path[-1]] = draw(_toml_value)
        elif how == "scale" and isinstance(old, float):
            node[path[-1]] = old * draw(st.floats(-3, 3))
        elif how == "delete" and isinstance(node, dict):
            del node[path[-1]]
        elif how == "add" and isinstance(node, dict):
            node[draw(st.text(max_size=6))] = draw(_toml_value)
    return d


def _check_urdf(robot: RobotParams) -> None:
    text = robot.urdf()
    root = ET.fromstring(text)
    assert root.tag == "robot" and root.get("name") == robot.name
    model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
    assert model.nq == 7 + len(JOINT_NAMES) and model.nv == 6 + len(JOINT_NAMES)
    # the same masses summed in another order: a few ulps of 27.8 kg
    assert pin.computeTotalMass(model) == pytest.approx(robot.total_mass, rel=1e-12)


@settings(max_examples=150, deadline=None)
@given(robot_tables())
def test_any_table_loads_or_is_one_invalid_parameter(d):
    try:
        robot = RobotParams.from_dict(d)
    except InvalidParameter as e:
        assert "\n" not in str(e) and str(e).startswith(f"invalid parameter {e.field}=")
        return
    _check_urdf(robot)


@settings(max_examples=30, deadline=None)
@given(robot_tables())
def test_any_toml_file_loads_or_is_one_invalid_parameter(tmp_path_factory, d):
    p = tmp_path_factory.mktemp("toml") / "robot.toml"
    p.write_text(tomli_w.dumps(d))
    try:
        robot = RobotParams.load_toml(p)
    except InvalidParameter:
        return
    assert robot == RobotParams.from_dict(d)
    _check_urdf(robot)


@st.composite
def valid_robot_tables(draw):
    """Tables that are valid by construction: lengths in (0, 10] m, a sole no thicker than
    the ankle height, inertias of real bodies (sums of second moments), ordered limits."""
    pos = st.floats(1e-3, 10.0)
    d: dict = {
        f: draw(pos)
        for f in ("thigh_length", "shin_length", "hip_width", "foot_length", "foot_width")
    }
    d["ankle_height"] = draw(pos)
    d["sole_thickness"] = d["ankle_height"] * draw(st.floats(1e-3, 1.0))
    d["ankle_to_sole_x"] = draw(st.floats(-10.0, 10.0))
    for b in ("torso", "thigh", "shin", "foot", "housing"):
        a, bb, c = (draw(st.floats(1e-6, 3e3)) for _ in range(3))  # second moments, kg m²
        d[b] = {
            "mass": draw(st.floats(1e-3, 1e4)),
            "com": [draw(st.floats(-10.0, 10.0)) for _ in range(3)],
            "inertia": [bb + c, a + c, a + bb],
        }
    lim: dict = {}
    for jn in (
        "hip_yaw",
        "hip_roll",
        "hip_pitch",
        "knee",
        "ankle_pitch",
        "ankle_roll",
        "ankle_yaw",
    ):
        lo = draw(st.floats(-6.0, 6.0))
        lim[jn] = [lo, min(lo + draw(st.floats(1e-3, 6.0)), 2 * np.pi)]
    lim["effort"], lim["velocity"] = draw(st.floats(1e-3, 1e6)), draw(st.floats(1e-3, 1e4))
    d["limits"] = lim
    d["name"] = draw(st.from_regex(r"[A-Za-z_][A-Za-z0-9_.-]{0,20}", fullmatch=True))
    return d


@settings(max_examples=40, deadline=None)
@given(valid_robot_tables())
def test_every_valid_table_loads_and_its_urdf_parses(d):
    robot = RobotParams.from_dict(d)
    assert robot.name == d["name"] and robot.limits.knee == tuple(d["limits"]["knee"])
    _check_urdf(robot)


@pytest.mark.parametrize("path", ["/dev/zero", "dir", "big"])
def test_a_parameter_file_that_is_no_small_regular_file_is_refused(tmp_path, path):
    """/dev/zero would be read forever, a FIFO would block: one line instead."""
    if path == "dir":
        path = tmp_path
    elif path == "big":
        path = tmp_path / "big.toml"
        path.write_text("# " + "x" * (1 << 20) + "\n")
    with pytest.raises(InvalidInput, match="not a regular file|bytes; at most"):
        RobotParams.load_toml(path)
