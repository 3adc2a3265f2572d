"""The bridge's ``--gcs``: the flight controller's traffic for a ground station.

A ground station counts lost frames by the gaps in each sender's sequence numbers. The
bridge keeps the HIL traffic (``HIL_*`` and the VSQP reference acknowledgements) on the
HIL link, so the frames it forwards would carry gaps where those were: 97 % "loss" at
500 Hz. The relay numbers the forwarded frames afresh, per sender, as a MAVLink router
that filters does, and computes their checksums again; a signed frame goes on unsigned
(the signature covers the sequence number, and the ground-station link is not the
signed one). A ground station then counts the loss that happened between it and the
bridge.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from vsqp_link.errors import LinkError
from vsqp_link.hil.protocol import REFERENCE_ACK_NAME, REFERENCE_NAME, mavlink, text

__all__ = ["GroundStationRelay", "stays_on_hil_link"]

_V2, _V1 = 0xFD, 0xFE
_SIGNED = 0x01  # MAVLINK_IFLAG_SIGNED


def stays_on_hil_link(msg: Any) -> bool:
    """Whether ``msg`` is HIL traffic, for the bridge and the flight controller only."""
    name = msg.get_type()
    if name.startswith("HIL_"):
        return True
    if name == "NAMED_VALUE_INT":
        return bool(text(msg.name) == REFERENCE_ACK_NAME)
    if name == "DEBUG_FLOAT_ARRAY":
        return bool(text(msg.name) == REFERENCE_NAME)
    return False


def renumbered(frame: bytes, seq: int) -> bytes:
    """``frame`` (one whole MAVLink 1 or 2 frame) with sequence number ``seq``, its
    checksum computed again, unsigned."""
    buf = bytearray(frame)
    if buf[0] == _V2:
        n = buf[1]
        end = 10 + n
        msgid = buf[7] | buf[8] << 8 | buf[9] << 16
        buf[2] &= ~_SIGNED & 0xFF
        buf[4] = seq
    elif buf[0] == _V1:
        n = buf[1]
        end = 6 + n
        msgid = buf[5]
        buf[2] = seq
    else:
        raise ValueError("not a MAVLink frame")
    crc = mavlink.x25crc(bytes(buf[1:end]))
    crc.accumulate(bytes([mavlink.mavlink_map[msgid].crc_extra]))
    return bytes(buf[:end]) + bytes([crc.crc & 0xFF, crc.crc >> 8])


class GroundStationRelay:
    """Forwards frames to a ground station's link, each sender numbered on its own.

    A ground station that goes away (its port closed: the send fails) costs the run
    nothing: ``warn`` is told once, the frames not sent are counted in :attr:`unsent`.
    """

    def __init__(self, link: Any, warn: Callable[[str], None] | None = None) -> None:
        self.link = link
        self._warn = warn
        self._seq: dict[tuple[int, int], int] = {}
        self.forwarded = 0
        self.unsent = 0

    def forward(self, msg: Any) -> None:
        if stays_on_hil_link(msg):
            return
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        seq = self._seq.get(source, 0)
        self._seq[source] = (seq + 1) % 256
        try:
            frame = renumbered(bytes(msg.get_msgbuf()), seq)
        except (KeyError, ValueError, IndexError):
            return  # a frame pymavlink could not place in the dialect: not forwarded
        try:
            self.link.write(frame)
        except LinkError as exc:
            self.unsent += 1
            if self.unsent == 1 and self._warn is not None:
                self._warn(f"warning: the ground station is gone ({exc}); the run goes on")
            return
        self.forwarded += 1
