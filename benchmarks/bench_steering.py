"""Steering design (§7.2): A_e and F on the ideal extended map (26 map evaluations) on one
core, and the DLQR gain K from them. Run with ``./run bench -k steering --repeat 1``."""

from __future__ import annotations


def cases():
    from stridelab.analysis.steering import ExtendedPoincareMap, default_design, design
    from stridelab.controllers.reference_gait import ReferenceGait

    gait = ReferenceGait.load()
    m = ExtendedPoincareMap(gait)
    d = default_design(gait)
    yield "steering: one extended-map evaluation (ideal model)", lambda: m(m.x_star), 1
    yield "steering: A_e and F, 26 evaluations, one core", lambda: design(gait, jobs=1), 1
    yield "steering: K by solve_discrete_are (r = 5)", lambda: d.gain(5.0), 100
