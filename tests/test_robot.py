"""Robot parameters: validation, TOML round trip, and the URDF's mass properties."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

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
    expect = {"torso": r.torso, "right_thigh": r.thigh, "left_shin": r.shin,
              "left_foot": r.foot, "right_hip_roll_link": r.housing}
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
        ({"foot": Body(1.0, (0, 0, 0), (0.1, -0.1, 0.1))}, "foot.inertia"),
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
