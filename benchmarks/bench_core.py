"""Pinocchio CRBA/RNEA through the project's models, and the stance-chain conversions."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from stridelab.core.impact import impact_map
from stridelab.core.robot import RobotParams
from stridelab.core.stance import StanceChain
from stridelab.core.state import RobotState


def cases():
    robot = RobotParams()
    chain = StanceChain(robot)
    fm = chain.floating
    rng = np.random.default_rng(0)
    lo, hi = robot.joint_limits()
    quat = rng.normal(size=4)
    s = RobotState(
        rng.normal(size=3),
        quat / np.linalg.norm(quat),
        rng.normal(size=3),
        rng.normal(size=3),
        rng.uniform(lo, hi),
        rng.normal(size=14),
    )
    q, v = fm.to_pinocchio(s)
    a = rng.normal(size=20)
    c = chain.coordinates(s, "left")
    qs = chain.pin_configuration(c.q)
    vs = chain.pin_velocity(c.dq)
    yield "core: floating crba (pin)", lambda: pin.crba(fm.model, fm.data, q), 1000
    yield "core: floating rnea (pin)", lambda: pin.rnea(fm.model, fm.data, q, v, a), 1000
    yield "core: stance-chain crba (pin)", lambda: pin.crba(chain.model, chain.data, qs), 1000
    yield "core: stance-chain rnea (Γ, ground wrench)", (lambda: chain.rnea(c.q, c.dq, a[6:])), 1000
    yield "core: FloatingModel.mass_matrix (world coords)", lambda: fm.mass_matrix(s), 500
    yield (
        "core: floating -> paper coordinates (left stance)",
        (lambda: chain.coordinates(s, "left")),
        500,
    )
    yield "core: paper coordinates -> floating (left stance)", lambda: chain.to_state(c), 500
    yield "core: flat-foot impact map", lambda: impact_map(fm, s, "left"), 200
    assert vs.shape == (20,)
