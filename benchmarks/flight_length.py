"""What ``single_vehicle_steps_per_s`` is made of: a flight's steps and its setup.

``vsqp-link bench`` times a single vehicle on the batch's flight, 0.4 s of yaw step
(200 control ticks), so its figure holds the flight's setup (the controller's design,
the plant's and the step observer's state, the compiled tick's binding) as well as its
steps. ``python benchmarks/flight_length.py`` flies one vehicle on 0.4, 4 and 40 s of
the same step (the best of ten flights each, as the bench takes) and prints steps per
second for each, and the least-squares line through the three: microseconds a step
and milliseconds a flight.
"""

from __future__ import annotations

import time

import numpy as np

from vsqp_link.airframe import default_airframe
from vsqp_link.control import ControllerConfig, ControllerKind, LawConfig
from vsqp_link.hil.bridge import Bridge
from vsqp_link.hil.loopback import LoopbackFlightController
from vsqp_link.timeline import Step, Timeline

DURATIONS_S = (0.4, 4.0, 40.0)
FLIGHTS = 10


def best_flight(duration_s: float) -> tuple[int, float]:
    """Ticks of a single vehicle's flight of ``duration_s``, and its best wall time [s]."""
    airframe = default_airframe()
    configs = {ControllerKind.ANDI: ControllerConfig(LawConfig(kind=ControllerKind.ANDI))}
    timeline = Timeline("yaw", duration_s, (Step("r_dot", 1.0, 0.1, 0.3),))
    Bridge(airframe).fly(LoopbackFlightController(airframe, configs), ControllerKind.ANDI, timeline)
    best, ticks = float("inf"), 0
    for _ in range(FLIGHTS):
        bridge = Bridge(airframe, batch=1)
        fc = LoopbackFlightController(airframe, configs)
        t0 = time.perf_counter()
        bridge.fly(fc, ControllerKind.ANDI, timeline)
        best = min(best, time.perf_counter() - t0)
        ticks = bridge.timing.ticks
    return ticks, best


if __name__ == "__main__":
    flights = [best_flight(d) for d in DURATIONS_S]
    for d, (ticks, wall) in zip(DURATIONS_S, flights, strict=True):
        rate = ticks / wall / 1e3
        print(f"{d:5.1f} s: {ticks:6d} steps in {wall * 1e3:7.3f} ms, {rate:6.0f} k/s")
    per_step, setup = np.polyfit([t for t, _ in flights], [w for _, w in flights], 1)
    print(f"a step {per_step * 1e6:.3f} us, a flight's setup {setup * 1e3:.3f} ms")
