"""Built-in ground models, registered as a plugin like any other.

``soft`` defaults to a ground the robot can stand on, on one foot, and walk on: 3.4e5 N/m and
949 N s/m per contact point (`SOFT_STIFFNESS`, `SOFT_DAMPING`). The compliant ground first
chosen (`GroundModel`'s own defaults, 3.4e4 N/m and 300 N s/m: a 1 mm sink, "a rubber sole on a
gym mat") is what ``make_ground("soft", stiffness=3.4e4, damping=300)`` (``--stiffness 3.4e4
--damping 300``) still gives. Why it was too soft, measured (docs/design.md, "The soft
ground"): under one sole the ground's roll stiffness is 4 k (w/2)² with w = 0.08 m the sole's
width, 218 N m/rad at 3.4e4 N/m, while the robot's weight tips it over with m g h ≈ 27.8 kg ×
9.81 m/s² × 0.8 m = 218 N m/rad: the one-legged robot sits on the edge of static stability.
Standing on one leg under the `stand` controller (pinocchio and pybullet alike, dt 0.5 ms,
3 s) its sole tilts 0.54 mm across its width within 0.3 s and keeps leaning (0.67 mm at
2.7 s); after a 0.05 rad/s roll kick the tilt grows by 0.16 mm every 0.3 s without slowing,
past the 1.5 mm at which the walking loop calls a stance foot rotated at 1.9 s (2.08 mm at
3 s); every law that assumes a flat sole lost it within 7.5 ms. Ten times stiffer the roll
stiffness is 10 m g h: 0.054 mm at rest (0.055 at 3 s), and after the kick 0.068 mm at
0.3 s, its growth slowing from 0.013 to 0.006 mm per 0.3 s, 0.155 mm at 3 s; the sink is
m g / (4 k) = 0.2 mm on one sole.
The damping is scaled by √10 to keep the damping ratio, c / (2 √(n k m)), at the old ground's.
"""

from __future__ import annotations

import math

from .hookspecs import hookimpl
from .plant import GroundModel

#: per-point stiffness of the default soft ground (N/m): 10 × GroundModel's 3.4e4 (see above)
SOFT_STIFFNESS = 3.4e5
#: per-point damping (N s/m): GroundModel's 300 × √10, the same damping ratio
SOFT_DAMPING = float(round(300.0 * math.sqrt(10.0)))  # 949.0


def rigid() -> GroundModel:
    return GroundModel("rigid")


def soft(stiffness: float = SOFT_STIFFNESS, damping: float = SOFT_DAMPING) -> GroundModel:
    return GroundModel("soft", stiffness=stiffness, damping=damping)


@hookimpl
def stridelab_register_grounds(register) -> None:
    register("rigid", rigid)
    register("soft", soft)
