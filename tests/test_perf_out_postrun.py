"""The post-run figures computed for all ticks at once are those of the per-tick definitions:
the Poincaré sections of a real walk as found tick by tick from `StanceChain.coordinates`,
and the ZMP in the stance sole frame as built per tick from the sole corners. Equal to the
last bit: the vectorised forms do the same floating-point operations on the same numbers."""

from __future__ import annotations

import numpy as np
import pytest

from stridelab.analysis.plots import _sole_frame_points
from stridelab.analysis.walking import parse_perturbation, poincare_crossings, walk
from stridelab.core.robot import SIDES
from stridelab.core.stance import THETA_WEIGHTS, theta


@pytest.fixture(scope="module")
def run():
    return walk("pinocchio", "wang2012", steps=3, perturb=parse_perturbation("paper"))


def _crossings_tick_by_tick(tr, chain, th_star):
    out, seen = [], set()
    for i in range(1, len(tr)):
        step = int(tr.step_index[i])
        if step in seen or tr.step_index[i - 1] != step:
            continue
        side = SIDES[int(tr.stance[i])]
        ca, cb = chain.coordinates(tr.state(i - 1), side), chain.coordinates(tr.state(i), side)
        ta, tb = theta(ca.q), theta(cb.q)
        if ta < th_star <= tb:
            w = (th_star - ta) / (tb - ta)
            q, dq = (1 - w) * ca.q + w * cb.q, (1 - w) * ca.dq + w * cb.dq
            t = float((1 - w) * tr.time[i - 1] + w * tr.time[i])
            out.append((step, t, np.array([q[1], dq[1], float(THETA_WEIGHTS @ dq)])))
            seen.add(step)
    return out


def test_sections_of_a_walk_are_those_of_the_stance_coordinates_tick_by_tick(run):
    tr, chain = run.sim.trajectory, run.controller.chain
    gait = run.controller.ref
    th_star = 0.4 * gait.theta_i + 0.6 * gait.theta_f
    got = poincare_crossings(tr, chain, th_star)
    want = _crossings_tick_by_tick(tr, chain, th_star)
    assert len(got) == len(want) >= 3  # one per step: the start's and the 3 steps'
    for g, (step, t, x) in zip(got, want, strict=True):
        assert g["step"] == step and g["time"] == t
        assert np.array_equal(g["x"], x)
    # the stance side changes at every touchdown: both sides' coordinates are exercised
    assert {int(tr.stance[np.searchsorted(tr.time, g["time"])]) for g in got} == {0, 1}


def test_zmp_in_the_sole_frame_is_the_per_tick_frame(run):
    tr = run.sim.trajectory
    got = _sole_frame_points(tr, tr.zmp)
    for i in range(len(tr)):
        c = tr.sole_corners[i, int(tr.stance[i])]
        ex = (c[0] - c[3]) / np.linalg.norm(c[0] - c[3])
        ey = (c[0] - c[1]) / np.linalg.norm(c[0] - c[1])
        d = tr.zmp[i] - c.mean(axis=0)
        np.testing.assert_array_equal(got[i], [d @ ex, d @ ey])
