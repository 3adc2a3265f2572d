"""A vehicle's MAVLink telemetry in MCAP: what ``vsqp-link watch`` records, and what
``vsqp-link logs import`` makes of a ground station's ``.tlog``.

Every frame goes to ``/mavlink/frames`` as it came (``vsqp_link.MavlinkFrame``: the
sender, the message id and the frame's bytes), and each message pymavlink decodes goes
to ``/mavlink/<NAME>`` as JSON (``mavlink.<NAME>``), one channel per message type. The
channel's JSON Schema is made from the message's MAVLink definition as pymavlink holds
it: each field's type, array length, units and enum. A value MAVLink cannot give
(a NaN float) is ``null``. The log time of each message is the wall-clock time it
was received (a ``.tlog``'s own time stamps, for an import).
"""

from __future__ import annotations

import base64
import json
import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from pymavlink.dialects.v20 import all as dialect

from vsqp_link import __version__
from vsqp_link.errors import ConfigError, RecorderError

__all__ = [
    "DIALECT",
    "FRAMES_TOPIC",
    "TelemetryRecorder",
    "channel_description",
    "import_tlog",
    "message_body",
    "message_schema",
    "read_tlog",
]

DIALECT: ModuleType = dialect
"""What ``watch`` and ``logs import`` decode with: pymavlink's ``all`` dialect (the
common set with every autopilot's own messages, PX4's development set and
ArduPilot's among them)."""

FRAMES_TOPIC = "/mavlink/frames"
FRAME_SCHEMA = "vsqp_link.MavlinkFrame"

_INTEGER = {"int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t"}
_INTEGER |= {"int64_t", "uint64_t", "uint8_t_mavlink_version"}
_NUMBER = {"float", "double"}

_FRAME_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": FRAME_SCHEMA,
    "description": "One MAVLink frame as it was received",
    "type": "object",
    "properties": {
        "system_id": {"type": "integer", "minimum": 0, "maximum": 255},
        "component_id": {"type": "integer", "minimum": 0, "maximum": 255},
        "sequence": {"type": "integer", "minimum": 0, "maximum": 255},
        "msgid": {"type": "integer", "minimum": 0},
        "name": {"type": "string", "description": "The message's name; '' if unknown"},
        "data": {
            "type": "string",
            "contentEncoding": "base64",
            "description": "The frame's bytes, signature included",
        },
    },
}


def _field_schema(cls: type, name: str, kind: str, length: int) -> dict[str, Any]:
    base = kind.split("[")[0]
    one: dict[str, Any]
    if base == "char":
        one = {"type": "string"}
        length = 0  # a char array is one string
    elif base in _INTEGER:
        one = {"type": "integer"}
    elif base in _NUMBER:
        one = {"type": ["number", "null"]}
    else:
        one = {}
    schema: dict[str, Any] = (
        {"type": "array", "items": one, "maxItems": length} if length else dict(one)
    )
    units = getattr(cls, "fieldunits_by_name", {}).get(name)
    enum = getattr(cls, "fieldenums_by_name", {}).get(name)
    notes = [f"[{units}]" if units else "", f"enum {enum}" if enum else ""]
    if any(notes):
        schema["description"] = " ".join(n for n in notes if n)
    return schema


def message_schema(cls: type) -> dict[str, Any]:
    """The JSON Schema of a pymavlink message class's ``/mavlink/<NAME>`` messages."""
    name = cls.msgname  # type: ignore[attr-defined]
    properties: dict[str, Any] = {
        "system_id": {"type": "integer"},
        "component_id": {"type": "integer"},
        "sequence": {"type": "integer"},
    }
    kinds = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))  # type: ignore[attr-defined]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))  # type: ignore[attr-defined]
    for field in cls.fieldnames:  # type: ignore[attr-defined]
        properties[field] = _field_schema(cls, field, kinds[field], lengths.get(field, 0))
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"mavlink.{name}",
        "description": f"MAVLink message {name} (id {cls.id}), decoded",  # type: ignore[attr-defined]
        "type": "object",
        "properties": properties,
    }


def channel_description(name: str) -> tuple[str, str, str, str, str]:
    """(topic, encoding, schema name, schema encoding, schema) of a message's channel
    (``FRAMES_TOPIC`` for the frames)."""
    if name == FRAMES_TOPIC:
        return (FRAMES_TOPIC, "json", FRAME_SCHEMA, "jsonschema", json.dumps(_FRAME_SCHEMA))
    cls = DIALECT.mavlink_map[DIALECT.__dict__[f"MAVLINK_MSG_ID_{name}"]]
    schema = json.dumps(message_schema(cls))
    return (f"/mavlink/{name}", "json", f"mavlink.{name}", "jsonschema", schema)


def all_channel_descriptions() -> list[tuple[str, str, str, str, str]]:
    """Every channel a watch can have: the frames, and each message of the dialect."""
    names = sorted(cls.msgname for cls in DIALECT.mavlink_map.values())
    return [channel_description(FRAMES_TOPIC), *(channel_description(n) for n in names)]


def _plain(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, bytes):
        return value.decode("ascii", errors="replace")
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def message_body(msg: Any) -> dict[str, Any]:
    """A decoded message as its ``/mavlink/<NAME>`` JSON body."""
    body: dict[str, Any] = {
        "system_id": msg.get_srcSystem(),
        "component_id": msg.get_srcComponent(),
        "sequence": msg.get_seq(),
    }
    for field in msg.get_fieldnames():
        body[field] = _plain(getattr(msg, field))
    return body


def frame_body(msg: Any) -> dict[str, Any]:
    decoded = not isinstance(msg, DIALECT.MAVLink_unknown)
    return {
        "system_id": msg.get_srcSystem(),
        "component_id": msg.get_srcComponent(),
        "sequence": msg.get_seq(),
        "msgid": msg.get_msgId(),
        "name": msg.get_type() if decoded else "",
        "data": base64.b64encode(bytes(msg.get_msgbuf())).decode(),
    }


_COMPRESSION = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, None: None}


class TelemetryRecorder:
    """Writes every frame of a MAVLink link to an MCAP file (:func:`record`).

    Channels are made as their messages first come; ``live``, when set, gets each
    message too (a :class:`~vsqp_link.logs.live.LiveServer` made with
    :func:`all_channel_descriptions`).
    """

    def __init__(
        self,
        path: str | Path,
        metadata: dict[str, dict[str, str]] | None = None,
        chunk_size: int = 256 * 1024,
        compression: str | None = "zstd",
        flush_interval_s: float = 1.0,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = Path(path)
        self.metadata = {"telemetry": {"vsqp_link": __version__}, **(metadata or {})}
        self.chunk_size = chunk_size
        self.compression = compression
        self.flush_interval_s = flush_interval_s
        self._now = now
        self._last_flush = now()
        self._context: foxglove.Context | None = None
        self._writer: Any = None
        self._logs: dict[str, Callable[[bytes, int], None]] = {}
        self._channels: list[Any] = []
        self.messages = 0
        self.live: Any = None

    def __enter__(self) -> TelemetryRecorder:
        if self.path.is_dir():
            raise RecorderError(f"cannot write log {self.path}: it is a folder")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RecorderError(f"cannot write log {self.path}: {exc.strerror or exc}") from None
        options = MCAPWriteOptions(
            compression=_COMPRESSION[self.compression],
            chunk_size=self.chunk_size,
            compression_threads=0,
            compression_level=1 if self.compression == "zstd" else 0,
        )
        self._context = foxglove.Context()
        try:
            self._writer = foxglove.open_mcap(
                self.path, allow_overwrite=True, context=self._context, writer_options=options
            )
            for name, data in self.metadata.items():
                self._writer.write_metadata(name, data)
        except (OSError, RuntimeError) as exc:
            self._context = None
            raise RecorderError(f"cannot write log {self.path}: {exc}") from None
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Finish the file (summary, index, footer); safe to call twice."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        try:
            writer.close()
        except (OSError, RuntimeError) as exc:
            raise RecorderError(
                f"cannot finish log {self.path}: {exc}; the log keeps what was written "
                "before (vsqp-link logs recover)"
            ) from None
        finally:
            self._logs.clear()
            for channel in self._channels:
                channel.close()
            self._channels.clear()
            self._context = None

    def _channel(self, topic: str, name: str) -> Callable[[bytes, int], None]:
        log = self._logs.get(topic)
        if log is None:
            topic, encoding, schema, schema_encoding, text = channel_description(name)
            channel = foxglove.Channel(
                topic,
                schema=foxglove.Schema(name=schema, encoding=schema_encoding, data=text.encode()),
                message_encoding=encoding,
                context=self._context,
            )
            self._channels.append(channel)
            log = self._logs[topic] = channel.base.log
        return log

    def _add(self, topic: str, name: str, log_time_ns: int, body: dict[str, Any]) -> None:
        data = json.dumps(body, separators=(",", ":")).encode()
        try:
            self._channel(topic, name)(data, log_time_ns)
        except (OSError, RuntimeError) as exc:
            raise RecorderError(f"cannot write log {self.path}: {exc}") from None
        self.messages += 1
        if self.live is not None:
            self.live.publish(topic, log_time_ns, data)

    def record(self, log_time_ns: int, msg: Any) -> None:
        """One received frame: raw on ``/mavlink/frames``, decoded on its own channel
        (a message the dialect lacks: raw only)."""
        if self._writer is None:
            raise RecorderError(f"log {self.path} is not open")
        self._add(FRAMES_TOPIC, FRAMES_TOPIC, log_time_ns, frame_body(msg))
        if not isinstance(msg, DIALECT.MAVLink_unknown):
            name = msg.get_type()
            self._add(f"/mavlink/{name}", name, log_time_ns, message_body(msg))
        if self._now() - self._last_flush >= self.flush_interval_s:
            self._last_flush = self._now()
            try:
                self._writer.flush()
            except (OSError, RuntimeError) as exc:
                raise RecorderError(
                    f"cannot write log {self.path}: {exc}; the log keeps what was written "
                    "before (vsqp-link logs recover)"
                ) from None


# -- .tlog ------------------------------------------------------------------------------
_V1, _V2 = 0xFE, 0xFD


def read_tlog(path: str | Path) -> Iterator[tuple[int, Any]]:
    """The frames of a ``.tlog`` (MAVProxy's and QGroundControl's telemetry log: each
    frame after its receive time, 8 bytes big-endian, microseconds since 1970) as
    (time [ns], message), decoded with :data:`DIALECT`.

    Raises :class:`~vsqp_link.errors.ConfigError` in one line when the file is not a
    tlog; a last frame cut short ends the reading (as a ground station that was
    killed leaves its log).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    parser = DIALECT.MAVLink(None, 0, 0)
    parser.robust_parsing = True
    offset, n = 0, len(data)
    frames = 0
    while offset + 9 <= n:
        stamp = int.from_bytes(data[offset : offset + 8], "big")
        magic = data[offset + 8]
        if magic not in (_V1, _V2) or offset + 10 > n:
            if frames == 0:
                raise ConfigError(
                    f"{path}: not a MAVLink telemetry log (.tlog): no frame at byte {offset}"
                )
            raise ConfigError(
                f"{path}: byte {offset + 8} is no MAVLink frame (after {frames} frames): "
                "the file is damaged"
            )
        length = data[offset + 9]
        if magic == _V2:
            signed = offset + 10 < n and data[offset + 10] & 0x01
            size = 12 + length + (13 if signed else 0)
        else:
            size = 8 + length
        end = offset + 8 + size
        if end > n:
            return  # the last frame, cut short
        msgs = parser.parse_buffer(data[offset + 8 : end]) or []
        parser.buf, parser.buf_index = bytearray(), 0
        for m in msgs:
            if not isinstance(m, DIALECT.MAVLink_bad_data):
                frames += 1
                yield stamp * 1000, m
        offset = end


def import_tlog(
    path: str | Path,
    output: str | Path,
    progress: Callable[[int], None] | None = None,
) -> int:
    """Write the frames of a ``.tlog`` to ``output`` as ``watch`` records them; return
    how many. ``progress`` is told the frames done as it goes."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    with TelemetryRecorder(
        output, {"import": {"source": path.name, "format": "tlog"}}, now=lambda: 0.0
    ) as rec:
        count = 0
        for count, (stamp, msg) in enumerate(read_tlog(path), 1):
            rec.record(stamp, msg)
            if progress is not None and count % 1000 == 0:
                progress(count)
    return count
