"""MAVLink 2 frames of the messages every lockstep tick carries, packed and split
without pymavlink's per-message machinery, into the same bytes and the same message
objects.

A lockstep tick sends ``ATTITUDE_QUATERNION``, ``LOCAL_POSITION_NED`` and
``HIL_SENSOR`` and gets ``HIL_ACTUATOR_CONTROLS`` back: pymavlink packs a frame in
about 3.3 us (a Python loop strips the payload's trailing zeros, a header object is
made) and parses one in about 4.7 us (its parser goes a frame at a time through a
general state machine). Both ends do this on the tick's critical path, eight times a
tick. :class:`Frames` does it for those messages only, unsigned: the layouts (field
order, array lengths, ``crc_extra``), the message classes and the CRC are pymavlink's
own (the dialect's), so a new dialect brings its own tables; what it cannot do alike
(a signed link, another message, a frame that is not whole) it leaves to pymavlink.
The tests hold both ways to pymavlink's, byte for byte and field for field.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

__all__ = ["HOT_MESSAGES", "Frames"]

HOT_MESSAGES = ("HIL_SENSOR", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIL_ACTUATOR_CONTROLS")
"""The messages of a lockstep tick, both ways (docs/protocol.md)."""

_HEADER = struct.Struct("<BBBBBBBHB")  # MAVLink 2: magic, len, flags, seq, ids, msgid
_CRC = struct.Struct("<H")
_MAGIC = 0xFD


class _Layout:
    """One message class's wire layout, from pymavlink's generated class."""

    __slots__ = ("cls", "msg_id", "crc_extra", "unpacker", "size", "values", "arguments")

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.msg_id = int(cls.id)
        self.crc_extra = bytes([cls.crc_extra])
        self.unpacker: struct.Struct = cls.unpacker
        self.size = cls.unpacker.size
        # the wire order (ordered_fieldnames), arrays spread: what pack() gives unpacker
        ordered = list(cls.ordered_fieldnames)
        arrays = dict(zip(ordered, cls.array_lengths, strict=True))  # (in wire order)
        if any(code in cls.unpacker.format for code in "sc"):
            raise ValueError(f"{cls.msgname}: a text field, which pymavlink trims")
        self.values = _wire_values(ordered, arrays)
        # the constructor's order (fieldnames) from the unpacked tuple, as decode() does
        starts, at = {}, 0
        for name in ordered:
            starts[name] = at
            at += max(1, arrays[name])
        self.arguments = _arguments([(starts[n], arrays[n]) for n in cls.fieldnames])


def _wire_values(ordered: list[str], arrays: dict[str, int]) -> Callable[[Any], tuple[Any, ...]]:
    def values(msg: Any) -> tuple[Any, ...]:
        out: list[Any] = []
        for name in ordered:
            if arrays[name]:
                out.extend(getattr(msg, name)[: arrays[name]])
            else:
                out.append(getattr(msg, name))
        return tuple(out)

    return values


def _arguments(spans: list[tuple[int, int]]) -> Callable[[tuple[Any, ...]], list[Any]]:
    if all(length == 0 for _, length in spans):
        order = [start for start, _ in spans]
        return lambda t: [t[i] for i in order]

    def arguments(t: tuple[Any, ...]) -> list[Any]:
        return [t[s] if n == 0 else list(t[s : s + n]) for s, n in spans]

    return arguments


class Frames:
    """Pack and split the hot messages of one pymavlink ``dialect`` module."""

    def __init__(self, dialect: Any) -> None:
        self._dialect = dialect
        self._mcrf4xx = getattr(dialect, "mcrf4xx", None)
        self._header_cls = dialect.MAVLink_header
        by_name = {cls.msgname: cls for cls in dialect.mavlink_map.values()}
        self._by_class = {}
        self._by_id = {}
        for name in HOT_MESSAGES:
            try:
                layout = _Layout(by_name[name])
            except (KeyError, ValueError):  # a dialect without it, or of another layout
                continue  # (pymavlink packs and parses it)
            self._by_class[layout.cls] = layout
            self._by_id[layout.msg_id] = layout

    def _crc(self, data: bytes) -> int:
        if self._mcrf4xx is not None:
            return int(self._mcrf4xx(data, 0xFFFF))
        return int(self._dialect.x25crc(data).crc)

    def pack(self, msg: Any, mav: Any) -> bytes | None:
        """The frame ``msg.pack(mav)`` makes, with ``mav``'s sequence number and ids;
        None for a message this does not pack (pymavlink does) or a signing ``mav``."""
        layout = self._by_class.get(type(msg))
        if layout is None or mav.signing.sign_outgoing:
            return None
        payload = layout.unpacker.pack(*layout.values(msg))
        # MAVLink 2 drops the payload's trailing zeros, keeping its first byte
        payload = payload.rstrip(b"\0") or payload[:1]
        msg_id = layout.msg_id
        head = _HEADER.pack(
            _MAGIC,
            len(payload),
            0,
            0,
            mav.seq,
            mav.srcSystem,
            mav.srcComponent,
            msg_id & 0xFFFF,
            msg_id >> 16,
        )
        body = head + payload
        return body + _CRC.pack(self._crc(body[1:] + layout.crc_extra))

    def split(self, data: bytes, mav: Any) -> list[Any] | None:
        """The messages of a datagram of whole, unsigned frames of the hot messages, as
        ``mav.parse_buffer`` decodes them; None if any frame is not such (or its CRC
        fails): pymavlink then parses the datagram."""
        out = []
        at, end = 0, len(data)
        header_cls = self._header_cls
        while at < end:
            if end - at < 12 or data[at] != _MAGIC or data[at + 2] != 0:
                return None  # not MAVLink 2, cut short, or signed (or unknown flags)
            mlen = data[at + 1]
            stop = at + 12 + mlen
            if stop > end:
                return None
            _, _, _, compat, seq, system, component, low, high = _HEADER.unpack_from(data, at)
            layout = self._by_id.get(low | (high << 16))
            if layout is None:
                return None
            crc = _CRC.unpack_from(data, stop - 2)[0]
            if crc != self._crc(data[at + 1 : stop - 2] + layout.crc_extra):
                return None
            payload = data[at + 10 : stop - 2]
            if len(payload) < layout.size:
                payload += bytes(layout.size - len(payload))
            m = layout.cls(*layout.arguments(layout.unpacker.unpack(payload[: layout.size])))
            msgbuf = bytearray(data[at:stop])
            m._signed = False
            m._msgbuf = msgbuf
            m._payload = msgbuf[6:-2]  # (pymavlink's own slice, for MAVLink 2 too)
            m._crc = crc
            m._header = header_cls(layout.msg_id, 0, compat, mlen, seq, system, component)
            out.append(m)
            at = stop
        mav.total_bytes_received += end
        mav.total_packets_received += len(out)
        return out
