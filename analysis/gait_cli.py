"""``stridelab gait ...`` commands (design, show, plot)."""

from __future__ import annotations

import click


@click.group()
def gait() -> None:
    """The reference gait: design it, show its figures, plot it."""
