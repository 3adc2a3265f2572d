"""6-DOF rigid body with motor dynamics, for a batch of vehicles.

Frames: NED world, FRD body, attitude as a quaternion ``[w, x, y, z]`` from body to
NED. Every motor pushes along body -z with thrust ``k u``; its moment is
``r x (0, 0, -k u)`` plus the reaction torque ``yaw_sign (tau u + beta u_dot)`` about
body z (drag and propeller inertia). Forces and moments are computed here from the
motor geometry, independently of the effectiveness matrices the controllers invert.

Integration over one plant step ``dt`` with the command held (zero-order hold), in the
compiled kernel ``plant/_kernel.pyx`` and its ``_step4.h`` (built at install time; it
steps the batch four vehicles at a time):

- motors, first-order: the exact exponential ``u' = u_c + (u - u_c) exp(-e dt)``;
  the realistic option picks the spin-up or spin-down corner frequency by the sign of
  ``u_c - u`` and limits the rate;
- angular rates: the exact integral of the motor moments (mean motor state over the
  step, and ``beta`` times the change of state), gyroscopic term at the start;
- attitude: the quaternion exponential of the mean rate;
- translation: thrust from the mean motor state, rotated by the attitude at the start,
  plus gravity; a flat ground at ``z = 0`` that the vehicle cannot go through.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

from vsqp_link.airframe import GRAVITY_M_S2, Airframe
from vsqp_link.kernels import argument, compiled

if TYPE_CHECKING:
    from vsqp_link.plant import _kernel as _compiled
    from vsqp_link.plant._kernel import PlantKernel
else:
    _compiled = compiled("vsqp_link.plant._kernel")

__all__ = ["ActuatorModel", "Plant", "PlantConfig", "PlantState", "Truth"]


class ActuatorModel(StrEnum):
    """How the plant's motors respond to commands."""

    FIRST_ORDER = "first-order"
    """(1) with the airframe's corner frequencies."""
    REALISTIC = "realistic"
    """Different spin-up and spin-down corner frequencies, and a rate limit."""


@dataclass(frozen=True)
class PlantConfig:
    """Settings of the simulated vehicle.

    Attributes
    ----------
    rate_hz : float
        Plant integration rate [Hz]; a multiple of the control rate.
    actuators : ActuatorModel
        How the motors respond to commands.
    initial_altitude_m : float
        Height above ground of the initial hover [m]; 0 starts at rest on the ground,
        motors stopped (as PX4 expects to boot), and the vehicle lifts off once its
        thrust exceeds its weight.
    bench : bool
        Clamped on a motor test bench: the body does not move, only the motors do.
    """

    rate_hz: float = 1000.0
    actuators: ActuatorModel = ActuatorModel.FIRST_ORDER
    initial_altitude_m: float = 10.0
    bench: bool = False


@dataclass(slots=True)
class PlantState:
    """State of a batch of vehicles at one instant (all arrays (B, .)).

    Attributes
    ----------
    position_ned_m, velocity_ned_m_s : (B, 3)
        Position [m] and velocity [m/s], NED.
    attitude : (B, 4)
        Quaternion ``[w, x, y, z]``, body to NED.
    rates_rad_s : (B, 3)
        Body angular rates, FRD.
    motors_pprz : (B, n)
        Motor state.
    command_pprz : (B, n)
        The command held over the last step, inside the limits (the accelerations at
        this instant depend on it through ``u_dot``).
    on_ground : (B,) bool
        Resting on the ground (pressed onto it, not moving).
    """

    position_ned_m: np.ndarray
    velocity_ned_m_s: np.ndarray
    attitude: np.ndarray
    rates_rad_s: np.ndarray
    motors_pprz: np.ndarray
    command_pprz: np.ndarray
    on_ground: np.ndarray

    def copy(self) -> PlantState:
        """A state with arrays of its own (the loop writes its states again)."""
        return PlantState(*(np.array(a) for a in self.arrays()))

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The seven arrays, in the order of the fields."""
        return (
            self.position_ned_m,
            self.velocity_ned_m_s,
            self.attitude,
            self.rates_rad_s,
            self.motors_pprz,
            self.command_pprz,
            self.on_ground,
        )


@dataclass(slots=True, init=False)
class Truth:
    """Accelerations at one instant, under the command held (all (B, .)).

    Attributes
    ----------
    specific_force_m_s2 : (B, 3)
        Body specific force: what an ideal accelerometer reads.
    angular_accel_rad_s2 : (B, 3)
        Body angular acceleration.
    motor_rate_pprz_s : (B, n)
        Rate of change of the motor state.
    outputs : (B, 4)
        The controlled outputs ``[a_z, p_dot, q_dot, r_dot]``: the plant's kernel writes
        them beside the rest; a truth made without them computes them from its fields.
    """

    specific_force_m_s2: np.ndarray
    angular_accel_rad_s2: np.ndarray
    motor_rate_pprz_s: np.ndarray
    outputs: np.ndarray = field(init=False)  # (dataclasses.replace computes them again)

    def __init__(
        self,
        specific_force_m_s2: np.ndarray,
        angular_accel_rad_s2: np.ndarray,
        motor_rate_pprz_s: np.ndarray,
        outputs: np.ndarray | None = None,
    ) -> None:
        self.specific_force_m_s2 = specific_force_m_s2
        self.angular_accel_rad_s2 = angular_accel_rad_s2
        self.motor_rate_pprz_s = motor_rate_pprz_s
        if outputs is None:
            outputs = np.concatenate([specific_force_m_s2[:, 2:3], angular_accel_rad_s2], 1)
        self.outputs = outputs

    @classmethod
    def empty(cls, batch: int, n: int) -> Truth:
        """A truth of ``batch`` vehicles of ``n`` motors, its arrays not yet written
        (:meth:`Plant.advance_into` writes them).

        Parameters
        ----------
        batch : int
            Number of vehicles ``B``.
        n : int
            Number of motors of each.
        """
        return cls(np.empty((batch, 3)), np.empty((batch, 3)), np.empty((batch, n)),
                   np.empty((batch, 4)))  # fmt: skip


class Plant:
    """The simulated vehicle; :meth:`step` advances a batch by one plant step.

    Parameters
    ----------
    airframe : Airframe
        The vehicle simulated: its geometry, mass, inertia and motors.
    config : PlantConfig or None
        The plant's settings; ``None`` means ``PlantConfig()``.
    """

    def __init__(self, airframe: Airframe, config: PlantConfig | None = None) -> None:
        self.airframe = airframe
        self.config = config or PlantConfig()
        self.dt = dt = 1.0 / self.config.rate_hz
        motors = airframe.motors
        k = np.array([m.thrust_n_per_pprz for m in motors])
        sign = np.array([float(m.yaw_sign) for m in motors])
        tau = sign * np.array([m.yaw_torque_nm_per_pprz for m in motors])
        beta = sign * np.array([m.prop_inertia_nm_per_pprz_s for m in motors])
        r = np.array([m.position_m for m in motors], dtype=float)
        n = len(motors)
        # (n, 3): r x F per pprz, F = (0, 0, -k): (-k r_y, k r_x, 0) (np.cross's terms
        # without its products by zero)
        moment_u = np.zeros((n, 3))
        moment_u[:, 0] = -k * r[:, 1]
        moment_u[:, 1] = k * r[:, 0]
        moment_u[:, 2] += tau
        moment_udot = np.zeros((n, 3))
        moment_udot[:, 2] = beta
        self.mass = airframe.mass_kg
        self.inertia = airframe.inertia_kg_m2
        self._inv_inertia = 1.0 / self.inertia
        Ixx, Iyy, Izz = self.inertia
        self._gyro_coeff = np.array([Izz - Iyy, Ixx - Izz, Iyy - Ixx])
        self._k_over_m = k / self.mass
        self._moment_u = moment_u
        self._moment_udot = moment_udot
        self.u_min = airframe.u_min
        self.u_max = airframe.u_max
        e = airframe.eps_u
        if self.config.actuators is ActuatorModel.REALISTIC:

            def pick(attr: str) -> np.ndarray:
                return np.array(
                    [getattr(m, attr) or m.corner_frequency_rad_s for m in motors], float
                )

            self._e_up, self._e_down = pick("spin_up_rad_s"), pick("spin_down_rad_s")
            self._rate_limit: np.ndarray | None = np.array(
                [m.rate_limit_pprz_s or np.inf for m in motors], dtype=float
            )
        else:
            self._e_up = self._e_down = e
            self._rate_limit = None
        self._a_up, self._a_down = np.exp(-self._e_up * dt), np.exp(-self._e_down * dt)
        # mean of the state over a step, as a fraction of (u - u_c): (1 - a)/(e dt)
        self._m_up = (1.0 - self._a_up) / (self._e_up * dt)
        self._m_down = (1.0 - self._a_down) / (self._e_down * dt)
        self._kernel = self._compiled()

    @property
    def kernel(self) -> PlantKernel:
        """The compiled kernel with this plant's constants (for a caller in C)."""
        return self._kernel

    def _compiled(self) -> PlantKernel:
        """The compiled kernel with this plant's constants."""
        f = argument
        realistic = self._rate_limit is not None
        return _compiled.PlantKernel(
            self.dt,
            GRAVITY_M_S2,
            f(self._k_over_m),
            f(self._inv_inertia),
            f(self._gyro_coeff, dtype=float),
            f(self._moment_u),
            f(self._moment_udot),
            f(self._a_up, dtype=float),
            f(self._a_down, dtype=float),
            f(self._m_up, dtype=float),
            f(self._m_down, dtype=float),
            f(self._e_up, dtype=float),
            f(self._e_down, dtype=float),
            f(self._rate_limit if realistic else np.zeros(len(self._k_over_m))),
            f(self.u_min, dtype=float),
            f(self.u_max, dtype=float),
            realistic,
            self.config.bench,
        )

    # -- initial state -------------------------------------------------------------------
    def initial_state(self, batch: int = 1) -> PlantState:
        """Level, heading north, at the configured altitude: hovering at trim, or (at 0 m)
        at rest on the ground with the motors stopped.

        Parameters
        ----------
        batch : int
            Number of vehicles ``B``.
        """
        if self.config.initial_altitude_m > 0:
            return self.hover_state(batch)
        state = self.hover_state(batch)
        stopped = np.broadcast_to(self.u_min, state.motors_pprz.shape).copy()
        return replace(
            state,
            motors_pprz=stopped,
            command_pprz=stopped.copy(),
            on_ground=np.ones(batch, dtype=bool),
        )

    def hover_state(self, batch: int = 1) -> PlantState:
        """Hovering at trim, level, heading north, at the configured altitude.

        Parameters
        ----------
        batch : int
            Number of vehicles ``B``.
        """
        n = self.airframe.n_actuators
        u = np.broadcast_to(self.airframe.hover_trim, (batch, n)).copy()
        attitude = np.zeros((batch, 4))
        attitude[:, 0] = 1.0
        position = np.zeros((batch, 3))
        position[:, 2] = -self.config.initial_altitude_m
        return PlantState(
            position_ned_m=position,
            velocity_ned_m_s=np.zeros((batch, 3)),
            attitude=attitude,
            rates_rad_s=np.zeros((batch, 3)),
            motors_pprz=u,
            command_pprz=u.copy(),
            on_ground=np.zeros(batch, dtype=bool),
        )

    # -- outputs ------------------------------------------------------------------------
    def truth(self, state: PlantState) -> Truth:
        """Specific force and angular acceleration at the instant of ``state`` (the
        compiled kernel's ``truth``).

        Parameters
        ----------
        state : PlantState
            The vehicles, under the command they hold (``command_pprz``).
        """
        B, n = state.motors_pprz.shape
        filled = (np.empty((B, 3)), np.empty((B, 3)), np.empty((B, n)), np.empty((B, 4)))
        self._kernel.truth(
            state.attitude,
            state.rates_rad_s,
            state.motors_pprz,
            state.command_pprz,
            state.on_ground,
            *filled,
        )
        return Truth(*filled)

    def extremes(self, state: PlantState, truth: Truth) -> tuple[float, float, float, float]:
        """The batch's largest tilt from level [rad], largest body rate [rad/s], largest
        acceleration relative to the ground [m/s^2] and lowest altitude [m]: what the
        abort limits of a sequence are held to (``Limits.breach``).

        Parameters
        ----------
        state : PlantState
        truth : Truth
            The truth at the instant of ``state``; the acceleration is its specific force
            rotated to NED, plus gravity.
        """
        return self._kernel.extremes(
            state.attitude, state.rates_rad_s, state.position_ned_m, truth.specific_force_m_s2
        )

    # -- one step -----------------------------------------------------------------------
    def step(self, state: PlantState, u_command: np.ndarray, steps: int = 1) -> PlantState:
        """Advance by ``steps`` plant steps ``dt`` with ``u_command`` (B, n) [pprz] held.

        The equations are the compiled kernel's (``plant/_kernel.pyx``), which loops
        over the batch; the module docstring states them.

        Parameters
        ----------
        state : PlantState
            The state to start from; the new state has arrays of its own.
        u_command : numpy.ndarray
            Motor commands, shape (B, n) [pprz]; clipped to each motor's range.
        steps : int
            Number of plant steps (each ``1 / PlantConfig.rate_hz``).
        """
        return self.advance(state, u_command, steps)[0]

    def advance_into(
        self,
        state: PlantState,
        u_command: np.ndarray,
        steps: int,
        out: PlantState,
        truth: Truth,
    ) -> None:
        """:meth:`advance`, writing the new state into ``out`` and its truth into
        ``truth`` (arrays of ``state``'s shapes, not ``state``'s own): the loop's way, a
        tick making no array.

        Parameters
        ----------
        state : PlantState
            The state to start from.
        u_command : numpy.ndarray
            Motor commands, shape (B, n) [pprz]; clipped to each motor's range.
        steps : int
            Number of plant steps (each ``1 / PlantConfig.rate_hz``).
        out : PlantState
            Written with the new state.
        truth : Truth
            Written with the truth of the new state.
        """
        try:  # (the kernel checks every array; commands of other layouts are copied)
            self._step_into(state, u_command, steps, out, truth)
        except ValueError:
            if u_command.dtype == np.float64 and u_command.flags.c_contiguous:
                raise
            u_command = np.ascontiguousarray(u_command, dtype=float)
            self._step_into(state, u_command, steps, out, truth)

    def _step_into(
        self, state: PlantState, u: np.ndarray, steps: int, out: PlantState, truth: Truth
    ) -> None:
        self._kernel.step(
            state.position_ned_m,
            state.velocity_ned_m_s,
            state.attitude,
            state.rates_rad_s,
            state.motors_pprz,
            u,
            state.on_ground,
            out.position_ned_m,
            out.velocity_ned_m_s,
            out.attitude,
            out.rates_rad_s,
            out.motors_pprz,
            out.command_pprz,
            out.on_ground,
            steps,
            truth.specific_force_m_s2,
            truth.angular_accel_rad_s2,
            truth.motor_rate_pprz_s,
            truth.outputs,
        )

    def advance(
        self, state: PlantState, u_command: np.ndarray, steps: int = 1
    ) -> tuple[PlantState, Truth]:
        """:meth:`step`, and the :meth:`truth` of the state it ends in, in one call.

        Parameters
        ----------
        state : PlantState
            The state to start from; the new state has arrays of its own.
        u_command : numpy.ndarray
            Motor commands, shape (B, n) [pprz]; clipped to each motor's range.
        steps : int
            Number of plant steps (each ``1 / PlantConfig.rate_hz``).
        """
        if u_command.dtype != np.float64 or not u_command.flags.c_contiguous:
            u_command = np.ascontiguousarray(u_command, dtype=float)
        p, v, q, w, u, target, ground, force, alpha, u_dot, outputs = self._kernel.advance(
            state.position_ned_m,
            state.velocity_ned_m_s,
            state.attitude,
            state.rates_rad_s,
            state.motors_pprz,
            u_command,
            state.on_ground,
            steps,
        )  # the new arrays made by the kernel: cheaper than from here
        return PlantState(p, v, q, w, u, target, ground), Truth(force, alpha, u_dot, outputs)
