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
from typing import TYPE_CHECKING

import numpy as np

from vsqp_link.airframe import GRAVITY_M_S2

if TYPE_CHECKING:
    from vsqp_link.control._kernel import OuterArguments

__all__ = ["OuterLoopConfig", "OuterLoops"]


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
    """Attitude and altitude hold for a batch of vehicles: the gains, run by the control
    kernel (:meth:`kernel_arguments`).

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

    def kernel_arguments(self) -> OuterArguments:
        """The loops' gains for the control kernel.

        The tick itself, in ``control/_kernel.pyx`` (``ControlKernel._hold`` and
        ``_demand``; ``_inner4.h``'s ``vsqp_outer4`` four vehicles at a time): the
        attitude error ``q_err = conj(q_ref) q`` as a rotation vector
        ``2 sign(q_err_w) q_err_xyz``, the demand ``-kp err - kd w`` clipped to the
        authority (on a braked yaw, ``-kd r``; on an active outer rate axis,
        ``kd (rate_ref - w)``; on active outer angles, ``q_ref`` from them), and
        ``a_z = (kp_alt (z_ref - z) - kd_alt v_z - g) / max(R33, 0.2)``.
        """
        c = self.config
        return {
            "attitude": c.attitude,
            "altitude": c.altitude,
            "kp_att": self.kp_att,
            "kd_att": self.kd_att,
            "max_angular_accel": self.max_angular_accel,
            "kp_alt": float(self.kp_alt),
            "kd_alt": float(self.kd_alt),
            "capture_rate": float(c.yaw_capture_rate_rad_s),
            "hover": self.hover,
            "gravity": GRAVITY_M_S2,
        }
