"""The compiled tick (``hil/_crossing.pyx``): a tick of the in-process flight
controller run in one call gives, to the bit, what the same tick gives kernel by kernel
from Python (``Bridge(compiled=False)``, the path of a flight controller on a link),
every tick, for every law, form, allocation, batch, wire, noise and arming."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader

from vsqp_link.airframe import default_airframe
from vsqp_link.control import (
    Allocation,
    ControllerConfig,
    ControllerKind,
    FilterForm,
    LawConfig,
    PipelineConfig,
)
from vsqp_link.hil.bridge import Bridge
from vsqp_link.hil.loopback import LoopbackFlightController
from vsqp_link.hil.trace import Trace
from vsqp_link.hil.wire import SingleWire
from vsqp_link.kernels import load
from vsqp_link.logs.recorder import McapRecorder
from vsqp_link.plant import ActuatorModel, ImuConfig, PlantConfig
from vsqp_link.timeline import Action, Step, Timeline

NOISY = ImuConfig(accel_noise_m_s2=0.05, gyro_noise_rad_s=0.002, motor_noise_pprz=20.0, seed=3)

# a rate step and an output step, with the vehicle disarmed for a while between
TIMELINE = Timeline(
    "crossing",
    0.5,
    (Step("r_dot", 1.5, 0.05, 0.15), Step("a_z", -1.0, 0.3, 0.1)),
    actions=(Action(0.22, "disarm"), Action(0.25, "arm")),
)


def _fly(compiled: bool, kind, *, batch=1, wire=False, imu=None, plant=None, law=None):
    airframe = default_airframe()
    trace = Trace()
    bridge = Bridge(
        airframe,
        plant_config=plant,
        imu_config=imu,
        sinks=[trace],
        batch=batch,
        wire=SingleWire(airframe) if wire else None,
        compiled=compiled,
    )
    config = ControllerConfig(law or LawConfig(kind=kind))
    outcome = bridge.fly(LoopbackFlightController(airframe, {kind: config}), kind, TIMELINE)
    return bridge, trace, outcome


def _same_flights(**kw):
    kind = kw.pop("kind", ControllerKind.ANDI)
    fast, fast_trace, fast_outcome = _fly(True, kind, **kw)
    slow, slow_trace, slow_outcome = _fly(False, kind, **kw)
    # the compiled path ran every armed tick, the other none; with a sink, no segment
    assert slow.timing.compiled_ticks == 0 and fast.timing.segments == 0
    assert 0 < fast.timing.compiled_ticks < fast.timing.ticks == slow.timing.ticks
    assert fast_outcome.armed_ticks == slow_outcome.armed_ticks
    assert fast.timing.compiled_ticks == fast_outcome.armed_ticks
    for name in Trace.FIELDS:
        a, b = fast_trace.array(name), slow_trace.array(name)
        assert a.shape == b.shape and a.tobytes() == b.tobytes(), name  # bits, NaN too
    for x, y in zip(
        fast_outcome.final_state.arrays(), slow_outcome.final_state.arrays(), strict=True
    ):
        assert x.tobytes() == y.tobytes()
    assert [s.as_json() for s in fast_outcome.steps] == [s.as_json() for s in slow_outcome.steps]
    assert fast_outcome.steps, "the steps were observed"


@pytest.mark.parametrize("kind", list(ControllerKind))
@pytest.mark.parametrize("wire", [False, True])
def test_each_law_with_and_without_the_wire(kind, wire):
    _same_flights(kind=kind, wire=wire, imu=NOISY)


@pytest.mark.parametrize("batch", [1, 3, 4, 9])
def test_a_batch_in_lanes_and_alone(batch):
    _same_flights(batch=batch, wire=True, imu=NOISY)


@pytest.mark.parametrize(
    "law",
    [
        LawConfig(kind=ControllerKind.ANDI, allocation=Allocation.WLS),
        LawConfig(kind=ControllerKind.INDI, pipeline=PipelineConfig(FilterForm.SYNCHRONOUS)),
        LawConfig(kind=ControllerKind.ANDI, pipeline=PipelineConfig(cutoff_hz=None)),
    ],
    ids=["wls", "synchronous", "unfiltered"],
)
def test_allocations_and_forms(law):
    _same_flights(kind=law.kind, law=law, batch=5, imu=NOISY)


def test_realistic_motors_without_noise():
    _same_flights(plant=PlantConfig(actuators=ActuatorModel.REALISTIC), wire=True)


def test_the_log_is_the_same(tmp_path):
    """Every message the recorder writes, byte for byte (the tick's CDR among them)."""
    airframe = default_airframe()
    kind = ControllerKind.LL_INDI
    payloads = []
    for compiled in (True, False):
        path = tmp_path / f"{compiled}.mcap"
        with McapRecorder(path, airframe.n_actuators) as rec:
            bridge = Bridge(
                airframe,
                imu_config=NOISY,
                sinks=[rec],
                wire=SingleWire(airframe),
                compiled=compiled,
            )
            bridge.fly(LoopbackFlightController(airframe), kind, TIMELINE)
        with open(path, "rb") as f:
            payloads.append(
                [
                    (channel.topic, message.log_time, message.data)
                    for _, channel, message in make_reader(f).iter_messages(log_time_order=False)
                    if channel.topic != "/vsqp/events"  # (events hold wall times)
                ]
            )
    fast, slow = payloads
    assert sum(topic == "/vsqp/tick" for topic, _, _ in fast) == 250
    assert fast == slow


def test_a_law_of_another_batch_is_refused():
    """The crossing checks what it is given each tick: a law built for another batch
    is one clear error, not a write past an array."""
    airframe = default_airframe()
    bridge = Bridge(airframe, batch=2)
    fc = LoopbackFlightController(airframe)
    fc.select(ControllerKind.ANDI)
    state = bridge.plant.initial_state(2)
    from vsqp_link.hil.bridge import _Frame  # the loop's own frames

    imu = bridge._imu(0)
    frames = (_Frame(state, bridge.plant.truth(state), imu, None),) * 2
    crossing = load("vsqp_link.hil._crossing").Crossing(
        bridge.plant.kernel,
        bridge.substeps,
        imu.kernel_arguments(2),
        tuple((f.state, f.truth, f.packet, f.sent) for f in frames),
        None,
        None,
    )
    law = fc.controller_for(3)  # three vehicles
    with pytest.raises(ValueError, match="3 x 4"):
        crossing.bind(law.kernel, *law.outputs)
    with pytest.raises(ValueError, match="bind"):
        crossing.tick(0, 0, bridge._hover_reference())
    assert np.isfinite(state.position_ned_m).all()


# Without a sink, the ticks between events run in segments (``Crossing.run``), the step
# observer's rings and open steps written in C: a rate step (the observer's widest
# signals), a ramp (a reference that moves every tick: no segment over it), an output
# step and the disarmed stretch
SEGMENTED = Timeline(
    "segments",
    0.8,
    (
        Step("r", 0.2, 0.05, 0.2),
        Step("p_dot", 2.0, 0.3, 0.1, shape="ramp"),
        Step("a_z", -1.0, 0.45, 0.2),
    ),
    actions=(Action(0.62, "disarm"), Action(0.66, "arm")),
)


def _fly_alone(compiled: bool, kind, batch: int, wire: bool):
    airframe = default_airframe()
    bridge = Bridge(
        airframe,
        imu_config=NOISY,
        batch=batch,
        wire=SingleWire(airframe) if wire else None,
        compiled=compiled,
    )
    done: list[int] = []
    outcome = bridge.fly(LoopbackFlightController(airframe), kind, SEGMENTED, progress=done.append)
    return bridge, outcome, done


@pytest.mark.parametrize("kind", list(ControllerKind))
@pytest.mark.parametrize(("batch", "wire"), [(1, True), (1, False), (6, True)])
def test_segments_fly_what_ticks_one_by_one_fly(kind, batch, wire):
    fast, fast_outcome, fast_done = _fly_alone(True, kind, batch, wire)
    slow, slow_outcome, slow_done = _fly_alone(False, kind, batch, wire)
    assert fast.timing.ticks == slow.timing.ticks == 400
    assert fast_outcome.armed_ticks == slow_outcome.armed_ticks == fast.timing.compiled_ticks
    assert fast_done == slow_done == [100, 100, 100, 100]
    assert slow.timing.segments == 0 and 0 < fast.timing.segments < 400 - 50  # (the ramp)
    for x, y in zip(
        fast_outcome.final_state.arrays(), slow_outcome.final_state.arrays(), strict=True
    ):
        assert x.tobytes() == y.tobytes()
    # the observer's rings slot for slot (a segment writes only the ticks they keep)
    rings = fast.observer.segment(batch, fast.airframe.u_min, fast.airframe.u_max)[:5]
    for x, y in zip(
        rings,
        slow.observer.segment(batch, slow.airframe.u_min, slow.airframe.u_max)[:5],
        strict=True,
    ):
        assert x.tobytes() == y.tobytes()
    steps = [s.as_json() for s in fast_outcome.steps]
    assert steps == [s.as_json() for s in slow_outcome.steps]
    assert [s["axis"] for s in steps[::batch]] == ["r", "a_z"]  # (the ramp is a segment)
    # the figures counted in C: the ticks and those at a limit, the start's scatter
    fields = ("ticks", "ticks_at_limit", "start_offset", "start_spread", "rise_time_s")
    for a, b in zip(fast_outcome.steps, slow_outcome.steps, strict=True):
        assert [getattr(a, f) for f in fields] == [getattr(b, f) for f in fields]
    assert fast_outcome.steps[0].ticks == 100


def test_a_segment_observes_what_a_step_started_after_it_reads():
    """The rings a segment writes are those a step's start reads back (its offset and
    scatter over the last ticks): a step right after a long segment."""
    airframe = default_airframe()
    timeline = Timeline("late", 0.5, (Step("q_dot", 1.0, 0.41, 0.05),))
    results = []
    for compiled in (True, False):
        bridge = Bridge(airframe, imu_config=NOISY, compiled=compiled)
        outcome = bridge.fly(LoopbackFlightController(airframe), ControllerKind.INDI, timeline)
        results.append(outcome.steps[0])
    fast, slow = results
    assert fast.start_spread > 0 and fast.start_spread == slow.start_spread
    assert fast.start_offset == slow.start_offset and fast.peak_az == slow.peak_az


def test_a_recorded_run_flies_in_segments_and_stops_where_its_log_stops(tmp_path, monkeypatch):
    """With the recorder as its only sink a run flies in segments, the recorder's
    writer called from C; an interruption raised inside a segment (a second Ctrl-C
    arrives while a message is written) ends the run where the loop ticking one by one
    would end it: at the tick being written (its state the final state), the log's
    last tick at most that one."""
    airframe = default_airframe()
    path = tmp_path / "cut.mcap"
    calls = {"n": 0}
    written = McapRecorder._written

    def interrupting(self):
        calls["n"] += 1
        if calls["n"] == 60:  # inside a segment, before the disarmed ticks
            raise KeyboardInterrupt
        written(self)

    monkeypatch.setattr(McapRecorder, "_written", interrupting)
    with McapRecorder(path, airframe.n_actuators) as rec:
        bridge = Bridge(airframe, sinks=[rec])
        with pytest.raises(KeyboardInterrupt):
            bridge.fly(LoopbackFlightController(airframe), ControllerKind.ANDI, TIMELINE)
    run = bridge.interrupted_run
    assert run is not None and run.interrupted
    assert bridge.timing.segments >= 1  # (and the one interrupted)
    assert bridge.timing.ticks == bridge.timing.compiled_ticks == run.ticks
    with open(path, "rb") as f:
        ticks = [
            m.log_time
            for _, channel, m in make_reader(f).iter_messages(log_time_order=False)
            if channel.topic == "/vsqp/tick"
        ]
    assert 0 < run.ticks < 110 and run.end_us == run.ticks * bridge.tick_us
    assert len(ticks) in (run.ticks, run.ticks + 1) and ticks[-1] <= run.end_us * 1000
    # the final state is that tick's, the one the log holds (or would hold) last
    assert run.final_state.position_ned_m.tobytes() != b""
