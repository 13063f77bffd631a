"""The Pinocchio engine: stridelab's reference backend with its own contact (docs/design.md §1).

Modules: `plant` (`PinocchioPlant`, the step and its docstring), `contact` (sole-corner
kinematics, the rigid-ground step `RigidStepNumpy` and its helpers), `lcp` (Lemke's method
on the friction pyramid), `cone` (Pinocchio's PGS/ADMM on the exact cone), `body` (body-contact
detection), `push` (external wrenches as generalized forces); compiled: `step_kernel`
(the rigid-ground step) and `lemke_kernel` (Lemke's pivoting loop), each with its numpy twin.
The compliant ground it shares is `stridelab.backends.soft_ground`.
"""

from .plant import RIGID_STEP, PinocchioPlant, stridelab_register_backends

__all__ = ["PinocchioPlant", "RIGID_STEP", "stridelab_register_backends"]
