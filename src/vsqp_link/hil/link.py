"""A MAVLink 2 link over serial, UDP or TCP: open, send, receive, count, sign.

Transport comes from pymavlink's ``mavutil`` for network URLs (``udpin:``, ``udpout:``,
``tcp:``, ``tcpin:``) and from pyserial for serial ports (opened exclusively, so a port
another program holds is reported busy). Framing, CRC and signing are pymavlink's
``MAVLink`` parser and packer of the common dialect; this module adds the counters a
HIL run reports (CRC errors, rejected signatures, foreign system ids) and a tap that
sees every byte in both directions, for the log.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import ipaddress
import os
import select
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from vsqp_link.errors import LinkError, read_text_file
from vsqp_link.hil.frames import Frames
from vsqp_link.hil.protocol import mavlink

__all__ = ["ConnectionClosed", "Link", "LinkStats", "load_signing_key", "open_link"]

NETWORK_SCHEMES = ("udpin:", "udpout:", "udp:", "tcpin:", "tcp:")


class Transport(Protocol):
    def recv(self, n: int) -> bytes: ...

    def write(self, data: bytes) -> Any: ...

    def fileno(self) -> int: ...

    def close(self) -> None: ...


class _Serial:
    def __init__(self, path: str, baud: int) -> None:
        import serial

        if not os.path.exists(path):  # (False for a name too long, too)
            raise LinkError(f"serial port {path} does not exist")
        try:
            self.port = serial.Serial(path, baud, timeout=0, write_timeout=1.0, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            text = str(exc)
            if "lock" in text.lower() or "busy" in text.lower() or "Errno 16" in text:
                raise LinkError(
                    f"serial port {path} is busy (another program has it open)"
                ) from None
            raise LinkError(f"cannot open serial port {path}: {text}") from None

    def recv(self, n: int) -> bytes:
        return bytes(self.port.read(max(n, self.port.in_waiting)))

    def write(self, data: bytes) -> Any:
        return self.port.write(data)

    def fileno(self) -> int:
        return int(self.port.fileno())

    def close(self) -> None:
        self.port.close()


def _udp_port_taken(url: str) -> bool:
    """Whether another socket holds the UDP port ``url`` listens on.

    pymavlink binds with ``SO_REUSEADDR``, so a second ``udpin`` on a port in use
    succeeds and the two processes share (or steal) each other's datagrams; a bind
    without it fails while any other socket holds the port.
    """
    host, port = url.split(":", 1)[1].rsplit(":", 1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind((host, int(port)))
        except OSError as exc:
            return exc.errno == errno.EADDRINUSE
    return False


def _bind_on_loopback(sock: socket.socket, url: str) -> None:
    """A ``udpout`` to a loopback address sends from a loopback address: pymavlink
    leaves the socket unbound, and the first send binds it to every interface."""
    host = url.split(":", 1)[1].rpartition(":")[0]
    try:
        loopback = ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return
    if loopback:
        with contextlib.suppress(OSError):  # already bound (it has sent): leave it
            sock.bind(("127.0.0.1", 0))


class _PymavlinkPrint:
    """What pymavlink's ``mavutil`` prints ("EOF on TCP socket", "[Errno 111]
    Connection refused sleeping"), sent to stderr instead of stdout, which ``--json``
    keeps for one JSON object; silent while a connection is opened, whose failure ends
    in our own one line."""

    quiet = False

    def __call__(self, *args: object, **kwargs: Any) -> None:
        if not self.quiet:
            print("pymavlink:", *args, file=sys.stderr)


_pymavlink_print = _PymavlinkPrint()


class ConnectionClosed(LinkError):
    """The peer of a TCP connection closed it."""


class _Network:
    def __init__(self, url: str) -> None:
        from pymavlink import mavutil

        self.url = url
        mavutil.print = _pymavlink_print  # (a module global of its own)
        if url.startswith(("udpin:", "udp:")) and _udp_port_taken(url):
            raise LinkError(
                f"cannot open {url}: the port is in use by another program (a `vsqp-link fc` "
                "or a ground station still running?)"
            )
        _pymavlink_print.quiet = True
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=255, dialect="development")
        except (OSError, ValueError) as exc:
            reason = getattr(exc, "strerror", None) or str(exc)
            raise LinkError(f"cannot open {url}: {reason}") from None
        finally:
            _pymavlink_print.quiet = False
        if url.startswith("udpout:") and isinstance(self.conn, mavutil.mavudp):
            _bind_on_loopback(self.conn.port, url)
        self._tcp: str | None = None  # "client" (tcp:) or "server" (tcpin:)
        if isinstance(self.conn, mavutil.mavtcp):
            self._tcp = "client"
        elif isinstance(self.conn, mavutil.mavtcpin):
            self._tcp = "server"

    def recv(self, n: int) -> bytes:
        conn = self.conn
        # a TCP peer that went away: pymavlink would report it on stdout at every read
        # of the dead socket, which select calls readable for ever (a busy loop)
        if self._tcp is not None and conn.port is not None:
            try:
                data = conn.port.recv(n)
            except BlockingIOError:
                return b""
            except OSError:
                data = b""
            if data:
                return bytes(data)
            if self._tcp == "client":
                raise ConnectionClosed(f"{self.url}: the other side closed the connection")
            # tcpin: listen for the next peer, as pymavlink does after a read error
            conn.port.close()
            conn.port = None
            conn.fd = conn.listen.fileno()
            return b""
        try:
            data = conn.recv(n)
        except OSError as exc:
            if exc.errno in (errno.ECONNRESET, errno.ECONNREFUSED):
                return b""
            raise
        return data.encode() if isinstance(data, str) else bytes(data)

    def write(self, data: bytes) -> Any:
        return self.conn.write(data)

    def fileno(self) -> int:
        return int(self.conn.fd)

    def close(self) -> None:
        self.conn.close()


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 signing key of a key file.

    The file holds 64 hexadecimal digits (the key itself), or a passphrase whose
    SHA-256 is the key, as Mission Planner and MAVProxy derive it.
    """
    path = Path(path)
    text = read_text_file(path, "signing key", LinkError).strip()
    if not text:
        raise LinkError(f"signing key {path} is empty")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode()).digest()


# zero bytes, more than the longest MAVLink frame (2.0, a full payload, signed)
_RESYNC = bytes(mavlink.HEADER_LEN_V2 + 255 + 2 + mavlink.MAVLINK_SIGNATURE_BLOCK_LEN)


@dataclass
class LinkStats:
    """Counters of one link."""

    frames_out: int = 0
    frames_in: int = 0
    bytes_out: int = 0
    bytes_in: int = 0
    crc_errors: int = 0
    """Frames with a bad checksum, and runs of bytes that are no frame (each run once)."""
    signature_rejected: int = 0
    """Frames unsigned or wrongly signed while signing is on."""
    foreign: int = 0
    """Frames from a system id other than the peer's."""
    unknown: int = 0
    """Frames of messages the dialect lacks (left out unless kept)."""


_yield: Callable[[], None] = getattr(os, "sched_yield", lambda: None)


class Link:
    """One MAVLink 2 link to a peer system.

    Parameters
    ----------
    transport : Transport
    url : str
        What the user gave, for messages.
    system, component : int
        Our ids.
    peer_system : int or None
        Frames from other systems are counted in ``stats.foreign`` and dropped; None
        accepts every system.
    signing_key : bytes, optional
        Sign what we send; accept only frames signed with this key.
    tap : callable, optional
        ``tap(direction, data, frames)`` sees every byte sent (``"out"``, with the
        number of frames) and read (``"in"``, frames 0: not parsed yet).
    spin_s : float
        How long a wait polls before it sleeps [s] (:meth:`wait_readable`); 0 sleeps at
        once.
    dialect : module, optional
        The pymavlink dialect frames are decoded with (the project's, by default).
    keep_unknown : bool
        Return frames of messages the dialect lacks too (``MAVLink_unknown``: the raw
        frame, undecoded), instead of leaving them out.
    """

    def __init__(
        self,
        transport: Transport,
        url: str,
        system: int,
        component: int,
        peer_system: int | None = None,
        signing_key: bytes | None = None,
        tap: Callable[[str, bytes, int], None] | None = None,
        spin_s: float = 0.0,
        dialect: Any = None,
        keep_unknown: bool = False,
    ) -> None:
        self.transport = transport
        self.dialect = mavlink if dialect is None else dialect
        self.keep_unknown = keep_unknown
        self.url = url
        self.spin_s = spin_s
        self._polling = True  # the last wait that found bytes took at most spin_s
        self.peer_system = peer_system
        self.tap = tap
        self.datagrams = url.startswith(("udpin:", "udpout:", "udp:"))
        self.stats = LinkStats()
        self.mav = self.dialect.MAVLink(None, system, component)
        self.mav.robust_parsing = True
        self._frames = _frames_of(self.dialect)
        self._in_junk = False
        self.signed = signing_key is not None
        if signing_key is not None:
            s = self.mav.signing
            s.secret_key = signing_key
            s.sign_outgoing = True
            s.link_id = 0
            # 10 us units since 2015-01-01, as MAVLink 2 signing wants
            s.timestamp = int((max(time.time(), 1420070400) - 1420070400) * 100_000)

    @property
    def frames(self) -> Frames:
        """The hot messages' frames of this link's dialect (:mod:`vsqp_link.hil.frames`)."""
        return self._frames

    # -- sending -------------------------------------------------------------------------
    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        """One frame with our ids, the next sequence number and, if on, a signature."""
        buf = self._frames.pack(msg, self.mav) or bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send(self, *msgs: mavlink.MAVLink_message) -> bytes:
        """Send frames in one write; return the bytes sent."""
        data = b"".join([self.pack(m) for m in msgs])
        self.write(data, len(msgs))
        return data

    def write(self, data: bytes, frames: int = 1) -> None:
        """Send bytes already framed (forwarded traffic)."""
        try:
            self.transport.write(data)
        except OSError as exc:
            raise LinkError(f"cannot send on {self.url}: {exc.strerror or exc}") from None
        self.stats.frames_out += frames
        self.stats.bytes_out += len(data)
        if self.tap is not None:
            self.tap("out", data, frames)

    def resync(self) -> None:
        """On a byte stream, end whatever frame the far side's parser believes it is in.

        A corrupted length or start byte can leave a stream parser inside a false frame.
        The parser then eats the frame's claimed length and starts again where that
        ends, so a run of writes of the same shape (one tick, sent again and again) can
        be misread in the same way each time: a cycle that never yields a frame. Zero
        bytes, more than the longest frame, end any false frame and are then skipped as
        no frame, up to the next real start. Sent before a repeat; on datagram links,
        whose parser starts afresh with each datagram, nothing is sent.
        """
        if not self.datagrams:
            self.write(_RESYNC, 0)

    # -- receiving -----------------------------------------------------------------------
    def wait_readable(self, timeout_s: float) -> bool:
        """Whether bytes can be read within ``timeout_s``.

        The first ``spin_s`` of the wait polls, the rest sleeps: bytes that come while
        it polls are read without waking a sleeping process, which costs about 100 us
        each way on a virtual machine (docs/performance.md, "Lockstep"). It polls only
        while the peer answers within ``spin_s`` (a lockstep peer): after a wait that
        found bytes later, the next sleeps at once (a peer in real time sends a period
        later, and polling through the period would hold a core for nothing). While it
        polls it yields the core to any process of its priority that wakes there.
        """
        timeout_s = max(timeout_s, 0.0)
        try:
            fd = [self.transport.fileno()]
            start = now = time.perf_counter()
            if self._polling and self.spin_s > 0 and timeout_s > 0:
                end = start + min(self.spin_s, timeout_s)
                while True:
                    if select.select(fd, [], [], 0.0)[0]:
                        return True
                    _yield()
                    now = time.perf_counter()
                    if now >= end:
                        break
            ready, _, _ = select.select(fd, [], [], max(start + timeout_s - now, 0.0))
        except (OSError, ValueError):
            time.sleep(timeout_s)
            return False
        if ready and timeout_s > 0 and self.spin_s > 0:  # (within the spin: found polling)
            self._polling = time.perf_counter() - start <= self.spin_s
        return bool(ready)

    def poll(self, timeout_s: float = 0.0) -> list[mavlink.MAVLink_message]:
        """Every frame that arrives within ``timeout_s`` (none waited for when 0).

        Returns as soon as some bytes were read; corrupt, unsigned and foreign frames
        are counted and left out.
        """
        if timeout_s > 0 and not self.wait_readable(timeout_s):
            return []
        out: list[mavlink.MAVLink_message] = []
        for _ in range(64):
            try:
                data = self.transport.recv(65536)
            except ConnectionClosed:
                raise
            except OSError as exc:
                raise LinkError(f"cannot read from {self.url}: {exc.strerror or exc}") from None
            if not data:
                break
            self.stats.bytes_in += len(data)
            if self.tap is not None:
                self.tap("in", data, 0)
            if self.datagrams:
                # frames never span UDP datagrams: a frame cut short by a corrupted
                # length must not swallow the next datagram's frames
                self._reset_parser()
            out.extend(self._parse(data))
            if not self.wait_readable(0.0):
                break
        return out

    def _reset_parser(self) -> None:
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = self.dialect.HEADER_LEN_V1 + 2

    def _parse(self, data: bytes) -> list[mavlink.MAVLink_message]:
        msgs = None
        if self.datagrams and not self.signed:  # (a datagram holds whole frames)
            msgs = self._frames.split(data, self.mav)
        if msgs is None:
            msgs = self.mav.parse_buffer(data) or []
        good = []
        stats = self.stats
        dialect = self.dialect
        for m in msgs:
            if isinstance(m, dialect.MAVLink_bad_data):
                reason = str(m.reason)
                junk = reason == "Bad prefix"  # bytes before a start: one run, once
                zeros = junk and not any(m.data)  # a resync (see resync): no error
                if "signature" in reason.lower():
                    stats.signature_rejected += 1
                elif not (zeros or (junk and self._in_junk)):  # (a run, several reads)
                    stats.crc_errors += 1
                self._in_junk = junk and not zeros
                continue
            self._in_junk = False
            if isinstance(m, dialect.MAVLink_unknown) and not self.keep_unknown:
                stats.unknown += 1
                continue
            if self.peer_system is not None and m.get_srcSystem() != self.peer_system:
                stats.foreign += 1
                continue
            stats.frames_in += 1
            good.append(m)
        return good

    def close(self) -> None:
        self.transport.close()


_FRAMES: dict[Any, Frames] = {}


def _frames_of(dialect: Any) -> Frames:
    """The hot messages' frames of ``dialect``, built once a dialect."""
    frames = _FRAMES.get(dialect)
    if frames is None:
        frames = _FRAMES[dialect] = Frames(dialect)
    return frames


def open_link(
    url: str,
    baud: int = 921600,
    system: int = 255,
    component: int = 190,
    peer_system: int | None = None,
    signing_key: bytes | None = None,
    tap: Callable[[str, bytes, int], None] | None = None,
    spin_s: float = 0.0,
    dialect: Any = None,
    keep_unknown: bool = False,
) -> Link:
    """Open ``url``: a pymavlink network URL or a serial port's path (``spin_s``:
    :class:`Link`'s).

    Raises :class:`~vsqp_link.errors.LinkError` with one line a user can act on.
    """
    transport: Transport
    if url.startswith(NETWORK_SCHEMES):
        check_url(url)
        if url.split(":", 1)[1].count(":") != 1:
            raise LinkError(f"{url}: expected {url.split(':', 1)[0]}:HOST:PORT")
        transport = _Network(url)
    elif url.startswith(("/dev/", "COM")) or os.path.exists(url):
        transport = _Serial(url, baud)
    else:
        raise LinkError(
            f"{url}: not a port; give a serial device (/dev/ttyACM0) or a pymavlink URL "
            "(udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT)"
        )
    return Link(
        transport,
        url,
        system,
        component,
        peer_system,
        signing_key,
        tap,
        spin_s,
        dialect,
        keep_unknown,
    )


def check_url(url: str) -> None:
    """Raise :class:`~vsqp_link.errors.LinkError` (one line) unless ``url`` is a
    network URL with a host and a port in 1..65535, or names a serial port; nothing is
    opened."""
    if not url.startswith(NETWORK_SCHEMES):
        return  # a serial device: whether it exists is said when it is opened
    scheme, host_port = url.split(":", 1)
    host, _, port = host_port.rpartition(":")
    if not host or not port.isdigit():
        raise LinkError(f"{url}: expected {scheme}:HOST:PORT")
    if not 1 <= int(port) <= 65535:
        raise LinkError(f"{url}: port {int(port)} is outside 1..65535")


def is_serial(url: str) -> bool:
    """Whether ``url`` names a serial port (and so has a baud rate to budget)."""
    return not url.startswith(NETWORK_SCHEMES)
