"""`stridelab report`: the paper's experiments on every engine as one HTML page (a row per
claim: the paper's figure, what it reports, each engine's measured figure, a verdict computed
from it), with the figures and each run's 3D viewer export."""

from .build import plan, run_report

__all__ = ["plan", "run_report"]
