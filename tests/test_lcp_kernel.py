"""The compiled Lemke kernel (backends/pinocchio/lemke_kernel.pyx) against the numpy path of
backends/lcp.py: the same pivots, bases and answers, on hypothesis-generated contact LCPs
and on the robot's resting and sliding problems; and the kernel is the one in use.

The kernel calls the same BLAS/LAPACK routines as the numpy path and does every other
operation in numpy's order, so the answers agree bit for bit; the tests ask for 1e-12
(relative) on z and w and exact equality of pivot counts, bases and failure messages.

The kernel is built by ``pip install`` (setup.py). Where it could not be (no C compiler),
these tests fail unless STRIDELAB_ALLOW_NUMPY_LEMKE=1, so that a broken build is noticed.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_lcp import _problem, contact_cases

from stridelab.backends.pinocchio import lcp
from stridelab.backends.pinocchio.lcp import friction_directions, lemke, pyramid_lcp, solve_pyramid
from stridelab.core.errors import SolverFailure

try:
    from stridelab.backends.pinocchio import lemke_kernel
except ImportError:  # pragma: no cover - only without a C compiler at install time
    lemke_kernel = None

if lemke_kernel is None:
    if os.environ.get("STRIDELAB_ALLOW_NUMPY_LEMKE") == "1":
        pytest.skip(
            "compiled Lemke kernel not built (allowed by STRIDELAB_ALLOW_NUMPY_LEMKE)",
            allow_module_level=True,
        )

REL = 1e-12
# without the kernel only test_kernel_is_built_and_in_use fails (the build is broken)
needs_kernel = pytest.mark.skipif(
    lemke_kernel is None,
    reason="backends/pinocchio/lemke_kernel is not built: test_kernel_is_built_and_in_use "
    "fails instead",
)


def test_kernel_is_built_and_in_use():
    assert lemke_kernel is not None, (
        "stridelab.backends.pinocchio.lemke_kernel is not importable: the extension was not built "
        "(pip install -e . compiles it; set STRIDELAB_ALLOW_NUMPY_LEMKE=1 to accept numpy)"
    )
    assert lcp.PIVOTING == "compiled"
    assert lcp._lemke_run is lcp._lemke_run_compiled
    assert lcp._try_basis is lemke_kernel.try_basis
    assert lcp._cold_start is lemke_kernel.cold_start


@contextlib.contextmanager
def _numpy_path():
    """Run `lemke` on the numpy path (as when the kernel is not built)."""
    saved = lcp._lemke_run, lcp._try_basis, lcp._cold_start
    lcp._lemke_run, lcp._try_basis, lcp._cold_start = (
        lcp._lemke_run_numpy,
        lcp._try_basis_numpy,
        lcp._cold_start_numpy,
    )
    try:
        yield
    finally:
        lcp._lemke_run, lcp._try_basis, lcp._cold_start = saved


def _outcome(fn):
    try:
        return fn(), None
    except SolverFailure as e:
        return None, str(e)


def _assert_same_result(a, b, scale):
    assert a.pivots == b.pivots
    assert a.warm == b.warm
    np.testing.assert_array_equal(a.basis, b.basis)
    np.testing.assert_allclose(a.z, b.z, rtol=0, atol=REL * scale)
    np.testing.assert_allclose(a.w, b.w, rtol=0, atol=REL * scale)


def _compare_lemke(A, c, **kw):
    """`lemke` on both paths: the same outcome (answer or failure message)."""
    got, err = _outcome(lambda: lemke(A, c, **kw))
    with _numpy_path():
        ref, ref_err = _outcome(lambda: lemke(A, c, **kw))
    assert err == ref_err
    if ref is not None:
        scale = max(1.0, float(np.abs(ref.z).max()), float(np.abs(ref.w).max()))
        _assert_same_result(got, ref, scale)
    return ref


def _compare_runs(A, c, pivot_tol=1e-12, tol=1e-9):
    """Every cold run (each covering vector, not only the first that succeeds) on both
    paths: the same pivots and answer, or the same failure after the same pivots."""
    n = len(c)
    cap = 50 * n + 100
    for cover in lcp._covers(n):
        out = []
        for run, start in (
            (lcp._lemke_run_compiled, lemke_kernel.cold_start),
            (lcp._lemke_run_numpy, lcp._cold_start_numpy),
        ):
            s = start(c, cover, pivot_tol)
            try:
                out.append(("ok", run(A, c, *s, cap, tol, pivot_tol)))
            except lcp._RunFailed as e:
                out.append((str(e), e.pivots))
        (ka, a), (kb, b) = out
        assert ka == kb
        if ka == "ok":
            za, wa, ba, pa = a
            zb, wb, bb, pb = b
            assert pa == pb
            np.testing.assert_array_equal(ba, bb)
            scale = max(1.0, float(np.abs(zb).max()), float(np.abs(wb).max()))
            np.testing.assert_allclose(za, zb, rtol=0, atol=REL * scale)
            np.testing.assert_allclose(wa, wb, rtol=0, atol=REL * scale)
        else:
            assert a == b


@needs_kernel
def test_cold_start_matches():
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 48):
        c = rng.normal(size=n)
        c[rng.integers(0, n)] = c.min()  # a tie for the entering row
        for cover in lcp._covers(n):
            a = lemke_kernel.cold_start(c, cover, 1e-12)
            b = lcp._cold_start_numpy(c, cover, 1e-12)
            assert a[4] == b[4]
            for u, v in zip(a[:4], b[:4], strict=True):
                np.testing.assert_array_equal(u, v)
            assert a[1].flags.f_contiguous


@needs_kernel
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(contact_cases)
def test_kernel_matches_numpy_on_contact_problems(case):
    k, nv, redundant, mu, m, soft, seed = case
    rng = np.random.default_rng(seed)
    p, _, _ = _problem(rng, k, nv, redundant, mu, soft)
    A, c = pyramid_lcp(p, friction_directions(m))
    ref = _compare_lemke(A, c)
    _compare_runs(A, c)
    if ref is not None:
        # warm: the exact basis, and the basis of a neighbouring problem
        _compare_lemke(A, c, basis_guess=ref.basis)
        p2 = type(p)(p.G, p.g + rng.normal(0, 0.02, p.g.shape), p.mu, p.R)
        A2, c2 = pyramid_lcp(p2, friction_directions(m))
        _compare_lemke(A2, c2, basis_guess=ref.basis)


@needs_kernel
@settings(max_examples=60, deadline=None)
@given(st.integers(1, 8), st.integers(0, 2**32 - 1))
def test_kernel_matches_numpy_on_general_lcps(n, seed):
    """Non-contact LCPs too (P-matrices and arbitrary ones: rays, pivot cap)."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    if seed % 2:
        A = A @ A.T + 0.1 * np.eye(n)
    c = rng.normal(size=n)
    _compare_lemke(A, c)
    _compare_lemke(A, c, max_pivots=2)
    _compare_runs(A, c)


@needs_kernel
def test_pivot_cap_and_failure_messages_match():
    # a ray for every covering vector: the same SolverFailure text on both paths
    A = -np.eye(2)
    c = np.array([-1.0, -1.0])
    _compare_lemke(A, c)
    _compare_lemke(A, c, max_pivots=0)


def _robot_problem(robot, state, dt=1e-3):
    """The contact problem of the first step from ``state`` with all 8 corners."""
    from stridelab.backends.pinocchio.contact import all_corners_problem
    from stridelab.core.models import FloatingModel

    return all_corners_problem(FloatingModel(robot), state, dt)


@pytest.fixture(scope="module")
def robot_problems():
    from stridelab.backends.pinocchio import PinocchioPlant
    from stridelab.core.plant import PlantSettings
    from stridelab.core.robot import JOINT_NAMES, RobotParams
    from stridelab.core.state import RobotState

    robot = RobotParams()
    stand = _robot_problem(robot, RobotState.standing(robot))
    glider = PinocchioPlant(robot, PlantSettings())
    glider.reset(
        RobotState.standing(robot).replace(
            base_lin_vel=np.array([0.3 * np.cos(0.5), 0.3 * np.sin(0.5), 0.0])
        )
    )
    slides = []
    for _ in range(7):
        glider.step(np.zeros(len(JOINT_NAMES)))
        slides.append(_robot_problem(robot, glider.state()))
    return stand, slides


@needs_kernel
@pytest.mark.parametrize("edges", [4, 8])
def test_kernel_matches_numpy_on_the_robot(robot_problems, edges):
    stand, slides = robot_problems
    D = friction_directions(edges)
    for p in [stand, *slides]:
        A, c = pyramid_lcp(p, D)
        _compare_runs(A, c)
        ref = _compare_lemke(A, c)
        assert ref is not None
        _compare_lemke(A, c, basis_guess=ref.basis)
    # warm from the previous step's basis, as the plant does
    prev = solve_pyramid(slides[0], D).basis
    for p in slides[1:]:
        got = solve_pyramid(p, D, basis_guess=prev)
        with _numpy_path():
            ref = solve_pyramid(p, D, basis_guess=prev)
        assert got.pivots == ref.pivots and got.warm == ref.warm
        np.testing.assert_array_equal(got.basis, ref.basis)
        np.testing.assert_allclose(
            got.impulses, ref.impulses, rtol=0, atol=REL * max(1.0, float(np.abs(ref.z).max()))
        )
        np.testing.assert_array_equal(got.sliding, ref.sliding)
        prev = ref.basis
    # the sliding problems really slide, on long pivot paths
    last = solve_pyramid(slides[-1], D)
    assert last.sliding.any() and last.pivots > 20
