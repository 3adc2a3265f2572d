"""The log's high-rate channels in a binary encoding Foxglove decodes: ROS 2 message
definitions (schema encoding ``ros2msg``) and CDR messages (message encoding ``cdr``).

A message here is a ``builtin_interfaces/Time`` stamp, then float scalars, fixed-size
float arrays and nested messages of those (all float32 or all float64), then at most a
few ``bool`` and ``string`` fields. Such a message has one fixed layout (its strings
aside): the recorder packs it with one :class:`struct.Struct`, a reader decodes it from
the schema text the file holds, never from this module's constants, so any log of this
form opens. Units are in each field's comment, and the resolution a value was rounded
to before float32 took it, ``(rounded to 2^k ...)``, where it was (the tick's fields;
docs/logs.md, "What a tick keeps").

CDR (OMG's Common Data Representation, as ROS 2 writes it): a 4-byte encapsulation
header (``00 01 00 00``: little-endian CDR), then the fields in order, each aligned to
its own size counted from the end of the header; a string is a ``uint32`` length (with
its terminating zero), its bytes and the zero.
"""

from __future__ import annotations

import re
import struct
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "ENCAPSULATION",
    "ROUNDED",
    "CdrLayout",
    "MESSAGE_TYPES",
    "TICK_ARRAYS",
    "TickArray",
    "TickParts",
    "tick_array",
    "definition",
    "parse_definition",
]

ENCAPSULATION = _HEADER = b"\x00\x01\x00\x00"
"""The 4 bytes before a CDR message: little-endian plain CDR, no options."""
_LITTLE = sys.byteorder == "little"
_SEPARATOR = "=" * 80

_TIME = "builtin_interfaces/Time"
_TIME_TEXT = "int32 sec\nuint32 nanosec\n"

_QUATERNION = "vsqp_link/Quaternion"
_TRUTH = "vsqp_link/Truth"
_IMU = "vsqp_link/Imu"
_ACTUATORS = "vsqp_link/Actuators"
_CONTROLLER = "vsqp_link/Controller"
_GPS = "vsqp_link/GpsFix"

_OUT = "[a_z m/s^2, p_dot, q_dot, r_dot rad/s^2]"

_QUATERNION_TEXT = (
    "# A rotation as a unit quaternion (Hamilton, scalar first)\n"
    "float32 w  # scalar part (rounded to 2^-18)\n"
    "float32 x  # vector part x (rounded to 2^-18)\n"
    "float32 y  # vector part y (rounded to 2^-18)\n"
    "float32 z  # vector part z (rounded to 2^-18)\n"
)
_CONTROLLER_TEXT = (
    "# Internals of an in-process control law (NaN when the law runs elsewhere)\n"
    f"float32[4] y_measured  # outputs from the sensors, unfiltered {_OUT} (rounded to 2^-8)\n"
    f"float32[4] y_used  # outputs the law used (filtered or estimated) {_OUT} "
    "(rounded to 2^-10)\n"
    f"float32[4] y_desired  # inner-loop demand y_d (ANDI) or nu (INDI) {_OUT} "
    "(rounded to 2^-10)\n"
    "float32[4] pseudo_control  # ANDI: v = eps_y (y_d - y) [output unit/s]; "
    "INDI, LL-INDI: nu - y [output unit] (rounded to 2^-8)\n"
    "float32[{n}] du_pprz  # actuator increments [pprz] (rounded to 2^0 pprz)\n"
    "float32[{n}] u_model_pprz  # actuator state the controller believes [pprz] "
    "(rounded to 2^0 pprz)\n"
)
_GPS_TEXT = (
    "# A GPS fix (sent at the GPS rate; sampled every tick)\n"
    "float64 latitude_deg  # [deg]\n"
    "float64 longitude_deg  # [deg]\n"
    "float64 altitude_m  # above mean sea level [m]\n"
    "float64[3] velocity_ned_m_s  # velocity north, east, down [m/s]\n"
)


@dataclass(frozen=True)
class TickArray:
    """One part of the logged tick (``vsqp_link/msg/Tick``), and where its values come
    from: :data:`TICK_ARRAYS` is the one description of the tick, from which its schema,
    the recorder's row and ``vsqp-link fc``'s live tick are built.

    Attributes
    ----------
    group : str
        The tick's field that holds it (a message: ``truth``, ``imu``, ``actuators``), or
        ``""`` for a field of the tick itself.
    name : str
        Its field's name in that message.
    type : str
        Its ROS 2 type: ``float32[3]``, ``float32[{n}]`` (one per motor) or a message type.
    comment : str
        What it holds, its unit, and the resolution its values are rounded to (the
        schema's comment, which :class:`CdrLayout` reads the rounding from).
    logged : str
        Where the bridge's recorder takes its values: an attribute path on the tick's
        parts (:class:`TickParts`).
    known : str or None
        Where a flight controller takes them, on the parts it has (the packet it was sent,
        its answer, its law's internals); None: the plant's own, which it does not know
        (NaN in its live view).
    """

    group: str
    name: str
    type: str
    comment: str
    logged: str
    known: str | None = None

    @property
    def path(self) -> str:
        """Its dotted path in the tick (``truth.rates_rad_s``), as :class:`CdrLayout` has it."""
        return f"{self.group}.{self.name}" if self.group else self.name


class TickParts(NamedTuple):
    """What a tick is made of, as :attr:`TickArray.logged` and :attr:`TickArray.known`
    name it: the plant's state and truth, the sensor packet sent, the command answered,
    the motor state measured, the law's internals (``ControllerInternals.packed``).
    A flight controller's parts leave the plant's (``state``, ``truth``, ``measured``)
    None."""

    state: Any
    truth: Any
    sent: Any
    command: Any
    measured: Any
    internals: Any


_TICK_GROUPS: dict[str, tuple[str, str, str]] = {
    # a field of the tick that is a message: its type, its comment, the type's own comment
    "truth": (
        _TRUTH,
        "the plant at the tick",
        "# Ground truth of the simulated vehicle (NED world, FRD body). The controlled\n"
        "# outputs are specific_force_m_s2[2] (a_z) and angular_accel_rad_s2 (p_dot, q_dot, "
        "r_dot)\n",
    ),
    "imu": (_IMU, "the IMU sample sent", "# IMU sample sent to the flight controller\n"),
    "actuators": (
        _ACTUATORS,
        "the commands answered",
        "# Actuator commands received from the flight controller, and the motor state\n"
        "# measured\n",
    ),
}

TICK_ARRAYS: tuple[TickArray, ...] = (
    TickArray(
        "truth",
        "position_ned_m",
        "float32[3]",
        "position north, east, down [m] (rounded to 2^-14 m)",
        "state.position_ned_m",
        "sent.position_ned_m",
    ),
    TickArray(
        "truth",
        "velocity_ned_m_s",
        "float32[3]",
        "velocity north, east, down [m/s] (rounded to 2^-14 m/s)",
        "state.velocity_ned_m_s",
        "sent.velocity_ned_m_s",
    ),
    TickArray("truth", "attitude", _QUATERNION, "body to NED", "state.attitude", "sent.attitude"),
    TickArray(
        "truth",
        "rates_rad_s",
        "float32[3]",
        "body rates p, q, r [rad/s] (rounded to 2^-14 rad/s)",
        "state.rates_rad_s",
    ),
    TickArray(
        "truth",
        "specific_force_m_s2",
        "float32[3]",
        "body specific force x, y, z [m/s^2]",
        "truth.specific_force_m_s2",
    ),
    TickArray(
        "truth",
        "angular_accel_rad_s2",
        "float32[3]",
        "body angular acceleration [rad/s^2] (rounded to 2^-16 rad/s^2)",
        "truth.angular_accel_rad_s2",
    ),
    TickArray(
        "truth",
        "motors_pprz",
        "float32[{n}]",
        "motor states, airframe order [pprz] (rounded to 2^0 pprz)",
        "state.motors_pprz",
    ),
    TickArray(
        "imu",
        "accel_m_s2",
        "float32[3]",
        "accelerometer, body specific force x, y, z [m/s^2] (rounded to 2^-8 m/s^2)",
        "sent.accel",
        "sent.accel",
    ),
    TickArray(
        "imu",
        "gyro_rad_s",
        "float32[3]",
        "gyroscope, body rates p, q, r [rad/s] (rounded to 2^-13 rad/s)",
        "sent.gyro",
        "sent.gyro",
    ),
    TickArray(
        "actuators",
        "command_pprz",
        "float32[{n}]",
        "commands, airframe motor order [pprz] (rounded to 2^-2 pprz)",
        "command.u_pprz",
        "command.u_pprz",
    ),
    TickArray(
        "actuators",
        "measured_pprz",
        "float32[{n}]",
        "measured motor state (with sensor noise) [pprz] (rounded to 2^0 pprz)",
        "measured",
    ),
    TickArray(
        "", "controller", _CONTROLLER, "the in-process law's internals", "internals", "internals"
    ),
)
"""The tick's arrays, in the order of its schema (which is written from them)."""


def tick_array(logged: str) -> TickArray:
    """The array of :data:`TICK_ARRAYS` whose values the recorder takes from ``logged``
    (``"internals"``: the law's internals).

    Parameters
    ----------
    logged : str
        Its :attr:`TickArray.logged`.
    """
    for a in TICK_ARRAYS:
        if a.logged == logged:
            return a
    raise KeyError(f"no array of the tick is logged from {logged}")


def _tick_definition() -> tuple[str, dict[str, str]]:
    """``vsqp_link/msg/Tick``'s text, and the texts of the messages of its groups."""
    text = "# One control tick: the plant, what was sent, what came back\n"
    text += f"{_TIME} timestamp  # simulation time\n"
    groups: dict[str, str] = {}
    group = ""
    for a in TICK_ARRAYS:
        line = f"{a.type} {a.name}  # {a.comment}\n"
        if not a.group:
            text += line
        else:
            kind, comment, header = _TICK_GROUPS[a.group]
            if a.group != group:
                if kind in groups:
                    raise ValueError(f"tick group {a.group}: its arrays are not side by side")
                text += f"{kind} {a.group}  # {comment}\n"
                groups[kind] = header
            groups[kind] += line
        group = a.group
    text += (
        "bool on_ground  # resting on the ground\n"
        "bool armed  # the flight controller is armed\n"
        "string law  # andi, indi or ll-indi; empty when the law runs elsewhere\n"
    )
    return text, groups


_TICK_TEXT, _GROUP_TEXTS = _tick_definition()
_SUBTYPES: dict[str, str] = {
    _QUATERNION: _QUATERNION_TEXT,
    **_GROUP_TEXTS,
    _CONTROLLER: _CONTROLLER_TEXT,
    _GPS: _GPS_TEXT,
}


MESSAGE_TYPES: dict[str, str] = {
    "vsqp_link/msg/Tick": _TICK_TEXT,
    "vsqp_link/msg/Navigation": "# Magnetometer, barometer and GPS sent to the flight "
    "controller (HIL runs)\n"
    f"{_TIME} timestamp  # simulation time\n"
    "float64[3] mag_gauss  # magnetometer, body x, y, z [gauss]\n"
    "float64 pressure_hpa  # static pressure [hPa]\n"
    "float64 pressure_altitude_m  # barometric altitude above mean sea level (ISA) [m]\n"
    "float64 temperature_c  # temperature [degC]\n"
    f"{_GPS} gps  # the GPS fix\n",
    # a flight controller's own log (PX4's ULog, imported): each at its logged times
    "vsqp_link/msg/BodyRates": "# Body rates and their derivative as the flight controller "
    "filtered them\n"
    f"{_TIME} timestamp  # time of the sample\n"
    "float32[3] rates_rad_s  # body rates p, q, r, FRD [rad/s]\n"
    "float32[3] angular_accel_rad_s2  # their derivative p_dot, q_dot, r_dot [rad/s^2]\n",
    "vsqp_link/msg/SpecificForce": "# Accelerometer as the flight controller filtered it\n"
    f"{_TIME} timestamp  # time of the sample\n"
    "float32[3] specific_force_m_s2  # body specific force x, y, z, FRD, with gravity "
    "(a_z is z) [m/s^2]\n",
    "vsqp_link/msg/MotorCommands": "# Motor commands of the flight controller\n"
    f"{_TIME} timestamp  # time of the command\n"
    "float32[{n}] command_pprz  # commands, airframe motor order; NaN: motor stopped "
    "(disarmed) [pprz]\n",
    "vsqp_link/msg/MotorStates": "# Motor states measured (ESC telemetry)\n"
    f"{_TIME} timestamp  # time of the measurement\n"
    "float32[{n}] measured_pprz  # motor states, airframe motor order [pprz]\n",
    "vsqp_link/msg/RatesSetpoint": "# The rate controller's setpoint\n"
    f"{_TIME} timestamp  # time of the setpoint\n"
    "float32[3] rates_rad_s  # body rates p, q, r demanded, FRD [rad/s]\n"
    "float32[3] thrust_body  # thrust demanded, body FRD, normalised (-1..1; "
    "hover about -MPC_THR_HOVER on z)\n",
}
"""The ROS 2 definition of each high-rate message; ``{n}`` is the number of motors.

The tick is float32 (a sensor's precision, and half the bytes), each value rounded to
the resolution its comment states (``definition(..., rounded=False)`` states none, and
its values are kept as float32 holds them); the navigation message
keeps float64 for the GPS's latitude and longitude. Logs of format 1 had ``/vsqp/truth``,
``/vsqp/imu``, ``/vsqp/actuators`` and ``/vsqp/controller`` in float64 instead of the
tick: :mod:`vsqp_link.logs.reader` reads both.
"""


def definition(name: str, n_actuators: int, rounded: bool = True) -> str:
    """The full ``ros2msg`` schema text of message ``name``: its definition, then the
    definition of every type it uses, each after a separator line and ``MSG: type``.
    ``rounded=False``: without the fields' resolutions (every value kept as float32
    holds it)."""
    bodies = {_TIME: _TIME_TEXT, **_SUBTYPES}
    text = MESSAGE_TYPES[name]
    used: list[str] = []
    pending = [text]
    while pending:  # the types used, and the types they use, each once
        body = pending.pop(0)
        for t in bodies:
            if t not in used and re.search(rf"^{re.escape(t)} ", body, re.M):
                used.append(t)
                pending.append(bodies[t])
    for t in used:
        text += f"{_SEPARATOR}\nMSG: {t}\n{bodies[t]}"
    if not rounded:
        text = ROUNDED.sub("", text)
    return text.replace("{n}", str(n_actuators))


ROUNDED = re.compile(r" ?\(rounded to 2\^(-?\d+)[^)]*\)")
"""A field's resolution in its comment: the value was rounded to the nearest multiple of
``2^k`` (ties to even) before float32 took it."""


@dataclass(frozen=True)
class _Field:
    type: str
    name: str
    count: int | None  # None: a scalar; N: a fixed array of N
    exponent: int | None = None  # rounded to 2^exponent (its comment says); None: not


def parse_definition(text: str) -> tuple[list[_Field], dict[str, list[_Field]]]:
    """The fields of a ``ros2msg`` schema text, and those of each type it defines."""
    sections = re.split(rf"^{_SEPARATOR}\s*$", text, flags=re.M)
    types: dict[str, list[_Field]] = {}
    main: list[_Field] = []
    for i, section in enumerate(sections):
        fields, name = [], None
        for line in section.splitlines():
            line, _, comment = line.partition("#")
            line = line.strip()
            rounded = ROUNDED.search(comment)
            exponent = None if rounded is None else int(rounded.group(1))
            if not line:
                continue
            if line.startswith("MSG:"):
                name = line[4:].strip()
                continue
            kind, field_name = line.split()[:2]
            m = re.fullmatch(r"(.+?)\[(\d+)\]", kind)
            if m is not None:
                fields.append(_Field(m.group(1), field_name, int(m.group(2)), exponent))
            elif kind.endswith("]"):
                raise ValueError(f"unbounded array {kind} {field_name}: not a fixed layout")
            else:
                fields.append(_Field(kind, field_name, None, exponent))
        if i == 0:
            main = fields
        elif name is not None:
            types[name] = fields
    return main, types


class CdrLayout:
    """Packs and decodes one message type of the form above.

    Parameters
    ----------
    text : str
        The ``ros2msg`` schema text (as :func:`definition` writes it, or as a log holds
        it).

    Decoded messages are dicts shaped as the JSON messages of earlier logs: nested
    types are dicts, arrays lists, the stamp ``{"sec", "nsec"}``. The floats of one
    message are all float32 or all float64 (so that none needs padding).
    """

    def __init__(self, text: str) -> None:
        main, self._types = parse_definition(text)
        if not main or main[0].type != _TIME:
            raise ValueError("a vsqp-link message starts with a builtin_interfaces/Time stamp")
        self._fields = main[1:]
        kinds: set[str] = set()
        self.slices: dict[str, tuple[int, int]] = {}
        """Each float field by its dotted path (``truth.rates_rad_s``): its first index
        and its count among the message's floats (:meth:`floats`)."""
        self.n_floats = 0
        self.names: list[str] = []
        """Each float's name as :func:`~vsqp_link.logs.export.flatten` names the decoded
        message's (``truth.position_ned_m[0]``), in field order."""
        scales: list[float] = []
        for f in self._fields:
            if f.type not in _TAIL:
                self.n_floats = self._place(f, f.name, self.n_floats, kinds, scales)
        scale = np.array(scales, float)
        self.scales = np.stack(
            [scale, np.divide(1.0, scale, np.zeros_like(scale), where=scale != 0)]
        )
        """Each float's ``2^-k`` of its field's resolution ``2^k`` (0 where the schema gives
        none), and in the second row its inverse: the writer rounds ``x`` to
        ``rint(x * scale) * inverse``."""
        if len(kinds) > 1:
            raise ValueError("float32 and float64 fields in one message: not a fixed layout")
        self.float_type = kinds.pop() if kinds else "float64"
        code = "f" if self.float_type == "float32" else "d"
        self.dtype = "<f4" if code == "f" else "<f8"
        tail = [f for f in self._fields if f.type in _TAIL]
        if any(f.type not in _TAIL for f in self._fields[len(self._fields) - len(tail) :]) or any(
            f.count is not None for f in tail
        ):
            raise ValueError("bool and string fields come last, one each")
        self._tail = tail
        self._bools = [f for f in tail if f.type == "bool"]
        self._strings = [f for f in tail if f.type == "string"]
        fixed = f"<4siI{self.n_floats}{code}{len(self._bools)}?"
        self._struct = struct.Struct(fixed)
        self.fixed_size = self._struct.size
        self._stamp = struct.Struct("<4siI")
        self._tails: dict[tuple[bool | str, ...], bytes] = {}

    def _place(self, f: _Field, path: str, at: int, kinds: set[str], scales: list[float]) -> int:
        """Record the slice of field ``f`` (and of its own fields) from float ``at``, and
        the scale of each of its floats."""
        if f.type in _FLOATS:
            kinds.add(f.type)
            self.slices[path] = (at, f.count or 1)
            self.names += [path] if f.count is None else [f"{path}[{i}]" for i in range(f.count)]
            scale = 0.0 if f.exponent is None else 2.0**-f.exponent
            scales += [scale] * (f.count or 1)
            return at + (f.count or 1)
        if f.type not in self._types:
            raise ValueError(f"field {f.name}: type {f.type} is not a float or a message of them")
        start = at
        for i in range(f.count or 1):
            item = path if f.count is None else f"{path}[{i}]"
            for g in self._types[f.type]:
                at = self._place(g, f"{item}.{g.name}", at, kinds, scales)
        self.slices[path] = (start, at - start)
        return at

    def row_order(self, paths: Iterable[str]) -> tuple[str, ...]:
        """``paths`` (fields, or messages of fields, by dotted path: ``truth.rates_rad_s``,
        ``controller``) in the order of the message's floats, checked to hold each float
        once: the one order a writer's arrays take, from the schema (a path the schema
        has not, a float left out or one given twice is a ``ValueError``)."""
        unknown = [p for p in paths if p not in self.slices]
        if unknown:
            raise ValueError(f"not fields of the message: {', '.join(unknown)}")
        order = tuple(sorted(paths, key=lambda p: self.slices[p][0]))
        at = 0
        for p in order:
            start, count = self.slices[p]
            if start != at:
                raise ValueError(f"{p} starts at float {start}, float {at} expected")
            at += count
        if at != self.n_floats:
            raise ValueError(f"the paths hold {at} floats of the message's {self.n_floats}")
        return order

    # -- writing ------------------------------------------------------------------------
    def pack(self, sec: int, nsec: int, floats: Sequence[Any], *tail: bool | str) -> bytes:
        """One CDR message: the stamp, the floats in field order, the bools, the strings.

        ``floats`` is a sequence of numpy arrays of the message's float type (``dtype``)
        whose elements, one array after the other, are the message's floats: their bytes
        are the CDR floats (little-endian, aligned by the 8-byte stamp before them).
        """
        return self.pack_floats(sec, nsec, self.float_bytes(floats), *tail)

    def float_bytes(self, floats: Sequence[Any]) -> bytes:
        """The bytes of ``floats`` (arrays of ``dtype``) as the message carries them."""
        if _LITTLE:
            return b"".join([a.tobytes() for a in floats])
        return b"".join([a.astype(self.dtype).tobytes() for a in floats])

    def pack_floats(self, sec: int, nsec: int, body: bytes, *tail: bool | str) -> bytes:
        """One CDR message from the bytes of its floats (:meth:`float_bytes`)."""
        if len(body) != self._struct.size - 12 - len(self._bools):
            raise ValueError(
                f"expected {self.n_floats} {self.float_type} values, got {len(body)} bytes"
            )
        return self._stamp.pack(_HEADER, sec, nsec) + body + self.tail(*tail)

    def tail(self, *tail: bool | str) -> bytes:
        """The bytes after the floats: the bools, then the strings (cached: a tick's
        bools and strings take few values, each packed once)."""
        end = self._tails.get(tail)
        if end is None:
            end = self._tail_bytes(tail)
            if len(self._tails) < 64:
                self._tails[tail] = end
        return end

    def _tail_bytes(self, tail: tuple[bool | str, ...]) -> bytes:
        """The bytes after the floats: the bools, then each string aligned to 4 (counted
        from the end of the 4-byte header, as CDR counts)."""
        nb = len(self._bools)
        start = self.fixed_size - nb  # where the bools begin in the message
        data = bytes(bool(b) for b in tail[:nb])
        for s in tail[nb:]:
            raw = str(s).encode() + b"\x00"
            pad = -(start + len(data) - 4) % 4
            data += b"\x00" * pad + struct.pack("<I", len(raw)) + raw
        return data

    # -- reading ------------------------------------------------------------------------
    float_offset = 12
    """Where a message's floats begin in its data: after the CDR header and the stamp."""

    def floats(self, data: bytes) -> Any:
        """The message's floats as a numpy array (a view of ``data``), in field order."""
        return np.frombuffer(data, self.dtype, self.n_floats, self.float_offset)

    @property
    def string_names(self) -> list[str]:
        return [f.name for f in self._strings]

    @property
    def tail_names(self) -> list[str]:
        """The names of the bools, then the strings, after the floats."""
        return [f.name for f in self._bools] + [f.name for f in self._strings]

    def tail_values(self, data: bytes) -> list[bool | str]:
        """The message's bools, then its strings (:attr:`tail_names`)."""
        values = self._struct.unpack_from(data)
        out: list[bool | str] = [bool(v) for v in values[3 + self.n_floats :]]
        offset = self.fixed_size
        for _ in self._strings:
            offset += -(offset - 4) % 4
            (length,) = struct.unpack_from("<I", data, offset)
            out.append(data[offset + 4 : offset + 3 + length].decode(errors="replace"))
            offset += 4 + length
        return out

    def decode(self, data: bytes) -> dict[str, Any]:
        values = self._struct.unpack_from(data)
        out: dict[str, Any] = {"timestamp": {"sec": values[1], "nsec": values[2]}}
        floats = values[3 : 3 + self.n_floats]
        at = 0
        for f in self._fields:
            if f.type in _TAIL:
                continue
            out[f.name], at = self._value(f, floats, at)
        for f, v in zip(self._bools, values[3 + self.n_floats :], strict=True):
            out[f.name] = bool(v)
        offset = self.fixed_size
        for f in self._strings:
            offset += -(offset - 4) % 4
            (length,) = struct.unpack_from("<I", data, offset)
            out[f.name] = data[offset + 4 : offset + 3 + length].decode(errors="replace")
            offset += 4 + length
        return out

    def _value(self, f: _Field, floats: tuple[float, ...], at: int) -> tuple[Any, int]:
        if f.type in _FLOATS:
            if f.count is None:
                return floats[at], at + 1
            return list(floats[at : at + f.count]), at + f.count
        items = []
        for _ in range(f.count or 1):
            item = {}
            for g in self._types[f.type]:
                item[g.name], at = self._value(g, floats, at)
            items.append(item)
        return (items[0] if f.count is None else items), at


_FLOATS = ("float32", "float64")
_TAIL = ("bool", "string")
