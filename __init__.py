"""stridelab: walking control of a 3D biped with flat feet on several physics engines."""

from .core.errors import (
    CapabilityMissing,
    InvalidInput,
    InvalidParameter,
    PluginLoadError,
    SimulationFailed,
    SolverFailure,
    StridelabError,
    UnknownName,
)
from .core.hookspecs import hookimpl
from .core.plant import ContactPoint, FootContact, GroundModel, Plant, PlantSettings
from .core.registry import available_backends, host, make_controller, make_plant
from .core.robot import JOINT_NAMES, RobotParams
from .core.state import RobotState

__version__ = "0.1.0"
__all__ = [
    "CapabilityMissing",
    "ContactPoint",
    "FootContact",
    "GroundModel",
    "InvalidInput",
    "InvalidParameter",
    "JOINT_NAMES",
    "Plant",
    "PlantSettings",
    "PluginLoadError",
    "RobotParams",
    "RobotState",
    "SimulationFailed",
    "SolverFailure",
    "StridelabError",
    "UnknownName",
    "available_backends",
    "host",
    "hookimpl",
    "make_controller",
    "make_plant",
]
