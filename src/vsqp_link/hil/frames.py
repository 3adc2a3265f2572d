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

:meth:`Frames.encoder` makes a hot message as pymavlink's ``*_encode`` does, but as a
:class:`Packed`: its values in wire order and no message object (building one is about
half of what a frame costs a tick). :meth:`Frames.pack` packs it; a signed link, or a
reader of its fields, gets the pymavlink message from :meth:`Packed.message`.
"""

from __future__ import annotations

import inspect
import operator
import struct
from collections.abc import Callable
from typing import Any

__all__ = ["HOT_MESSAGES", "Frames", "Packed"]

HOT_MESSAGES = ("HIL_SENSOR", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIL_ACTUATOR_CONTROLS")
"""The messages of a lockstep tick, both ways (docs/protocol.md)."""

_HEADER = struct.Struct("<BBBBBBBHB")  # MAVLink 2: magic, len, flags, seq, ids, msgid
_CRC = struct.Struct("<H")
_MAGIC = 0xFD


class _Layout:
    """One message class's wire layout, from pymavlink's generated class."""

    __slots__ = (
        "cls", "msg_id", "crc_extra", "unpacker", "size", "values", "arguments", "wire"
    )  # fmt: skip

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
        # the constructor's order (fieldnames) from the unpacked tuple, as decode() does
        starts, at = {}, 0
        for name in ordered:
            starts[name] = at
            at += max(1, arrays[name])
        self.arguments = _arguments([(starts[n], arrays[n]) for n in cls.fieldnames])
        # and back: the constructor's arguments in wire order, as pack() takes them (an
        # extension field left out takes the constructor's default, as *_encode's does)
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        self.wire = wire = _wire_order(
            [(cls.fieldnames.index(n), arrays[n]) for n in ordered],
            tuple(p.default for p in params),
            sum(p.default is inspect.Parameter.empty for p in params),
        )
        # a message's own values in wire order: its fields, as its constructor took them
        fields = operator.attrgetter(*cls.fieldnames)
        one = len(cls.fieldnames) == 1

        def values(msg: Any) -> tuple[Any, ...]:
            return wire((fields(msg),) if one else fields(msg))

        self.values = values


def _arguments(spans: list[tuple[int, int]]) -> Callable[[tuple[Any, ...]], list[Any]]:
    if all(length == 0 for _, length in spans):
        order = [start for start, _ in spans]
        return lambda t: [t[i] for i in order]

    def arguments(t: tuple[Any, ...]) -> list[Any]:
        return [t[s] if n == 0 else list(t[s : s + n]) for s, n in spans]

    return arguments


def _wire_order(
    spans: list[tuple[int, int]], defaults: tuple[Any, ...], required: int
) -> Callable[[tuple[Any, ...]], tuple[Any, ...]]:
    n_fields = len(defaults)

    def complete(args: tuple[Any, ...]) -> tuple[Any, ...]:
        if not required <= len(args) <= n_fields:
            raise TypeError(f"{len(args)} arguments for {required} to {n_fields} fields")
        return (*args, *defaults[len(args) :])

    if all(length == 0 for _, length in spans):
        pick = operator.itemgetter(*[at for at, _ in spans])

        def flat(args: tuple[Any, ...]) -> tuple[Any, ...]:
            return pick(args if len(args) == n_fields else complete(args))  # type: ignore[no-any-return]

        return flat

    def wire(args: tuple[Any, ...]) -> tuple[Any, ...]:
        if len(args) != n_fields:
            args = complete(args)
        out: list[Any] = []
        for at, length in spans:
            if length:
                out.extend(args[at][:length])
            else:
                out.append(args[at])
        return tuple(out)

    return wire


class Packed:
    """A hot message made by :meth:`Frames.encoder`: its values in wire order (the
    tuple ``unpacker.pack`` takes), for :meth:`Frames.pack`; :meth:`message` is the
    pymavlink message ``*_encode`` would have made of the same arguments."""

    __slots__ = ("_layout", "values")

    def __init__(self, layout: _Layout, values: tuple[Any, ...]) -> None:
        self._layout, self.values = layout, values

    def get_msgId(self) -> int:  # noqa: N802 (pymavlink's name)
        return self._layout.msg_id

    def get_type(self) -> str:
        return str(self._layout.cls.msgname)

    def message(self) -> Any:
        """The pymavlink message of these values."""
        layout = self._layout
        return layout.cls(*layout.arguments(self.values))

    def pack(self, mav: Any, force_mavlink1: bool = False) -> bytes:
        """The frame pymavlink packs (a signed one where ``mav`` signs)."""
        return bytes(self.message().pack(mav, force_mavlink1=force_mavlink1))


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

    def encoder(self, name: str) -> Callable[..., Any] | None:
        """A maker of the hot message ``name`` from the arguments of its pymavlink
        ``*_encode`` (in that order): a :class:`Packed`; None where this dialect's
        ``name`` is not one :class:`Frames` packs."""
        layout = next((x for x in self._by_id.values() if x.cls.msgname == name), None)
        if layout is None:
            return None
        wire = layout.wire

        def encode(*args: Any) -> Packed:
            return Packed(layout, wire(args))

        return encode

    def pack(self, msg: Any, mav: Any) -> bytes | None:
        """The frame ``msg.pack(mav)`` makes, with ``mav``'s sequence number and ids;
        None for a message this does not pack (pymavlink does) or a signing ``mav``."""
        if type(msg) is Packed:
            layout, values = msg._layout, msg.values
        else:
            found = self._by_class.get(type(msg))
            if found is None:
                return None
            layout, values = found, found.values(msg)
        if mav.signing.sign_outgoing:
            return None
        payload = layout.unpacker.pack(*values)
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
