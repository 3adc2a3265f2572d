"""The live view's cost to the loop; run by ``vsqp-link bench`` (``loop``, ``hil``).

- ``live_stalled_client_x_realtime``: ``sim_x_realtime``'s loop (loopback, recording,
  the built-in ``yaw-step`` for each law) streaming live to a client that subscribed to
  every channel and never reads, measured in the same run beside the loop without a
  live view (five passes each, interleaved, medians); ``live_stalled_vs_none`` their ratio, and
  ``live_stalled_dropped`` the messages the client lost;
- ``live_client_p99_period_error_ms`` (``hil``): the real-time loop's p99 period
  error with a client connected that reads everything, beside
  ``realtime_p99_period_error_ms`` without one.
"""

from __future__ import annotations

import contextlib
import json
import socket
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from typing import Any

from vsqp_link.logs.live import SUBPROTOCOL, LiveServer
from vsqp_link.logs.recorder import channel_descriptions


@contextlib.contextmanager
def stalled_client(port: int) -> Iterator[Any]:
    """A client that connects, subscribes to every channel and never reads again (a
    small receive buffer: the socket fills soon)."""
    from websockets.sync.client import connect

    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", port))
    with connect(
        f"ws://127.0.0.1:{port}",
        sock=sock,
        subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
        max_queue=1,
        ping_interval=None,
        close_timeout=0.5,
    ) as ws:
        ws.recv(timeout=5)  # serverInfo
        channels = json.loads(ws.recv(timeout=5))["channels"]
        subs = [{"id": i, "channelId": c["id"]} for i, c in enumerate(channels)]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        yield ws


_READER = textwrap.dedent(
    """
    import json, sys
    from websockets.sync.client import connect
    with connect(sys.argv[1], subprotocols=["foxglove.websocket.v1"]) as ws:
        ws.recv()
        channels = json.loads(ws.recv())["channels"]
        subs = [{"id": i, "channelId": c["id"]} for i, c in enumerate(channels)]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        print("subscribed", flush=True)
        n = 0
        try:
            for message in ws:
                n += 1
        except Exception:
            pass
    print(n, flush=True)
    """
)


@contextlib.contextmanager
def reading_client(port: int) -> Iterator[subprocess.Popen[str]]:
    """A client in its own process that subscribes to every channel and reads all."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _READER, f"ws://127.0.0.1:{port}"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        proc.stdout.readline()  # subscribed
        yield proc
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def server(n_actuators: int) -> LiveServer:
    """A live view on a free loopback port, listening."""
    return LiveServer(channel_descriptions(n_actuators), "127.0.0.1", 0).start()
