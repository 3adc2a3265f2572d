"""Analysis of runs: the step-response figures of a flight (``steps``), the
repetitions of a step across runs and logs (``repetitions``), the closed loop's coupling
in closed form (``coupling``), the Monte Carlo of uncertain beliefs (``montecarlo``),
an actuator's identification from a motor test (``identify``) and the figures
(``plots``)."""

from vsqp_link.analysis.steps import RISE_FRACTION, StepObserver, StepResult

__all__ = ["RISE_FRACTION", "StepObserver", "StepResult"]
