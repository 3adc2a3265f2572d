"""Every flight controller, clock and sink the loop takes has all of its protocol: the
bridge calls each member without asking whether it is there."""

from __future__ import annotations

import inspect
import typing

import pytest

from vsqp_link.cli.hil import _HilStatus
from vsqp_link.hil.bridge import (
    Clock,
    FlightController,
    SimulatedClock,
    Sink,
    WallClock,
    WholeTickSink,
)
from vsqp_link.hil.loopback import LoopbackFlightController
from vsqp_link.hil.mavlink_fc import MavlinkFlightController
from vsqp_link.hil.motorbench import MotorBench
from vsqp_link.hil.px4 import Px4FlightController
from vsqp_link.hil.trace import Trace
from vsqp_link.logs.recorder import McapRecorder

IMPLEMENTATIONS = [
    (FlightController, LoopbackFlightController),
    (FlightController, MavlinkFlightController),
    (FlightController, Px4FlightController),
    (FlightController, MotorBench),
    (Clock, SimulatedClock),
    (Clock, WallClock),
    (Sink, McapRecorder),
    (Sink, Trace),
    (Sink, WholeTickSink),
    (Sink, _HilStatus),
]


def _members(protocol: type) -> tuple[dict[str, object], set[str]]:
    """The protocol's methods and its declared attributes."""
    methods = {
        name: f
        for name, f in vars(protocol).items()
        if inspect.isfunction(f) and not name.startswith("_")
    }
    return methods, set(typing.get_type_hints(protocol))


def _parameters(f: object) -> list[str] | None:
    """The parameters after ``self``; None when it takes ``*args``."""
    params = list(inspect.signature(f).parameters.values())[1:]  # type: ignore[arg-type]
    if any(p.kind is inspect.Parameter.VAR_POSITIONAL for p in params):
        return None
    return [p.name for p in params]


@pytest.mark.parametrize(
    ("protocol", "cls"), IMPLEMENTATIONS, ids=[c.__name__ for _, c in IMPLEMENTATIONS]
)
def test_each_implementation_has_its_whole_protocol(protocol, cls):
    methods, attributes = _members(protocol)
    assert methods or attributes
    for name, declared in methods.items():
        implemented = getattr(cls, name, None)
        assert callable(implemented), f"{cls.__name__} has no {name}()"
        params = _parameters(implemented)
        if params is not None:  # (a sink that ignores a tick's values takes *args)
            assert params == _parameters(declared), f"{cls.__name__}.{name}{params}"
    hints = typing.get_type_hints(cls)
    for name in attributes:
        assert hasattr(cls, name) or name in hints, f"{cls.__name__} does not declare {name}"


def test_the_protocols_declare_what_the_loop_reads():
    """The members the bridge and the sessions use (once read through getattr)."""
    fc_methods, fc_attributes = _members(FlightController)
    assert {"select", "set_armed", "exchange"} <= set(fc_methods)
    assert "answers_in_wire_units" in fc_attributes
    sink_methods, _ = _members(Sink)
    assert {"marker", "record_plant", "record_command"} <= set(sink_methods)
    _, clock_attributes = _members(Clock)
    assert {"late_ticks", "times"} <= clock_attributes
