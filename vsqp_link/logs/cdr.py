"""The log's high-rate channels in a binary encoding Foxglove decodes: ROS 2 message
definitions (schema encoding ``ros2msg``) and CDR messages (message encoding ``cdr``).

A message here is a ``builtin_interfaces/Time`` stamp, then float64 scalars, fixed-size
float64 arrays and nested messages of those, then at most a few ``bool`` and ``string``
fields. Such a message has one fixed layout (its strings aside): the recorder packs it
with one :class:`struct.Struct`, a reader decodes it from the schema text the file
holds, never from this module's constants, so any log of this form opens. Units are in
each field's comment.

CDR (OMG's Common Data Representation, as ROS 2 writes it): a 4-byte encapsulation
header (``00 01 00 00``: little-endian CDR), then the fields in order, each aligned to
its own size counted from the end of the header; a string is a ``uint32`` length (with
its terminating zero), its bytes and the zero.
"""

from __future__ import annotations

import re
import struct
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["CdrLayout", "MESSAGE_TYPES", "definition", "parse_definition"]

_HEADER = b"\x00\x01\x00\x00"
_LITTLE = sys.byteorder == "little"
_SEPARATOR = "=" * 80

_TIME = "builtin_interfaces/Time"
_TIME_TEXT = "int32 sec\nuint32 nanosec\n"

_QUATERNION = "vsqp_link/Quaternion"
_OUTPUTS = "vsqp_link/Outputs"
_GPS = "vsqp_link/GpsFix"

_SUBTYPES: dict[str, str] = {
    _QUATERNION: "# A rotation as a unit quaternion (Hamilton, scalar first)\n"
    "float64 w\nfloat64 x\nfloat64 y\nfloat64 z\n",
    _OUTPUTS: "# The controlled outputs\n"
    "float64 a_z  # vertical specific force, positive down [m/s^2]\n"
    "float64 p_dot  # roll acceleration [rad/s^2]\n"
    "float64 q_dot  # pitch acceleration [rad/s^2]\n"
    "float64 r_dot  # yaw acceleration [rad/s^2]\n",
    _GPS: "# A GPS fix (sent at the GPS rate; sampled every tick)\n"
    "float64 latitude_deg  # [deg]\n"
    "float64 longitude_deg  # [deg]\n"
    "float64 altitude_m  # above mean sea level [m]\n"
    "float64[3] velocity_ned_m_s  # velocity north, east, down [m/s]\n",
}

_OUT = "[a_z m/s^2, p_dot, q_dot, r_dot rad/s^2]"

MESSAGE_TYPES: dict[str, str] = {
    "vsqp_link/msg/Truth": "# Ground truth of the simulated vehicle at the control tick "
    "(NED world, FRD body)\n"
    f"{_TIME} timestamp  # simulation time\n"
    "float64[3] position_ned_m  # position north, east, down [m]\n"
    "float64[3] velocity_ned_m_s  # velocity north, east, down [m/s]\n"
    f"{_QUATERNION} attitude  # body to NED\n"
    "float64[3] rates_rad_s  # body rates p, q, r [rad/s]\n"
    "float64[3] specific_force_m_s2  # body specific force x, y, z [m/s^2]\n"
    "float64[3] angular_accel_rad_s2  # body angular acceleration [rad/s^2]\n"
    f"{_OUTPUTS} outputs  # a_z [m/s^2, positive down], p_dot, q_dot, r_dot [rad/s^2]\n"
    "float64[{n}] motors_pprz  # motor states, airframe order [pprz]\n"
    "bool on_ground  # resting on the ground\n",
    "vsqp_link/msg/Imu": "# IMU sample sent to the flight controller\n"
    f"{_TIME} timestamp  # simulation time\n"
    "float64[3] accel_m_s2  # accelerometer, body specific force x, y, z [m/s^2]\n"
    "float64[3] gyro_rad_s  # gyroscope, body rates p, q, r [rad/s]\n",
    "vsqp_link/msg/Navigation": "# Magnetometer, barometer and GPS sent to the flight "
    "controller (HIL runs)\n"
    f"{_TIME} timestamp  # simulation time\n"
    "float64[3] mag_gauss  # magnetometer, body x, y, z [gauss]\n"
    "float64 pressure_hpa  # static pressure [hPa]\n"
    "float64 pressure_altitude_m  # barometric altitude above mean sea level (ISA) [m]\n"
    "float64 temperature_c  # temperature [degC]\n"
    f"{_GPS} gps  # the GPS fix\n",
    "vsqp_link/msg/Actuators": "# Actuator commands received from the flight controller, "
    "and the motor state measured\n"
    f"{_TIME} timestamp  # simulation time\n"
    "float64[{n}] command_pprz  # commands, airframe motor order [pprz]\n"
    "float64[{n}] measured_pprz  # measured motor state (with sensor noise) [pprz]\n"
    "bool armed  # the flight controller is armed\n",
    "vsqp_link/msg/Controller": "# Internals of an in-process control law\n"
    f"{_TIME} timestamp  # simulation time\n"
    f"float64[4] y_measured  # outputs from the sensors, unfiltered {_OUT}\n"
    f"float64[4] y_used  # outputs the law used (filtered or estimated) {_OUT}\n"
    f"float64[4] y_desired  # inner-loop demand y_d (ANDI) or nu (INDI) {_OUT}\n"
    "float64[4] pseudo_control  # ANDI: v = eps_y (y_d - y) [output unit/s]; "
    "INDI, LL-INDI: nu - y [output unit]\n"
    "float64[{n}] du_pprz  # actuator increments [pprz]\n"
    "float64[{n}] u_model_pprz  # actuator state the controller believes [pprz]\n"
    "string controller  # andi, indi or ll-indi\n",
}
"""The ROS 2 definition of each high-rate message; ``{n}`` is the number of motors."""


def definition(name: str, n_actuators: int) -> str:
    """The full ``ros2msg`` schema text of message ``name``: its definition, then the
    definition of every type it uses, each after a separator line and ``MSG: type``."""
    text = MESSAGE_TYPES[name].replace("{n}", str(n_actuators))
    used = [t for t in (_TIME, *_SUBTYPES) if re.search(rf"^{re.escape(t)} ", text, re.M)]
    for t in used:
        body = _TIME_TEXT if t == _TIME else _SUBTYPES[t]
        text += f"{_SEPARATOR}\nMSG: {t}\n{body}"
    return text


@dataclass(frozen=True)
class _Field:
    type: str
    name: str
    count: int | None  # None: a scalar; N: a fixed array of N


def parse_definition(text: str) -> tuple[list[_Field], dict[str, list[_Field]]]:
    """The fields of a ``ros2msg`` schema text, and those of each type it defines."""
    sections = re.split(rf"^{_SEPARATOR}\s*$", text, flags=re.M)
    types: dict[str, list[_Field]] = {}
    main: list[_Field] = []
    for i, section in enumerate(sections):
        fields, name = [], None
        for line in section.splitlines():
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            if line.startswith("MSG:"):
                name = line[4:].strip()
                continue
            kind, field_name = line.split()[:2]
            m = re.fullmatch(r"(.+?)\[(\d+)\]", kind)
            if m is not None:
                fields.append(_Field(m.group(1), field_name, int(m.group(2))))
            elif kind.endswith("]"):
                raise ValueError(f"unbounded array {kind} {field_name}: not a fixed layout")
            else:
                fields.append(_Field(kind, field_name, None))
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
    types are dicts, arrays lists, the stamp ``{"sec", "nsec"}``.
    """

    def __init__(self, text: str) -> None:
        main, self._types = parse_definition(text)
        if not main or main[0].type != _TIME:
            raise ValueError("a vsqp-link message starts with a builtin_interfaces/Time stamp")
        self._fields = main[1:]
        self.n_floats = sum(self._floats(f) for f in self._fields if f.type not in _TAIL)
        tail = [f for f in self._fields if f.type in _TAIL]
        if any(f.type not in _TAIL for f in self._fields[len(self._fields) - len(tail) :]) or any(
            f.count is not None for f in tail
        ):
            raise ValueError("bool and string fields come last, one each")
        self._tail = tail
        self._bools = [f for f in tail if f.type == "bool"]
        self._strings = [f for f in tail if f.type == "string"]
        fixed = f"<4siI{self.n_floats}d{len(self._bools)}?"
        self._struct = struct.Struct(fixed)
        self.fixed_size = self._struct.size
        self._stamp = struct.Struct("<4siI")

    def _floats(self, f: _Field) -> int:
        if f.type == "float64":
            return f.count or 1
        if f.type in self._types:
            return (f.count or 1) * sum(self._floats(g) for g in self._types[f.type])
        raise ValueError(f"field {f.name}: type {f.type} is not float64 or a message of them")

    # -- writing ------------------------------------------------------------------------
    def pack(self, sec: int, nsec: int, floats: Sequence[Any], *tail: bool | str) -> bytes:
        """One CDR message: the stamp, the floats in field order, the bools, the strings.

        ``floats`` is a sequence of float64 numpy arrays whose elements, one array after
        the other, are the message's floats: their bytes are the CDR floats (little-endian,
        aligned by the 8-byte stamp before them), joined without a copy into one array.
        """
        if _LITTLE:
            body = b"".join([a.tobytes() for a in floats])
        else:
            body = b"".join([a.astype("<f8").tobytes() for a in floats])
        if len(body) != 8 * self.n_floats:
            raise ValueError(f"expected {self.n_floats} float64 values, got {len(body)} bytes")
        data = self._stamp.pack(_HEADER, sec, nsec) + body
        nb = len(self._bools)
        if nb:
            data += bytes(bool(b) for b in tail[:nb])
        for s in tail[nb:]:
            raw = str(s).encode() + b"\x00"
            pad = -(len(data) - 4) % 4
            data += b"\x00" * pad + struct.pack("<I", len(raw)) + raw
        return data

    # -- reading ------------------------------------------------------------------------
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
        if f.type == "float64":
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


_TAIL = ("bool", "string")
