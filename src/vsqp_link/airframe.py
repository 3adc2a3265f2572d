"""The vehicle: mass, inertia, motors, and the effectiveness the control laws invert.

An airframe is a TOML file (the default VSQP ships as package data, ``vsqp.toml``).
Everything the control laws need is derived from it here: ``F_u`` and ``F_udot``
(paper (11)-(13)), ``eps_u`` (14), ``eps_y`` (8) and the hover trim.

Outputs, in order (:data:`OUTPUTS`): body-z specific force ``a_z`` [m/s^2] and the body
angular accelerations ``p_dot, q_dot, r_dot`` [rad/s^2]. Frames: FRD body, NED world.
Actuator unit: pprz (0..9600 on the VSQP). Every motor pushes along body -z.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from vsqp_link.errors import AirframeError, read_text_file
from vsqp_link.usertext import load_toml, toml_comment, toml_string

__all__ = [
    "GRAVITY_M_S2",
    "HOVER_OUTPUTS",
    "OUTPUTS",
    "OUTPUT_UNITS",
    "Airframe",
    "Motor",
    "acting",
    "airframe_to_toml",
    "slowest_acting",
    "default_airframe",
    "load_airframe",
    "parse_airframe",
]

GRAVITY_M_S2 = 9.80665
"""Standard gravity [m/s^2]."""

OUTPUTS: tuple[str, ...] = ("a_z", "p_dot", "q_dot", "r_dot")
"""Names of the controlled outputs, in the order of the rows of ``F_u``."""

OUTPUT_UNITS: tuple[str, ...] = ("m/s^2", "rad/s^2", "rad/s^2", "rad/s^2")

HOVER_OUTPUTS: tuple[float, ...] = (-GRAVITY_M_S2, 0.0, 0.0, 0.0)
"""The outputs in hover: ``a_z = -g`` (specific force, FRD), no rotation."""

_NONZERO_RTOL = 1e-9


@dataclass(frozen=True)
class Motor:
    """One motor-propeller pair.

    Attributes
    ----------
    name : str
        The motor's name, unique within its airframe (a bench plan's motor steps name
        motors by it).
    position_m : numpy.ndarray, shape (3,)
        Position relative to the centre of gravity, FRD body frame [m].
    yaw_sign : int
        +1 when drag torque and spin-up torque push the body to positive yaw, else -1.
    thrust_n_per_pprz : float
        Thrust effectiveness ``k`` [N/pprz].
    yaw_torque_nm_per_pprz : float
        Drag-torque effectiveness ``tau`` [Nm/pprz], magnitude.
    prop_inertia_nm_per_pprz_s : float
        Torque per rate of change of the motor state, ``beta`` [Nm/(pprz/s)], magnitude.
    corner_frequency_rad_s : float
        First-order corner frequency ``e`` of (1) [rad/s].
    min_pprz, max_pprz : float
        Actuator range [pprz].
    spin_up_rad_s, spin_down_rad_s : float or None
        Corner frequencies when speeding up / slowing down, used by the plant's
        realistic-actuator option; ``None`` means ``corner_frequency_rad_s``.
    rate_limit_pprz_s : float or None
        Largest rate of change of the motor state in the realistic-actuator option
        [pprz/s]; ``None`` means no limit.
    channel : int or None
        Index of this motor's control in MAVLink's ``HIL_ACTUATOR_CONTROLS.controls``
        (0..15); ``None`` means the motor's position in the list.
    control_min, control_max : float
        The normalised controls that command ``min_pprz`` and ``max_pprz``; in between
        the map is linear. The default 0..1 is PX4's for motors.
    """

    name: str
    position_m: np.ndarray
    yaw_sign: int
    thrust_n_per_pprz: float
    yaw_torque_nm_per_pprz: float
    prop_inertia_nm_per_pprz_s: float
    corner_frequency_rad_s: float
    min_pprz: float = 0.0
    max_pprz: float = 9600.0
    spin_up_rad_s: float | None = None
    spin_down_rad_s: float | None = None
    rate_limit_pprz_s: float | None = None
    channel: int | None = None
    control_min: float = 0.0
    control_max: float = 1.0


N_CONTROL_CHANNELS = 16
"""Controls in one ``HIL_ACTUATOR_CONTROLS`` message."""

MAX_CORNER_FREQUENCY_RAD_S = 1e4
"""The fastest motor an airframe may have: 1.6 kHz, about three times a 1 kHz control
rate's Nyquist frequency (a multirotor's motors are 5 to 200 rad/s)."""


@dataclass(frozen=True)
class Airframe:
    """A rigid vehicle with ``n`` motors; see the module docstring for conventions.

    Build it with :func:`parse_airframe`, :func:`load_airframe` or
    :func:`default_airframe`; the constructor validates and raises
    :class:`~vsqp_link.errors.AirframeError` naming the bad field.

    Attributes
    ----------
    name : str
        The vehicle's name (errors name it when there is no ``source``).
    mass_kg : float
        Mass [kg].
    inertia_kg_m2 : numpy.ndarray
        Principal moments of inertia ``[Ixx, Iyy, Izz]`` about the FRD body axes, shape
        (3,) [kg m^2].
    motors : tuple of Motor
        The ``n`` motors, at least one; their order is the order of the actuator columns
        (``F_u``, the commands).
    control_rate_hz : float
        Rate of the control loop that flies the vehicle [Hz], at most
        :data:`MAX_RATE_HZ`.
    description : str
        A line of free text about the vehicle.
    source : str
        Where the airframe was read from (a file's path), named in errors; not compared
        when airframes are.
    """

    name: str
    mass_kg: float
    inertia_kg_m2: np.ndarray
    motors: tuple[Motor, ...]
    control_rate_hz: float = 500.0
    description: str = ""
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        where = self.source or self.name
        if not (math.isfinite(self.mass_kg) and self.mass_kg > 0):
            raise AirframeError(f"{where}: mass_kg must be positive, got {self.mass_kg}")
        inertia = np.asarray(self.inertia_kg_m2, dtype=float)
        if inertia.shape != (3,) or not np.all(np.isfinite(inertia) & (inertia > 0)):
            raise AirframeError(
                f"{where}: inertia_kg_m2 must be three positive numbers [Ixx, Iyy, Izz], "
                f"got {self.inertia_kg_m2!r}"
            )
        object.__setattr__(self, "inertia_kg_m2", inertia)
        if not (math.isfinite(self.control_rate_hz) and 0 < self.control_rate_hz <= MAX_RATE_HZ):
            raise AirframeError(
                f"{where}: control_rate_hz must be positive and at most {MAX_RATE_HZ:g}, "
                f"got {self.control_rate_hz}"
            )
        if not self.motors:
            raise AirframeError(f"{where}: at least one [[motors]] entry is needed")
        names = [m.name for m in self.motors]
        if len(set(names)) != len(names):
            raise AirframeError(f"{where}: motor names must be unique, got {names}")
        for i, m in enumerate(self.motors):
            _check_motor(where, i, m)
        channels = self.channels.tolist()
        beyond = [i for i, c in enumerate(channels) if c >= N_CONTROL_CHANNELS]
        if beyond:
            i = beyond[0]
            raise AirframeError(
                f"{where}: motors[{i}] ('{self.motors[i].name}') has no channel, and its "
                f"index {i} is beyond the {N_CONTROL_CHANNELS} channels of "
                f"HIL_ACTUATOR_CONTROLS (0..{N_CONTROL_CHANNELS - 1}): at most "
                f"{N_CONTROL_CHANNELS} motors"
            )
        if len(set(channels)) != len(channels):
            raise AirframeError(
                f"{where}: control channels must differ between motors, got {channels}"
            )
        rank = np.linalg.matrix_rank(self.F_u)
        if rank < len(OUTPUTS):
            raise AirframeError(
                f"{where}: effectiveness F_u is rank-deficient (rank {rank} < "
                f"{len(OUTPUTS)} outputs {', '.join(OUTPUTS)}): the motors cannot "
                "control every output independently"
            )
        trim = self.hover_trim
        for m, u in zip(self.motors, trim, strict=True):
            if not m.min_pprz <= u <= m.max_pprz:
                raise AirframeError(
                    f"{where}: hover trim of motor '{m.name}' is {u:.0f} pprz, outside "
                    f"its range [{m.min_pprz:g}, {m.max_pprz:g}]: the vehicle cannot hover"
                )

    # -- sizes ---------------------------------------------------------------------
    @property
    def n_actuators(self) -> int:
        return len(self.motors)

    @property
    def n_outputs(self) -> int:
        return len(OUTPUTS)

    # -- per-motor columns -------------------------------------------------------------
    def _column(self, attr: str) -> np.ndarray:
        return np.array([float(getattr(m, attr)) for m in self.motors])

    @cached_property
    def positions_m(self) -> np.ndarray:
        """Motor positions, shape (n, 3), FRD [m]."""
        return np.array([m.position_m for m in self.motors], dtype=float)

    @cached_property
    def thrust(self) -> np.ndarray:
        """``k`` per motor, shape (n,) [N/pprz]."""
        return self._column("thrust_n_per_pprz")

    @cached_property
    def yaw_torque(self) -> np.ndarray:
        """Signed drag torque per motor, ``yaw_sign * tau``, shape (n,) [Nm/pprz]."""
        out: np.ndarray = self._column("yaw_sign") * self._column("yaw_torque_nm_per_pprz")
        return out

    @cached_property
    def prop_inertia(self) -> np.ndarray:
        """Signed ``yaw_sign * beta`` per motor, shape (n,) [Nm/(pprz/s)]."""
        out: np.ndarray = self._column("yaw_sign") * self._column("prop_inertia_nm_per_pprz_s")
        return out

    @cached_property
    def eps_u(self) -> np.ndarray:
        """Actuator corner frequencies, the diagonal of ``eps_u`` (14), shape (n,) [rad/s]."""
        return self._column("corner_frequency_rad_s")

    @cached_property
    def u_min(self) -> np.ndarray:
        return self._column("min_pprz")

    @cached_property
    def u_max(self) -> np.ndarray:
        return self._column("max_pprz")

    # -- effectiveness ----------------------------------------------------------------
    @cached_property
    def J(self) -> np.ndarray:
        """``diag(1/m, 1/Ixx, 1/Iyy, 1/Izz)`` (11)."""
        return np.diag(1.0 / np.concatenate([[self.mass_kg], self.inertia_kg_m2]))

    @cached_property
    def F_u(self) -> np.ndarray:
        """Effectiveness of the actuator state on the outputs (12), shape (4, n).

        Row ``a_z``: ``-k/m``; rows ``p_dot, q_dot``: the moment ``r x (0, 0, -k)``
        over the inertia; row ``r_dot``: ``yaw_sign tau / Izz``.
        """
        return self.effectiveness()[0]

    @cached_property
    def F_udot(self) -> np.ndarray:
        """Effectiveness of the actuator rate on the outputs (13), shape (4, n)."""
        return self.effectiveness()[1]

    def effectiveness(
        self,
        thrust: np.ndarray | None = None,
        yaw_torque: np.ndarray | None = None,
        prop_inertia: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``F_u`` (12) and ``F_udot`` (13) of this airframe, or of a batch of airframes
        that differ from it in their motors' values (what a Monte Carlo's controllers
        believe): shapes (..., 4, n).

        Parameters
        ----------
        thrust : numpy.ndarray, shape (..., n), or None
            ``k`` per motor [N/pprz]; None: the motors'.
        yaw_torque : numpy.ndarray, shape (..., n), or None
            ``tau`` per motor, without its sign [Nm/pprz]; None: the motors'.
        prop_inertia : numpy.ndarray, shape (..., n), or None
            ``beta`` per motor, without its sign [Nm/(pprz/s)]; None: the motors'.
        """
        sign = self._column("yaw_sign")
        k = self.thrust if thrust is None else np.asarray(thrust, dtype=float)
        tau = self.yaw_torque if yaw_torque is None else sign * np.asarray(yaw_torque)
        beta = self.prop_inertia if prop_inertia is None else sign * np.asarray(prop_inertia)
        x, y = self.positions_m[:, 0], self.positions_m[:, 1]
        forces_moments = np.stack([-k, -y * k, x * k, tau], axis=-2)
        rows = np.zeros((*beta.shape[:-1], len(OUTPUTS), self.n_actuators))
        rows[..., 3, :] = beta
        F_u: np.ndarray = self.J @ forces_moments
        F_udot: np.ndarray = self.J @ rows
        return F_u, F_udot

    @cached_property
    def eps_y(self) -> np.ndarray:
        """Pseudo-control gains (8): per output, the slowest actuator acting on it [rad/s]."""
        return slowest_acting(self.F_u, self.eps_u)

    @cached_property
    def hover_outputs(self) -> np.ndarray:
        """The outputs in hover: ``a_z = -g`` (specific force, FRD), no rotation."""
        return np.array(HOVER_OUTPUTS)

    @cached_property
    def hover_trim(self) -> np.ndarray:
        """Actuator state that hovers with the linear model, shape (n,) [pprz].

        The minimum-norm solution of ``F_u u = [-g, 0, 0, 0]`` (unique for four motors).
        """
        trim, *_ = np.linalg.lstsq(self.F_u, self.hover_outputs, rcond=None)
        out: np.ndarray = trim
        return out

    @cached_property
    def authority(self) -> np.ndarray:
        """Largest demand per output, either sign, reachable from hover [output unit].

        A demand on one output alone is allocated as ``du = F_u^+ e_i y``; it is
        reachable while every motor stays in its range around the trim.
        """
        P = np.linalg.pinv(self.F_u)
        up, down = self.u_max - self.hover_trim, self.u_min - self.hover_trim
        out = np.empty(self.n_outputs)
        for i in range(self.n_outputs):
            d = P[:, i]
            with np.errstate(divide="ignore"):
                pos = np.where(d > 0, up / d, np.where(d < 0, down / d, np.inf))
                neg = np.where(d > 0, -down / d, np.where(d < 0, -up / d, np.inf))
            out[i] = min(pos.min(), neg.min())
        return out

    @cached_property
    def capability(self) -> np.ndarray:
        """Largest demand per output, either sign, any allocation can hold [output unit].

        A linear programme per output and sign: push ``F_u (u - trim)`` along that
        output while the other outputs stay at hover and every motor in its range.
        Above :attr:`authority` (the pseudo-inverse's reach) only a constrained
        allocation (WLS) gets there; above this, nothing does.
        """
        from scipy.optimize import linprog

        F, trim = self.F_u, self.hover_trim
        bounds = list(zip(self.u_min - trim, self.u_max - trim, strict=True))
        out = np.empty(self.n_outputs)
        for i in range(self.n_outputs):
            others = np.delete(F, i, axis=0)
            best = np.inf
            for sign in (1.0, -1.0):
                res = linprog(-sign * F[i], A_eq=others, b_eq=np.zeros(len(others)), bounds=bounds)
                best = min(best, float(-res.fun) if res.status == 0 else 0.0)
            out[i] = best
        return out

    # -- the flight controller's controls ----------------------------------------------
    @cached_property
    def channels(self) -> np.ndarray:
        """Control channel of each motor in ``HIL_ACTUATOR_CONTROLS``, shape (n,)."""
        return np.array(
            [i if m.channel is None else m.channel for i, m in enumerate(self.motors)], dtype=int
        )

    @cached_property
    def _control_map(self) -> tuple[np.ndarray, np.ndarray]:
        c_min = self._column("control_min")
        scale = (self.u_max - self.u_min) / (self._column("control_max") - c_min)
        return c_min, scale

    def controls_from_pprz(self, u_pprz: np.ndarray) -> np.ndarray:
        """Normalised controls, shape (B, 16), for motor commands ``u_pprz`` (B, n).

        Channels no motor uses are 0.

        Parameters
        ----------
        u_pprz : numpy.ndarray
            Motor commands of ``B`` vehicles, shape (B, n), in the order of
            :attr:`motors` [pprz].
        """
        c_min, scale = self._control_map
        u = np.asarray(u_pprz, dtype=float)
        controls = np.zeros((u.shape[0], N_CONTROL_CHANNELS))
        controls[:, self.channels] = c_min + (u - self.u_min) / scale
        return controls

    @cached_property
    def _control_lists(self) -> tuple[list[int], list[float], list[float], list[float]]:
        c_min, scale = self._control_map
        return self.channels.tolist(), c_min.tolist(), scale.tolist(), self.u_min.tolist()

    def control_row(self, u_pprz: Sequence[float]) -> list[float]:
        """:meth:`controls_from_pprz` of one vehicle's commands, as the 16 floats of
        its ``HIL_ACTUATOR_CONTROLS``: the same arithmetic, float by float (numpy on a
        (1, n) array costs a flight controller 3 us a tick).

        Parameters
        ----------
        u_pprz : Sequence[float]
            The vehicle's ``n`` motor commands, in the order of :attr:`motors` [pprz].
        """
        channels, c_min, scale, u_min = self._control_lists
        out = [0.0] * N_CONTROL_CHANNELS
        for ch, cm, s, lo, x in zip(channels, c_min, scale, u_min, u_pprz, strict=True):
            out[ch] = cm + (x - lo) / s
        return out

    def pprz_from_controls(self, controls: np.ndarray) -> np.ndarray:
        """Motor commands [pprz], shape (B, n), from normalised controls (B, 16).

        The inverse of :meth:`controls_from_pprz`; not clipped to the motors' range.

        Parameters
        ----------
        controls : numpy.ndarray
            Normalised controls of ``B`` vehicles, shape (B, 16), indexed by channel (as
            ``HIL_ACTUATOR_CONTROLS.controls``).
        """
        c_min, scale = self._control_map
        c = np.asarray(controls, dtype=float)[:, self.channels]
        out: np.ndarray = self.u_min + (c - c_min) * scale
        return out

    def with_control_rate(self, rate_hz: float) -> Airframe:
        """The same vehicle flown by a controller at ``rate_hz``.

        Parameters
        ----------
        rate_hz : float
            The new ``control_rate_hz`` [Hz].
        """
        return replace(self, control_rate_hz=float(rate_hz))

    def with_corner_frequencies(self, eps_u: np.ndarray) -> Airframe:
        """A copy with other corner frequencies (for model-error studies).

        Parameters
        ----------
        eps_u : numpy.ndarray
            The new ``corner_frequency_rad_s`` of each motor, shape (n,), in the order of
            :attr:`motors` [rad/s].
        """
        motors = tuple(
            replace(m, corner_frequency_rad_s=float(e))
            for m, e in zip(self.motors, eps_u, strict=True)
        )
        return replace(self, motors=motors)

    def with_prop_inertia(self, scale: float) -> Airframe:
        """A copy with every ``beta`` multiplied by ``scale`` (0 turns F_udot off).

        Parameters
        ----------
        scale : float
            Factor on every motor's ``prop_inertia_nm_per_pprz_s``.
        """
        motors = tuple(
            replace(m, prop_inertia_nm_per_pprz_s=m.prop_inertia_nm_per_pprz_s * scale)
            for m in self.motors
        )
        return replace(self, motors=motors)


def acting(F_u: np.ndarray) -> np.ndarray:
    """Which actuators act on which output: ``G[i, n] != 0`` (relative to the row).

    Parameters
    ----------
    F_u : numpy.ndarray
        Effectiveness, shape (m, n); an entry counts as nonzero above ``1e-9`` times the
        largest magnitude of its row.
    """
    out: np.ndarray = np.abs(F_u) > _NONZERO_RTOL * np.abs(F_u).max(axis=-1, keepdims=True)
    return out


def slowest_acting(F_u: np.ndarray, eps_u: np.ndarray) -> np.ndarray:
    """Rule (8): ``eps_y[i] = min{ eps_u[n] : G[i, n] != 0 }``.

    ``eps_u`` may carry a batch dimension, (B, n), giving (B, m).

    Parameters
    ----------
    F_u : numpy.ndarray
        Effectiveness, shape (m, n); which entries act is :func:`acting`'s.
    eps_u : numpy.ndarray
        Actuator corner frequencies, shape (n,) or (B, n) [rad/s].
    """
    out: np.ndarray = np.where(acting(F_u), np.asarray(eps_u)[..., None, :], np.inf).min(axis=-1)
    return out


def _check_motor(where: str, i: int, m: Motor) -> None:
    label = f"{where}: motors[{i}] ('{m.name}')"
    pos = np.asarray(m.position_m, dtype=float)
    if pos.shape != (3,) or not np.all(np.isfinite(pos)):
        raise AirframeError(f"{label}: position_m must be three finite numbers [x, y, z]")
    if m.yaw_sign not in (1, -1):
        raise AirframeError(f"{label}: yaw_sign must be 1 or -1, got {m.yaw_sign!r}")
    for name in ("thrust_n_per_pprz", "corner_frequency_rad_s"):
        value = getattr(m, name)
        if not (math.isfinite(value) and value > 0):
            raise AirframeError(f"{label}: {name} must be positive, got {value}")
    for name in ("corner_frequency_rad_s", "spin_up_rad_s", "spin_down_rad_s"):
        value = getattr(m, name)
        if value is not None and value > MAX_CORNER_FREQUENCY_RAD_S:
            raise AirframeError(
                f"{label}: {name} {value:g} rad/s is beyond any motor's (at most "
                f"{MAX_CORNER_FREQUENCY_RAD_S:g} rad/s)"
            )
    for name in ("yaw_torque_nm_per_pprz", "prop_inertia_nm_per_pprz_s"):
        value = getattr(m, name)
        if not (math.isfinite(value) and value >= 0):
            raise AirframeError(f"{label}: {name} must be zero or positive, got {value}")
    if not (math.isfinite(m.min_pprz) and math.isfinite(m.max_pprz) and m.min_pprz < m.max_pprz):
        raise AirframeError(
            f"{label}: min_pprz ({m.min_pprz}) must be finite and below max_pprz ({m.max_pprz})"
        )
    for name in ("spin_up_rad_s", "spin_down_rad_s", "rate_limit_pprz_s"):
        value = getattr(m, name)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise AirframeError(f"{label}: {name} must be positive when given, got {value}")
    if m.channel is not None and (
        isinstance(m.channel, bool)
        or not isinstance(m.channel, int)
        or not 0 <= m.channel < N_CONTROL_CHANNELS
    ):
        raise AirframeError(
            f"{label}: channel must be an integer 0..{N_CONTROL_CHANNELS - 1}, got {m.channel!r}"
        )
    if not (
        math.isfinite(m.control_min)
        and math.isfinite(m.control_max)
        and m.control_min != m.control_max
    ):
        raise AirframeError(
            f"{label}: control_min ({m.control_min}) and control_max ({m.control_max}) "
            "must be finite and different"
        )


_TOP_KEYS = {f.name for f in fields(Airframe)} - {"source"}
_MOTOR_KEYS = {f.name for f in fields(Motor)}
_MOTOR_REQUIRED = {
    "name",
    "position_m",
    "yaw_sign",
    "thrust_n_per_pprz",
    "yaw_torque_nm_per_pprz",
    "prop_inertia_nm_per_pprz_s",
    "corner_frequency_rad_s",
}


def _unknown(where: str, section: str, given: dict[str, Any], allowed: set[str]) -> None:
    extra = sorted(set(given) - allowed)
    if extra:
        raise AirframeError(
            f"{where}: unknown key{'s' if len(extra) > 1 else ''} "
            f"{', '.join(repr(k) for k in extra)} in {section} "
            f"(expected: {', '.join(sorted(allowed))})"
        )


MAX_RATE_HZ = 100_000.0
"""The highest control rate an airframe may have (and ``--rate`` take) [Hz]: a tick is
a whole number of microseconds, and the plant steps at a multiple of the rate."""


def _number(where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise AirframeError(f"{where}: {key} must be a number, got {value!r}")
    return float(value)


def parse_airframe(text: str, source: str = "<airframe>") -> Airframe:
    """Build an :class:`Airframe` from TOML text; ``source`` names it in errors.

    Parameters
    ----------
    text : str
        The airframe's TOML.
    source : str
        Where the text came from; errors name it, and it becomes the airframe's
        ``source``.
    """
    data = load_toml(text, source, AirframeError)
    _unknown(source, "the top level", data, _TOP_KEYS)
    for key in ("name", "mass_kg", "inertia_kg_m2", "motors"):
        if key not in data:
            raise AirframeError(f"{source}: missing key '{key}'")
    raw_motors = data["motors"]
    if not isinstance(raw_motors, list) or not all(isinstance(m, dict) for m in raw_motors):
        raise AirframeError(f"{source}: motors must be an array of tables ([[motors]])")
    motors = []
    for i, raw in enumerate(raw_motors):
        label = f"motors[{i}]"
        _unknown(source, label, raw, _MOTOR_KEYS)
        missing = sorted(_MOTOR_REQUIRED - set(raw))
        if missing:
            raise AirframeError(f"{source}: {label} is missing {', '.join(missing)}")
        kwargs: dict[str, Any] = {"name": str(raw["name"])}
        pos = raw["position_m"]
        if not isinstance(pos, list) or len(pos) != 3:
            raise AirframeError(f"{source}: {label}.position_m must be [x, y, z] in metres")
        kwargs["position_m"] = np.array([_number(source, f"{label}.position_m", p) for p in pos])
        kwargs["yaw_sign"] = raw["yaw_sign"]
        if "channel" in raw:
            kwargs["channel"] = raw["channel"]
        for key in _MOTOR_KEYS - {"name", "position_m", "yaw_sign", "channel"}:
            if key in raw:
                kwargs[key] = _number(source, f"{label}.{key}", raw[key])
        motors.append(Motor(**kwargs))
    inertia = data["inertia_kg_m2"]
    if not isinstance(inertia, list):
        raise AirframeError(f"{source}: inertia_kg_m2 must be [Ixx, Iyy, Izz]")
    return Airframe(
        name=str(data["name"]),
        mass_kg=_number(source, "mass_kg", data["mass_kg"]),
        inertia_kg_m2=np.array([_number(source, "inertia_kg_m2", v) for v in inertia]),
        motors=tuple(motors),
        control_rate_hz=_number(source, "control_rate_hz", data.get("control_rate_hz", 500.0)),
        description=str(data.get("description", "")),
        source=source,
    )


def load_airframe(path: str | Path) -> Airframe:
    """Read and validate an airframe file.

    Parameters
    ----------
    path : str or Path
        The airframe's TOML file; errors name it, and it becomes the airframe's
        ``source``.
    """
    path = Path(path)
    text = read_text_file(path, "airframe file", AirframeError)
    return parse_airframe(text, source=str(path))


def default_airframe_text() -> str:
    """The TOML text of the built-in VSQP airframe."""
    return resources.files("vsqp_link.data").joinpath("vsqp.toml").read_text(encoding="utf-8")


def default_airframe() -> Airframe:
    """The built-in VSQP airframe (docs/math.md, "The default airframe")."""
    return parse_airframe(default_airframe_text(), source="vsqp.toml (built-in)")


def airframe_to_toml(airframe: Airframe, header: str = "") -> str:
    """The airframe as TOML that :func:`parse_airframe` reads back to an equal airframe.

    Parameters
    ----------
    airframe : Airframe
    header : str
        Text written above the airframe as TOML comment lines, one per line of it; ``""``
        writes none.
    """

    def num(v: float) -> str:
        return repr(float(v))

    lines = [toml_comment(header)] if header else []
    lines += [
        f"name = {toml_string(airframe.name)}",
        f"description = {toml_string(airframe.description)}",
        f"mass_kg = {num(airframe.mass_kg)}",
        f"inertia_kg_m2 = [{', '.join(num(v) for v in airframe.inertia_kg_m2)}]",
        f"control_rate_hz = {num(airframe.control_rate_hz)}",
    ]
    for m in airframe.motors:
        lines += [
            "",
            "[[motors]]",
            f"name = {toml_string(m.name)}",
            f"position_m = [{', '.join(num(v) for v in m.position_m)}]",
            f"yaw_sign = {int(m.yaw_sign)}",
        ]
        for key in (
            "thrust_n_per_pprz",
            "yaw_torque_nm_per_pprz",
            "prop_inertia_nm_per_pprz_s",
            "corner_frequency_rad_s",
            "min_pprz",
            "max_pprz",
            "spin_up_rad_s",
            "spin_down_rad_s",
            "rate_limit_pprz_s",
            "control_min",
            "control_max",
        ):
            value = getattr(m, key)
            if value is not None:
                lines.append(f"{key} = {num(value)}")
        if m.channel is not None:
            lines.append(f"channel = {int(m.channel)}")
    return "\n".join(lines) + "\n"
