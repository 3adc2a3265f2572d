"""The MCAP recorder: every signal of a run, in encodings Foxglove reads.

Channels: ``/vsqp/truth``, ``/vsqp/imu``, ``/vsqp/actuators`` and ``/vsqp/controller`` at
every control tick (and ``/vsqp/navigation`` in HIL runs), ROS 2 messages in CDR
(:mod:`vsqp_link.logs.cdr`: a fifth of the bytes of JSON, and exact doubles); the
low-rate ones JSON with JSON Schemas (:mod:`vsqp_link.logs.schemas`): ``/vsqp/pose``
(``foxglove.PoseInFrame``) at 50 Hz for the 3D panel; ``/vsqp/reference`` when the
reference changes; ``/vsqp/markers`` at run and step boundaries; ``/vsqp/events``
(``foxglove.Log``) for what a person should read; ``/vsqp/mavlink``, in HIL runs, the
raw MAVLink frames of each tick in each direction. Log and publish times are
nanoseconds of simulation time. Metadata records: ``airframe`` (the TOML text),
``controllers`` (settings per law), ``run`` (software version, sequence, seed, ...),
in HIL runs ``link`` (port, rates, clock mode, signing, link budget), and, as the file
is finished, ``warnings`` (the events of level warning and above: their count and the
first 100).

The recorder is a context manager: the file is started on enter and finished on exit,
also when the run ends by an error or Ctrl-C.

Crash safety: the chunk in progress is closed and written out at least once a second
of wall time (and whenever it is full), so a killed process leaves a file from which
everything but the last second can be recovered (``vsqp-link logs recover``). A write
that fails (a full disk) raises :class:`~vsqp_link.errors.RecorderError`; what was
written before stays readable.
"""

from __future__ import annotations

import base64
import json
import re
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType, Writer

from vsqp_link import __version__
from vsqp_link.errors import ConfigError, RecorderError
from vsqp_link.logs.cdr import CdrLayout, definition
from vsqp_link.logs.schemas import CDR_TOPICS, SCHEMAS, TOPICS
from vsqp_link.plant import PlantState, Truth
from vsqp_link.signals import ActuatorCommand, Marker, Reference, SensorPacket

__all__ = ["LogLevel", "McapRecorder", "warning_event"]


class LogLevel:
    """``foxglove.LogLevel`` values."""

    DEBUG, INFO, WARNING, ERROR, FATAL = 1, 2, 3, 4, 5


_LEVEL_NAMES = {LogLevel.WARNING: "warning", LogLevel.ERROR: "error", LogLevel.FATAL: "fatal"}
_WARNINGS_KEPT = 100


def warning_event(log_time_ns: int, body: dict[str, Any]) -> dict[str, Any] | None:
    """An event (a ``foxglove.Log`` body) of level warning and above, as ``logs info``
    lists it: ``time_s``, ``level``, ``message``; None for one below."""
    level = body.get("level")
    if not isinstance(level, int) or level < LogLevel.WARNING:
        return None
    return {
        "time_s": log_time_ns * 1e-9,
        "level": _LEVEL_NAMES.get(level, str(level)),
        "message": str(body.get("message", "")),
    }


_TS = '{"timestamp":{"sec":%d,"nsec":%d},'


# ten significant digits: a third of the cost of repr() per float, and finer than any
# sensor; the in-memory trace keeps full precision where a test needs it
_F = "%.10g"


class McapRecorder:
    """Writes one MCAP log; a :class:`~vsqp_link.hil.bridge.Sink` of the bridge.

    Parameters
    ----------
    path : str or Path
        Output file; its folder is created.
    n_actuators : int
    metadata : dict of str to dict of str to str
        Metadata records to write (name to key/value pairs).
    chunk_size : int
        Bytes per chunk before it is compressed and written.
    pose_every : int
        Write ``/vsqp/pose`` every this many ticks (10: 50 Hz at 500 Hz).
    flush_interval_s : float
        Close and write the chunk in progress at least this often (wall time) [s].
    open_file, now : callables
        How the file is opened and wall time read (``open``, ``time.monotonic``).
    """

    def __init__(
        self,
        path: str | Path,
        n_actuators: int,
        metadata: dict[str, dict[str, str]] | None = None,
        chunk_size: int = 512 * 1024,
        compression: CompressionType = CompressionType.ZSTD,
        pose_every: int = 10,
        flush_interval_s: float = 1.0,
        open_file: Callable[..., Any] = open,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = Path(path)
        self.n = n_actuators
        self.metadata = metadata or {}
        self.chunk_size = chunk_size
        self.compression = compression
        self.pose_every = pose_every
        self.flush_interval_s = flush_interval_s
        self._open_file, self._now = open_file, now
        self._last_flush = 0.0
        self._failed = False
        self.messages = 0
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._ticks = 0
        self._warnings: list[dict[str, Any]] = []  # level warning and above: the first 100
        self._warning_count = 0
        # the high-rate channels: ros2msg schemas, CDR messages (vsqp_link.logs.cdr)
        self._schema_text = {
            name: definition(name, n_actuators) for name in set(CDR_TOPICS.values())
        }
        layout = {name: CdrLayout(text) for name, text in self._schema_text.items()}
        self._truth = layout[CDR_TOPICS["/vsqp/truth"]].pack
        self._imu = layout[CDR_TOPICS["/vsqp/imu"]].pack
        self._nav = layout[CDR_TOPICS["/vsqp/navigation"]].pack
        self._act = layout[CDR_TOPICS["/vsqp/actuators"]].pack
        self._ctl = layout[CDR_TOPICS["/vsqp/controller"]].pack
        self._pose_fmt = (
            f'{_TS}"frame_id":"ned","pose":{{"position":{{"x":{_F},"y":{_F},"z":{_F}}},'
            f'"orientation":{{"x":{_F},"y":{_F},"z":{_F},"w":{_F}}}}}}}'
        )
        self._controller = ""

    # -- lifecycle -----------------------------------------------------------------------
    def __enter__(self) -> McapRecorder:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise RecorderError(
                f"cannot write log {self.path}: {self.path.parent} is a file, not a folder"
            ) from None
        except OSError as exc:
            raise RecorderError(
                f"cannot write log {self.path}: cannot make folder {exc.filename}: {exc.strerror}"
            ) from None
        try:
            self._file = self._open_file(self.path, "wb")
        except OSError as exc:
            raise RecorderError(f"cannot write log {self.path}: {exc.strerror}") from None
        writer = Writer(self._file, chunk_size=self.chunk_size, compression=self.compression)
        try:
            writer.start(profile="", library=f"vsqp-link {__version__}")
            schema_ids = {
                name: writer.register_schema(name, "jsonschema", json.dumps(s).encode())
                for name, s in SCHEMAS.items()
            }
            for topic, schema in TOPICS.items():
                self._channels[topic] = writer.register_channel(topic, "json", schema_ids[schema])
            for name, text in sorted(self._schema_text.items()):
                schema_ids[name] = writer.register_schema(name, "ros2msg", text.encode())
            for topic, schema in CDR_TOPICS.items():
                self._channels[topic] = writer.register_channel(topic, "cdr", schema_ids[schema])
            for name, data in self.metadata.items():
                writer.add_metadata(name, data)
            self._writer = writer
            self._flush()
        except OSError as exc:
            self._file.close()
            raise RecorderError(f"cannot write log {self.path}: {exc.strerror}") from None
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Finish the file (summary, index, footer) and close it; safe to call twice.

        After a failed write (a full disk) the file is closed as it is: its complete
        chunks stay readable, and ``vsqp-link logs recover`` rebuilds a valid file.
        """
        if self._writer is not None:
            writer, self._writer = self._writer, None
            try:
                if not self._failed:
                    # what went wrong in the runs, where a reader finds it without
                    # reading the events of the whole log (they sit in most chunks)
                    writer.add_metadata(
                        "warnings",
                        {"count": str(self._warning_count), "events": json.dumps(self._warnings)},
                    )
                    writer.finish()
            except OSError:
                self._failed = True
            finally:
                assert self._file is not None
                try:
                    self._file.close()
                except OSError:
                    self._failed = True

    def _flush(self) -> None:
        assert self._writer is not None
        self._writer.flush()
        self._last_flush = self._now()

    # -- writing -------------------------------------------------------------------------
    def _write(self, topic: str, time_us: int, text: str) -> None:
        if "nan" in text or "inf" in text:
            text = _json_safe(text)
        self._add(topic, time_us, text.encode())

    def _add(self, topic: str, time_us: int, data: bytes) -> None:
        if self._writer is None:
            raise RecorderError(f"log {self.path} is not open for writing")
        t_ns = time_us * 1000
        try:
            self._writer.add_message(self._channels[topic], t_ns, data, t_ns)
            if self._now() - self._last_flush >= self.flush_interval_s:
                self._flush()
        except OSError as exc:
            self._failed = True
            raise RecorderError(
                f"cannot write log {self.path}: {exc.strerror or exc}; the log keeps what was "
                "written before (vsqp-link logs recover)"
            ) from None
        self.messages += 1

    def event(self, time_us: int, message: str, level: int = LogLevel.INFO) -> None:
        """A human-readable event on ``/vsqp/events`` (``foxglove.Log``)."""
        sec, usec = divmod(time_us, 1_000_000)
        body = {
            "timestamp": {"sec": sec, "nsec": usec * 1000},
            "level": level,
            "message": message,
            "name": "vsqp-link",
            "file": "",
            "line": 0,
        }
        self._write("/vsqp/events", time_us, json.dumps(body))
        warning = warning_event(time_us * 1000, body)
        if warning is not None:
            self._warning_count += 1
            if len(self._warnings) < _WARNINGS_KEPT:
                self._warnings.append(warning)

    def frames(self, time_us: int, direction: str, data: bytes, count: int) -> None:
        """Raw MAVLink frames on ``/vsqp/mavlink``: ``direction`` ``to_fc`` or ``from_fc``."""
        sec, usec = divmod(time_us, 1_000_000)
        b64 = base64.b64encode(data).decode("ascii")
        text = (
            f'{{"timestamp":{{"sec":{sec},"nsec":{usec * 1000}}},"direction":"{direction}",'
            f'"count":{count},"data":"{b64}"}}'
        )
        # base64 may spell "nan" or "inf": no JSON clean-up here
        self._add("/vsqp/mavlink", time_us, text.encode())

    def location(
        self,
        time_us: int,
        latitude_deg: float,
        longitude_deg: float,
        altitude_m: float,
        horizontal_std_m: float,
        vertical_std_m: float,
    ) -> None:
        """A GPS fix as sent to the flight controller, on ``/vsqp/gps``
        (``foxglove.LocationFix``, its covariance from the accuracy the fix claims)."""
        sec, usec = divmod(time_us, 1_000_000)
        h, v = horizontal_std_m**2, vertical_std_m**2
        body = {
            "timestamp": {"sec": sec, "nsec": usec * 1000},
            "frame_id": "gps",
            "latitude": latitude_deg,
            "longitude": longitude_deg,
            "altitude": altitude_m,
            "position_covariance": [h, 0.0, 0.0, 0.0, h, 0.0, 0.0, 0.0, v],
            "position_covariance_type": 1,  # APPROXIMATED: from the claimed accuracy
        }
        self._write("/vsqp/gps", time_us, json.dumps(body))

    def _reference(self, time_us: int, reference: Reference) -> None:
        sec, usec = divmod(time_us, 1_000_000)
        body = {
            "timestamp": {"sec": sec, "nsec": usec * 1000},
            "values": [float(v) for v in reference.values],
            "active": [bool(a) for a in reference.active],
        }
        self._write("/vsqp/reference", time_us, json.dumps(body))

    def marker(self, marker: Marker) -> None:
        sec, usec = divmod(marker.time_us, 1_000_000)
        body = {
            "timestamp": {"sec": sec, "nsec": usec * 1000},
            "kind": marker.kind,
            "controller": marker.controller,
            "sequence": marker.sequence,
            "run_index": marker.run_index,
            "axis": marker.axis,
            "amplitude": marker.amplitude,
            "step_index": marker.step_index,
            "note": marker.note,
        }
        if marker.ticks is not None:
            body["ticks"] = marker.ticks
            body["ticks_at_limit"] = marker.ticks_at_limit
        self._write("/vsqp/markers", marker.time_us, json.dumps(body))
        self._reference(marker.time_us, marker.reference)
        self._controller = marker.controller
        what = marker.kind.replace("_", " ")
        if marker.axis is not None:
            what += f" {marker.axis} {marker.amplitude:+g}"
        note = f" ({marker.note})" if marker.note else ""
        if marker.kind == "abort":
            level = LogLevel.ERROR
        elif marker.note in ("interrupted", "aborted"):
            level = LogLevel.WARNING
        else:
            level = LogLevel.INFO
        self.event(marker.time_us, f"{marker.controller} {marker.sequence}: {what}{note}", level)

    def record(
        self,
        time_us: int,
        state: PlantState,
        truth: Truth,
        packet: SensorPacket,
        command: ActuatorCommand,
    ) -> None:
        self.record_plant(time_us, state, truth, packet)
        self.record_command(time_us, state, packet, command)

    def record_plant(
        self, time_us: int, state: PlantState, truth: Truth, packet: SensorPacket
    ) -> None:
        """What is known before the flight controller answers: truth, IMU, pose.

        The bridge writes it while a flight controller on a link computes.
        """
        if state.motors_pprz.shape[0] != 1:
            raise ConfigError("the MCAP recorder logs one vehicle; run batches without it")
        sec, usec = divmod(time_us, 1_000_000)
        ts = (sec, usec * 1000)
        outputs = truth.outputs
        row = np.concatenate(
            [
                state.position_ned_m[0],
                state.velocity_ned_m_s[0],
                state.attitude[0],
                state.rates_rad_s[0],
                truth.specific_force_m_s2[0],
                truth.angular_accel_rad_s2[0],
                outputs[0],
                state.motors_pprz[0],
            ]
        )
        ground = bool(state.on_ground[0])
        self._add("/vsqp/truth", time_us, self._truth(*ts, row, ground))
        imu = np.concatenate([packet.accel[0], packet.gyro[0]])
        self._add("/vsqp/imu", time_us, self._imu(*ts, imu))
        nav = packet.navigation
        if nav is not None:
            row = np.concatenate(
                [
                    nav.mag_gauss[0],
                    nav.pressure_hpa[:1],
                    nav.pressure_altitude_m[:1],
                    nav.temperature_c[:1],
                    nav.latitude_deg[:1],
                    nav.longitude_deg[:1],
                    nav.gps_altitude_m[:1],
                    nav.gps_velocity_ned_m_s[0],
                ]
            )
            self._add("/vsqp/navigation", time_us, self._nav(*ts, row))
        if self._ticks % self.pose_every == 0:
            p = state.position_ned_m[0].tolist()
            w, x, y, z = state.attitude[0].tolist()
            self._write("/vsqp/pose", time_us, self._pose_fmt % (*ts, *p, x, y, z, w))
        self._ticks += 1

    def record_command(
        self, time_us: int, state: PlantState, packet: SensorPacket, command: ActuatorCommand
    ) -> None:
        """The flight controller's answer: actuator commands and, in-process, internals."""
        sec, usec = divmod(time_us, 1_000_000)
        ts = (sec, usec * 1000)
        measured = (state.motors_pprz if packet.motors_pprz is None else packet.motors_pprz)[0]
        row = np.concatenate([command.u_pprz[0], measured])
        self._add("/vsqp/actuators", time_us, self._act(*ts, row, bool(command.armed)))
        c = command.internals
        if c is not None:
            inner = c.packed[0]  # y_measured, y_used, y_desired, v, du, u_model
            self._add("/vsqp/controller", time_us, self._ctl(*ts, inner, self._controller))


_NON_FINITE = re.compile(r"(?<![\w\"])-?(?:nan|inf)(?![\w\"])")


def _json_safe(text: str) -> str:
    """Replace the ``nan`` and ``inf`` that ``repr`` writes by ``null`` (valid JSON)."""
    return _NON_FINITE.sub("null", text)
