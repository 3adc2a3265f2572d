"""The measurement pipeline shared by ANDI, INDI and LL-INDI.

Measured outputs ``y_meas = [a_z, p_dot, q_dot, r_dot]``: ``a_z`` is the accelerometer's
body-z reading; the angular accelerations are the gyro differentiated over one sample,
``(w[k] - w[k-1]) f_s``, which is the *mean* angular acceleration over the last interval.

Two forms (docs/math.md, "The control laws"):

*synchronous* (Smeur et al. 2016)
    The same second-order Butterworth on ``y_meas`` and on the modelled actuator state
    ``u_m``; the law gets ``(LPF(y_meas), LPF(u_m))`` so outputs and actuator state stay
    in phase. For INDI the filter cancels out of the loop; for ANDI it does not.

*complementary* (Paparazzi's oneloop ANDI)
    Predict the outputs from the unfiltered model, ``y_m = F_u u_m + F_udot u_m_dot``,
    and correct it with the low-passed difference between measurement and prediction,
    ``y_est = y_m + LPF(y_meas) - LPF(y_m_meas)``. The law gets ``(y_est, u_m)``.
    ``y_m_meas`` is the prediction *as the sensor sees it*: for the gyro-derived outputs
    the model averaged over the last interval, exactly as differentiation averages, so
    that a perfect sensor gives ``y_est = y_m`` with no discretisation residue.

A cut-off of ``None`` removes the low-pass (the forms still differ: synchronous then
uses the raw measurement, complementary the model corrected by the raw difference).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

from vsqp_link.control.filters import Butterworth2
from vsqp_link.errors import ConfigError
from vsqp_link.kernels import argument, compiled

if TYPE_CHECKING:
    from vsqp_link.control import _kernel as _compiled
    from vsqp_link.control._kernel import PipelineArguments
else:
    _compiled = compiled("vsqp_link.control._kernel")

__all__ = ["FilterForm", "MeasurementPipeline", "PipelineConfig"]


class FilterForm(StrEnum):
    """How measured outputs and actuator state are filtered (see module docstring)."""

    SYNCHRONOUS = "synchronous"
    COMPLEMENTARY = "complementary"


@dataclass(frozen=True)
class PipelineConfig:
    """Settings of :class:`MeasurementPipeline`.

    Attributes
    ----------
    form : FilterForm
    cutoff_hz : float or None
        Cut-off of the second-order Butterworth [Hz]; ``None``: no low-pass.
    """

    form: FilterForm = FilterForm.COMPLEMENTARY
    cutoff_hz: float | None = 20.0


class MeasurementPipeline:
    """Turns sensor samples and the actuator model into what a law uses: the design
    (the low-pass); the equations of the module docstring run in the control kernel
    (``control/_kernel.pyx``, ``ControlKernel._inner``).

    ``y_meas`` row 0 is the accelerometer's z, rows 1 to 3 the differentiated gyro x, y,
    z: the gyro rows' prediction is the model averaged over the interval, the
    accelerometer's the instantaneous model.

    Parameters
    ----------
    F_u, F_udot : numpy.ndarray, shape (m, n)
        The effectiveness the prediction uses (the airframe's).
    fs_hz : float
    config : PipelineConfig
    """

    def __init__(
        self, F_u: np.ndarray, F_udot: np.ndarray, fs_hz: float, config: PipelineConfig
    ) -> None:
        m = F_u.shape[-2]
        if m != 4:
            raise ConfigError(f"measurement pipeline: expected 4 outputs, F_u has {m} rows")
        self.config = config
        self.fs_hz = fs_hz
        self.m = m
        self.F_u, self.F_udot = argument(F_u), argument(F_udot)
        self.lpf: Butterworth2 | None = None  # None: no low-pass
        if config.cutoff_hz is not None:
            try:
                self.lpf = Butterworth2(config.cutoff_hz, fs_hz)
            except ValueError as exc:
                raise ConfigError(f"filter cut-off: {exc}") from None

    def kernel_arguments(self) -> PipelineArguments:
        """What :class:`~vsqp_link.control.Controller` hands the control kernel."""
        form = _compiled.Form  # (the kernel's own enum)
        return {
            "form": form.SYNCHRONOUS
            if self.config.form is FilterForm.SYNCHRONOUS
            else form.COMPLEMENTARY,
            "filtered": self.lpf is not None,
            "lpf": np.zeros(5) if self.lpf is None else self.lpf.coefficients,
            "F_u": self.F_u,
            "F_udot": self.F_udot,
            "fs": float(self.fs_hz),
        }
