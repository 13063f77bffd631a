"""The lean contact reports (issue 14, item 3): `FootContact` holds the per-point report as
arrays and builds `ContactPoint` objects only when `points` is read; PyBullet answers
`foot_contacts` and `body_contacts` from one contact query; DART's state is built once per
step from the numbers its finite check read."""

from __future__ import annotations

import pickle

import numpy as np
import pybullet as pb
import pytest

from stridelab.core.plant import ContactPoint, FootContact, PlantSettings
from stridelab.core.registry import make_plant
from stridelab.core.robot import N_JOINTS, SIDES, RobotParams
from stridelab.core.state import RobotState

ROBOT = RobotParams()


def test_points_and_arrays_are_two_views_of_one_report():
    P = np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
    N = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    F = np.array([[1.0, 0.0, 10.0], [0.0, -1.0, 20.0]])
    a = FootContact("left", True, np.arange(6.0), np.zeros(3), positions=P, normals=N, forces=F)
    assert a.n_points == 2 and a._points is None  # nothing built yet
    pts = a.points
    assert all(isinstance(q, ContactPoint) for q in pts) and a.points is pts  # built once
    assert np.array_equal([q.position for q in pts], P)
    assert [q.normal_force for q in pts] == [10.0, 20.0]
    b = FootContact.from_points("left", np.zeros(3), pts)
    assert b.n_points == 2
    for name in ("positions", "normals", "forces"):
        assert np.array_equal(getattr(b, name), getattr(a, name))
    # the wrench of from_points: Σ f and Σ r × f about the origin (r × f by hand)
    assert np.array_equal(b.wrench, [1.0, -1.0, 30.0, 2.0, -1.0, 0.0])
    empty = FootContact("right", False, np.zeros(6), np.zeros(3))
    assert empty.points == () and empty.n_points == 0 and empty.positions.shape == (0, 3)
    with pytest.raises(AttributeError, match="immutable"):
        a.in_contact = False
    c = pickle.loads(pickle.dumps(a))
    assert c.side == "left" and np.array_equal(c.forces, F) and np.array_equal(c.wrench, a.wrench)
    with pytest.raises(ValueError, match="not both"):
        FootContact("left", True, np.zeros(6), np.zeros(3), pts, positions=P, normals=N, forces=F)


@pytest.mark.parametrize("backend", ["pybullet", "dart"])
def test_engine_report_arrays_sum_to_its_wrench(backend, standing):
    """Each engine builds the arrays and sums the wrench itself; `from_points` over the
    points built from those arrays gives the same wrench to round-off (the two sum the same
    terms in another order: 1e-12 of the 136 N a sole carries)."""
    with standing(backend) as p:
        c = p.foot_contacts()
        for sd in SIDES:
            f = c[sd]
            assert f.in_contact and f.n_points == 4 and f.positions.shape == (4, 3)
            ref = FootContact.from_points(sd, f.origin, f.points)
            assert np.allclose(ref.wrench, f.wrench, rtol=0, atol=1e-12 * 136.0)
            assert np.allclose(f.normals, [0.0, 0.0, 1.0], rtol=0, atol=1e-12)
        total = sum(c[sd].force[2] for sd in SIDES)
        # standing still: the soles carry the weight (the PD's sag leaves 1e-3 of it moving)
        assert total == pytest.approx(ROBOT.total_mass * 9.81, rel=1e-3)


def test_pybullet_one_query_serves_feet_and_body(monkeypatch):
    """A robot lying on its back: the torso touches, and the feet's report does not depend on
    the order in which the two are asked; one engine query per step serves both."""
    queries = []
    real = pb.getContactPoints

    def counted(*args, **kw):  # the real engine call, counted
        queries.append(args)
        return real(*args, **kw)

    monkeypatch.setattr(pb, "getContactPoints", counted)
    half = np.sqrt(0.5)
    lying = RobotState.standing(ROBOT, base_pos=(0.0, 0.0, 0.12)).replace(
        base_quat=(0.0, half, 0.0, half)  # torso axis along x, on the ground
    )
    answers = []
    for body_first in (False, True):
        with make_plant("pybullet", ROBOT, PlantSettings()) as p:
            p.reset(lying)
            for _ in range(100):
                p.step(np.zeros(N_JOINTS))
            queries.clear()
            if body_first:
                body = p.body_contacts()
                feet = p.foot_contacts()
            else:
                feet = p.foot_contacts()
                body = p.body_contacts()
            assert p.body_contacts() == body and p.foot_contacts() is feet
            assert len(queries) == 1
            answers.append((body, [feet[sd].wrench.copy() for sd in SIDES]))
    assert "torso" in answers[0][0] and answers[0][0] == answers[1][0]
    assert all(np.array_equal(a, b) for a, b in zip(answers[0][1], answers[1][1], strict=True))


def test_dart_state_is_read_once_per_step_and_follows_resets(standing):
    with standing("dart", 20) as p:
        s = p.state()
        assert p.state() is s  # one state per step
        p.step(np.zeros(N_JOINTS))
        s2 = p.state()
        assert s2 is not s and not np.array_equal(s2.as_vector(), s.as_vector())
        assert not s2.q.flags.writeable and not s2.base_pos.flags.writeable
        p.reset(s)
        assert p.state() is not s and p.state().allclose(s, atol=1e-15)


def test_pinocchio_trusted_contacts_are_what_the_checked_constructor_builds(standing):
    """The Pinocchio plant builds its contacts with `FootContact.trusted` (no checks): each
    is, field for field and bit for bit, what ``FootContact(...)`` builds from the same
    arrays, read-only and immutable like it; a sole in the air has no points."""
    with standing("pinocchio") as p:
        for lifted in (False, True):
            if lifted:  # the robot 5 cm up: both soles in the air this tick
                s = p.state()
                p.reset(s.replace(base_pos=s.base_pos + [0.0, 0.0, 0.05]))
                p.step(np.zeros(N_JOINTS))
            c = p.foot_contacts()
            for sd in SIDES:
                f = c[sd]
                ref = FootContact(
                    sd,
                    f.in_contact,
                    f.wrench,
                    f.origin,
                    positions=f.positions.copy(),
                    normals=f.normals.copy(),
                    forces=f.forces.copy(),
                )
                assert f.in_contact == ref.in_contact == (f.n_points > 0)
                # standing, the Lemke solution may leave one of the 4 corners unloaded
                assert f.n_points == ref.n_points and (f.n_points == 0) == lifted
                assert lifted or f.n_points >= 3
                for name in ("positions", "normals", "forces"):
                    a, b = getattr(f, name), getattr(ref, name)
                    assert a.shape == b.shape and np.array_equal(a, b)
                    assert not a.flags.writeable
                assert [q.normal_force for q in f.points] == [q.normal_force for q in ref.points]
                assert not f.wrench.flags.writeable and not f.origin.flags.writeable
                with pytest.raises(AttributeError, match="immutable"):
                    f.in_contact = True
