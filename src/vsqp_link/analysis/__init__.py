"""Analysis of runs: step-response figures (and, later, coupling and Monte Carlo)."""

from vsqp_link.analysis.steps import RISE_FRACTION, StepObserver, StepResult

__all__ = ["RISE_FRACTION", "StepObserver", "StepResult"]
