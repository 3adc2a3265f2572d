"""PX4 v1.16 parameters for an airframe, and QGroundControl's ``.params`` files.

PX4 flies its own controllers; what it needs to know of the vehicle is its geometry
and motor constants (control allocation) and gains that suit its inertia and motors.
:func:`px4_parameters` derives both from an :class:`~vsqp_link.airframe.Airframe`, each
derived value with a line saying from what.

How PX4 v1.16 turns its controllers' outputs into motor commands (the facts the gains
rest on; file names are PX4's):

- Each rotor ``i`` has a thrust coefficient ``CA_ROTORi_CT`` [N at full command], a
  moment ratio ``CA_ROTORi_KM`` [m] (drag torque over thrust; positive for a
  counter-clockwise propeller, whose drag yaws the body to the right) and a position
  and thrust axis. Its column of the effectiveness matrix is
  ``moment = CT (p x a) - CT KM a``, ``force = CT a`` for a command in 0..1
  (``ActuatorEffectivenessRotors::computeEffectivenessMatrix``).
- The allocator inverts it (pseudo-inverse) and normalises the inverse's columns
  (``ControlAllocationPseudoInverse::updateControlAllocationMatrixScale``): roll and
  pitch share one scale, the larger of ``sqrt(|col|^2 / (nonzero / 2))``; yaw's is the
  column's largest element; the collective's the mean magnitude of its column. The rate
  controller's torque setpoint of 1 is therefore ``1 / scale`` newton-metres on its
  axis, and a collective of 1 is ``1 / scale`` newtons.
- The rate controller is ``K (P e + I int(e) - D d(rate)/dt) + FF rate_sp`` per axis
  (``RateControl``), on torques in these normalised units.

The gains follow from that: on each axis the plant from normalised torque to body rate
is ``b / (s (s / w_m + 1))`` with ``b = 1 / (scale I)`` and ``w_m`` the corner
frequency of the slowest motor acting on the axis (the airframe's ``eps_y``). The rate
loop crosses over at ``w_m / 4`` (phase margin about 76 degrees before delays); the
integrator's zero is a fifth of that; the attitude loop is a quarter of the rate loop;
the horizontal velocity loop a third of the slowest attitude loop. The paper's point,
that a controller which ignores the motors' different dynamics couples yaw into a_z,
is then measured on PX4's own controller, not tuned away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsqp_link.airframe import GRAVITY_M_S2, Airframe
from vsqp_link.errors import ConfigError, read_text_file

__all__ = [
    "MAV_PARAM_TYPE_INT32",
    "MAV_PARAM_TYPE_REAL32",
    "LOG_PROFILE",
    "Px4Allocation",
    "Px4Parameter",
    "hover_thrust",
    "parse_params",
    "px4_allocation",
    "px4_parameters",
    "read_params",
    "write_params",
]

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
"""MAVLink's ``MAV_PARAM_TYPE`` of PX4's integer and float parameters."""

PX4_VERSION = "1.16"
CROSSOVER_OF_MOTOR = 0.25
"""Rate-loop crossover as a fraction of the slowest acting motor's corner frequency."""
INTEGRATOR_OF_CROSSOVER = 0.2
ATTITUDE_OF_RATE = 0.25
VELOCITY_OF_ATTITUDE = 1.0 / 3.0
MAX_ROTORS = 12
"""``CA_ROTOR_COUNT``'s largest value in PX4 v1.16."""
OUTPUT_CHANNELS = 16
"""Outputs of PX4 SITL's ``pwm_out_sim`` (``PWM_MAIN_FUNC1..16``) and of HITL's
(``HIL_ACT_FUNC1..16``)."""
MOTOR_FUNCTION = 101
"""PX4's output function of motor 1 (``Motor1``; motor ``i`` is ``101 + i``)."""
SDLOG_DEFAULT = 1 << 0
SDLOG_SYSTEM_IDENTIFICATION = 1 << 3
SDLOG_HIGH_RATE = 1 << 4
"""Bits of PX4's ``SDLOG_PROFILE`` (``SDLogProfileMask``, ``logger/logged_topics.h``).
The default profile logs ``vehicle_angular_velocity`` every 20 ms,
``vehicle_acceleration`` every 50 ms and ``actuator_motors`` every 100 ms; high rate logs
the angular velocity, the motors, the rate setpoints and ``esc_status`` at the rate
they are published, system identification ``vehicle_acceleration`` too
(``logged_topics.cpp``)."""
LOG_PROFILE = SDLOG_DEFAULT | SDLOG_SYSTEM_IDENTIFICATION | SDLOG_HIGH_RATE
"""The profile step analysis and motor identification need (``logs analyze`` of a ULog)."""
_RATE_P_MAX = 0.5
"""The largest ``MC_*RATE_P`` within every axis' documented range: a larger loop gain
goes into ``MC_*RATE_K``."""


@dataclass(frozen=True)
class Px4Parameter:
    """One PX4 parameter: name, value, MAVLink type, and where the value comes from."""

    name: str
    value: float
    type: int = MAV_PARAM_TYPE_REAL32
    why: str = ""


@dataclass(frozen=True)
class Px4Allocation:
    """PX4's control allocation of an airframe, as PX4 v1.16 computes it.

    Attributes
    ----------
    effectiveness : (6, n)
        Roll, pitch, yaw moment [Nm] and force x, y, z [N] per motor command (0..1).
    mix : (n, 6)
        The normalised inverse: motor commands per normalised torque and thrust.
    scale : (6,)
        The normalisation: a normalised setpoint of 1 is ``1 / scale`` Nm (or N).
    """

    effectiveness: np.ndarray
    mix: np.ndarray
    scale: np.ndarray

    @property
    def torque_per_unit_nm(self) -> np.ndarray:
        """Roll, pitch, yaw torque of a normalised torque setpoint of 1 [Nm]."""
        out: np.ndarray = 1.0 / self.scale[:3]
        return out

    @property
    def thrust_per_unit_n(self) -> float:
        """Collective thrust of a normalised thrust setpoint of 1 [N]."""
        return float(1.0 / self.scale[5])


def _ct(airframe: Airframe) -> np.ndarray:
    """Thrust at full command [N]: PX4's commands 0..1 span each motor's range."""
    return np.array([m.thrust_n_per_pprz * (m.max_pprz - m.min_pprz) for m in airframe.motors])


def _km(airframe: Airframe) -> np.ndarray:
    """Drag torque over thrust [m], signed as PX4 takes it (positive: yaws right)."""
    return np.array(
        [m.yaw_sign * m.yaw_torque_nm_per_pprz / m.thrust_n_per_pprz for m in airframe.motors]
    )


def px4_allocation(airframe: Airframe) -> Px4Allocation:
    """The effectiveness, normalised mix and scales PX4 computes for ``airframe``."""
    ct, km = _ct(airframe), _km(airframe)
    axis = np.array([0.0, 0.0, -1.0])  # every motor pushes along body -z (airframe)
    n = airframe.n_actuators
    e = np.zeros((6, n))
    for i, p in enumerate(airframe.positions_m):
        e[:3, i] = ct[i] * np.cross(p, axis) - ct[i] * km[i] * axis
        e[3:, i] = ct[i] * axis
    mix = np.linalg.pinv(e)
    scale = np.ones(6)
    rp = []
    for j in (0, 1):
        nonzero = int(np.count_nonzero(np.abs(mix[:, j]) > 1e-3))
        rp.append(math.sqrt(float(mix[:, j] @ mix[:, j]) / (nonzero / 2.0)) if nonzero else 1.0)
    scale[0] = scale[1] = max(rp)
    scale[2] = float(mix[:, 2].max())
    for j in (5, 4, 3):  # thrust z first: the others default to it
        col = np.abs(mix[:, j])
        nonzero = int(np.count_nonzero(col > np.finfo(np.float32).eps))
        scale[j] = float(col.sum() / nonzero) if nonzero else scale[5]
    return Px4Allocation(e, mix / scale, scale)


def hover_thrust(airframe: Airframe) -> float:
    """PX4's normalised collective thrust that holds the airframe's weight
    (``MPC_THR_HOVER``)."""
    return airframe.mass_kg * GRAVITY_M_S2 / px4_allocation(airframe).thrust_per_unit_n


def _rate_gains(axis: str, loop_gain: float, crossover: float) -> list[tuple[str, float]]:
    """``MC_<axis>RATE_P/I/D/FF/K`` for a loop gain ``K P`` and a crossover [rad/s]."""
    p = min(loop_gain, _RATE_P_MAX)
    k = loop_gain / p
    return [
        (f"MC_{axis}RATE_K", k),
        (f"MC_{axis}RATE_P", p),
        (f"MC_{axis}RATE_I", p * INTEGRATOR_OF_CROSSOVER * crossover),
        (f"MC_{axis}RATE_D", 0.0),
        (f"MC_{axis}RATE_FF", 0.0),
    ]


def px4_parameters(airframe: Airframe, target: str = "sitl") -> list[Px4Parameter]:
    """PX4 v1.16 parameters that make PX4 fly ``airframe``.

    ``target`` is ``sitl`` (outputs ``PWM_MAIN_FUNCn`` of PX4 SITL's ``pwm_out_sim``) or
    ``hitl`` (``HIL_ACT_FUNCn`` of a board with ``SYS_HITL`` 1). Raises
    :class:`ConfigError` for an airframe PX4 cannot take.
    """
    if target not in ("sitl", "hitl"):
        raise ConfigError(f"target {target!r}: expected sitl or hitl")
    n = airframe.n_actuators
    if n > MAX_ROTORS:
        raise ConfigError(f"{airframe.name}: {n} motors; PX4's CA_ROTOR_COUNT takes at most 12")
    channels = airframe.channels
    if channels.max() >= OUTPUT_CHANNELS:
        raise ConfigError(f"{airframe.name}: a motor's channel is beyond PX4's 16 outputs")
    # (the airframe's F_u has full rank: PX4's effectiveness, the same, has too)
    alloc = px4_allocation(airframe)
    ct, km = _ct(airframe), _km(airframe)
    out: list[Px4Parameter] = []

    def add(name: str, value: float, why: str = "", integer: bool = False) -> None:
        kind = MAV_PARAM_TYPE_INT32 if integer else MAV_PARAM_TYPE_REAL32
        out.append(Px4Parameter(name, float(value), kind, why))

    add("CA_AIRFRAME", 0, "multirotor: the airframe's motors all push along body -z", True)
    add("CA_ROTOR_COUNT", n, f"the airframe's {n} motors", True)
    for i, m in enumerate(airframe.motors):
        x, y, z = m.position_m
        add(f"CA_ROTOR{i}_PX", x, f"motor {m.name}: position [m], body FRD")
        add(f"CA_ROTOR{i}_PY", y)
        add(f"CA_ROTOR{i}_PZ", z)
        add(f"CA_ROTOR{i}_AX", 0.0, "thrust axis: body -z")
        add(f"CA_ROTOR{i}_AY", 0.0)
        add(f"CA_ROTOR{i}_AZ", -1.0)
        add(
            f"CA_ROTOR{i}_CT",
            ct[i],
            f"thrust at full command [N]: {m.thrust_n_per_pprz:g} N/pprz x "
            f"{m.max_pprz - m.min_pprz:g} pprz",
        )
        add(
            f"CA_ROTOR{i}_KM",
            km[i],
            f"drag torque over thrust [m]: yaw_sign {m.yaw_sign:+d} x "
            f"{m.yaw_torque_nm_per_pprz:g} / {m.thrust_n_per_pprz:g}",
        )
    prefix = "PWM_MAIN_FUNC" if target == "sitl" else "HIL_ACT_FUNC"
    by_channel = {int(c): i for i, c in enumerate(channels)}
    for c in range(OUTPUT_CHANNELS):
        motor = by_channel.get(c)
        if motor is None:
            add(f"{prefix}{c + 1}", 0, "not a motor of the airframe: disabled", True)
        else:
            add(
                f"{prefix}{c + 1}",
                MOTOR_FUNCTION + motor,
                f"output {c + 1} is HIL_ACTUATOR_CONTROLS.controls[{c}]: motor "
                f"{airframe.motors[motor].name} (Motor{motor + 1})",
                True,
            )
    add("THR_MDL_FAC", 0.0, "thrust is linear in the command (the airframe's N/pprz)")
    weight = airframe.mass_kg * GRAVITY_M_S2
    add(
        "MPC_THR_HOVER",
        hover_thrust(airframe),
        f"weight {weight:.4g} N over {alloc.thrust_per_unit_n:.4g} N per unit of PX4's "
        "normalised collective",
    )
    corner = airframe.eps_y[1:]  # slowest motor acting on p_dot, q_dot, r_dot
    inertia = airframe.inertia_kg_m2
    torque = alloc.torque_per_unit_nm
    attitude = []
    for j, axis in enumerate(("ROLL", "PITCH", "YAW")):
        b = torque[j] / inertia[j]
        crossover = CROSSOVER_OF_MOTOR * corner[j]
        gains = _rate_gains(axis, crossover / b, crossover)
        why = (
            f"{axis.lower()} rate loop: crossover {crossover:.3g} rad/s = "
            f"{CROSSOVER_OF_MOTOR:g} x the slowest acting motor's {corner[j]:g} rad/s; "
            f"plant {torque[j]:.4g} Nm per unit torque / {inertia[j]:g} kg m^2 = "
            f"{b:.4g} rad/s^2 per unit; K x P = crossover / that; I: zero at "
            f"{INTEGRATOR_OF_CROSSOVER:g} x crossover; no D (the motors' lag dominates)"
        )
        for k, (name, value) in enumerate(gains):
            add(name, value, why if k == 0 else "")
        att = ATTITUDE_OF_RATE * crossover
        attitude.append(att)
        add(
            f"MC_{axis}_P",
            att,
            f"{axis.lower()} attitude loop: {ATTITUDE_OF_RATE:g} x its rate loop's crossover",
        )
    velocity = VELOCITY_OF_ATTITUDE * min(attitude[:2])
    add(
        "MPC_XY_VEL_P_ACC",
        velocity,
        f"horizontal velocity loop: {VELOCITY_OF_ATTITUDE:.3g} x the slower of roll and pitch "
        f"attitude loops ({min(attitude[:2]):.3g} rad/s)",
    )
    add("MPC_XY_VEL_I_ACC", velocity * INTEGRATOR_OF_CROSSOVER, "zero at a fifth of it")
    add("MPC_XY_VEL_D_ACC", 0.0)
    add("MPC_XY_P", velocity * ATTITUDE_OF_RATE, "horizontal position loop: a quarter of it")
    add(
        "SDLOG_PROFILE",
        LOG_PROFILE,
        "log: default, system identification and high rate (the rates, their derivative, "
        "a_z and the motors at the rate loop's rate, for `vsqp-link logs analyze` of the ULog)",
        True,
    )
    return out


def _number(value: float, kind: int) -> str:
    if kind == MAV_PARAM_TYPE_INT32:
        return str(int(round(value)))
    return format(float(np.float32(value)), ".9g")


def write_params(
    params: list[Px4Parameter], title: str = "", system: int = 1, component: int = 1
) -> str:
    """``params`` as a QGroundControl ``.params`` file: tab-separated
    ``system component name value type`` lines, each value's derivation in a
    ``#`` line before it (QGroundControl and :func:`parse_params` skip ``#`` lines)."""
    lines = [
        f"# Onboard parameters for Vehicle {system}",
        "#",
        "# Stack: PX4 Pro",
        "# Vehicle: Multi-Rotor",
        f"# Version: {PX4_VERSION}",
    ]
    if title:
        lines.append(f"# {title}")
    lines += ["#", "# Vehicle-Id Component-Id Name Value Type"]
    for p in params:
        if p.why:
            lines.append(f"# {p.name}: {p.why}")
        lines.append(f"{system}\t{component}\t{p.name}\t{_number(p.value, p.type)}\t{p.type}")
    return "\n".join(lines) + "\n"


def parse_params(text: str, source: str = "<params>") -> list[Px4Parameter]:
    """The parameters of a QGroundControl ``.params`` file; a bad line raises
    :class:`ConfigError` naming ``source:line``."""
    params: list[Px4Parameter] = []
    seen: dict[str, int] = {}
    for number, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        where = f"{source}:{number}"
        cols = stripped.split("\t") if "\t" in stripped else stripped.split()
        if len(cols) != 5:
            raise ConfigError(
                f"{where}: expected 5 columns (system, component, name, value, type), "
                f"got {len(cols)}"
            )
        _, _, name, value, kind = cols
        try:
            kind_i = int(kind)
            val = float(value)
        except ValueError:
            raise ConfigError(
                f"{where}: {name}: value {value!r} or type {kind!r} is not a number"
            ) from None
        if not 1 <= kind_i <= 10:
            raise ConfigError(f"{where}: {name}: type {kind_i} is not a MAV_PARAM_TYPE (1..10)")
        if not math.isfinite(val):
            raise ConfigError(f"{where}: {name}: value {value} is not finite")
        if not 0 < len(name.encode("ascii", "replace")) <= 16:
            raise ConfigError(f"{where}: {name!r}: a MAVLink parameter name has 1 to 16 characters")
        if name in seen:
            raise ConfigError(f"{where}: {name} again (first on line {seen[name]})")
        seen[name] = number
        params.append(Px4Parameter(name, val, kind_i))
    if not params:
        raise ConfigError(f"{source}: no parameter lines")
    return params


def read_params(path: str | Path) -> list[Px4Parameter]:
    """:func:`parse_params` of a file."""
    return parse_params(read_text_file(Path(path), "parameter file", ConfigError), str(path))
