"""The measurement pipeline shared by ANDI, INDI and LL-INDI.

Measured outputs ``y_meas = [a_z, p_dot, q_dot, r_dot]``: ``a_z`` is the accelerometer's
body-z reading; the angular accelerations are the gyro differentiated over one sample,
``(w[k] - w[k-1]) f_s``, which is the *mean* angular acceleration over the last interval.

Two forms (MATH.md, "Filtering"):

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

import numpy as np

from vsqp_link.control.filters import Butterworth2, FirstOrderActuatorModel, PassThrough
from vsqp_link.errors import ConfigError

__all__ = ["FilterForm", "MeasurementPipeline", "PipelineConfig", "rows_times"]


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


# where each output is measured: a_z <- accelerometer z (row 0); p_dot, q_dot, r_dot <-
# the differentiated gyro x, y, z (rows 1 to 3)
_ACCEL_ROWS = np.array([0])
_GYRO_ROWS = np.array([1, 2, 3])


def rows_times(x: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``x[b] @ M[b]`` for each vehicle ``b``; ``M`` is (k, m), shared, or (B, k, m)."""
    if M.ndim == 2:
        return x @ M
    return (x[:, None, :] @ M)[:, 0, :]


class MeasurementPipeline:
    """Turns sensor samples and the actuator model into what a law uses.

    Parameters
    ----------
    F_u, F_udot : numpy.ndarray, shape (m, n), or (B, m, n) for a batch of beliefs
    fs_hz : float
    config : PipelineConfig
    """

    def __init__(
        self, F_u: np.ndarray, F_udot: np.ndarray, fs_hz: float, config: PipelineConfig
    ) -> None:
        m = F_u.shape[-2]
        if m != len(_ACCEL_ROWS) + len(_GYRO_ROWS):
            raise ConfigError(f"measurement pipeline: expected 4 outputs, F_u has {m} rows")
        self.config = config
        self.fs_hz = fs_hz
        self.m = m
        if config.cutoff_hz is None:
            self.lpf: Butterworth2 | PassThrough = PassThrough()
        else:
            try:
                self.lpf = Butterworth2(config.cutoff_hz, fs_hz)
            except ValueError as exc:
                raise ConfigError(f"filter cut-off: {exc}") from None
        self.F_u_T = np.swapaxes(F_u, -1, -2)
        self.F_udot_T = np.swapaxes(F_udot, -1, -2)
        # prediction of the measured outputs from [u_mean, u, du_interval * fs, u_dot]:
        # gyro rows see interval means, accelerometer rows the instantaneous state
        gyro = np.zeros((m, 1), dtype=bool)
        gyro[_GYRO_ROWS] = True
        G_mean = np.where(gyro, F_u, 0.0)
        G_inst = np.where(gyro, 0.0, F_u)
        Gd_mean = np.where(gyro, F_udot, 0.0)
        Gd_inst = np.where(gyro, 0.0, F_udot)
        self._predict_meas_T = np.swapaxes(
            np.concatenate([G_mean, G_inst, Gd_mean, Gd_inst], axis=-1), -1, -2
        )
        self._gyro_prev: np.ndarray | None = None

    def measure(self, accel: np.ndarray, gyro: np.ndarray) -> np.ndarray:
        """``y_meas`` from one sample: accelerometer z and the differentiated gyro."""
        if self._gyro_prev is None:
            self._gyro_prev = gyro
        y = np.concatenate([accel[:, 2:3], (gyro - self._gyro_prev) * self.fs_hz], axis=1)
        self._gyro_prev = gyro
        return y

    def update(
        self, accel: np.ndarray, gyro: np.ndarray, model: FirstOrderActuatorModel
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One sample in; ``(y_meas, y_used, u_used)`` out, all (B, .)."""
        y_meas = self.measure(accel, gyro)
        m = self.m
        if self.config.form is FilterForm.SYNCHRONOUS:
            filtered = self.lpf.step(np.concatenate([y_meas, model.u], axis=1))
            return y_meas, filtered[:, :m], filtered[:, m:]
        u_dot = model.u_dot
        y_model = rows_times(model.u, self.F_u_T) + rows_times(u_dot, self.F_udot_T)
        stacked = np.concatenate(
            [model.u_mean_last_interval, model.u, (model.u - model.u_prev) * self.fs_hz, u_dot],
            axis=1,
        )
        y_model_meas = rows_times(stacked, self._predict_meas_T)
        filtered = self.lpf.step(np.concatenate([y_meas, y_model_meas], axis=1))
        y_est = y_model + filtered[:, :m] - filtered[:, m:]
        return y_meas, y_est, model.u
