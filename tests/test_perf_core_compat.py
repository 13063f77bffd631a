"""The public API the performance change (c906205..) altered, kept working: a user's
`StanceLift` built from a `FloatingModel` sees the loop's heights; `FootContact` rejects half
an array report, holds read-only point arrays on every engine, has `replace` and loads the
dataclass's pickles; `Recorder.freeze` takes a `FloatingModel` as before; DART's state holds
arrays nothing else does."""

from __future__ import annotations

import base64
import pickle

import numpy as np
import pytest

import stridelab.analysis.walking as walking
import stridelab.core.simulation as simulation
from stridelab.core.guards import FootKinematics, StanceLift, Touchdown
from stridelab.core.models import FloatingModel
from stridelab.core.plant import ContactPoint, FootContact
from stridelab.core.robot import N_JOINTS, SIDES, RobotParams
from stridelab.core.state import RobotState
from stridelab.core.trajectory import Recorder

ROBOT = RobotParams()
FM = FloatingModel(ROBOT)
P = np.array([[0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
N = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
F = np.array([[1.0, 0.0, 10.0], [0.0, -1.0, 20.0]])


class _Logged(StanceLift):
    """A StanceLift that logs the stance heights it saw at each tick it was asked."""

    def __init__(self, *args) -> None:
        super().__init__(*args)
        self.log: dict[float, np.ndarray] = {}

    def check(self, tick):
        end = super().check(tick)
        self.log[tick.t] = self.heights(tick.stance).copy()
        return end


def test_users_stance_lift_from_a_model_sees_the_loops_heights(monkeypatch):
    """``StanceLift(model, max_lift, touchdown)`` as before the shared pass, given to
    ``simulate(guards=...)`` of one walking step on pinocchio: at every tick both were asked,
    its heights are the loop's own guard's to the last bit (not the NaN it starts with), and
    ``heights(state, side)`` still answers for a state."""
    loop_guards: list[_Logged] = []

    def loop_lift(*args):
        loop_guards.append(_Logged(*args))
        return loop_guards[-1]

    user = _Logged(FloatingModel(ROBOT), 1.0, Touchdown(14.0, 0.05, 3, 0.03))
    assert user.owns_kinematics and np.isnan(user.heights("right")).all()
    real = walking.simulate

    def with_user_guard(*args, **kw):
        return real(*args, **{**kw, "guards": [*kw.get("guards", ()), user]})

    monkeypatch.setattr(simulation, "StanceLift", loop_lift)
    monkeypatch.setattr(walking, "simulate", with_user_guard)
    r = walking.walk("pinocchio", "wang2012", 1)
    assert r.metrics["steps_completed"] == 1
    (loop,) = loop_guards
    assert not loop.owns_kinematics and isinstance(loop.kinematics, FootKinematics)
    common = sorted(set(loop.log) & set(user.log))
    assert len(common) > 500
    for t in common:
        assert np.array_equal(user.log[t], loop.log[t]) and np.isfinite(user.log[t]).all()
    end = r.sim.end_state
    for side in SIDES:
        np.testing.assert_allclose(
            user.heights(end, side), FM.sole_corners(end, side)[:, 2], rtol=0, atol=1e-15
        )


def test_foot_contact_rejects_half_an_array_report():
    z6, z3 = np.zeros(6), np.zeros(3)
    with pytest.raises(ValueError, match="all three"):
        FootContact("left", True, z6, z3, positions=P)
    with pytest.raises(ValueError, match="all three"):
        FootContact("left", True, z6, z3, positions=P, normals=N)
    with pytest.raises(ValueError, match="all three"):
        FootContact("left", True, z6, z3, forces=F)
    with pytest.raises(ValueError, match="k x 3"):
        FootContact("left", True, z6, z3, positions=P[:, :2], normals=N, forces=F)
    with pytest.raises(ValueError, match="differ in length"):
        FootContact("left", True, z6, z3, positions=P, normals=N[:1], forces=F)
    # lists are converted to float arrays; a float k x 3 ndarray is taken as it is
    a = FootContact("left", True, z6, z3, positions=P.tolist(), normals=N, forces=[[0, 0, 1]] * 2)
    assert a.positions.dtype == float and a.forces.dtype == float and a.normals is N
    # a generator of points still works, in the constructor and in from_points
    pts = a.points
    b = FootContact("left", True, z6, z3, (q for q in pts))
    assert b.points == pts and b.n_points == 2
    c = FootContact.from_points("left", z3, (q for q in pts))
    assert c.n_points == 2 and c.wrench[2] == 2.0


@pytest.mark.parametrize("backend", ["pinocchio", "pybullet", "dart"])
def test_contact_point_arrays_are_read_only_on_every_engine(backend, standing):
    with standing(backend) as p:
        c = p.foot_contacts()
        for sd in SIDES:
            f = c[sd]
            assert f.n_points > 0
            for name in ("positions", "normals", "forces"):
                arr = getattr(f, name)
                assert not arr.flags.writeable
                with pytest.raises(ValueError, match="read-only"):
                    arr[0, 0] = 9.0
            assert not f.points[0].force.flags.writeable
    # arrays built from points are read-only too
    pts = (ContactPoint(P[0].copy(), N[0].copy(), F[0].copy()),)
    assert not FootContact.from_points("right", np.zeros(3), pts).forces.flags.writeable


def test_replace_gives_what_dataclasses_replace_gave():
    a = FootContact("left", True, np.arange(6.0), np.zeros(3), positions=P, normals=N, forces=F)
    b = a.replace(in_contact=False)
    assert b is not a and b.side == "left" and b.in_contact is False
    assert b.wrench is a.wrench and b.positions is a.positions and b.forces is a.forces
    F2 = 2.0 * F
    c = a.replace(forces=F2, side="right")
    assert c.side == "right" and c.forces is F2 and c.positions is a.positions
    pts = (ContactPoint(P[0], N[0], F[0]),)
    d = a.replace(points=pts)
    assert d.points is pts and d.n_points == 1
    e = FootContact("right", True, np.zeros(6), np.zeros(3), pts).replace(origin=np.ones(3))
    assert e.points is pts and np.array_equal(e.origin, np.ones(3))
    with pytest.raises(TypeError):
        a.replace(bogus=1)
    with pytest.raises(ValueError, match="not both"):
        a.replace(points=pts, forces=F)


#: ``pickle.dumps`` (protocol 5) of the frozen dataclass FootContact of c906205:
#: ``FootContact("right", True, np.arange(6.0), np.zeros(3), points)``, the two points of P,
#: N, F (made by loading that commit's core/plant.py as stridelab.core.plant)
_OLD_PICKLE = base64.b64decode(
    "gASV4wIAAAAAAACMFHN0cmlkZWxhYi5jb3JlLnBsYW50lIwLRm9vdENvbnRhY3SUk5QpgZR9lCiMBHNpZGWU"
    "jAVyaWdodJSMCmluX2NvbnRhY3SUiIwGd3JlbmNolIwWbnVtcHkuX2NvcmUubXVsdGlhcnJheZSMDF9yZWNv"
    "bnN0cnVjdJSTlIwFbnVtcHmUjAduZGFycmF5lJOUSwCFlEMBYpSHlFKUKEsBSwaFlGgMjAVkdHlwZZSTlIwC"
    "ZjiUiYiHlFKUKEsDjAE8lE5OTkr/////Sv////9LAHSUYolDMAAAAAAAAAAAAAAAAAAA8D8AAAAAAAAAQAAA"
    "AAAAAAhAAAAAAAAAEEAAAAAAAAAUQJR0lGKMBm9yaWdpbpRoC2gOSwCFlGgQh5RSlChLAUsDhZRoGIlDGAAA"
    "AAAAAAAAAAAAAAAAAAAAAAAAAAAAAJR0lGKMBnBvaW50c5RoAIwMQ29udGFjdFBvaW50lJOUKYGUfZQojAhw"
    "b3NpdGlvbpRoC2gOSwCFlGgQh5RSlChLAUsDhZRoGIlDGJqZmZmZmbk/AAAAAAAAAAAAAAAAAAAAAJR0lGKM"
    "Bm5vcm1hbJRoC2gOSwCFlGgQh5RSlChLAUsDhZRoGIlDGAAAAAAAAAAAAAAAAAAAAAAAAAAAAADwP5R0lGKM"
    "BWZvcmNllGgLaA5LAIWUaBCHlFKUKEsBSwOFlGgYiUMYAAAAAAAA8D8AAAAAAAAAAAAAAAAAACRAlHSUYnVi"
    "aCYpgZR9lChoKWgLaA5LAIWUaBCHlFKUKEsBSwOFlGgYiUMYAAAAAAAAAACamZmZmZm5PwAAAAAAAAAAlHSU"
    "YmgwaAtoDksAhZRoEIeUUpQoSwFLA4WUaBiJQxgAAAAAAAAAAAAAAAAAAAAAAAAAAAAA8D+UdJRiaDdoC2gO"
    "SwCFlGgQh5RSlChLAUsDhZRoGIlDGAAAAAAAAAAAAAAAAAAA8L8AAAAAAAA0QJR0lGJ1YoaUdWIu"
)


def test_a_pickle_of_the_dataclass_loads():
    c = pickle.loads(_OLD_PICKLE)
    assert isinstance(c, FootContact) and c.side == "right" and c.in_contact is True
    assert c.n_points == 2 and isinstance(c.points[1], ContactPoint)
    assert np.array_equal(c.positions, P) and np.array_equal(c.forces, F)
    assert np.array_equal(c.wrench, np.arange(6.0)) and not c.forces.flags.writeable


def test_freeze_takes_a_floating_model_as_before():
    kin = FootKinematics(FM)
    rec = Recorder(4)
    contacts = {s: FootContact(s, True, np.arange(6.0), np.zeros(3)) for s in SIDES}
    s = FM.standing_state(np.zeros(N_JOINTS))
    for k in range(3):
        vec = s.replace(base_pos=s.base_pos + [0.01 * k, 0.0, 0.0]).as_vector()
        kin.update(vec)
        rec.add(0.001 * k, vec, np.zeros(N_JOINTS), contacts, 0, 0, None, kin)
    by_model = rec.freeze({}, FM).sole_corners
    assert by_model.any()
    assert np.array_equal(by_model, rec.freeze({}, ROBOT.sole_corners_in_foot()).sole_corners)
    for side_i, side in enumerate(SIDES):
        np.testing.assert_allclose(
            by_model[-1, side_i], FM.sole_corners(RobotState.from_vector(vec), side), atol=1e-15
        )


def test_dart_state_arrays_are_held_by_the_state_alone(standing):
    with standing("dart", 5) as p:
        p.step(np.zeros(N_JOINTS))
        s = p.state()
        assert p._after is None and not s.base_pos.flags.writeable
        assert p.state() is s
