"""Exceptions of stridelab: one base class, specific subclasses whose messages name the options."""

from __future__ import annotations

from collections.abc import Iterable


class StridelabError(Exception):
    """Base class of every error stridelab raises on purpose."""


class InvalidInput(StridelabError, ValueError):
    """Bad input from the user (CLI exit status 2)."""


def reject_unknown_fields(cls, given, what: str) -> None:
    """Raise `InvalidInput` naming the keys of ``given`` that are not fields of the dataclass
    ``cls`` and the valid ones: "unknown <what>(s) a, b; valid: ..."."""
    import dataclasses

    known = {f.name for f in dataclasses.fields(cls)}
    bad = set(given) - known
    if bad:
        raise InvalidInput(
            f"unknown {what}(s) {', '.join(sorted(bad))}; valid: {', '.join(sorted(known))}"
        )


class InvalidParameter(InvalidInput):
    """A robot or plant parameter is out of its valid range; the message names the field."""

    def __init__(self, field: str, value: object, requirement: str) -> None:
        self.field = field
        self.value = value
        shown = repr(value)
        if len(shown) > 80:  # a whole table given where a number goes: the line stays short
            shown = shown[:77] + "..."
        super().__init__(f"invalid parameter {field}={shown}: {requirement}")


class UnknownName(InvalidInput, KeyError):
    """A name (backend, controller, ground, option) that is not registered."""

    def __init__(self, kind: str, name: str, valid: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.valid = sorted(valid)
        super().__init__(kind, name)

    def __str__(self) -> str:
        opts = ", ".join(self.valid) if self.valid else "(none registered)"
        return f"unknown {self.kind} {self.name!r}; valid: {opts}"


class CapabilityMissing(StridelabError):
    """A caller needs a capability that a backend does not declare."""

    def __init__(self, backend: str, capability: str, available: Iterable[str]) -> None:
        self.backend = backend
        self.capability = capability
        super().__init__(
            f"backend {backend!r} lacks capability {capability!r}; "
            f"it has: {', '.join(sorted(available)) or '(none)'}"
        )


class SimulationFailed(StridelabError):
    """A run that cannot continue (engine error, divergence); CLI exit status 1."""


class SolverFailure(SimulationFailed):
    """A numerical solver (LCP, QP, optimiser) failed; carries its problem data for replay."""

    def __init__(self, message: str, **problem: object) -> None:
        self.problem = problem
        super().__init__(message)


class PluginLoadError(StridelabError):
    """A plugin could not be imported or registered."""
