"""Sensors of the simulated vehicle: an IMU with white noise and constant bias, and a
motor-speed sensor (ESC telemetry, or the optical probe of a motor test bench).

Every random draw comes from a :class:`numpy.random.Generator` made from the seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsqp_link.plant.rigid_body import PlantState, Truth
from vsqp_link.signals import SensorPacket

__all__ = ["Imu", "ImuConfig"]


@dataclass(frozen=True)
class ImuConfig:
    """IMU error model, per sample at the control rate.

    Attributes
    ----------
    accel_noise_m_s2, gyro_noise_rad_s : float
        Standard deviation of the white noise per axis.
    motor_noise_pprz : float
        Standard deviation of the white noise of the measured motor state [pprz].
    accel_bias_m_s2, gyro_bias_rad_s : tuple of 3 floats, or array (B, 3)
        Constant bias per axis (per vehicle when given with a batch dimension).
    seed : int
    """

    accel_noise_m_s2: float = 0.0
    gyro_noise_rad_s: float = 0.0
    motor_noise_pprz: float = 0.0
    accel_bias_m_s2: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0)
    gyro_bias_rad_s: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0)
    seed: int = 0

    @classmethod
    def noisy(cls, seed: int = 0) -> ImuConfig:
        """A consumer MEMS IMU sampled at 500 Hz (about the VSQP's)."""
        return cls(accel_noise_m_s2=0.05, gyro_noise_rad_s=0.002, motor_noise_pprz=20.0, seed=seed)


class Imu:
    """Samples a :class:`SensorPacket` from the plant state."""

    def __init__(self, config: ImuConfig | None = None) -> None:
        self.config = config or ImuConfig()
        self.rng = np.random.default_rng(self.config.seed)
        c = self.config
        self._accel_bias = np.asarray(c.accel_bias_m_s2, dtype=float)
        self._gyro_bias = np.asarray(c.gyro_bias_rad_s, dtype=float)
        self._noisy = c.accel_noise_m_s2 > 0 or c.gyro_noise_rad_s > 0
        self._motor_noise = c.motor_noise_pprz
        self._sigma = np.repeat([c.accel_noise_m_s2, c.gyro_noise_rad_s], 3)

    def sample(self, state: PlantState, truth: Truth, time_us: int) -> SensorPacket:
        accel = truth.specific_force_m_s2 + self._accel_bias
        gyro = state.rates_rad_s + self._gyro_bias
        if self._noisy:
            noise = self.rng.standard_normal((accel.shape[0], 6)) * self._sigma
            accel = accel + noise[:, :3]
            gyro = gyro + noise[:, 3:]
        motors = state.motors_pprz
        if self._motor_noise > 0:
            motors = motors + self.rng.standard_normal(motors.shape) * self._motor_noise
        return SensorPacket(
            time_us=time_us,
            accel=accel,
            gyro=gyro,
            attitude=state.attitude,
            position_ned_m=state.position_ned_m,
            velocity_ned_m_s=state.velocity_ned_m_s,
            motors_pprz=motors,
            rates_rad_s=state.rates_rad_s,
            specific_force_m_s2=truth.specific_force_m_s2,
        )
