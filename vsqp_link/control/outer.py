"""Outer loops that keep the vehicle hovering while one inner-loop axis is stepped.

Each loop turns a state error into an inner-loop demand with a critically damped
second-order law, ``y_d = w_n^2 (x_ref - x) - 2 zeta w_n x_dot``:

- attitude hold: body angular-acceleration demands ``p_dot, q_dot, r_dot`` from the
  attitude error (level, at a held heading). When a step on the yaw axis ends, the
  vehicle still turns: the loop first brakes the yaw rate (rate damping alone on yaw),
  and holds the heading where the rate has fallen below ``yaw_capture_rate_rad_s``.
  Holding the heading of the step's end instead made the vehicle turn back through its
  overshoot, with demands clipped to the authority: after a 1 s yaw-acceleration step
  it was still turning 3 s later, and the next step of a sequence started from a
  turning vehicle, not from hover;
- altitude hold: the body-z specific force ``a_z`` that gives the demanded vertical
  acceleration at the current tilt.

While an axis is stepped its loop is out of the way (the step sets that output). The
loops read the ground-truth state of the sensor packet (``HIL_STATE_QUATERNION``):
state estimation is not the subject here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsqp_link.airframe import GRAVITY_M_S2
from vsqp_link.rotations import heading_rad, quat_multiply

__all__ = ["OuterLoopConfig", "OuterLoops"]

_ONES2 = np.ones(2)


@dataclass(frozen=True)
class OuterLoopConfig:
    """Gains and switches of the outer loops.

    Attributes
    ----------
    attitude, altitude : bool
        Whether each loop runs; off, its outputs stay at the hover demand
        (``a_z = -g``, no angular acceleration): a pure inner-loop run.
    attitude_w_n_rad_s, yaw_w_n_rad_s, altitude_w_n_rad_s : float
        Natural frequencies, well below the actuators' (about 22 rad/s).
    damping : float
    authority_fraction : float
        The angular-acceleration demands of the attitude loop are clipped to this
        fraction of what the airframe can give on each axis from hover
        (``Airframe.authority``), so that holding hover does not saturate the motors
        and leaves the rest to the other axes.
    yaw_capture_rate_rad_s : float
        After a step on the yaw axis, the yaw rate below which the heading is held
        (above it, the loop brakes the rate).
    """

    attitude: bool = True
    altitude: bool = True
    attitude_w_n_rad_s: float = 6.0
    yaw_w_n_rad_s: float = 3.0
    altitude_w_n_rad_s: float = 2.0
    damping: float = 0.9
    authority_fraction: float = 0.5
    yaw_capture_rate_rad_s: float = 0.05


class OuterLoops:
    """Attitude and altitude hold for a batch of vehicles.

    Parameters
    ----------
    config : OuterLoopConfig
    hover_outputs : numpy.ndarray, shape (4,)
        The inner-loop demand in hover, ``[-g, 0, 0, 0]``.
    authority : numpy.ndarray, shape (4,), optional
        Largest demand per output the airframe can meet (see ``authority_fraction``).
    """

    def __init__(
        self,
        config: OuterLoopConfig,
        hover_outputs: np.ndarray,
        authority: np.ndarray | None = None,
    ) -> None:
        limit = np.full(3, np.inf) if authority is None else np.asarray(authority)[1:]
        self.max_angular_accel = config.authority_fraction * limit
        self.config = config
        self.hover = np.asarray(hover_outputs, dtype=float)
        w_att, w_yaw = config.attitude_w_n_rad_s, config.yaw_w_n_rad_s
        self.kp_att = np.array([w_att**2, w_att**2, w_yaw**2])
        self.kd_att = 2.0 * config.damping * np.array([w_att, w_att, w_yaw])
        self.kp_alt = config.altitude_w_n_rad_s**2
        self.kd_alt = 2.0 * config.damping * config.altitude_w_n_rad_s
        self.heading_ref: np.ndarray | None = None
        self.altitude_ref: np.ndarray | None = None
        self._active_prev = np.zeros(4, dtype=bool)
        self._outer_prev: np.ndarray | None = None
        self._q_ref_conj = np.zeros((1, 4))
        self._braking: np.ndarray | None = None  # (B,): yaw still braked after a step

    def update(
        self,
        attitude: np.ndarray,
        rates: np.ndarray,
        position_ned: np.ndarray,
        velocity_ned: np.ndarray,
        ref_values: np.ndarray,
        ref_active: np.ndarray,
        outer: np.ndarray | None = None,
        outer_active: np.ndarray | None = None,
    ) -> np.ndarray:
        """Inner-loop demand ``y_d``, shape (B, 4), with stepped axes from the reference.

        ``outer``/``outer_active`` (6,): outer-loop references on ``roll, pitch, yaw``
        [rad] (yaw relative to the held heading) and body rates ``p, q, r`` [rad/s];
        an active rate axis is a rate loop (gain ``2 zeta w_n``), an active angle is
        held instead of level or the heading.
        """
        batch = attitude.shape[0]
        released = self._active_prev & ~ref_active
        outer_on = outer_active is not None and bool(outer_active.any())
        if outer_on or self._outer_prev is not None:
            prev = self._outer_prev if self._outer_prev is not None else np.zeros(6, bool)
            now = outer_active if outer_active is not None else np.zeros(6, bool)
            if prev[5] and not now[5]:  # a yaw-rate step ends: hold the heading reached
                released = released.copy()
                released[3] = True
            self._outer_prev = np.array(now, dtype=bool) if outer_on else None
        # after a step on the yaw axis the yaw loop brakes the rate alone (below), and
        # the heading is captured once the rate is small
        capture = None
        braking = self._braking
        if released[3] and self.heading_ref is not None:
            braking = np.ones(batch, dtype=bool)
        if braking is not None:
            still = braking & (np.abs(rates[:, 2]) >= self.config.yaw_capture_rate_rad_s)
            capture = braking & ~still
            braking = self._braking = still if still.any() else None
        captured = self.heading_ref is None
        if self.heading_ref is None:
            self.heading_ref = heading_rad(attitude)
        elif capture is not None and capture.any():
            self.heading_ref = np.where(capture, heading_rad(attitude), self.heading_ref)
            captured = True
        if captured:
            half = 0.5 * self.heading_ref
            # conj(q_ref) for q_ref the pure rotation about z to the held heading
            self._q_ref_conj = np.zeros((batch, 4))
            self._q_ref_conj[:, 0] = np.cos(half)
            self._q_ref_conj[:, 3] = -np.sin(half)
        if self.altitude_ref is None or released[0]:
            self.altitude_ref = position_ned[:, 2].copy()
        self._active_prev = ref_active
        y_d = np.empty((batch, 4))
        y_d[:] = self.hover
        cfg = self.config
        if cfg.attitude:
            q_ref_conj = self._q_ref_conj
            if outer_on:
                assert outer is not None and outer_active is not None
                angles = np.where(outer_active[:3], outer[:3], 0.0)
                q_ref_conj = _euler_conj(angles, self.heading_ref)
            q_err = quat_multiply(q_ref_conj, attitude)
            # rotation vector of the error (small angles), shortest way round
            err = np.copysign(2.0, q_err[:, :1]) * q_err[:, 1:]
            demand = -self.kp_att * err - self.kd_att * rates
            if braking is not None:
                demand[:, 2] = np.where(braking, -self.kd_att[2] * rates[:, 2], demand[:, 2])
            if outer_on:
                assert outer is not None and outer_active is not None
                rate_loop = self.kd_att * (outer[3:] - rates)
                demand = np.where(outer_active[3:], rate_loop, demand)
            lim = self.max_angular_accel
            y_d[:, 1:] = np.minimum(np.maximum(demand, -lim), lim)
        if cfg.altitude:
            xy = attitude[:, 1:3]
            r33 = 1.0 - 2.0 * (xy * xy) @ _ONES2
            a_down = self.kp_alt * (self.altitude_ref - position_ned[:, 2])
            a_down -= self.kd_alt * velocity_ned[:, 2]
            y_d[:, 0] = (a_down - GRAVITY_M_S2) / np.maximum(r33, 0.2)
        return np.where(ref_active, ref_values, y_d)


def _euler_conj(angles: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """conj(q_ref), q_ref = yaw(heading + angles[2]) pitch(angles[1]) roll(angles[0]),
    shape (B, 4) (ZYX Euler angles, FRD body to NED)."""
    roll, pitch = 0.5 * angles[0], 0.5 * angles[1]
    yaw = 0.5 * (heading + angles[2])
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    q = np.stack(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ],
        axis=-1,
    )
    return q * np.array([1.0, -1.0, -1.0, -1.0])
