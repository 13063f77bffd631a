"""The engine-neutral `Controller` interface."""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .plant import FootContacts
from .robot import RobotParams, Side
from .state import RobotState

#: What the loop announces (`LoopEvent.kind`): a step begins (at the start and after every
#: touchdown), θ crosses the controller's Poincaré section upwards (once per step, for
#: controllers with a ``theta_section``), the swing foot lands, and how the run ended.
EVENT_KINDS = ("step_started", "section_crossed", "touchdown", "fell", "diverged", "done", "end")


@dataclass(frozen=True)
class LoopEvent:
    """One event of the simulation loop, as controllers (`Controller.on_event`) and observers
    (``simulate(observers=...)``) receive it. ``state`` is the floating state of the tick it
    happened on; ``info`` holds the kind's own figures (``section_crossed``: θ and the reduced
    state x = [q2, q̇2, θ̇] in the stance chain's coordinates; ``touchdown``: contact points,
    normal force and how long the landing waited; the end kinds: the detail)."""

    kind: str
    time: float
    step: int
    stance: Side
    state: RobotState | None = None
    info: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class StepEvent:
    """A touchdown of the swing foot: the legs exchange roles."""

    time: float
    step_index: int
    new_stance: Side
    state: RobotState
    info: dict[str, Any] = field(default_factory=dict)


class Controller(abc.ABC):
    """A torque law that sees only what the robot's sensors give: the floating state and the
    foot contacts (flags, wrenches), never engine internals.

    The simulation loop calls `reset` once, then `torques` every tick, and `on_touchdown`
    when the swing foot lands (only if `walks` is true: a standing controller keeps its
    stance side).
    """

    name: ClassVar[str] = "abstract"
    #: whether touchdown of the swing foot exchanges the legs
    walks: ClassVar[bool] = False
    #: The parameters the controller takes, with their defaults, as `Plant.default_options`
    #: declares an engine's: `core.registry.make_controller` (and so ``--param KEY=VALUE``
    #: on the command line, and `analysis.walking.walk`'s ``controller_params``) rejects any
    #: other name with the list of valid ones. None: not declared, the factory's own
    #: signature decides.
    default_params: ClassVar[dict[str, Any] | None] = None

    def __init__(self, robot: RobotParams) -> None:
        self.robot = robot
        self.stance: Side = "right"

    def reset(self, state: RobotState, stance: Side) -> None:
        """Start from ``state`` with ``stance`` the supporting foot."""
        self.stance = stance

    @abc.abstractmethod
    def torques(self, state: RobotState, contacts: FootContacts, t: float) -> np.ndarray:
        """Joint torques (14, canonical order) for this tick."""

    def on_touchdown(self, event: StepEvent) -> None:
        """Leg exchange at an impact: per-step updates (impact corrections, steering)."""
        self.stance = event.new_stance

    def on_event(self, event: LoopEvent) -> None:  # noqa: B027 - optional hook
        """Every `LoopEvent` of the run, after the loop has acted on it (the touchdown's leg
        exchange has been made by `on_touchdown` first); nothing by default."""

    def diagnostics(self) -> dict[str, Any]:
        """Per-tick figures the loop records (e.g. desired ZMP); empty by default."""
        return {}
