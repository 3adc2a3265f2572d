"""The shell around the core: the bridge loop, its clocks and flight controllers."""

from vsqp_link.hil.bridge import (
    Bridge,
    FlightController,
    LoopTiming,
    RunOutcome,
    SimulatedClock,
    Sink,
    WallClock,
)
from vsqp_link.hil.loopback import LoopbackFlightController

__all__ = [
    "Bridge",
    "FlightController",
    "LoopTiming",
    "LoopbackFlightController",
    "RunOutcome",
    "SimulatedClock",
    "Sink",
    "WallClock",
]
