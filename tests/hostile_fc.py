"""A flight controller that lies, for the bridge to survive (``python hostile_fc.py URL
SEED``): written from MAVLink's message definitions with pymavlink, not from the
bridge's code.

It acknowledges every command and reference (so the bridge connects and flies), and
answers each ``HIL_SENSOR`` with one of: good controls, NaN, infinities, 1e30, a time
in the future, a time in the past, controls beyond their range; between the answers it
floods the link at about 10,000 frames a second: answers with random times, frames of
other system ids, ``STATUSTEXT``, frames cut short (a wrong length), garbage bytes,
``MAV_CMD_SET_MESSAGE_INTERVAL`` with parameters that are no numbers.
It prints "hostile fc: serving" once listening, and stops on SIGTERM.
"""

from __future__ import annotations

import os
import random
import signal
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

HOSTILE = [float("nan"), float("inf"), float("-inf"), 1e30, -1e30]


def main() -> None:
    url, seed = sys.argv[1], int(sys.argv[2])
    rng = random.Random(seed)
    conn = mavutil.mavlink_connection(url, source_system=1, source_component=1, dialect="common")
    mav = mavlink.MAVLink(None, 1, 1)
    strangers = [mavlink.MAVLink(None, s, 1) for s in (2, 3, 7, 42)]
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    print("hostile fc: serving", file=sys.stderr, flush=True)
    hover = [0.45] * 4 + [0.0] * 12
    last_flood = time.monotonic()

    def send(m, sender=mav) -> None:
        conn.write(bytes(m.pack(sender)))
        sender.seq = (sender.seq + 1) % 256

    while not stop:
        m = conn.recv_match(blocking=True, timeout=0.01)
        if m is not None:
            name = m.get_type()
            if name == "COMMAND_LONG":
                send(mav.command_ack_encode(m.command, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 255, 0))
            elif name == "DEBUG_FLOAT_ARRAY":
                ms = (m.time_usec // 1000) & 0xFFFFFFFF
                send(mav.named_value_int_encode(ms, b"VSQP_RACK", m.array_id))
            elif name == "HIL_SENSOR":
                t = m.time_usec
                kind = rng.randrange(8)
                controls = list(hover)
                if kind == 1:
                    controls[rng.randrange(4)] = rng.choice(HOSTILE)
                elif kind == 2:
                    controls = [rng.choice(HOSTILE)] * 16
                elif kind == 3:
                    t += rng.randrange(1, 10**9)  # the future
                elif kind == 4:
                    t = max(0, t - rng.randrange(1, 10**6))  # the past
                elif kind == 5:
                    controls[rng.randrange(4)] = rng.uniform(-50, 50)  # beyond the range
                send(mav.hil_actuator_controls_encode(t, controls, 128, 0))
        now = time.monotonic()
        n = int((now - last_flood) * 10_000)  # 10,000 frames a second
        if n:
            last_flood = now
            for _ in range(min(n, 500)):
                kind = rng.randrange(7)
                if kind == 0:
                    t = rng.randrange(0, 2**40)
                    controls = [rng.choice([*HOSTILE, 0.5])] * 16
                    send(mav.hil_actuator_controls_encode(t, controls, 128, 0))
                elif kind == 1:
                    s = rng.choice(strangers)
                    send(s.hil_actuator_controls_encode(rng.randrange(2**40), hover, 128, 0), s)
                elif kind == 2:
                    send(mav.statustext_encode(rng.randrange(8), b"flooding"))
                elif kind == 3:
                    frame = bytes(mav.heartbeat_encode(2, 0, 0, 0, 0).pack(mav))
                    conn.write(frame[: rng.randrange(1, len(frame))])  # cut short
                elif kind == 4:
                    conn.write(rng.randbytes(rng.randrange(1, 64)))
                elif kind == 5:
                    send(mav.heartbeat_encode(2, 0, 0x80, 1, 4))
                else:  # a request the bridge takes values from, with values that are none
                    v = rng.choice(HOSTILE)
                    command = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
                    send(mav.command_long_encode(255, 0, command, 0, v, v, 0, 0, 0, 0, 0))


if __name__ == "__main__":
    main()
