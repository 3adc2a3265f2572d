"""The live view: the log's channels streamed over the Foxglove WebSocket protocol.

The protocol is ``foxglove.websocket.v1`` (the specification: ``docs/spec.md`` of
github.com/foxglove/ws-protocol). On connection the server sends ``serverInfo`` and
``advertise`` (JSON text: each channel's topic, message encoding and schema, the log's
own); a client subscribes to channels by id; each message of a subscribed channel then
goes to it as one binary frame: opcode 1, the subscription id (uint32), the log time
(uint64, ns; simulation time, as in the log), and the message's bytes as the log holds
them. Foxglove decodes them with the advertised schemas, as it decodes the log.

The loop never waits for a client. :meth:`LiveServer.publish` appends the message to
the queue of each client subscribed to its channel, which holds ``backlog`` messages:
a full one drops its oldest, and what a client was not sent is counted (published
minus sent): a slow or stalled client loses messages, the loop loses no tick, and
memory stays bounded (``backlog`` messages and the socket's buffers per client,
``max_clients`` clients). A thread with its own asyncio loop sends the queues every
``send_every_s``, at most ``send_limit`` messages a client each time, in one write (a
run faster than real time streams more than a view can show: the rest is counted as
dropped, not sent at the cost of the loop's time).
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import json
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from vsqp_link.errors import ConfigError

__all__ = ["SUBPROTOCOL", "LiveChannel", "LiveServer", "LiveStats", "parse_address"]

SUBPROTOCOL = "foxglove.websocket.v1"
DEFAULT_ADDRESS = "127.0.0.1:8765"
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

    def as_json(self) -> dict[str, Any]:
        return {
            "address": self.address,
            "clients": self.clients,
            "sent": self.sent,
            "dropped": self.dropped,
            "refused": self.refused,
        }

    def describe(self) -> str:
        if not self.clients:
            return f"live view on ws://{self.address}: no client connected"
        lost = (
            f", {self.dropped:,} not delivered (a client slower than the loop)"
            if self.dropped
            else ", none lost"
        )
        plural = "s" if self.clients != 1 else ""
        return f"live view on ws://{self.address}: {self.clients} client{plural}, " + (
            f"{self.sent:,} messages sent{lost}"
        )


@dataclass(eq=False)
class _Client:
    queue: deque[tuple[int, int, bytes]]
    """At most ``backlog`` messages: appending to a full queue drops its oldest."""
    subscriptions: dict[int, int] = field(default_factory=dict)
    """Subscription id -> channel id."""
    published: int = 0
    """Messages put in the queue (by the loop's thread)."""
    sent: int = 0
    """Messages taken from it and handed to the connection (by the server's thread);
    every other message published was dropped."""


class LiveServer:
    """A Foxglove WebSocket server for the channels of one log.

    Parameters
    ----------
    channels : list of (topic, encoding, schema name, schema encoding, schema text)
        The log's channels (``McapRecorder.channel_descriptions``).
    host, port : where to listen (loopback unless a host is given).
    backlog : messages kept per client before the oldest is dropped.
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
    ) -> None:
        self.channels = [LiveChannel(i + 1, *c) for i, c in enumerate(channels)]
        self._by_id = {c.id: c for c in self.channels}
        self.host, self.port = host, port
        self.backlog = backlog
        self.max_clients = max_clients
        self.send_every_s = send_every_s
        self.send_limit = send_limit
        self.write_limit = write_limit
        self.name = name
        self.stats = LiveStats()
        self._clients: set[_Client] = set()
        self._targets: dict[str, tuple[tuple[_Client, int], ...]] = {}
        """Topic -> the (client, subscription id) pairs it goes to; replaced whole by
        the server's thread, read by :meth:`publish` without a lock."""
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stopping: asyncio.Event | None = None
        self._session = str(time.time_ns())

    # -- the loop's side ----------------------------------------------------------------
    def publish(self, topic: str, log_time_ns: int, data: bytes) -> None:
        """Queue one message of ``topic`` for the clients subscribed to it; never waits."""
        targets = self._targets.get(topic)
        if targets:
            for client, subscription in targets:
                client.published += 1  # a full queue drops its oldest as this one goes in
                client.queue.append((subscription, log_time_ns, data))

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

    def close(self, drain_s: float = 0.5) -> LiveStats:
        """Send what the queues hold (for up to ``drain_s``), close every connection,
        stop; the figures of the session."""
        loop, thread = self._loop, self._thread
        if loop is None or thread is None:
            return self.stats
        deadline = time.monotonic() + drain_s
        while time.monotonic() < deadline and any(c.queue for c in list(self._clients)):
            time.sleep(0.01)
        if self._stopping is not None:
            with contextlib.suppress(RuntimeError):  # the loop ended already
                loop.call_soon_threadsafe(self._stopping.set)
        thread.join(5.0)
        self._loop = self._thread = None
        for client in list(self._clients):
            self._retire(client)
        return self.stats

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
            server.close(close_connections=True)

    async def _connection(self, ws: Any) -> None:
        if len(self._clients) >= self.max_clients:
            self.stats.refused += 1
            await ws.close(1013, "too many clients")
            return
        client = _Client(deque(maxlen=self.backlog))
        self._clients.add(client)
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
        self._route()
        self.stats.sent += client.sent
        self.stats.dropped += client.published - client.sent  # lost, or never sent
        client.queue.clear()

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
        targets: dict[str, list[tuple[_Client, int]]] = {}
        for client in self._clients:
            for sid, cid in client.subscriptions.items():
                targets.setdefault(self._by_id[cid].topic, []).append((client, sid))
        self._targets = {topic: tuple(pairs) for topic, pairs in targets.items()}

    async def _pump(self, ws: Any, client: _Client) -> None:
        """Send the client's queue every ``send_every_s``: the frames of a batch in one
        write to the connection's transport (written here, not by ``ws.send`` a message
        at a time: the server's thread holds the interpreter for microseconds, not for
        a millisecond, so the loop's thread is not kept from it). Nothing is written
        while the transport holds ``write_limit`` bytes a client has not taken."""
        queue, frame = client.queue, _frame
        while True:
            await asyncio.sleep(self.send_every_s)
            transport = ws.transport
            if transport.is_closing() or transport.get_write_buffer_size() > self.write_limit:
                continue
            frames = []
            for _ in range(min(len(queue), self.send_limit)):
                try:
                    frames.append(frame(*queue.popleft()))
                except IndexError:
                    break
            if frames:
                client.sent += len(frames)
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
