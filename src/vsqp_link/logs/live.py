"""The live view: the log's channels streamed over the Foxglove WebSocket protocol.

The protocol is ``foxglove.websocket.v1`` (the specification: ``docs/spec.md`` of
github.com/foxglove/ws-protocol). On connection the server sends ``serverInfo`` and
``advertise`` (JSON text: each channel's topic, message encoding and schema, the log's
own); a client subscribes to channels by id; each message of a subscribed channel then
goes to it as one binary frame: opcode 1, the subscription id (uint32), the log time
(uint64, ns; simulation time, as in the log), and the message's bytes as the log holds
them. Foxglove decodes them with the advertised schemas, as it decodes the log.

The loop never waits for a client. :meth:`LiveServer.publish` puts each message in the
queues of the clients subscribed to its channel, and never waits. What a view must show
is kept: every message of :data:`KEPT_TOPICS` (markers and events), and of every other
channel up to :data:`KEEP_RATE_HZ` messages a second of log time, in bursts of up to
:data:`KEEP_BURST` (a token bucket per client and channel, as the generic cell rate
algorithm keeps it): so a channel at that rate or below (the GPS at 10 Hz, the
reference) is never thinned, and a faster one (the tick at the control rate, the pose at
50 Hz) shows at least that rate. The rest of a faster channel goes into a queue of
``backlog`` messages that drops its oldest when full. A thread with its own asyncio loop
sends both queues every ``send_every_s``, merged in the order the messages were
published, at most ``send_limit`` messages a client each time, in one write (a run
faster than real time streams more than a view can show: what is not kept is thinned,
not sent at the cost of the loop's time).

What a client was not sent is counted per channel (published minus sent). Memory stays
bounded: ``backlog`` messages, and at most ``kept_limit`` bytes of kept ones, per client,
``max_clients`` clients. A client that falls ``kept_limit`` bytes behind on the kept
messages is disconnected (close code 1008) rather than thinned: a view that stays
connected has every marker and event.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import json
import socket
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from vsqp_link.errors import ConfigError
from vsqp_link.logs.schemas import EVENTS, MARKERS

__all__ = [
    "KEEP_BURST",
    "KEEP_RATE_HZ",
    "KEPT_TOPICS",
    "SUBPROTOCOL",
    "LiveChannel",
    "LiveServer",
    "LiveStats",
    "parse_address",
]

SUBPROTOCOL = "foxglove.websocket.v1"
DEFAULT_ADDRESS = "127.0.0.1:8765"
KEPT_TOPICS = frozenset({MARKERS, EVENTS, "/mavlink/STATUSTEXT"})
"""Channels of which every message reaches a client that stays connected: the run's
markers (steps, segments, aborts, arming) and its events (and a watched vehicle's
STATUSTEXT), what a person reads."""
KEEP_RATE_HZ = 10.0
"""Of every other channel, the messages a client is never denied, per second of log
time (simulation time): a channel published at this rate or below is never thinned."""
KEEP_BURST = 10
"""... and in a burst (after as long a pause), up to this many at once."""
_Entry = tuple[int, int, int, int, bytes]
"""A queued message: its number in the order of publication, the subscription id, the
channel id, the log time [ns] and its bytes."""
_MESSAGE_DATA = struct.Struct("<BIQ")  # opcode 1, subscription id, log time [ns]
_LENGTH16 = struct.Struct(">BBH")
_LENGTH64 = struct.Struct(">BBQ")


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``PORT`` alone, on loopback) as a (host, port) pair; a
    :class:`ConfigError` in one line when it is not one."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = "127.0.0.1", text
    host = host.strip("[]") or "127.0.0.1"
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError(f"--live: expected HOST:PORT, got {text!r}") from None
    if not 1 <= port <= 65535:
        raise ConfigError(f"--live: port {port} is not in 1..65535")
    return host, port


@dataclass(frozen=True)
class LiveChannel:
    """One channel as the log declares it (topic, message encoding, schema)."""

    id: int
    topic: str
    encoding: str
    """``cdr`` or ``json``."""
    schema_name: str
    schema_encoding: str
    """``ros2msg`` or ``jsonschema``."""
    schema: str

    def advertised(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "topic": self.topic,
            "encoding": self.encoding,
            "schemaName": self.schema_name,
            "schema": self.schema,
            "schemaEncoding": self.schema_encoding,
        }


@dataclass
class LiveStats:
    """What the live view did over a session."""

    address: str = ""
    clients: int = 0
    """Clients that connected."""
    sent: int = 0
    """Messages handed to clients' connections."""
    dropped: int = 0
    """Messages a client's queue had no room for, or still held when the session
    ended: lost by that client, not by the log."""
    refused: int = 0
    """Clients turned away (more than ``max_clients`` at once)."""
    cut_off: int = 0
    """Clients disconnected for falling ``kept_limit`` bytes behind on the kept messages."""
    sent_by_topic: dict[str, int] = field(default_factory=dict)
    dropped_by_topic: dict[str, int] = field(default_factory=dict)
    """:attr:`sent` and :attr:`dropped` per channel (every channel a client subscribed
    to and was published a message of)."""

    def as_json(self) -> dict[str, Any]:
        topics = sorted(set(self.sent_by_topic) | set(self.dropped_by_topic))
        return {
            "address": self.address,
            "clients": self.clients,
            "sent": self.sent,
            "dropped": self.dropped,
            "refused": self.refused,
            "cut_off": self.cut_off,
            "channels": {
                t: {
                    "sent": self.sent_by_topic.get(t, 0),
                    "dropped": self.dropped_by_topic.get(t, 0),
                }
                for t in topics
            },
        }

    def describe(self) -> str:
        if not self.clients:
            return f"live view on ws://{self.address}: no client connected"
        plural = "s" if self.clients != 1 else ""
        text = (
            f"live view on ws://{self.address}: {self.clients} client{plural}, "
            f"{self.sent:,} messages sent"
        )
        if not self.dropped:
            text += ", none lost"
        else:
            lost = sorted(
                ((t, n) for t, n in self.dropped_by_topic.items() if n),
                key=lambda item: (-item[1], item[0]),
            )
            by_topic = ", ".join(f"{t} {n:,}" for t, n in lost)
            text += (
                f", {self.dropped:,} not delivered (a client slower than the loop; "
                f"by channel: {by_topic})"
            )
            kept = [t for t in self.sent_by_topic if t in KEPT_TOPICS]
            if kept and not any(t in KEPT_TOPICS for t, _ in lost):
                text += "; every marker and event delivered"
        if self.cut_off:
            text += f"; {self.cut_off} disconnected, too far behind on the markers and events"
        return text


@dataclass(eq=False)
class _Client:
    channels: int
    """The server's channels (ids 1 to ``channels``)."""
    queue: deque[_Entry]
    """The messages not kept (seq, subscription, channel, log time, data): at most
    ``backlog``, appending to a full queue drops its oldest."""
    kept: deque[_Entry] = field(default_factory=deque)
    """The kept messages, as :attr:`queue` holds its own, never dropped."""
    subscriptions: dict[int, int] = field(default_factory=dict)
    """Subscription id -> channel id."""
    keep_at: list[int] = field(default_factory=list)
    """Per channel id, the token bucket's theoretical arrival time [ns of log time]: a
    message at ``t`` is kept when ``keep_at - t`` is within the burst's tolerance."""
    published: list[int] = field(default_factory=list)
    """Per channel id, the messages put in a queue (by the loop's thread)."""
    sent: list[int] = field(default_factory=list)
    """Per channel id, the messages taken from the queues and handed to the connection
    (by the server's thread); every other message published was dropped."""
    kept_in: int = 0
    """Bytes put in :attr:`kept` (by the loop's thread) ..."""
    kept_out: int = 0
    """... and taken from it (by the server's thread)."""
    held: _Entry | None = None
    """A message taken from :attr:`queue` and not sent yet: a kept one published before
    it goes first."""
    cut: bool = False
    """Too far behind on the kept messages: being disconnected."""

    def __post_init__(self) -> None:
        n = self.channels + 1
        self.keep_at, self.published, self.sent = [0] * n, [0] * n, [0] * n

    @property
    def total_sent(self) -> int:
        return sum(self.sent)

    def take(self, limit: int) -> list[_Entry]:
        """Up to ``limit`` messages of both queues, in the order they were published."""
        kept, queue = self.kept, self.queue
        held = self.held
        out: list[_Entry] = []
        while len(out) < limit:
            if held is None:
                try:
                    held = queue.popleft()
                except IndexError:
                    held = None
            if kept and (held is None or kept[0][0] < held[0]):
                entry = kept.popleft()
                self.kept_out += len(entry[4])
                out.append(entry)
            elif held is not None:
                out.append(held)
                held = None
            else:
                break
        self.held = held
        return out

    @property
    def waiting(self) -> bool:
        """Whether it has messages not sent yet."""
        return bool(self.kept or self.queue or self.held is not None)


class LiveServer:
    """A Foxglove WebSocket server for the channels of one log.

    Parameters
    ----------
    channels : list of (topic, encoding, schema name, schema encoding, schema text)
        The log's channels (``McapRecorder.channel_descriptions``).
    host, port : where to listen (loopback unless a host is given).
    backlog : messages not kept (module docstring) held per client before the oldest
        is dropped.
    kept_limit : bytes of kept messages a client may be behind before it is
        disconnected.
    """

    def __init__(
        self,
        channels: list[tuple[str, str, str, str, str]],
        host: str = "127.0.0.1",
        port: int = 8765,
        backlog: int = 1024,
        max_clients: int = 8,
        send_every_s: float = 0.01,
        send_limit: int = 200,
        write_limit: int = 1 << 16,
        name: str = "vsqp-link",
        kept_limit: int = 16 << 20,
    ) -> None:
        self.channels = [LiveChannel(i + 1, *c) for i, c in enumerate(channels)]
        self._by_id = {c.id: c for c in self.channels}
        period = round(1e9 / KEEP_RATE_HZ)
        # per channel id: (period, tolerance) of its token bucket [ns]; 0 for a kept one
        self._bucket = {
            c.id: (0, 0) if c.topic in KEPT_TOPICS else (period, (KEEP_BURST - 1) * period)
            for c in self.channels
        }
        self.host, self.port = host, port
        self.backlog = backlog
        self.kept_limit = kept_limit
        self.max_clients = max_clients
        self.send_every_s = send_every_s
        self.send_limit = send_limit
        self.write_limit = write_limit
        self.name = name
        self.stats = LiveStats()
        self._clients: set[_Client] = set()
        self._sockets: dict[_Client, Any] = {}
        self._targets: dict[str, tuple[tuple[_Client, int, int, int, int], ...]] = {}
        """Topic -> the (client, subscription id, channel id, bucket period, tolerance)
        it goes to; replaced whole by the server's thread, read by :meth:`publish`
        without a lock."""
        self._seq = 0
        self._close_timeout_s = 1.0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stopping: asyncio.Event | None = None
        self._session = str(time.time_ns())

    # -- the loop's side ----------------------------------------------------------------
    def publish(self, topic: str, log_time_ns: int, data: bytes) -> None:
        """Queue one message of ``topic`` for the clients subscribed to it; never waits."""
        targets = self._targets.get(topic)
        if not targets:
            return
        seq = self._seq = self._seq + 1
        for client, subscription, channel, period, tolerance in targets:
            client.published[channel] += 1
            entry = (seq, subscription, channel, log_time_ns, data)
            if period:  # a token bucket of the channel (GCRA): kept within its rate
                due = client.keep_at[channel]
                if due - log_time_ns > tolerance:
                    client.queue.append(entry)  # a full queue drops its oldest
                    continue
                client.keep_at[channel] = (due if due > log_time_ns else log_time_ns) + period
            client.kept.append(entry)
            client.kept_in += len(data)
            if client.kept_in - client.kept_out > self.kept_limit and not client.cut:
                client.cut = True
                self._cut_off(client)

    def _cut_off(self, client: _Client) -> None:
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):  # the loop ended already
                loop.call_soon_threadsafe(self._close_client, client)

    def _close_client(self, client: _Client) -> None:
        ws = self._sockets.get(client)
        if ws is not None:
            self.stats.cut_off += 1
            asyncio.ensure_future(ws.close(1008, "too far behind on the markers and events"))

    def subscribers(self, topic: str | None = None) -> int:
        """Subscriptions to ``topic`` (to any channel, without one), now."""
        if topic is None:
            return sum(len(t) for t in self._targets.values())
        return len(self._targets.get(topic, ()))

    def wait_for_subscriber(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for a client to subscribe to a channel; whether one
        did (``--live-wait``: the run starts when the view is there)."""
        deadline = time.monotonic() + timeout_s
        while not self.subscribers():
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    # -- lifecycle ----------------------------------------------------------------------
    def start(self) -> LiveServer:
        """Listen, in a thread of its own; a :class:`ConfigError` in one line when the
        address cannot be had (in use, not this machine's)."""
        ready = threading.Event()
        failure: list[str] = []

        def run() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            try:
                loop.run_until_complete(self._main(ready, failure))
            finally:
                loop.close()

        self._thread = threading.Thread(target=run, name="vsqp-live", daemon=True)
        self._thread.start()
        ready.wait(10.0)
        if failure or not ready.is_set():
            self._thread.join(2.0)
            reason = failure[0] if failure else "the server did not start"
            raise ConfigError(f"cannot serve the live view on {self.host}:{self.port}: {reason}")
        self.stats.address = f"{self.host}:{self.port}"
        return self

    def close(self, drain_s: float = 0.5, kept_idle_s: float = 2.0) -> LiveStats:
        """Send what the queues hold, close every connection, stop; the figures of the
        session. The kept messages, and what a connection holds, are sent to the end
        as long as the client takes some every ``kept_idle_s``; the others for up to
        ``drain_s``."""
        loop, thread = self._loop, self._thread
        if loop is None or thread is None:
            return self.stats
        now = time.monotonic()
        deadline, idle_since = now + drain_s, now
        progress: tuple[int, int] | None = None
        while True:
            clients = [c for c in list(self._clients) if not c.cut]
            held = sum(self._buffered(c) for c in clients)
            if not held and not any(c.waiting for c in clients):
                break
            now = time.monotonic()
            if held or any(c.kept for c in clients):
                state = (sum(c.total_sent for c in clients), held)
                if state != progress:
                    progress, idle_since = state, now
                elif now - idle_since >= kept_idle_s:
                    break  # a client that takes nothing: it keeps what it was not sent
            elif now >= deadline:
                break
            time.sleep(0.01)
        self._close_timeout_s = kept_idle_s
        if self._stopping is not None:
            with contextlib.suppress(RuntimeError):  # the loop ended already
                loop.call_soon_threadsafe(self._stopping.set)
        thread.join(5.0 + kept_idle_s)
        self._loop = self._thread = None
        for client in list(self._clients):
            self._retire(client)
        return self.stats

    def _buffered(self, client: _Client) -> int:
        """Bytes the client's connection holds, not yet taken by the system."""
        ws = self._sockets.get(client)
        transport = None if ws is None else ws.transport
        return 0 if transport is None else int(transport.get_write_buffer_size())

    def __enter__(self) -> LiveServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the server's thread ------------------------------------------------------------
    async def _main(self, ready: threading.Event, failure: list[str]) -> None:
        from websockets.asyncio.server import serve

        self._stopping = asyncio.Event()
        try:
            server = await serve(
                self._connection,
                self.host,
                self.port,
                subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
                compression=None,
                max_size=1 << 20,
                close_timeout=1.0,
            )
        except OSError as exc:
            reasons = {errno.EADDRINUSE: "the port is in use", errno.EADDRNOTAVAIL: "no such host"}
            failure.append(reasons.get(exc.errno or 0, exc.strerror or str(exc)))
            ready.set()
            return
        if self.port == 0:  # a free port, chosen by the system (tests)
            self.port = server.sockets[0].getsockname()[1]
        ready.set()
        async with server:
            await self._stopping.wait()
            for ws in list(self._sockets.values()):  # (the closing handshake comes after
                ws.close_timeout = self._close_timeout_s  # what a slow client still reads)
            server.close(close_connections=True)

    async def _connection(self, ws: Any) -> None:
        if len(self._clients) >= self.max_clients:
            self.stats.refused += 1
            await ws.close(1013, "too many clients")
            return
        client = _Client(len(self.channels), deque(maxlen=self.backlog))
        sock = ws.transport.get_extra_info("socket")
        if sock is not None:  # what the system holds for a client, bounded too
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.write_limit)
        self._clients.add(client)
        self._sockets[client] = ws
        self.stats.clients += 1
        pump = asyncio.create_task(self._pump(ws, client))
        try:
            await ws.send(
                json.dumps(
                    {
                        "op": "serverInfo",
                        "name": self.name,
                        "capabilities": [],
                        "supportedEncodings": [],
                        "metadata": {},
                        "sessionId": self._session,
                    }
                )
            )
            await ws.send(
                json.dumps({"op": "advertise", "channels": [c.advertised() for c in self.channels]})
            )
            async for message in ws:
                if isinstance(message, str):
                    error = self._request(client, message)
                    if error is not None:
                        await ws.send(json.dumps({"op": "status", "level": 1, "message": error}))
        except Exception:  # noqa: BLE001 - a client's connection ends, the server goes on
            pass
        finally:
            pump.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await pump
            self._retire(client)

    def _retire(self, client: _Client) -> None:
        if client not in self._clients:
            return
        self._clients.discard(client)
        self._sockets.pop(client, None)
        self._route()
        stats = self.stats
        for channel in self.channels:
            published, sent = client.published[channel.id], client.sent[channel.id]
            if not published:
                continue
            topic = channel.topic
            stats.sent_by_topic[topic] = stats.sent_by_topic.get(topic, 0) + sent
            stats.dropped_by_topic[topic] = (
                stats.dropped_by_topic.get(topic, 0) + published - sent  # lost, or never sent
            )
            stats.sent += sent
            stats.dropped += published - sent
        client.queue.clear()
        client.kept.clear()
        client.held = None

    def _request(self, client: _Client, text: str) -> str | None:
        """A client's JSON request; what was wrong with it, or None."""
        try:
            request = json.loads(text)
            op = request["op"]
            if op == "subscribe":
                for s in request["subscriptions"]:
                    sid, cid = int(s["id"]), int(s["channelId"])
                    if cid not in self._by_id:
                        return f"subscribe: no channel {cid}"
                    client.subscriptions[sid] = cid
            elif op == "unsubscribe":
                for sid in request["subscriptionIds"]:
                    client.subscriptions.pop(int(sid), None)
            else:
                return None  # requests of capabilities this server does not advertise
        except (ValueError, KeyError, TypeError) as exc:
            return f"malformed request: {exc}"
        finally:
            self._route()
        return None

    def _route(self) -> None:
        targets: dict[str, list[tuple[_Client, int, int, int, int]]] = {}
        for client in self._clients:
            for sid, cid in client.subscriptions.items():
                period, tolerance = self._bucket[cid]
                targets.setdefault(self._by_id[cid].topic, []).append(
                    (client, sid, cid, period, tolerance)
                )
        self._targets = {topic: tuple(pairs) for topic, pairs in targets.items()}

    async def _pump(self, ws: Any, client: _Client) -> None:
        """Send the client's queues every ``send_every_s``: the frames of a batch in one
        write to the connection's transport (written here, not by ``ws.send`` a message
        at a time: the server's thread holds the interpreter for microseconds, not for
        a millisecond, so the loop's thread is not kept from it). Nothing is written
        while the transport holds ``write_limit`` bytes a client has not taken."""
        frame, sent = _frame, client.sent
        while True:
            await asyncio.sleep(self.send_every_s)
            transport = ws.transport
            if transport.is_closing() or transport.get_write_buffer_size() > self.write_limit:
                continue
            frames = []
            for _, subscription, channel, log_time_ns, data in client.take(self.send_limit):
                frames.append(frame(subscription, log_time_ns, data))
                sent[channel] += 1
            if frames:
                transport.write(b"".join(frames))


def _frame(subscription: int, log_time_ns: int, data: bytes) -> bytes:
    """One Message Data of the protocol as a WebSocket binary frame (RFC 6455, section
    5.2: FIN, opcode 2, the payload length in 7, 16 or 64 bits; a server's frames are
    not masked)."""
    payload_size = _MESSAGE_DATA.size + len(data)
    if payload_size < 126:
        head = bytes((0x82, payload_size))
    elif payload_size < 1 << 16:
        head = _LENGTH16.pack(0x82, 126, payload_size)
    else:
        head = _LENGTH64.pack(0x82, 127, payload_size)
    return head + _MESSAGE_DATA.pack(1, subscription, log_time_ns) + data
