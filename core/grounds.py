"""Built-in ground models, registered as a plugin like any other."""

from __future__ import annotations

from .hookspecs import hookimpl
from .plant import GroundModel


def rigid() -> GroundModel:
    return GroundModel("rigid")


def soft(stiffness: float = GroundModel.stiffness, damping: float = GroundModel.damping):
    return GroundModel("soft", stiffness=stiffness, damping=damping)


@hookimpl
def stridelab_register_grounds(register) -> None:
    register("rigid", rigid)
    register("soft", soft)
