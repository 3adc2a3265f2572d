"""The bridge loop's clocks (``hil/bridge.py``): as fast as it can, or paced to the
wall, counting what it could not keep up with."""

from __future__ import annotations

import numpy as np
import pytest

from vsqp_link.cli import main


def test_wall_clock_paces_each_tick_and_counts_late_ones():
    from vsqp_link.hil.bridge import WallClock

    wall = [100.0]
    slept = []

    def sleep(s):
        slept.append(s)
        wall[0] += s

    clock = WallClock(tolerance_s=0.002, now=lambda: wall[0], sleep=sleep)
    clock.start(5.0)
    wall[0] += 0.0005  # the tick's work took 0.5 ms of a 2 ms tick
    clock.wait_until(5.002)
    assert slept == [pytest.approx(0.0015)]
    wall[0] += 0.010  # a slow tick: 10 ms for the next 2 ms
    overruns = []
    clock.on_overrun = lambda t, behind: overruns.append((t, behind))
    clock.wait_until(5.004)
    assert len(slept) == 1 and clock.late_ticks == 1
    assert overruns == []  # 8 ms behind is late, not an overrun (0.5 s)
    wall[0] += 0.6
    clock.wait_until(5.006)
    clock.wait_until(5.008)
    # told once, with how far behind: 612 ms of wall since the start against 6 ms of ticks
    assert overruns == [(5.006, pytest.approx(0.612 - 0.006))]


def test_wall_clock_polls_the_last_of_its_wait_and_sleeps_the_rest():
    from vsqp_link.hil.bridge import WallClock

    wall = [100.0]
    slept = []

    def now():  # each reading of the clock takes 10 us of wall time
        wall[0] += 1e-5
        return wall[0]

    def sleep(s):
        slept.append(s)
        wall[0] += s

    clock = WallClock(tolerance_s=0.002, now=now, sleep=sleep, spin_s=0.0002)
    clock.start(5.0)
    start = wall[0]
    wall[0] += 0.0005  # the tick's work: 0.5 ms of 2 ms
    clock.wait_until(5.002)
    # slept all but the spin, then read the clock until the tick was due, not past it
    assert slept == [pytest.approx(0.002 - 0.0005 - 1e-5 - 0.0002)]
    assert start + 0.002 <= wall[0] <= start + 0.002 + 1e-5
    slept.clear()
    wall[0] += 0.0019  # a wait shorter than the spin: polled whole, no sleep
    clock.wait_until(5.004)
    assert slept == [] and start + 0.004 <= wall[0] <= start + 0.004 + 1e-5
    assert clock.late_ticks == 0


@pytest.mark.realtime
def test_realtime_run_is_paced_by_the_wall_clock(tmp_path, monkeypatch):
    from vsqp_link.hil import bridge as bridge_module

    waits = []
    monkeypatch.setattr(bridge_module.WallClock, "wait_until", lambda self, t: waits.append(t))
    path = tmp_path / "rt.mcap"
    assert (
        main(
            [
                "hil",
                "--realtime",
                "--sequence",
                "roll-step",
                "--controller",
                "andi",
                "--out",
                str(path),
            ]
        )
        == 0
    )
    # the wall clock is anchored after the first tick, then waited on for every other
    assert len(waits) == 3.0 * 500 - 1 and waits[0] == pytest.approx(0.004)
    assert np.all(np.diff(waits) == pytest.approx(0.002))


def _noisy_andi_run(vsqp, sinks=(), wire=None):
    from vsqp_link.control import ControllerConfig, ControllerKind, LawConfig
    from vsqp_link.hil.bridge import Bridge
    from vsqp_link.hil.loopback import LoopbackFlightController
    from vsqp_link.plans import builtin_timeline
    from vsqp_link.plant import ImuConfig

    kind = ControllerKind.ANDI
    bridge = Bridge(vsqp, imu_config=ImuConfig.noisy(seed=3), sinks=sinks, wire=wire)
    fc = LoopbackFlightController(vsqp, {kind: ControllerConfig(LawConfig(kind=kind))})
    sequence = builtin_timeline("yaw-step")
    return bridge, bridge.fly(fc, kind, sequence), sequence


def test_the_loop_in_place_equals_a_loop_of_new_arrays_tick_for_tick(vsqp):
    """The bridge's ticks write two frames in place; the same flight stepped here with
    the allocating calls (``Plant.advance``, ``Imu.sample``, a new array per value)
    gives the same states and commands, to the bit."""
    from vsqp_link.control import Controller, ControllerConfig, ControllerKind, LawConfig
    from vsqp_link.hil.trace import Trace
    from vsqp_link.plant import Imu

    trace = Trace()
    bridge, outcome, sequence = _noisy_andi_run(vsqp, sinks=[trace])
    imu = Imu(bridge._imu(0).config)  # the run's seed, as the bridge derives it
    plant = bridge.plant
    controller = Controller(vsqp, ControllerConfig(LawConfig(kind=ControllerKind.ANDI)))
    schedule = sequence.schedule(vsqp.control_rate_hz, vsqp.hover_outputs)
    state = plant.initial_state()
    truth = plant.truth(state)
    positions, commands = [], []
    for k in range(schedule.n_ticks):
        packet = imu.sample(state, truth, k * bridge.tick_us)
        u = controller.update(packet, schedule.reference(k)).u_pprz.copy()
        positions.append(state.position_ned_m)
        commands.append(u)
        state, truth = plant.advance(state, u, bridge.substeps)
    np.testing.assert_array_equal(trace.array("position"), np.stack(positions))
    np.testing.assert_array_equal(trace.array("command"), np.stack(commands))
    np.testing.assert_array_equal(outcome.final_state.attitude, state.attitude)


def test_a_tick_makes_no_array_the_frames_are_written_in_place(vsqp):
    """Over a whole flight the flight controller sees the arrays of two frames only,
    and the run's final state is a copy the next flight leaves as it is."""
    from vsqp_link.control import ControllerKind
    from vsqp_link.hil.bridge import WholeTickSink
    from vsqp_link.hil.loopback import LoopbackFlightController

    class Arrays(WholeTickSink):
        def __init__(self):
            self.ids = set()

        def record(self, time_us, state, truth, packet, command):
            self.ids.add((id(state.position_ned_m), id(truth.outputs), id(packet.accel)))

    seen = Arrays()
    bridge, first, sequence = _noisy_andi_run(vsqp, sinks=[seen])
    assert len(seen.ids) == 2
    kept = first.final_state.copy()
    bridge.fly(LoopbackFlightController(vsqp), ControllerKind.INDI, sequence, run_index=1)
    for a, b in zip(first.final_state.arrays(), kept.arrays(), strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_ticks_parts_are_timed_when_asked_and_only_then(vsqp):
    """The parts' clock reads cost the loop a twentieth of a recorded tick: the bridge
    times them for the benchmark only; the whole loop it times always."""
    from vsqp_link.control import ControllerKind
    from vsqp_link.hil.bridge import Bridge
    from vsqp_link.hil.loopback import LoopbackFlightController
    from vsqp_link.plans import builtin_timeline

    sequence = builtin_timeline("yaw-step")
    for parts in (False, True):
        bridge = Bridge(vsqp, time_parts=parts)
        bridge.fly(LoopbackFlightController(vsqp), ControllerKind.ANDI, sequence)
        t = bridge.timing
        timed = t.controller_s + t.plant_s + t.sinks_s
        assert t.ticks == round(sequence.duration_s * vsqp.control_rate_hz) and t.total_s > 0
        if parts:
            assert min(t.controller_s, t.plant_s, t.sinks_s) > 0 and timed < t.total_s
        else:
            assert timed == 0.0


class _Calls:
    """A sink that notes every call, with copies of the values it was given."""

    def __init__(self):
        self.calls = []

    def marker(self, marker):
        self.calls.append(("marker", marker.time_us, str(marker.kind)))

    def record_plant(self, time_us, state, truth, packet):
        self.calls.append(("plant", time_us, state.position_ned_m.tolist(), packet.gyro.tolist()))

    def record_command(self, time_us, state, packet, command):
        values = (state.position_ned_m.tolist(), packet.gyro.tolist(), command.u_pprz.tolist())
        self.calls.append(("command", time_us, *values))


class _OnALink:
    """The loopback flight controller as one on a link answers: ``meanwhile`` while the
    answer is computed; gone (:class:`~vsqp_link.errors.PeerGone`) at its tick
    ``gone_at``, before the packet went out or after."""

    def __init__(self, fc, gone_at=None, after_send=False):
        self.fc, self.gone_at, self.after_send, self.ticks = fc, gone_at, after_send, 0

    def __getattr__(self, name):
        return getattr(self.fc, name)

    def exchange(self, packet, reference, meanwhile=None):
        from vsqp_link.errors import PeerGone

        gone = self.ticks == self.gone_at
        self.ticks += 1
        if gone and not self.after_send:
            raise PeerGone("the peer went away before the packet went out")
        if meanwhile is not None:
            meanwhile()
        if gone:
            raise PeerGone("the peer went away before it answered")
        return self.fc.exchange(packet, reference)


@pytest.mark.parametrize("gone_at", [None, 0, 1, 700, 1999])
@pytest.mark.parametrize("after_send", [False, True])
def test_a_command_on_a_link_recorded_while_the_next_is_computed_is_never_lost(
    vsqp, gone_at, after_send
):
    """On a link the loop records a tick's command while the flight controller computes
    the next tick's answer. The sinks still get each tick's plant side, then its
    command, before anything of the next tick (its markers too), with the values of
    its own tick: the calls of the same flight in process, where each tick records its
    command in its own turn. A run that ends however it ends (the peer gone before a
    packet went out, or before it answered) still records every command answered."""
    from vsqp_link.control import ControllerKind
    from vsqp_link.errors import PeerGone
    from vsqp_link.hil.bridge import Bridge
    from vsqp_link.hil.loopback import LoopbackFlightController
    from vsqp_link.plans import builtin_timeline

    kind, sequence = ControllerKind.ANDI, builtin_timeline("yaw-step")
    in_process, on_link = _Calls(), _Calls()
    Bridge(vsqp, sinks=[in_process]).fly(LoopbackFlightController(vsqp), kind, sequence)
    fc = _OnALink(LoopbackFlightController(vsqp), gone_at, after_send)
    bridge = Bridge(vsqp, sinks=[on_link])
    if gone_at is None:
        bridge.fly(fc, kind, sequence)
        assert on_link.calls == in_process.calls
        return
    with pytest.raises(PeerGone):
        bridge.fly(fc, kind, sequence)
    commands = [c for c in in_process.calls if c[0] == "command"]
    assert len(commands) == round(sequence.duration_s * vsqp.control_rate_hz) > gone_at
    # every tick answered, its command with it, then the end of the run
    last = in_process.calls.index(commands[gone_at - 1]) if gone_at else 0
    if gone_at == 0:
        flown = [c for c in in_process.calls[:3] if c[0] == "marker"]
    else:
        flown = in_process.calls[: last + 1]
    if after_send:  # (the plant's side of the tick sent, recorded while it was computed)
        flown.append(next(c for c in in_process.calls[len(flown) :] if c[0] == "plant"))
    assert on_link.calls[: len(flown)] == flown
    assert [c[0] for c in on_link.calls[len(flown) :]] == ["marker"]  # the run's end
