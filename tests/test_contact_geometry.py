"""ZMP from a wrench equals the centre of pressure of the point forces that make it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stridelab.core.contact_geometry import cop_from_points, wrench_about, zmp_from_wrench
from stridelab.core.errors import InvalidInput
from stridelab.core.plant import ContactPoint, FootContact

coord = st.floats(-0.2, 0.2)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(coord, coord, st.floats(0.1, 100), st.floats(-30, 30), st.floats(-30, 30)),
        min_size=1,
        max_size=8,
    ),
    st.tuples(coord, coord),
)
def test_zmp_equals_cop_of_coplanar_point_forces(pts, origin_xy):
    pos = np.array([[x, y, 0.0] for x, y, *_ in pts])
    frc = np.array([[fx, fy, fz] for *_, fz, fx, fy in pts])
    origin = np.array([origin_xy[0], origin_xy[1], 0.0])
    points = tuple(ContactPoint(p, np.array([0, 0, 1.0]), f) for p, f in zip(pos, frc, strict=True))
    fc = FootContact.from_points("right", origin, points)
    # tolerance: a handful of products of O(100) numbers; relative round-off 1e-12
    np.testing.assert_allclose(
        zmp_from_wrench(fc.wrench, origin),
        cop_from_points(pos, frc),
        atol=1e-12 * (1 + np.abs(frc).sum()),
    )


def test_wrench_about_moves_the_moment():
    w = np.array([0, 0, 10.0, 0, 0, 0])
    m = wrench_about(w, np.array([0.1, 0, 0]), np.zeros(3))
    np.testing.assert_allclose(m[3:], [0, -1.0, 0])


def test_no_zmp_without_load():
    with pytest.raises(InvalidInput, match="normal force"):
        zmp_from_wrench(np.zeros(6), np.zeros(3))
