"""The parameters of the reference-gait design (issue 7) and their valid ranges.

Every number that shapes the designed gait is here and is saved with it in the data file, so
`stridelab gait design` with the same parameters regenerates the same gait.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ...core.errors import InvalidInput, reject_unknown_fields

#: name -> (low, high, unit, meaning): the valid range of each parameter (closed interval).
RANGES: dict[str, tuple[float, float, str, str]] = {
    "step_length": (0.20, 0.65, "m", "forward distance between successive sole centres"),
    "speed": (0.25, 1.0, "m/s", "mean forward speed (duration = step_length / speed)"),
    "step_width": (0.12, 0.30, "m", "lateral distance between successive sole centres"),
    "mu": (0.2, 1.5, "", "Coulomb friction coefficient of the ground (PlantSettings default)"),
    "friction_use": (0.3, 1.0, "", "allowed |f_t| / (mu f_n), in the step and the impulse"),
    "zmp_margin": (0.0, 0.03, "m", "ZMP distance inside every edge of the stance sole"),
    "impulse_margin": (0.0, 0.03, "m", "impact-impulse centre of pressure inside the sole"),
    "clearance": (0.005, 0.08, "m", "lowest swing-sole corner over the middle of the step"),
    "feet_gap": (0.0, 0.10, "m", "lateral gap between the two soles' facing edges"),
    "knee_min": (0.0, 0.6, "rad", "least knee bend of both knees"),
    "torso_tilt_max": (0.02, 0.4, "rad", "largest torso roll and pitch"),
    "torso_yaw_max": (0.02, 0.4, "rad", "largest torso yaw relative to the stance sole"),
    "theta_rate_min": (0.0, 1.0, "rad/s", "least |dθ/dt| (θ strictly monotonic)"),
    "phase_slope_max": (0.5, 100.0, "rad/rad", "largest |∂h_d/∂θ| of any joint (θ as phase)"),
    "release_speed": (0.0, 0.3, "m/s", "least upward speed of the released sole's corners"),
    "landing_speed": (0.0, 0.3, "m/s", "least downward speed of the landing sole's corners"),
    "landing_speed_max": (0.05, 2.0, "m/s", "largest speed of the landing sole's corners"),
    "swing_height_max": (0.03, 0.4, "m", "highest swing-sole corner"),
    "leg_yaw_max": (0.02, 0.6, "rad", "largest |angle| of the four hip and ankle yaw joints"),
    "swing_tilt_max": (0.02, 1.0, "rad", "largest roll and pitch of the swing sole"),
    "joint_margin": (0.0, 0.2, "rad", "distance kept from every joint's position limits"),
    "normal_force_min": (0.0, 200.0, "N", "least normal force on the stance sole"),
    "smoothing": (0.0, 1e-2, "N² m² s⁴", "weight of ∫|q̈|² dt added to ∫|Γ|² dt (regulariser)"),
    "samples": (10, 60, "", "collocation samples of the step (constraints and cost)"),
}


@dataclass(frozen=True)
class GaitParams:
    """Design parameters of one step of the symmetric periodic gait (SI units).

    Defaults: a 0.45 m step at 0.6 m/s (docs/design.md: the paper's figures suggest 0.4-0.5 m at
    0.5-0.8 m/s); the landing sole 0.19 m to the side (the hip width: legs parallel); friction
    mu = 0.7 (`PlantSettings` default) used up to 80 %; ZMP 1 cm inside the sole; 2 cm of
    swing clearance mid-step and the swing sole at most 6 cm high (the axis of the paper's
    Fig. 7). The others keep the gait humanlike and leave the controllers room (docs/design.md's
    pitfalls: without them the optimiser twists the body about the stance foot and locks the
    knee): torso roll/pitch/yaw within 0.1 rad, hip and ankle yaw within 0.2 rad, knees bent at
    least 0.15 rad, swing sole tilted at most 0.3 rad, every joint 0.05 rad inside its limits,
    the landing sole's corners arriving at 0.02-0.3 m/s, the released sole's corners leaving
    at >= 0.02 m/s. ``phase_slope_max`` = 2 keeps every joint's |∂h_d/∂θ| <= 2 rad/rad:
    θ is the law's phase, and an impact that lands δθ away from θ_i shifts every reference by
    up to that slope times δθ, which the eq. (26)-(27) correction must absorb in half a step.
    Without it the optimum has 6.6 rad/rad on the stance knee at θ_i; the paper's
    perturbation then lands 0.026 rad past θ_i, the correction asks the knee for 20 rad/s²
    and the law unloads the sole (44 N, then -225 N asked) at the 2nd impact (measured on
    Pinocchio). With it the torque cost is 18 % higher and that perturbation is walked
    through (README.md). ``smoothing`` adds 1e-4 ∫|q̈|² dt (about 0.1 % of the
    objective) so that the light swing foot's joints, on which the torque cost is nearly
    flat, have one well-defined optimum: starts then agree, and the path is smoother.
    """

    step_length: float = 0.45
    speed: float = 0.6
    step_width: float = 0.19
    mu: float = 0.7
    friction_use: float = 0.8
    zmp_margin: float = 0.01
    impulse_margin: float = 0.01
    clearance: float = 0.02
    feet_gap: float = 0.03
    knee_min: float = 0.15
    torso_tilt_max: float = 0.1
    torso_yaw_max: float = 0.1
    theta_rate_min: float = 0.1
    phase_slope_max: float = 2.0
    release_speed: float = 0.02
    landing_speed: float = 0.02
    landing_speed_max: float = 0.3
    swing_height_max: float = 0.06
    leg_yaw_max: float = 0.2
    swing_tilt_max: float = 0.3
    joint_margin: float = 0.05
    normal_force_min: float = 20.0
    smoothing: float = 1e-4
    samples: int = 24

    def __post_init__(self) -> None:
        for name, (lo, hi, unit, meaning) in RANGES.items():
            v = getattr(self, name)
            ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            if name == "samples":
                ok = ok and float(v).is_integer()
            if not (ok and lo <= v <= hi):
                u = f" {unit}" if unit else ""
                raise InvalidInput(
                    f"gait parameter {name}={v!r} out of range: valid {lo:g}..{hi:g}{u} ({meaning})"
                )
        if self.samples % 2:
            raise InvalidInput(
                f"gait parameter samples={self.samples} must be even "
                "(Simpson's rule on the samples)"
            )

    @property
    def duration(self) -> float:
        return self.step_length / self.speed

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> GaitParams:
        reject_unknown_fields(cls, d, "gait parameter")
        return cls(**d)
