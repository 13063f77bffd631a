"""What every stridelab figure does: matplotlib without a display (Agg), and one way to write
a figure and free it."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """matplotlib.pyplot on the Agg backend, imported on first use (the plotting modules are
    optional for everything that does not draw)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path: Path, dpi: int) -> Path:
    """Lay out, write ``path`` (PNG at ``dpi``), close the figure; returns ``path``."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path
