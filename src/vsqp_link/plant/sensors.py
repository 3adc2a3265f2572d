"""Sensors of the simulated vehicle: an IMU with white noise and constant bias, a
motor-speed sensor (ESC telemetry, or the optical probe of a motor test bench), and the
navigation sensors a flight controller's own estimator reads (magnetometer, barometer,
GPS), sampled only where they are sent (``ImuConfig.navigation``: the HIL link).

Every random draw comes from a :class:`numpy.random.Generator` made from the seed; the
navigation sensors draw from a stream of their own, so switching them on leaves the
IMU's noise as it was.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from vsqp_link.kernels import argument, compiled
from vsqp_link.plant.rigid_body import PlantState, Truth
from vsqp_link.signals import NavigationSample, SensorPacket

if TYPE_CHECKING:
    from vsqp_link.plant import _kernel as _compiled
else:
    _compiled = compiled("vsqp_link.plant._kernel")

__all__ = [
    "EARTH_RADIUS_M",
    "HOME_ALT_M",
    "HOME_LAT_DEG",
    "HOME_LON_DEG",
    "MAG_DECLINATION_DEG",
    "MAG_INCLINATION_DEG",
    "MAG_NED_GAUSS",
    "MAG_STRENGTH_GAUSS",
    "Imu",
    "ImuConfig",
    "field_ned_gauss",
    "geodetic",
]

# Where the simulated vehicle is: the TU Delft campus, 0 m above mean sea level
HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 51.9906, 4.3768, 0.0
EARTH_RADIUS_M = 6_371_000.0
"""The mean radius: the flat-earth map about home is good to millimetres over a test
area of a few hundred metres."""
_COS_HOME_LAT = math.cos(math.radians(HOME_LAT_DEG))
MAG_DECLINATION_DEG, MAG_INCLINATION_DEG, MAG_STRENGTH_GAUSS = 2.250, 66.962, 0.49353
"""Earth's field at home: the World Magnetic Model (WMM-2020 at 2024.4) as PX4 v1.16
tabulates it (``src/lib/world_magnetic_model/geo_magnetic_tables.hpp``, 10-degree grid)
and interpolates it (bilinearly, ``geo_mag_declination.cpp``). A flight controller's
estimator takes its heading from the field it expects here: a simulated field off
by a degree is a heading off by a degree."""


def field_ned_gauss(declination_deg: float, inclination_deg: float, strength: float) -> np.ndarray:
    """The NED field vector of a declination (east of north), an inclination (down from
    the horizontal) and a strength."""
    d, i = math.radians(declination_deg), math.radians(inclination_deg)
    out: np.ndarray = strength * np.array(
        [math.cos(i) * math.cos(d), math.cos(i) * math.sin(d), math.sin(i)]
    )
    return out


MAG_NED_GAUSS = field_ned_gauss(MAG_DECLINATION_DEG, MAG_INCLINATION_DEG, MAG_STRENGTH_GAUSS)
"""Earth's field at home, NED [gauss]."""
# home, for the kernel's flat-earth map: lat0, lon0, alt0 and degrees per metre north, east
_HOME = np.array(
    [
        HOME_LAT_DEG,
        HOME_LON_DEG,
        HOME_ALT_M,
        math.degrees(1.0 / EARTH_RADIUS_M),
        math.degrees(1.0 / EARTH_RADIUS_M) / _COS_HOME_LAT,
    ]
)


def geodetic(position_ned_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Latitude and longitude [deg] and altitude above mean sea level [m] of NED
    positions (B, 3) about home, on a local flat-earth map (the compiled
    ``plant/_kernel.pyx`` ``geodetic``, which the navigation sample uses too)."""
    p = np.ascontiguousarray(position_ned_m, dtype=float)
    return _compiled.geodetic(p, _HOME)


@dataclass(frozen=True)
class ImuConfig:
    """Sensor error model: the IMU, the motor-speed sensor and the navigation sensors,
    per sample at the control rate.

    Attributes
    ----------
    accel_noise_m_s2, gyro_noise_rad_s : float
        Standard deviation of the white noise per axis.
    motor_noise_pprz : float
        Standard deviation of the white noise of the measured motor state [pprz].
    accel_bias_m_s2, gyro_bias_rad_s : tuple of 3 floats, or array (B, 3)
        Constant bias per axis (per vehicle when given with a batch dimension).
    seed : int
        Seed of the noise: the IMU's and the motors' stream, and the navigation sensors'
        stream of their own.
    navigation : bool
        Also sample the magnetometer, barometer and GPS into the packet (the HIL link
        sends them; no law here reads them).
    mag_noise_gauss : float
        Standard deviation of the magnetometer's white noise per axis [gauss].
    baro_noise_m : float
        Standard deviation of the barometer's white noise, as altitude [m] (the
        pressure carries the same error).
    gps_noise_m, gps_velocity_noise_m_s : float
        Standard deviation of the GPS fix's white noise per NED axis [m], [m/s].
    """

    accel_noise_m_s2: float = 0.0
    gyro_noise_rad_s: float = 0.0
    motor_noise_pprz: float = 0.0
    accel_bias_m_s2: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0)
    gyro_bias_rad_s: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0)
    seed: int = 0
    navigation: bool = False
    mag_noise_gauss: float = 0.0
    baro_noise_m: float = 0.0
    gps_noise_m: float = 0.0
    gps_velocity_noise_m_s: float = 0.0

    @classmethod
    def noisy(cls, seed: int = 0) -> ImuConfig:
        """A consumer MEMS IMU sampled at 500 Hz (about the VSQP's), with the
        magnetometer, barometer and GPS of a small flight controller.

        Parameters
        ----------
        seed : int
            Seed of the noise (``ImuConfig.seed``).
        """
        return cls(
            accel_noise_m_s2=0.05,
            gyro_noise_rad_s=0.002,
            motor_noise_pprz=20.0,
            seed=seed,
            mag_noise_gauss=0.003,
            baro_noise_m=0.1,
            gps_noise_m=0.3,
            gps_velocity_noise_m_s=0.05,
        )

    @classmethod
    def px4(cls, seed: int = 0) -> ImuConfig:
        """What PX4's sensor checks take for real sensors: :meth:`noisy` (no value
        repeats, so nothing is "stale"), small constant biases of the IMU (within what
        PX4's estimator learns without a "high bias" warning), and the navigation
        sensors on. The GPS fix's white noise is 5 cm: a real receiver's error drifts
        slowly, and PX4 reads white noise of 0.3 m at 10 Hz as a fix drifting too fast
        to fly on ("GPS Horizontal Pos Drift too high").

        Parameters
        ----------
        seed : int
            Seed of the noise (``ImuConfig.seed``).
        """
        return replace(
            cls.noisy(seed),
            accel_bias_m_s2=(0.02, -0.015, 0.01),
            gyro_bias_rad_s=(0.001, -0.0008, 0.0005),
            navigation=True,
            gps_noise_m=0.05,
            gps_velocity_noise_m_s=0.02,
        )


_NONE = np.empty((0, 0))
_BLOCK_DRAWS = 1 << 15
"""Standard normal draws taken from the generator at once (a few hundred ticks)."""


class Imu:
    """Samples a :class:`SensorPacket` from the plant state.

    Parameters
    ----------
    config : ImuConfig or None
        The sensor error model; ``None`` means ``ImuConfig()``: no noise, no bias, no
        navigation sensors.
    """

    def __init__(self, config: ImuConfig | None = None) -> None:
        self.config = config or ImuConfig()
        self._rng: np.random.Generator | None = None  # made on the first noisy sample
        c = self.config
        self._accel_bias = np.asarray(c.accel_bias_m_s2, dtype=float)
        self._gyro_bias = np.asarray(c.gyro_bias_rad_s, dtype=float)
        self._noisy = c.accel_noise_m_s2 > 0 or c.gyro_noise_rad_s > 0
        self._motor_noise = float(c.motor_noise_pprz)
        self._sigma = np.repeat([c.accel_noise_m_s2, c.gyro_noise_rad_s], 3).astype(float)
        # the navigation sensors' own stream: the IMU's draws stay the same without them
        self._nav_rng: np.random.Generator | None = None  # made on the first navigation
        nav_sigma = [c.mag_noise_gauss] * 3 + [c.baro_noise_m]
        nav_sigma += [c.gps_noise_m] * 3 + [c.gps_velocity_noise_m_s] * 3
        self._nav_sigma = np.array(nav_sigma)
        self._nav_noisy = bool(self._nav_sigma.any())
        self._imu_sample = _compiled.imu_sample  # (and a missing kernel said here)
        self._block = _NONE
        self._row = 0
        self._shape = (0, 0)
        self._bias_shape = -1
        self._accel_bias_rows = self._gyro_bias_rows = _NONE

    @property
    def rng(self) -> np.random.Generator:
        """The generator of the IMU's and the motors' noise (seeded by the config)."""
        if self._rng is None:
            self._rng = np.random.default_rng(self.config.seed)
        return self._rng

    def _draws(self, batch: int, n: int) -> np.ndarray:
        """This sample's standard normal draws, the IMU's (B, 6) then the motors' (B, n),
        as one row of a block drawn ahead: the generator's stream, in the order one
        draw per sample would take it."""
        if self._row >= len(self._block) or self._shape != (batch, n):
            width = (6 * batch if self._noisy else 0) + (n * batch if self._motor_noise > 0 else 0)
            rows = max(1, _BLOCK_DRAWS // max(width, 1))
            self._block = self.rng.standard_normal((rows, width))
            self._row, self._shape = 0, (batch, n)
        row = self._block[self._row]
        self._row += 1
        out: np.ndarray = row
        return out

    def sample(self, state: PlantState, truth: Truth, time_us: int) -> SensorPacket:
        """The packet at ``time_us``: truth plus bias plus noise (the compiled
        ``plant/_kernel.pyx`` ``imu_sample``), in a packet of its own.

        Parameters
        ----------
        state : PlantState
            The vehicles sampled.
        truth : Truth
            The truth at the instant of ``state`` (its specific force is what the
            accelerometer reads).
        time_us : int
            Simulation time of the sample, the packet's ``time_us`` [us].
        """
        return self.sample_into(state, truth, time_us, self.packet_for(state, truth))

    def packet_for(self, state: PlantState, truth: Truth) -> SensorPacket:
        """A packet that :meth:`sample_into` fills from ``state`` and ``truth``: arrays
        of its own for the samples, ``state``'s and ``truth``'s for the rest (made once
        a run, for each of the loop's two states).

        Parameters
        ----------
        state : PlantState
            The state the packet is sampled from; the packet holds its attitude,
            position, velocity and rates.
        truth : Truth
            The truth the packet is sampled from; the packet holds its specific force.
        """
        batch, n = state.motors_pprz.shape
        return SensorPacket(
            0,
            np.empty((batch, 3)),
            np.empty((batch, 3)),
            state.attitude,
            state.position_ned_m,
            state.velocity_ned_m_s,
            np.empty((batch, n)),
            state.rates_rad_s,
            truth.specific_force_m_s2,
            None,
        )

    def sample_into(
        self, state: PlantState, truth: Truth, time_us: int, packet: SensorPacket
    ) -> SensorPacket:
        """:meth:`sample`, written into ``packet`` (made by :meth:`packet_for` for this
        ``state`` and ``truth``): the same draws, the same values, no array made.

        Parameters
        ----------
        state : PlantState
            The vehicles sampled.
        truth : Truth
            The truth at the instant of ``state``.
        time_us : int
            Simulation time of the sample, the packet's ``time_us`` [us].
        packet : SensorPacket
            Written with the sample, and returned.
        """
        u = state.motors_pprz
        batch, n = u.shape
        draws = self._draws(batch, n) if self._noisy or self._motor_noise > 0 else _NONE
        accel_bias, gyro_bias = self._bias_rows(batch)
        self._imu_sample(
            truth.specific_force_m_s2,
            state.rates_rad_s,
            u,
            accel_bias,
            gyro_bias,
            draws,
            self._noisy,
            self._sigma,
            self._motor_noise,
            packet.accel,
            packet.gyro,
            packet.motors_pprz,
        )
        packet.time_us = time_us
        if self.config.navigation:
            packet.navigation = self.navigation(state)
        return packet

    def _bias_rows(self, batch: int) -> tuple[np.ndarray, np.ndarray]:
        """The accelerometer's and the gyro's biases, a row (3,) for each vehicle."""
        if self._bias_shape != batch:
            self._accel_bias_rows = argument(self._accel_bias, batch, 3)
            self._gyro_bias_rows = argument(self._gyro_bias, batch, 3)
            self._bias_shape = batch
        return self._accel_bias_rows, self._gyro_bias_rows

    def kernel_arguments(
        self, batch: int
    ) -> tuple[np.ndarray, np.ndarray, bool, np.ndarray, float, Callable[[int, int], np.ndarray]]:
        """What the compiled sample takes besides the state, for a caller in C (the
        bridge's compiled tick, ``hil/_crossing.pyx``), which then samples as
        :meth:`sample_into` does, from the same stream: the biases (B, 3) each, whether
        the IMU is noisy, its six sigmas, the motors' sigma and the callable of a
        sample's draws (called only where there is noise).

        Parameters
        ----------
        batch : int
            Number of vehicles ``B``.
        """
        if self.config.navigation:
            raise ValueError("the compiled tick samples no navigation sensors")
        accel_bias, gyro_bias = self._bias_rows(batch)
        return accel_bias, gyro_bias, self._noisy, self._sigma, self._motor_noise, self._draws

    def navigation(self, state: PlantState) -> NavigationSample:
        """Magnetometer, barometer and GPS of the vehicles in ``state`` (the compiled
        ``plant/_kernel.pyx`` ``navigation_sample``, which states the equations: Earth's
        field at home in body axes, the ISA barometer, the flat-earth GPS fix).

        Parameters
        ----------
        state : PlantState
            The vehicles sampled.
        """
        position = state.position_ned_m
        draws = _NONE
        if self._nav_noisy:
            if self._nav_rng is None:
                self._nav_rng = np.random.default_rng([self.config.seed, 1])
            draws = self._nav_rng.standard_normal((position.shape[0], 10))
        mag, pressure, baro, temperature, lat, lon, altitude, velocity = (
            _compiled.navigation_sample(
                state.attitude,
                position,
                state.velocity_ned_m_s,
                draws,
                self._nav_sigma,
                MAG_NED_GAUSS,
                _HOME,
            )
        )
        return NavigationSample(
            mag_gauss=mag,
            pressure_hpa=pressure,
            pressure_altitude_m=baro,
            temperature_c=temperature,
            latitude_deg=lat,
            longitude_deg=lon,
            gps_altitude_m=altitude,
            gps_velocity_ned_m_s=velocity,
        )
