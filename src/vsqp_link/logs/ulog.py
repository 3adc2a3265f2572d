"""PX4 flight logs in: a ULog as an MCAP of the project's channels (``logs import``).

The ULog is read with ``pyulog`` (the PX4 project's reader), only the topics below.
Each PX4 topic becomes a channel of its own, at its own logged times (the sample's
time, ``timestamp_sample``, where the topic has one), in the frames PX4 logs them in
(body FRD, NED); docs/logs.md has the table:

==============================  ===========================  ==========================
PX4 topic                       channel                      what
==============================  ===========================  ==========================
``vehicle_angular_velocity``    ``/vsqp/rates``              p, q, r and p_dot, q_dot,
                                                             r_dot (``xyz_derivative``)
``vehicle_acceleration``        ``/vsqp/specific_force``     a_z is its z; where it is
(else ``sensor_combined``)                                   not logged, the raw IMU's
``actuator_motors``             ``/vsqp/motor_commands``     through the airframe's
                                                             output range
``esc_status``                  ``/vsqp/motor_states``       ``--rpm-at-full``: pprz
``vehicle_rates_setpoint``      ``/vsqp/rates_setpoint``     and the steps found in it
``vehicle_attitude`` +          ``/vsqp/pose``               at most 50 Hz
``vehicle_local_position``
logged messages                 ``/vsqp/events``
``vehicle_status``,             ``/vsqp/markers``            arm, disarm, takeoff, land
``vehicle_land_detected``
==============================  ===========================  ==========================

Steps are found in the rate setpoints (:func:`~vsqp_link.analysis.steps.setpoint_steps`)
and written as the ``step_start`` and ``step_end`` markers ``logs analyze`` groups by
(controller ``px4``, the sequence named after the file). The parameters PX4 logged and
its version are metadata records (``px4``, ``px4_parameters``). What a ULog does not
hold (the truth, a law's internals, the tick) is absent from the MCAP, not zero.

A ULog has no end record: a file whose last message is incomplete was cut short (PX4
lost power, or the copy stopped). It is refused in one line unless ``partial``, which
imports the whole messages before the cut.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vsqp_link import __version__
from vsqp_link.airframe import Airframe, airframe_to_toml
from vsqp_link.analysis.steps import setpoint_steps
from vsqp_link.errors import ConfigError, RecorderError
from vsqp_link.logs.cdr import ENCAPSULATION, CdrLayout, definition
from vsqp_link.logs.events import LogLevel, warning_event
from vsqp_link.logs.recorder import event_body, pose_text
from vsqp_link.logs.schemas import EVENTS, FLIGHT_TOPICS, MARKERS, POSE, SCHEMAS, TOPICS
from vsqp_link.px4_params import LOG_PROFILE, px4_allocation
from vsqp_link.signals import MarkerKind

__all__ = ["MAGIC", "ImportedFlight", "import_ulog", "is_ulog", "px4_topic_of"]

MAGIC = b"ULog\x01\x12\x35"
"""The first 7 bytes of every ULog (the 8th is its version)."""

RATES, FORCE, COMMANDS, STATES, SETPOINT = FLIGHT_TOPICS
_READ = [
    "vehicle_angular_velocity",
    "vehicle_acceleration",
    "sensor_combined",
    "actuator_motors",
    "esc_status",
    "vehicle_rates_setpoint",
    "vehicle_attitude",
    "vehicle_local_position",
    "vehicle_status",
    "vehicle_land_detected",
]
_POSE_HZ = 50.0
"""``/vsqp/pose`` at most this often (it is for Foxglove's 3D panel; the recorder's rate)."""
_SITL_ESC = (
    "PX4 SITL's esc_status is its own motor command x 6000 rpm "
    "(simulator_mavlink), not a measurement"
)
_PROFILE_HINT = (
    f"SDLOG_PROFILE {LOG_PROFILE} (default + system identification + high rate) logs it "
    "at the rate it is published; `vsqp-link airframe px4-params` sets it"
)
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
_MODULE = re.compile(r"(?:\[([\w-]+)\]\s*)?(.*)", re.S)
_ULOG_LEVELS = {"0": 5, "1": 5, "2": 5, "3": 4, "4": 3, "5": 2, "6": 2, "7": 1}
"""ULog's log levels (syslog's, as ASCII digits) as ``foxglove.LogLevel``."""


def is_ulog(path: str | Path) -> bool:
    """``path`` starts as a ULog does (whatever its name)."""
    try:
        with open(path, "rb") as f:
            return f.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def px4_topic_of(metadata: dict[str, dict[str, str]], channel: str) -> str | None:
    """The PX4 topic a channel of an imported log came from (None: not imported)."""
    record = metadata.get("import")
    if record is None or record.get("format") != "ulog":
        return None
    out: str | None = json.loads(record.get("channels", "{}")).get(channel, {}).get("px4_topic")
    return out


@dataclass
class ImportedFlight:
    """What :func:`import_ulog` wrote."""

    output: Path
    messages: int
    duration_s: float
    steps: int
    channels: dict[str, dict[str, Any]]
    """Channel: its PX4 topic, message count and median rate [Hz]."""
    notes: list[str] = field(default_factory=list)
    """What the log lacks and why (no motor states, a fallback taken, a cut)."""


class _Tracked:
    """A file whose last read is remembered: pyulog ends its reading silently where a
    message is incomplete, which is how a cut-short ULog is told from a whole one."""

    def __init__(self, f: io.BufferedReader) -> None:
        self._f = f
        self.short_read = False

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        # a whole file ends on a header read that finds nothing; a cut one anywhere else
        self.short_read = 0 <= len(data) < n and not (n == 3 and len(data) == 0)
        return data

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


def _parse(path: Path, topics: list[str] | None) -> tuple[Any, bool, bool]:
    """The ULog's ``topics`` (pyulog's ``ULog``; None: its header and definitions
    only), whether the file was cut short, and whether pyulog skipped damaged
    messages in it."""
    from pyulog import ULog
    from pyulog.core import ULogException

    if not is_ulog(path):
        if path.stat().st_size < len(MAGIC):
            raise ConfigError(f"{path}: not a ULog file ({path.stat().st_size} bytes)")
        raise ConfigError(f"{path}: not a ULog file (no ULog magic at the start)")
    try:
        with open(path, "rb") as raw:
            tracked = _Tracked(raw)
            # pyulog prints "File corruption detected" on stdout: it is said here instead
            with contextlib.redirect_stdout(io.StringIO()):
                ulog = ULog(tracked, topics or [], parse_header_only=topics is None)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except ULogException as exc:
        raise ConfigError(f"{path}: cut short or damaged in its header ({exc})") from None
    except Exception as exc:  # pyulog fails in many ways on a damaged definition section
        raise ConfigError(f"{path}: a damaged ULog ({type(exc).__name__}: {exc})") from None
    return ulog, tracked.short_read, bool(ulog.file_corruption)


def _dataset(ulog: Any, name: str) -> Any | None:
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0 and len(d.data["timestamp"]):
            return d
    return None


def _times_us(d: Any) -> np.ndarray:
    """The sample's time where the topic has one, else the publication's [us]."""
    t = d.data.get("timestamp_sample", d.data["timestamp"])
    return np.asarray(t, dtype=np.int64)


def _columns(d: Any, names: list[str]) -> np.ndarray:
    return np.column_stack([np.asarray(d.data[n], dtype=np.float64) for n in names])


def _rate_hz(t_us: np.ndarray) -> float:
    return 1e6 / float(np.median(np.diff(t_us))) if len(t_us) > 1 else 0.0


def _pack(name: str, n: int, t_us: np.ndarray, values: np.ndarray) -> list[bytes]:
    """The CDR messages of ``values`` (T, k) at ``t_us``, packed as one array (a layout of
    float32 fields only: the stamp, then the floats)."""
    layout = CdrLayout(definition(name, n))
    k = layout.n_floats
    rows = np.zeros(
        len(t_us),
        dtype=[("head", "V4"), ("sec", "<i4"), ("nsec", "<u4"), ("floats", "<f4", (k,))],
    )
    assert rows.dtype.itemsize == layout.fixed_size
    rows["head"] = np.void(ENCAPSULATION)
    sec, usec = np.divmod(t_us, 1_000_000)
    rows["sec"], rows["nsec"] = sec, usec * 1000
    rows["floats"] = values.reshape(len(t_us), k)
    data = rows.tobytes()
    size = layout.fixed_size
    return [data[i : i + size] for i in range(0, len(data), size)]


class _Writer:
    """The imported MCAP: channels as their first message comes, Foxglove's writer."""

    def __init__(self, path: Path, n: int, metadata: dict[str, dict[str, str]]) -> None:
        if path.is_dir():
            raise RecorderError(f"cannot write log {path}: it is a folder")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecorderError(f"cannot write log {path}: {exc.strerror or exc}") from None
        self.path, self.n, self.messages = path, n, 0
        import foxglove  # (here: `logs` commands on an MCAP need none of it)
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        self._foxglove = foxglove
        self._context = foxglove.Context()
        options = MCAPWriteOptions(
            compression=MCAPCompression.Zstd, compression_threads=0, compression_level=1
        )
        try:
            self._writer = foxglove.open_mcap(
                path, allow_overwrite=True, context=self._context, writer_options=options
            )
            for name, data in metadata.items():
                self._writer.write_metadata(name, data)
        except (OSError, RuntimeError) as exc:
            raise RecorderError(f"cannot write log {path}: {exc}") from None
        self._channels: dict[str, Any] = {}

    def _channel(self, topic: str) -> Any:
        channel = self._channels.get(topic)
        if channel is None:
            if topic in FLIGHT_TOPICS:
                name = FLIGHT_TOPICS[topic]
                schema = self._foxglove.Schema(
                    name=name, encoding="ros2msg", data=definition(name, self.n).encode()
                )
                encoding = "cdr"
            else:
                name = TOPICS[topic]
                schema = self._foxglove.Schema(
                    name=name, encoding="jsonschema", data=json.dumps(SCHEMAS[name]).encode()
                )
                encoding = "json"
            channel = self._foxglove.Channel(
                topic, schema=schema, message_encoding=encoding, context=self._context
            )
            self._channels[topic] = channel
        return channel

    def write(self, topic: str, t_us: np.ndarray, messages: list[bytes]) -> None:
        log = self._channel(topic).base.log
        try:
            for t, data in zip((t_us * 1000).tolist(), messages, strict=True):
                log(data, t)
        except (OSError, RuntimeError) as exc:
            raise RecorderError(f"cannot write log {self.path}: {exc}") from None
        self.messages += len(messages)

    def close(self, metadata: dict[str, dict[str, str]]) -> None:
        try:
            for name, data in metadata.items():
                self._writer.write_metadata(name, data)
            self._writer.close()
        except (OSError, RuntimeError) as exc:
            raise RecorderError(f"cannot write log {self.path}: {exc}") from None
        finally:
            for channel in self._channels.values():
                channel.close()


def import_ulog(
    path: str | Path,
    output: str | Path,
    airframe: Airframe,
    rpm_at_full: float | None = None,
    partial: bool = False,
    progress: Callable[[str], None] | None = None,
) -> ImportedFlight:
    """Write the PX4 flight log ``path`` to ``output`` as an MCAP of the project's
    channels (the module's table), motor commands in ``airframe``'s units.

    ``rpm_at_full``: the motors' speed at full command [rpm], which maps ESC telemetry
    to motor states, ``min + range (rpm / rpm_at_full)^2`` (thrust goes with the
    square of the speed, and is linear in the command with ``THR_MDL_FAC`` 0); without
    it, or from SITL, no motor states. ``progress`` is told each stage.

    Raises :class:`ConfigError` in one line for a file that is not a ULog, is cut short
    (unless ``partial``) or damaged, or lacks a topic every PX4 profile logs.
    """
    path, output = Path(path), Path(output)
    say = progress or (lambda _stage: None)
    say("reading")
    header, _, _ = _parse(path, None)
    sitl = header.msg_info_dict.get("ver_hw", "") == "PX4_SITL"
    # esc_status is the largest topic PX4 logs: read only where it becomes motor states
    wanted = [t for t in _READ if t != "esc_status" or (rpm_at_full is not None and not sitl)]
    ulog, cut, damaged = _parse(path, wanted)
    notes: list[str] = []
    end_s = ulog.last_timestamp * 1e-6
    if cut and not partial:
        raise ConfigError(
            f"{path}: cut short (its last message is incomplete, after {end_s:.1f} s of "
            "log); `--partial` imports the whole messages before the cut"
        )
    if damaged and not partial:
        raise ConfigError(
            f"{path}: damaged (messages that do not parse, before {end_s:.1f} s of log); "
            "`--partial` imports the ones that do"
        )
    if cut:
        notes.append(f"cut short after {end_s:.1f} s of log: imported the messages before it")
    if damaged:
        notes.append("damaged: imported the messages that parse (pyulog skipped the others)")
    rates = _dataset(ulog, "vehicle_angular_velocity")
    setpoints = _dataset(ulog, "vehicle_rates_setpoint")
    force = _dataset(ulog, "vehicle_acceleration")
    force_topic = "vehicle_acceleration"
    if force is None:
        force, force_topic = _dataset(ulog, "sensor_combined"), "sensor_combined"
        if force is not None:
            notes.append("no vehicle_acceleration: a_z is sensor_combined's (unfiltered)")
    for d, what, topic in (
        (rates, "the body rates", "vehicle_angular_velocity"),
        (force, "a_z", "vehicle_acceleration"),
        (setpoints, "the rate setpoints, where steps are found", "vehicle_rates_setpoint"),
    ):
        if d is None:
            where = " (cut short before it)" if cut else ""
            raise ConfigError(
                f"{path}: no {topic} ({what}){where}: every SDLOG_PROFILE logs it, so the "
                "log's topics were chosen by hand (etc/logging/logger_topics.txt)"
            )
    assert rates is not None and force is not None and setpoints is not None
    n = airframe.n_actuators
    motors = _dataset(ulog, "actuator_motors")
    if motors is not None:
        logged = sum(1 for k in motors.data if k.startswith("control["))
        if logged < n:
            raise ConfigError(
                f"{path}: actuator_motors has {logged} motors, the airframe {airframe.name} {n}"
            )
    info = {k: str(v) for k, v in ulog.msg_info_dict.items() if isinstance(v, (str, int, float))}
    info["version"] = ulog.get_version_info_str() or ""
    name = path.stem
    metadata = {
        "run": {"source": "px4", "sequence": name, "vsqp_link_version": __version__},
        "px4": info,
        "px4_parameters": {k: repr(v) for k, v in sorted(ulog.initial_parameters.items())},
        "airframe": {
            "toml": airframe_to_toml(
                airframe, f"{airframe.name}: the units of {path.name}'s motor commands"
            )
        },
    }
    say("writing")
    channels: dict[str, dict[str, Any]] = {}
    writer = _Writer(output, n, metadata)
    try:

        def channel(topic: str, px4: str, t_us: np.ndarray, messages: list[bytes]) -> None:
            channels[topic] = {
                "px4_topic": px4,
                "messages": len(messages),
                "rate_hz": round(_rate_hz(t_us), 3),
            }
            writer.write(topic, t_us, messages)

        def cdr(topic: str, px4: str, t_us: np.ndarray, values: np.ndarray) -> None:
            channel(topic, px4, t_us, _pack(FLIGHT_TOPICS[topic], n, t_us, values))

        xyz = [f"xyz[{i}]" for i in range(3)]
        derivative = [f"xyz_derivative[{i}]" for i in range(3)]
        cdr(RATES, "vehicle_angular_velocity", _times_us(rates), _columns(rates, xyz + derivative))
        accel = (
            xyz
            if force_topic == "vehicle_acceleration"
            else [f"accelerometer_m_s2[{i}]" for i in range(3)]
        )
        cdr(FORCE, force_topic, _times_us(force), _columns(force, accel))
        thrust = [f"thrust_body[{i}]" for i in range(3)]
        t = np.asarray(setpoints.data["timestamp"], dtype=np.int64)
        cdr(
            SETPOINT,
            "vehicle_rates_setpoint",
            t,
            _columns(setpoints, ["roll", "pitch", "yaw", *thrust]),
        )
        low = np.array([m.min_pprz for m in airframe.motors])
        span = np.array([m.max_pprz for m in airframe.motors]) - low
        if motors is None:
            notes.append("no actuator_motors: no motor commands")
        else:
            controls = _columns(motors, [f"control[{i}]" for i in range(n)])
            cdr(COMMANDS, "actuator_motors", _times_us(motors), low + span * controls)
        esc = _dataset(ulog, "esc_status")
        if sitl:
            notes.append(f"no motor states: {_SITL_ESC}")
        elif rpm_at_full is None:
            notes.append("no motor states: --rpm-at-full maps esc_status's rpm to them")
        elif esc is None:
            notes.append("no esc_status: no motor states")
        else:
            rpm = _columns(esc, [f"esc[{i}].esc_rpm" for i in range(n)])
            t = np.asarray(esc.data["timestamp"], dtype=np.int64)
            cdr(STATES, "esc_status", t, low + span * (rpm / rpm_at_full) ** 2)
        pose = _pose(ulog)
        if pose is not None:
            channel(POSE, "vehicle_attitude, vehicle_local_position", *pose)
        markers = _markers(ulog, setpoints, name, airframe)
        start = int(ulog.start_timestamp)
        events = [(start, event_body(start, f"import: {note}")) for note in notes]
        for m in ulog.logged_messages:
            # "[commander] Takeoff detected": the module is the event's name
            module, text = _MODULE.match(_ANSI.sub("", m.message).strip()).groups()  # type: ignore[union-attr]
            body = event_body(int(m.timestamp), text, _level(m))
            events.append(
                (int(m.timestamp), {**body, "name": f"px4/{module}" if module else "px4"})
            )
        events.sort(key=lambda e: e[0])
        for topic, rows in ((EVENTS, events), (MARKERS, markers)):
            if rows:
                writer.write(
                    topic,
                    np.array([r[0] for r in rows], dtype=np.int64),
                    [json.dumps(r[1]).encode() for r in rows],
                )
    except BaseException:
        writer.close({})
        raise
    warnings = [w for w in (warning_event(t * 1000, b) for t, b in events) if w is not None]
    writer.close(
        {
            "import": {
                "format": "ulog",
                "source": path.name,
                "channels": json.dumps(channels),
                "notes": json.dumps(notes),
            },
            "warnings": {"count": str(len(warnings)), "events": json.dumps(warnings[:100])},
            "markers": {
                "count": str(len(markers)),
                "markers": json.dumps([[t * 1000, b] for t, b in markers]),
            },
        }
    )
    return ImportedFlight(
        output,
        writer.messages,
        (ulog.last_timestamp - ulog.start_timestamp) * 1e-6,
        sum(1 for _, b in markers if b["kind"] == MarkerKind.STEP_START),
        channels,
        notes,
    )


def _level(m: Any) -> int:
    code = m.log_level & 0x07 if isinstance(m.log_level, int) else int(str(m.log_level)[-1])
    return _ULOG_LEVELS.get(str(code), LogLevel.INFO)


def _pose(ulog: Any) -> tuple[np.ndarray, list[bytes]] | None:
    """``/vsqp/pose`` from the attitude, thinned to :data:`_POSE_HZ`, and the local
    position at each of its times (the last one logged before it)."""
    att = _dataset(ulog, "vehicle_attitude")
    if att is None:
        return None
    t = np.asarray(att.data["timestamp"], dtype=np.int64)
    keep = np.concatenate([[0], np.nonzero(np.diff(t // int(1e6 / _POSE_HZ)))[0] + 1])
    t = t[keep]
    q = _columns(att, [f"q[{i}]" for i in range(4)])[keep]
    pos = np.zeros((len(t), 3))
    local = _dataset(ulog, "vehicle_local_position")
    if local is not None:
        tl = np.asarray(local.data["timestamp"], dtype=np.int64)
        i = np.clip(np.searchsorted(tl, t, side="right") - 1, 0, len(tl) - 1)
        pos = _columns(local, ["x", "y", "z"])[i]
    texts = [
        pose_text(ti, p, qi) for ti, p, qi in zip(t.tolist(), pos.tolist(), q.tolist(), strict=True)
    ]
    return t, [x.encode() for x in texts]


_THRUST_STEP = 0.01
"""The smallest step of PX4's normalised collective found as a step of a_z."""


def _markers(
    ulog: Any, setpoints: Any, sequence: str, airframe: Airframe
) -> list[tuple[int, dict[str, Any]]]:
    """Run, arming, takeoff and landing markers, and the steps of the rate setpoints:
    of the body rates, and of the collective as steps of a_z (a collective of 1 is
    ``px4_allocation(airframe).thrust_per_unit_n`` newtons, along body z)."""
    start, end = int(ulog.start_timestamp), int(ulog.last_timestamp)
    base = {"controller": "px4", "sequence": sequence, "run_index": 0}

    def marker(kind: str, t_us: int, **more: Any) -> tuple[int, dict[str, Any]]:
        sec, usec = divmod(t_us, 1_000_000)
        body = {"timestamp": {"sec": sec, "nsec": usec * 1000}, "kind": kind, **base}
        body.update({"axis": None, "amplitude": None, "step_index": None, "note": ""})
        body.update(more)
        return t_us, body

    found = [marker(MarkerKind.RUN_START, start), marker(MarkerKind.RUN_END, end)]
    status = _dataset(ulog, "vehicle_status")
    if status is not None:
        armed = np.asarray(status.data["arming_state"]) == 2  # ARMING_STATE_ARMED
        ts = np.asarray(status.data["timestamp"], dtype=np.int64)
        for i in np.nonzero(np.diff(armed.astype(int)))[0] + 1:
            found.append(marker("arm" if armed[i] else "disarm", int(ts[i])))
    land = _dataset(ulog, "vehicle_land_detected")
    if land is not None:
        landed = np.asarray(land.data["landed"]).astype(bool)
        tl = np.asarray(land.data["timestamp"], dtype=np.int64)
        for i in np.nonzero(np.diff(landed.astype(int)))[0] + 1:
            kind = MarkerKind.LAND if landed[i] else MarkerKind.TAKEOFF
            found.append(marker(kind, int(tl[i])))
    t = np.asarray(setpoints.data["timestamp"], dtype=np.int64)
    axes = {"p": "roll", "q": "pitch", "r": "yaw"}
    steps = []
    for axis, column in axes.items():
        y = np.asarray(setpoints.data[column], dtype=np.float64)
        steps += [(i0, i1, axis, amp) for i0, i1, amp in setpoint_steps(t * 1e-6, y)]
    per_unit = px4_allocation(airframe).thrust_per_unit_n / airframe.mass_kg
    thrust = np.asarray(setpoints.data["thrust_body[2]"], dtype=np.float64)
    steps += [
        (i0, i1, "a_z", amp * per_unit)
        for i0, i1, amp in setpoint_steps(t * 1e-6, thrust, _THRUST_STEP)
    ]
    steps.sort()
    for k, (i0, i1, axis, amp) in enumerate(steps):
        amp = float(np.float32(amp))
        field_name = axes.get(axis, "thrust_body[2]")
        note = f"step {k + 1}, from vehicle_rates_setpoint.{field_name}"
        found.append(
            marker(
                MarkerKind.STEP_START, int(t[i0]), axis=axis, amplitude=amp, step_index=k, note=note
            )
        )
        found.append(
            marker(
                MarkerKind.STEP_END, int(t[i1]), axis=axis, amplitude=amp, step_index=k, note=note
            )
        )
    found.sort(key=lambda m: m[0])
    return found
