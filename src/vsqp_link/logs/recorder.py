"""The MCAP recorder: every signal of a run, in encodings Foxglove reads.

Channels: ``/vsqp/tick`` at every control tick, one message with the truth, the IMU
sample, the actuators and the in-process law's internals (and ``/vsqp/navigation`` in
HIL runs), ROS 2 messages in CDR (:mod:`vsqp_link.logs.cdr`, float32); the
low-rate ones JSON with JSON Schemas (:mod:`vsqp_link.logs.schemas`): ``/vsqp/pose``
(``foxglove.PoseInFrame``) at 50 Hz for the 3D panel; ``/vsqp/reference`` when the
reference changes; ``/vsqp/markers`` at run and step boundaries; ``/vsqp/events``
(``foxglove.Log``) for what a person should read; ``/vsqp/mavlink``, in HIL runs, the
raw MAVLink frames of each tick in each direction. Log and publish times are
nanoseconds of simulation time. Metadata records: ``airframe`` (the TOML text),
``controllers`` (settings per law), ``run`` (software version, sequence, seed, ...),
in HIL runs ``link`` (port, rates, clock mode, signing, link budget), and, as the file
is finished, ``warnings`` (the events of level warning and above: their count and the
first 100) and ``markers`` (every marker, the index ``logs analyze`` reads).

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
import logging
import re
import sys
import time
import weakref
from collections.abc import Callable, Sequence
from operator import attrgetter
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np

from vsqp_link.errors import ConfigError, RecorderError
from vsqp_link.kernels import compiled
from vsqp_link.logs.cdr import (
    ENCAPSULATION,
    TICK_ARRAYS,
    CdrLayout,
    TickParts,
    definition,
    tick_array,
)
from vsqp_link.logs.events import LogLevel, warning_event
from vsqp_link.logs.schemas import (
    CDR_TOPICS,
    EVENTS,
    GPS,
    LOG_FORMAT,
    MARKERS,
    MAVLINK,
    NAVIGATION,
    POSE,
    REFERENCE,
    SCHEMAS,
    TICK,
    TOPICS,
)
from vsqp_link.plant import PlantState, Truth
from vsqp_link.signals import ActuatorCommand, Marker, MarkerKind, Reference, SensorPacket

if TYPE_CHECKING:
    import foxglove
    import foxglove.mcap

    from vsqp_link import _wire
    from vsqp_link.logs.live import LiveServer
else:
    _wire = compiled("vsqp_link._wire")

__all__ = ["LogLevel", "McapRecorder", "warning_event"]


_WARNINGS_KEPT = 100
_MARKERS_INDEXED = 100_000
"""Markers kept for the ``markers`` metadata record; a log with more has none."""


class _WriteFailures(logging.Filter):
    """Foxglove's writer reports a failed write (a full disk) through Python's logging,
    once per message, and carries on: the first marks the open recorders failed (they
    raise at their next write), and none reaches the user's terminal."""

    recorders: weakref.WeakSet[McapRecorder] = weakref.WeakSet()

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        if not text.startswith("error logging message"):
            return True
        for recorder in self.recorders:
            if recorder._write_error is None:
                recorder._write_error = text
        return False


logging.getLogger("foxglove.log_sink_set").addFilter(_WriteFailures())


_TS = '{"timestamp":{"sec":%d,"nsec":%d},'


# the pose for the 3D panel: seven significant digits, a float32's (as the tick's)
_F = "%.7g"
_POSE = (
    f'{_TS}"frame_id":"ned","pose":{{"position":{{"x":{_F},"y":{_F},"z":{_F}}},'
    f'"orientation":{{"x":{_F},"y":{_F},"z":{_F},"w":{_F}}}}}}}'
)


_POSE_C = _POSE.replace("%d", "%lld").encode()
"""The same template for C's ``snprintf`` (``hil/_wire.pyx``, ``pose_json``)."""


def pose_text(time_us: int, position_ned_m: Sequence[float], attitude: Sequence[float]) -> str:
    """The ``/vsqp/pose`` message (``foxglove.PoseInFrame``, frame ``ned``) of a vehicle
    at ``position_ned_m`` [m] with the attitude quaternion ``[w, x, y, z]``; a non-finite
    value is ``null``."""
    sec, usec = divmod(time_us, 1_000_000)
    w, x, y, z = attitude
    text = _POSE % (sec, usec * 1000, *position_ned_m, x, y, z, w)
    return _json_safe(text) if "nan" in text or "inf" in text else text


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
    compression : str or None
        How chunks are compressed: ``"zstd"`` (smaller), ``"lz4"`` (faster), or ``None``.
    pose_every : int
        Write ``/vsqp/pose`` every this many ticks (10: 50 Hz at 500 Hz).
    flush_interval_s : float
        Close and write the chunk in progress at least this often (wall time) [s].
    now : callable
        How wall time is read (``time.monotonic``).
    rounded : bool
        Round each value of ``/vsqp/tick`` to the resolution its schema gives (the
        default: a log a third smaller, every value kept far finer than the noisy
        sensors' noise, docs/logs.md); False keeps every value as float32 holds it.

    The writer is Foxglove's own (``foxglove-sdk``, written in Rust): a message costs
    it about a microsecond, the ``mcap`` package's Python writer four. It keeps no
    Python file: a write that fails shows when the chunk is flushed (at least once a
    second), and raises :class:`~vsqp_link.errors.RecorderError` then.
    """

    def __init__(
        self,
        path: str | Path,
        n_actuators: int,
        metadata: dict[str, dict[str, str]] | None = None,
        chunk_size: int = 512 * 1024,
        compression: str | None = "zstd",
        pose_every: int = 10,
        flush_interval_s: float = 1.0,
        now: Callable[[], float] = time.monotonic,
        rounded: bool = True,
    ) -> None:
        self.path = Path(path)
        self.n = n_actuators
        self.rounded = rounded
        self.metadata = dict(metadata or {})
        self.metadata["run"] = {**self.metadata.get("run", {}), "log_format": str(LOG_FORMAT)}
        self.chunk_size = chunk_size
        self.compression = compression
        self.pose_every = pose_every
        self.flush_interval_s = flush_interval_s
        self._now = now
        self._last_flush = 0.0
        self._failed = False
        self._write_error: str | None = None
        self.messages = 0
        self._context: foxglove.Context | None = None
        self._writer: foxglove.mcap.MCAPWriter | None = None
        self._channels: dict[str, foxglove.Channel] = {}
        # each channel's own log (Channel.log only checks the type of what it is given),
        # while the file is open
        self._logs: dict[str, Callable[[bytes, int], None]] = {}
        # the ticks recorded (an array: the compiled tick's writer counts in it too, so
        # that the poses keep one cadence)
        self._tick_count = np.zeros(1, dtype=np.int64)
        self._markers: list[str] = []  # [log_time_ns, body] as JSON, for the index
        self._markers_complete = True
        self._warnings: list[dict[str, Any]] = []  # level warning and above: the first 100
        self._warning_count = 0
        # the high-rate channels: ros2msg schemas, CDR messages (vsqp_link.logs.cdr)
        self._schema_text = {
            name: definition(name, n_actuators, rounded) for name in set(CDR_TOPICS.values())
        }
        layout = {name: CdrLayout(text) for name, text in self._schema_text.items()}
        tick = layout[CDR_TOPICS[TICK]]
        self._tick = tick.pack_floats
        self._ticks_packer = TickPacker(tick)
        # the tick's arrays, as logs/cdr.py's TICK_ARRAYS describes them, in the schema's
        # order (CdrLayout.row_order checks that they hold each float of it once)
        logged = {a.path: attrgetter(a.logged) for a in TICK_ARRAYS}
        self._row_getters = tuple(logged[p] for p in tick.row_order(logged))
        self._nav = layout[CDR_TOPICS[NAVIGATION]].pack
        self._pose_json = _wire.pose_json
        # (time_us, state, truth, packet) of the tick whose answer is awaited
        self._plant_part: tuple[int, PlantState, Truth, SensorPacket] | None = None
        self._controller = ""
        self.live: LiveServer | None = None
        """Where the messages also stream as they are written (``vsqp-link hil --live``)."""

    def channel_descriptions(self) -> list[tuple[str, str, str, str, str]]:
        """The log's channels (:func:`channel_descriptions`)."""
        return channel_descriptions(self.n, self.rounded)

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
        if self.path.is_dir():
            raise RecorderError(f"cannot write log {self.path}: it is a folder")
        # Foxglove's SDK, imported where a log is written (a reader needs none of it)
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        compressions = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, None: None}
        options = MCAPWriteOptions(
            compression=compressions[self.compression],
            chunk_size=self.chunk_size,
            # compress on the writing thread: zstd's own threads would take the second
            # core from the loop and from a flight controller running beside it
            compression_threads=0,
            # zstd's level 1, not its default 3: a tick's message costs the loop 1.3 us
            # instead of 2.0 us, for a log 1 % larger (noisy floats barely compress
            # at any level; docs/performance.md)
            compression_level=1 if self.compression == "zstd" else 0,
        )
        context = foxglove.Context()
        try:
            writer = foxglove.open_mcap(
                self.path, allow_overwrite=True, context=context, writer_options=options
            )
        except (OSError, RuntimeError) as exc:
            raise RecorderError(f"cannot write log {self.path}: {_reason(exc)}") from None
        self._context, self._writer = context, writer
        _WriteFailures.recorders.add(self)
        try:
            for topic, encoding, schema, schema_encoding, text in self.channel_descriptions():
                self._channels[topic] = foxglove.Channel(
                    topic,
                    schema=foxglove.Schema(
                        name=schema, encoding=schema_encoding, data=text.encode()
                    ),
                    message_encoding=encoding,
                    context=context,
                )
                self._logs[topic] = self._channels[topic].base.log
            for name, data in self.metadata.items():
                writer.write_metadata(name, data)
            self._flush()
        except (OSError, RuntimeError) as exc:  # the writer's own error: as _flush says it
            self._failed = True
            self.close()
            raise RecorderError(f"cannot write log {self.path}: {_reason(exc)}") from None
        except RecorderError:
            self.close()
            raise
        finally:
            del writer  # the writer is the recorder's (or gone): no frame keeps it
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
        writer, self._writer = self._writer, None
        if writer is None:
            return
        failed_before = self._failed or self._write_error is not None
        error: BaseException | None = None
        try:
            if not failed_before:
                # what went wrong in the runs, where a reader finds it without reading
                # the events of the whole log (they sit in most chunks)
                writer.write_metadata(
                    "warnings",
                    {"count": str(self._warning_count), "events": json.dumps(self._warnings)},
                )
                if self._markers_complete:
                    # every marker, so that `logs analyze` finds the steps without
                    # reading the chunks that hold them
                    writer.write_metadata(
                        "markers",
                        {
                            "count": str(len(self._markers)),
                            "markers": "[" + ",".join(self._markers) + "]",
                        },
                    )
            writer.close()
        except (OSError, RuntimeError) as exc:
            error = exc
        finally:
            self._logs.clear()
            for channel in self._channels.values():
                channel.close()
            self._channels.clear()
            self._context = None
            _WriteFailures.recorders.discard(self)
        if error is not None or self._write_error is not None:
            self._failed = True
            if not failed_before:  # not said yet: the last chunk could not be written
                raise RecorderError(
                    f"cannot write log {self.path}: {_reason(error or self._write_error)}; "
                    "the log keeps what was written before (vsqp-link logs recover)"
                )

    def _flush(self) -> None:
        assert self._writer is not None
        try:
            self._writer.flush()
        except (OSError, RuntimeError) as exc:
            self._failed = True
            raise RecorderError(
                f"cannot write log {self.path}: {_reason(exc)}; the log keeps what was "
                "written before (vsqp-link logs recover)"
            ) from None
        self._last_flush = self._now()

    # -- writing -------------------------------------------------------------------------
    def _write(self, topic: str, time_us: int, text: str) -> None:
        if "nan" in text or "inf" in text:
            text = _json_safe(text)
        self._add(topic, time_us, text.encode())

    def _add(self, topic: str, time_us: int, data: bytes) -> None:
        log = self._logs.get(topic)
        if log is None:
            raise RecorderError(f"log {self.path} is not open for writing")
        log(data, time_us * 1000)
        if self.live is not None:
            self.live.publish(topic, time_us * 1000, data)
        self._written()

    def _written(self) -> None:
        """After a message is handed to the writer: a failed write raised, the count,
        the flush once a ``flush_interval_s``."""
        if self._write_error is not None:
            self._failed = True
            raise RecorderError(
                f"cannot write log {self.path}: {_reason(self._write_error)}; the log keeps "
                "what was written before (vsqp-link logs recover)"
            )
        self.messages += 1
        if self._now() - self._last_flush >= self.flush_interval_s:
            self._flush()

    def event(self, time_us: int, message: str, level: int = LogLevel.INFO) -> None:
        """A human-readable event on ``/vsqp/events`` (``foxglove.Log``)."""
        body = event_body(time_us, message, level)
        self._write(EVENTS, time_us, json.dumps(body))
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
        self._add(MAVLINK, time_us, text.encode())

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
        self._write(GPS, time_us, json.dumps(body))

    def _reference(self, time_us: int, reference: Reference) -> None:
        sec, usec = divmod(time_us, 1_000_000)
        body = {
            "timestamp": {"sec": sec, "nsec": usec * 1000},
            "values": [float(v) for v in reference.values],
            "active": [bool(a) for a in reference.active],
        }
        self._write(REFERENCE, time_us, json.dumps(body))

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
        text = json.dumps(body)
        self._write(MARKERS, marker.time_us, text)
        if len(self._markers) < _MARKERS_INDEXED:
            self._markers.append(f"[{marker.time_us * 1000},{text}]")
        else:
            self._markers_complete = False
        self._reference(marker.time_us, marker.reference)
        self._controller = marker.controller
        what = marker.kind.replace("_", " ")
        if marker.axis is not None:
            what += f" {marker.axis} {marker.amplitude:+g}"
        note = f" ({marker.note})" if marker.note else ""
        if marker.kind is MarkerKind.ABORT:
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
        """What is known before the flight controller answers: the truth and the IMU
        sample, kept for the tick message (written with the answer), and the navigation
        and the pose, written now.

        The bridge calls it while a flight controller on a link computes.
        """
        if len(state.on_ground) != 1:
            raise ConfigError("the MCAP recorder logs one vehicle; run batches without it")
        # the tick message is written with the answer, from the same arrays: the loop
        # writes them again in the next tick, not before
        self._plant_part = (time_us, state, truth, packet)
        nav = packet.navigation
        if nav is not None:
            sec, usec = divmod(time_us, 1_000_000)
            fix = (
                nav.mag_gauss,
                nav.pressure_hpa[:1],
                nav.pressure_altitude_m[:1],
                nav.temperature_c[:1],
                nav.latitude_deg[:1],
                nav.longitude_deg[:1],
                nav.gps_altitude_m[:1],
                nav.gps_velocity_ned_m_s,
            )
            self._add(NAVIGATION, time_us, self._nav(sec, usec * 1000, fix))
        count = self._tick_count
        if count[0] % self.pose_every == 0:
            self._add(POSE, time_us, self._pose(time_us, state))
        count[0] += 1

    def _pose(self, time_us: int, state: PlantState) -> bytes:
        """The pose message of :func:`pose_text`, formatted by the compiled ``pose_json``
        (the same text)."""
        sec, usec = divmod(time_us, 1_000_000)
        try:
            data: bytes | None = self._pose_json(
                _POSE_C, sec, usec * 1000, state.position_ned_m, state.attitude
            )
        except ValueError:  # arrays of other layouts
            data = None
        if data is None:  # (or a value not finite: Python's text, its null)
            p, q = state.position_ned_m.tolist()[0], state.attitude.tolist()[0]
            return pose_text(time_us, p, q).encode()
        return data

    def record_command(
        self, time_us: int, state: PlantState, packet: SensorPacket, command: ActuatorCommand
    ) -> None:
        """The flight controller's answer (actuator commands and, in-process, the law's
        internals): with the plant's side of :meth:`record_plant`, the tick's message."""
        part = self._plant_part
        if part is None or part[0] != time_us:
            raise RecorderError(f"log {self.path}: a tick's answer without its plant record")
        self._plant_part = None
        _, state, truth, sent = part
        row, law = self._row(state, truth, sent, command)
        data = self._ticks_packer.pack(time_us, row, state.on_ground.item(), command.armed, law)
        self._add(TICK, time_us, data)

    def _row(
        self, state: PlantState, truth: Truth, sent: SensorPacket, command: ActuatorCommand
    ) -> tuple[tuple[np.ndarray, ...], str]:
        """The tick's arrays in the schema's order, and the law's name."""
        measured = state.motors_pprz if sent.motors_pprz is None else sent.motors_pprz
        c = command.internals
        if c is None:
            internals, law = self._ticks_packer.no_internals, ""
        else:  # y_measured, y_used, y_desired, v, du, u_model
            internals, law = c.packed, self._controller
        parts = TickParts(state, truth, sent, command, measured, internals)
        return tuple(get(parts) for get in self._row_getters), law  # (one vehicle: rows)

    @property
    def writes_compiled(self) -> bool:
        """Whether :meth:`tick_writer` serves on this host: its packer writes the
        little-endian CDR the log holds in the machine's own byte order."""
        return _LITTLE

    def tick_writer(
        self, frames: Sequence[tuple[PlantState, Truth, SensorPacket]], command: ActuatorCommand
    ) -> _wire.TickWriter:
        """The compiled writer of the ticks a caller in C runs (the bridge's compiled
        tick, ``hil/_crossing.pyx``): for the loop's two ``frames`` (state, truth, the
        packet as sent) and the ``command`` each tick writes again, the same messages
        as :meth:`record_plant` and :meth:`record_command` (loopback: no navigation)."""
        if len(frames) != 2 or not self.writes_compiled:
            raise ValueError("the compiled writer takes the loop's two frames, little-endian")
        if any(len(state.on_ground) != 1 for state, _, _ in frames):
            raise ConfigError("the MCAP recorder logs one vehicle; run batches without it")
        pose_log, tick_log = self._logs.get(POSE), self._logs.get(TICK)
        if pose_log is None or tick_log is None:
            raise RecorderError(f"log {self.path} is not open for writing")
        logs = (pose_log, tick_log)
        rows = [self._row(state, truth, sent, command) for state, truth, sent in frames]
        packer = self._ticks_packer
        return _wire.TickWriter(
            tuple(row for row, _ in rows),
            tuple(state.on_ground for state, _, _ in frames),
            tuple(state.position_ned_m for state, _, _ in frames),
            tuple(state.attitude for state, _, _ in frames),
            ENCAPSULATION,
            packer.n_floats,
            packer.tails(command.armed, rows[0][1]),
            packer.scales,
            _POSE_C,
            self.pose_every,
            self._tick_count,
            (POSE, TICK),
            logs,
            self._written,
            self.live,
            self._pose,
            tuple(state for state, _, _ in frames),
        )


def event_body(time_us: int, message: str, level: int = LogLevel.INFO) -> dict[str, Any]:
    """An event of ``/vsqp/events`` (``foxglove.Log``; ``level`` 2 is info)."""
    sec, usec = divmod(time_us, 1_000_000)
    return {
        "timestamp": {"sec": sec, "nsec": usec * 1000},
        "level": level,
        "message": message,
        "name": "vsqp-link",
        "file": "",
        "line": 0,
    }


class TickPacker:
    """Packs ``/vsqp/tick`` messages from float64 arrays (the recorder's, and the live
    view of ``vsqp-link fc``): one compiled pass for the stamp, the floats as float32,
    and the cached bools and law; numpy for arrays it does not take."""

    def __init__(self, tick: CdrLayout) -> None:
        self._layout = self.layout = tick
        self.n_floats = tick.n_floats
        # the compiled packer of a whole message (the floats as float32 in one pass)
        self._message32 = _wire.float32_message if _LITTLE else None
        # each float's resolution, as the schema gives it (None: none has one)
        self._scales = tick.scales if tick.scales.any() else None
        self.no_internals = np.full((1, tick.slices[tick_array("internals").path][1]), np.nan)
        """The controller's floats of a tick whose law ran elsewhere (NaN), as an array
        :meth:`pack` takes."""

    @property
    def scales(self) -> np.ndarray | None:
        """Each float's scale and its inverse (2, :attr:`n_floats`), as the schema's
        resolutions give them; None where no value has one (an exact log)."""
        return self._scales

    def tails(self, armed: bool, law: str) -> tuple[bytes, bytes]:
        """The message's tail in the air and on the ground, for ``armed`` and ``law``."""
        return (
            self._layout.tail(False, bool(armed), law),
            self._layout.tail(True, bool(armed), law),
        )

    @classmethod
    def for_airframe(cls, n_actuators: int) -> TickPacker:
        return cls(CdrLayout(definition(CDR_TOPICS[TICK], n_actuators)))

    def pack(
        self,
        time_us: int,
        arrays: tuple[np.ndarray, ...],
        on_ground: bool,
        armed: bool,
        law: str,
    ) -> bytes:
        """The message at ``time_us`` of the floats of ``arrays`` (truth, IMU, actuators,
        controller internals, in the schema's order), each rounded to the resolution the
        schema gives it, then the tail."""
        tail = self._layout.tail(bool(on_ground), bool(armed), law)  # (cached there)
        scales = self._scales
        if self._message32 is not None:
            try:
                return self._message32(ENCAPSULATION, time_us, arrays, self.n_floats, tail, scales)
            except ValueError:  # not C-contiguous float64: packed by numpy
                pass
        # numpy (or a big-endian host): the compiled packer's arithmetic
        x = np.concatenate([np.asarray(a, float).reshape(-1) for a in arrays])
        if x.size != self.n_floats:
            raise ValueError(f"expected {self.n_floats} float32 values, got {x.size}")
        if scales is not None:  # rint(x * scale) * inverse, where a scale is given
            scale, inverse = scales
            with np.errstate(invalid="ignore"):
                x = np.where(scale != 0.0, np.rint(x * scale) * inverse, x)
        body = x.astype(_F32).tobytes()
        sec, usec = divmod(time_us, 1_000_000)
        return self._layout.pack_floats(sec, usec * 1000, body, bool(on_ground), bool(armed), law)


def channel_descriptions(
    n_actuators: int, rounded: bool = True
) -> list[tuple[str, str, str, str, str]]:
    """The channels of a log of a vehicle of ``n_actuators`` motors: topic, message
    encoding, schema name, schema encoding and schema text each (what the file declares,
    and what the live view advertises). ``rounded``: the tick's values are rounded to
    the resolutions its schema gives (:func:`~vsqp_link.logs.cdr.definition`)."""
    json_channels = [
        (topic, "json", schema, "jsonschema", json.dumps(SCHEMAS[schema]))
        for topic, schema in TOPICS.items()
    ]
    cdr_channels = [
        (topic, "cdr", schema, "ros2msg", definition(schema, n_actuators, rounded))
        for topic, schema in CDR_TOPICS.items()
    ]
    return json_channels + cdr_channels


_F32 = np.dtype("<f4")
_LITTLE = sys.byteorder == "little"


def _reason(exc: BaseException | str | None) -> str:
    """What the writer said, without its wrapping (``FoxgloveError: MCAP error: ...``)."""
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    text = str(exc)
    for cause in ("No space left on device", "File too large", "Permission denied"):
        if cause in text:
            return cause
    return re.sub(r" \(os error \d+\)$", "", text.removeprefix("FoxgloveError: "))


_NON_FINITE = re.compile(r"(?<![\w\"])-?(?:nan|inf)(?![\w\"])")


def _json_safe(text: str) -> str:
    """Replace the ``nan`` and ``inf`` that ``repr`` writes by ``null`` (valid JSON)."""
    return _NON_FINITE.sub("null", text)
