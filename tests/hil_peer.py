"""Helpers of the HIL tests: free ports, a `vsqp-link fc` process, links in memory,
a UDP proxy that corrupts bytes, a pseudo-terminal "cable" at a given baud rate."""

from __future__ import annotations

import contextlib
import os
import random
import select
import socket
import subprocess
import sys
import threading
import time
import tty
from collections.abc import Iterator
from pathlib import Path

from vsqp_link.hil.link import Link
from vsqp_link.hil.protocol import BRIDGE_COMPONENT, BRIDGE_SYSTEM, FC_COMPONENT, FC_SYSTEM


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class FcProcess(subprocess.Popen):
    """``vsqp-link fc`` in a second process; what it says on stderr is read as it comes
    (so a chatty one never blocks on a full pipe), kept in :meth:`said`."""

    def __init__(self, cmd: list[str]) -> None:
        super().__init__(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self._lines: list[str] = []
        self.serving = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.stderr is not None
        for line in self.stderr:
            self._lines.append(line)
            if line.startswith("vsqp-link fc: serving"):
                self.serving.set()

    def said(self) -> str:
        """Everything it wrote on stderr (all of it once it has ended)."""
        if self.poll() is not None:
            self._reader.join(timeout=10)
        return "".join(self._lines)

    def wait_serving(self, timeout: float = 120.0) -> None:
        """Until it says it serves (its port open): a peer started after that finds
        it there, however slowly this machine started it."""
        deadline = time.monotonic() + timeout
        while not self.serving.wait(0.05):
            if self.poll() is not None or time.monotonic() > deadline:
                self.kill()
                self.wait()
                raise AssertionError(f"vsqp-link fc did not start serving: {self.said()}")


@contextlib.contextmanager
def fc_process(port: str, *args: str, idle_exit: float = 10.0) -> Iterator[FcProcess]:
    """``vsqp-link fc --port PORT ARGS`` in a second process, stopped at the end. When
    it listens (everything but a TCP client, which connects to the bridge), the block
    starts once it serves."""
    cmd = [sys.executable, "-m", "vsqp_link", "fc", "--port", port, "--idle-exit", str(idle_exit)]
    proc = FcProcess([*cmd, *args])
    try:
        if not port.startswith("tcp:"):
            proc.wait_serving()
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        proc.said()  # (joins the reader)


class SocketTransport:
    """One end of a socket pair, as a link transport."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        sock.setblocking(False)

    def recv(self, n: int) -> bytes:
        try:
            return self.sock.recv(n)
        except BlockingIOError:
            return b""

    def write(self, data: bytes) -> int:
        self.sock.sendall(data)
        return len(data)

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()


def link_pair(bridge_key: bytes | None = None, fc_key: bytes | None = None) -> tuple[Link, Link]:
    """A bridge link and a flight-controller link joined in memory."""
    a, b = socket.socketpair()
    bridge = Link(
        SocketTransport(a), "pair:bridge", BRIDGE_SYSTEM, BRIDGE_COMPONENT, FC_SYSTEM, bridge_key
    )
    fc = Link(SocketTransport(b), "pair:fc", FC_SYSTEM, FC_COMPONENT, None, fc_key)
    return bridge, fc


class UdpProxy:
    """Forwards UDP both ways between a client and ``target``; subclasses change the
    datagrams on the way (:meth:`upstream` to the target, :meth:`downstream` back)."""

    def __init__(self, target_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = int(self.sock.getsockname()[1])
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.up.bind(("127.0.0.1", 0))
        self.target = ("127.0.0.1", target_port)
        self.client: tuple[str, int] | None = None
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def upstream(self, data: bytes) -> bytes:
        return data

    def downstream(self, data: bytes) -> bytes:
        return data

    def _run(self) -> None:
        while not self.stop.is_set():
            ready, _, _ = select.select([self.sock, self.up], [], [], 0.1)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                with contextlib.suppress(OSError):
                    if s is self.sock:
                        self.client = addr
                        out, to, via = self.upstream(data), self.target, self.up
                    elif self.client is not None:
                        out, to, via = self.downstream(data), self.client, self.sock
                    else:
                        continue
                    if out:  # (every frame dropped: no empty datagram)
                        via.sendto(out, to)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.sock.close()
        self.up.close()


class CorruptingUdpProxy(UdpProxy):
    """Flips bytes both ways: each byte (XOR with a random non-zero value) with
    probability ``rate``, from a seeded generator."""

    def __init__(self, target_port: int, rate: float, seed: int = 0) -> None:
        self.rate = rate
        self.rng = random.Random(seed)
        self.flipped = 0
        super().__init__(target_port)

    def _corrupt(self, data: bytes) -> bytes:
        out = bytearray(data)
        for i in range(len(out)):
            if self.rng.random() < self.rate:
                out[i] ^= self.rng.randrange(1, 256)
                self.flipped += 1
        return bytes(out)

    upstream = downstream = _corrupt


class FrameDroppingUdpProxy(UdpProxy):
    """Drops chosen MAVLink frames, either way: the first frame of each ``(message type,
    millisecond)`` in ``drop``, once (a resent one goes through). The millisecond is
    the frame's ``time_boot_ms``, or its ``time_usec`` // 1000."""

    def __init__(self, target_port: int, drop: set[tuple[str, int]]) -> None:
        from vsqp_link.hil.protocol import mavlink

        self.pending = set(drop)
        self.dropped: list[tuple[str, int]] = []
        self.parsers = {way: mavlink.MAVLink(None) for way in ("up", "down")}
        for parser in self.parsers.values():
            parser.robust_parsing = True
        super().__init__(target_port)

    def _drop(self, way: str, data: bytes) -> bytes:
        kept = []
        for m in self.parsers[way].parse_buffer(data) or []:
            ms = getattr(m, "time_boot_ms", None)
            if ms is None:
                ms = getattr(m, "time_usec", -1000) // 1000
            key = (m.get_type(), ms)
            if key in self.pending:
                self.pending.discard(key)
                self.dropped.append(key)
                continue
            kept.append(bytes(m.get_msgbuf()))
        return b"".join(kept)

    def upstream(self, data: bytes) -> bytes:
        return self._drop("up", data)

    def downstream(self, data: bytes) -> bytes:
        return self._drop("down", data)


class PtyCable:
    """Two pseudo-terminals joined like a serial cable at ``baud`` (8N1: baud / 10 B/s).

    ``a`` and ``b`` are the device paths to open; bytes written to one come out of the
    other no faster than the baud rate allows. With ``flip_rate``, each byte is flipped
    on the way (XOR with a random non-zero value) with that probability, from a
    generator seeded with ``seed``: a noisy cable.
    """

    def __init__(self, baud: int = 921600, flip_rate: float = 0.0, seed: int = 0) -> None:
        self.flip_rate = flip_rate
        self.rng = random.Random(seed)
        self.flipped = 0
        self.ma, sa = os.openpty()
        self.mb, sb = os.openpty()
        for fd in (self.ma, self.mb, sa, sb):
            tty.setraw(fd)
        self.a, self.b = os.ttyname(sa), os.ttyname(sb)
        self._slaves = (sa, sb)
        self.bytes_per_s = baud / 10.0
        self.moved = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        # a token bucket per direction, topped up at the byte rate
        budget = {self.ma: 0.0, self.mb: 0.0}
        other = {self.ma: self.mb, self.mb: self.ma}
        pending: dict[int, bytearray] = {self.ma: bytearray(), self.mb: bytearray()}
        last = time.monotonic()
        while not self.stop.is_set():
            ready, _, _ = select.select([self.ma, self.mb], [], [], 0.001)
            for fd in ready:
                try:
                    pending[fd] += os.read(fd, 65536)
                except OSError:
                    pass
            now = time.monotonic()
            for fd in (self.ma, self.mb):
                budget[fd] = min(budget[fd] + (now - last) * self.bytes_per_s, 4096.0)
                n = min(len(pending[fd]), int(budget[fd]))
                if n > 0:
                    chunk = bytearray(pending[fd][:n])
                    if self.flip_rate:
                        for i in range(n):
                            if self.rng.random() < self.flip_rate:
                                chunk[i] ^= self.rng.randrange(1, 256)
                                self.flipped += 1
                    try:
                        written = os.write(other[fd], bytes(chunk))
                    except OSError:
                        written = 0
                    del pending[fd][:written]
                    budget[fd] -= written
                    self.moved += written
            last = now

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        for fd in (self.ma, self.mb, *self._slaves):
            with contextlib.suppress(OSError):
                os.close(fd)


def read_frames(path: Path) -> dict[str, list[bytes]]:
    """The raw frames of ``/vsqp/mavlink`` by direction, as logged."""
    import base64

    from vsqp_link.logs.reader import read_topic

    _, msgs = read_topic(path, "/vsqp/mavlink")
    out: dict[str, list[bytes]] = {"to_fc": [], "from_fc": []}
    for m in msgs:
        out[m["direction"]].append(base64.b64decode(m["data"]))
    return out


class DuplicatingUdpProxy(UdpProxy):
    """Duplicates datagrams both ways, each with probability ``rate`` (a seeded
    generator): the copy goes after one to four datagrams more, so it comes late and
    out of order (a reference's copy after a newer reference)."""

    def __init__(self, target_port: int, rate: float, seed: int = 0) -> None:
        self.rate = rate
        self.rng = random.Random(seed)
        self.held: dict[str, list[list]] = {"up": [], "down": []}  # [datagrams to wait, data]
        self.duplicated = 0
        super().__init__(target_port)

    def _duplicate(self, way: str, data: bytes) -> bytes:
        out = data
        for copy in self.held[way]:
            copy[0] -= 1
            if copy[0] == 0:
                out += copy[1]
        self.held[way] = [c for c in self.held[way] if c[0] > 0]
        if self.rng.random() < self.rate:
            self.held[way].append([self.rng.randint(1, 4), data])
            self.duplicated += 1
        return out

    def upstream(self, data: bytes) -> bytes:
        return self._duplicate("up", data)

    def downstream(self, data: bytes) -> bytes:
        return self._duplicate("down", data)
