"""The bridge loop: one loop for simulation and HIL.

The bridge owns the plant, the clock, the timeline and the sinks (recorder, step
observer). The flight controller is behind :class:`FlightController`; with the
in-process loopback controller and a simulated clock this loop *is* the simulation.

One control tick ``k`` (at ``t_k``):

1. the sequence's abort limits are checked; the step schedule's events at ``k``
   become markers, and the reference for ``k`` (as the wire rounds it);
2. the IMU samples the plant state at ``t_k`` into a sensor packet;
3. the flight controller answers the packet and the reference with commands;
4. the sinks record ``t_k``: truth and packet (while a flight controller on a link
   computes), then the command (on a link: while it computes ``t_{k+1}``'s answer,
   before anything of ``t_{k+1}`` is recorded);
5. the plant advances to ``t_{k+1}`` in ``plant_rate / control_rate`` steps with the
   commands held (zero-order hold);
6. the clock waits, if it paces to the wall.

With the in-process flight controller armed, 2, 3 and 5 are one compiled call
(``hil/_crossing.pyx``: each kernel's own C, on the run's arrays, checked once a run),
and so is 4 for a sink with a compiled writer (the MCAP recorder's); the loop keeps
the events, the observers, the other sinks and the clock. Where no other sink and no
observer needs Python between events, the ticks up to the next event are one call (a
segment). A flight controller on a link takes them one by one. Each way gives the
same bits.

A tick makes no array of its state, truth, packets or commands (the navigation
sample of a HIL link aside): they live in two frames made once a run, tick ``k``
reading frame ``k % 2`` and the plant writing tick ``k + 1``'s into the other (the
compiled kernels take their outputs). So the state, truth, packet and command a sink
or a flight controller is given hold through their own tick only (the next one writes
them again); whatever keeps one copies it (``Trace`` does, ``RunOutcome.final_state``
is a copy).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from collections.abc import Sequence as Seq
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from vsqp_link.airframe import Airframe
from vsqp_link.analysis.steps import (
    STEPPED_AXES,
    HoldObserver,
    HoldResult,
    HoverObserver,
    HoverResult,
    StepObserver,
    StepResult,
)
from vsqp_link.control import Controller, LawName
from vsqp_link.errors import ConfigError, PeerGone
from vsqp_link.hil.loopback import LoopbackFlightController
from vsqp_link.hil.wire import SingleWire
from vsqp_link.kernels import compiled, keep_freed_memory
from vsqp_link.plant import Imu, ImuConfig, Plant, PlantConfig, PlantState, Truth
from vsqp_link.signals import ActuatorCommand, Marker, MarkerKind, Reference, SensorPacket
from vsqp_link.timeline import (
    Action,
    ActionKind,
    Event,
    EventKind,
    Limits,
    Schedule,
    Shape,
    Timeline,
)

if TYPE_CHECKING:
    from vsqp_link._wire import TickWriter
    from vsqp_link.hil import _crossing
    from vsqp_link.hil._crossing import Crossing
else:
    _crossing = compiled("vsqp_link.hil._crossing")

__all__ = [
    "Bridge",
    "Clock",
    "CompiledSink",
    "FlightController",
    "LoopTiming",
    "RunOutcome",
    "SimulatedClock",
    "Sink",
    "StopRequest",
    "WallClock",
    "WholeTickSink",
]


_perf = time.perf_counter


class StopRequest(threading.Event):
    """The ``stop`` of a run: set by a signal handler, with what asked for the stop."""

    reason = "the user (Ctrl-C)"

    def request(self, reason: str | None) -> None:
        """Stop at the next tick boundary; ``reason``: what asked (``Terminated``).

        Parameters
        ----------
        reason : str or None
            What asked for the stop, as the log's event names it (a signal's name:
            ``Terminated``); None: ``a signal``.
        """
        self.reason = reason or "a signal"
        self.set()


ABORT_LANDING_S = 15.0
"""How long an aborted flight of PX4 is given to land, when its sequence has no landing
segment to say [s]."""


class FlightController(Protocol):
    """What the bridge needs of a flight controller, in-process or over MAVLink."""

    answers_in_wire_units: bool
    """Its commands come decoded from MAVLink's float32 controls: the wire rounds them
    no second time."""

    def select(self, kind: LawName) -> None:
        """Switch to the control law ``kind``, starting from hover (a flight controller
        that flies its own laws, such as PX4, is named instead).

        Parameters
        ----------
        kind : LawName
            The law's name (or a label where there is no law of ours: ``px4``, ``bench``).
        """

    def set_armed(self, armed: bool) -> None:
        """Arm or disarm (a sequence's ``arm`` and ``disarm`` segments).

        Parameters
        ----------
        armed : bool
            True arms, False disarms.
        """

    def maneuver(self, kind: str, height_m: float = 0.0) -> None:
        """A sequence's ``takeoff`` (to ``height_m`` above the ground) or ``land``
        segment, or ``hold`` (an abort: no step more, hold the position); a flight
        controller that flies none raises :class:`ConfigError`.

        Parameters
        ----------
        kind : str
            ``takeoff``, ``land`` or ``hold``.
        height_m : float
            The takeoff's height above the ground [m]; the other maneuvers ignore it.
        """

    def exchange(
        self,
        packet: SensorPacket,
        reference: Reference,
        meanwhile: Callable[[], None] | None = None,
    ) -> ActuatorCommand:
        """Answer one sensor packet (and the reference in force) with commands.

        ``meanwhile``, when given, is called exactly once, as soon as the packet is
        on its way: a flight controller on a link calls it before it waits for the
        answer, so the bridge records while the far side computes.

        Parameters
        ----------
        packet : SensorPacket
            The tick's sensor packet, as the wire rounds it where it does.
        reference : Reference
            The reference in force at the tick.
        meanwhile : Callable[[], None] or None
            What the bridge does while the answer is computed (the sinks'
            ``record_command`` of the tick before, the step observer, their
            ``record_plant``); None: nothing.
        """


class Sink(Protocol):
    """Something that takes what the loop produces: a recorder, a trace, a status line.

    A tick comes in two parts: what is known before the flight controller answers
    (``record_plant``, while a flight controller on a link computes), then its answer
    (``record_command``). A sink that wants the whole tick at once derives from
    :class:`WholeTickSink`. The arrays it is given are the loop's frames, written again
    from the next tick on: a sink that keeps values copies them.

    A :class:`CompiledSink` also offers ``tick_writer(frames, command)``: a compiled
    writer (``_wire.pyx``, ``TickWriter``) of the same records, for the loop's two
    frames (state, truth, packet as sent) and the command each tick writes again. The
    loop's compiled ticks then have it write them, from C, instead of calling
    ``record_plant`` and ``record_command`` (``McapRecorder.tick_writer``).
    """

    def marker(self, marker: Marker) -> None: ...

    def record_plant(
        self, time_us: int, state: PlantState, truth: Truth, packet: SensorPacket
    ) -> None: ...

    def record_command(
        self, time_us: int, state: PlantState, packet: SensorPacket, command: ActuatorCommand
    ) -> None: ...


@runtime_checkable
class CompiledSink(Sink, Protocol):
    """A :class:`Sink` that writes the compiled ticks' records itself, from C, where
    :attr:`writes_compiled` (the MCAP recorder)."""

    @property
    def writes_compiled(self) -> bool: ...

    def tick_writer(
        self, frames: Seq[tuple[PlantState, Truth, SensorPacket]], command: ActuatorCommand
    ) -> TickWriter: ...


class WholeTickSink:
    """A :class:`Sink` that takes each tick whole, in :meth:`record`, once answered."""

    _truth: Truth | None = None

    def marker(self, marker: Marker) -> None:
        pass

    def record_plant(
        self, time_us: int, state: PlantState, truth: Truth, packet: SensorPacket
    ) -> None:
        self._truth = truth

    def record_command(
        self, time_us: int, state: PlantState, packet: SensorPacket, command: ActuatorCommand
    ) -> None:
        assert self._truth is not None, "record_plant comes first"
        self.record(time_us, state, self._truth, packet, command)

    def record(
        self,
        time_us: int,
        state: PlantState,
        truth: Truth,
        packet: SensorPacket,
        command: ActuatorCommand,
    ) -> None:
        """One whole tick.

        The arguments are the loop's frames, written again from the next tick on: a sink
        that keeps values copies them.

        Parameters
        ----------
        time_us : int
            The tick's time [us of the session's clock].
        state : PlantState
            The plant's state at the tick.
        truth : Truth
            Its accelerations and outputs under the command held.
        packet : SensorPacket
            The sensor packet as sent to the flight controller (as the wire rounds it
            where it does).
        command : ActuatorCommand
            The flight controller's answer, as the wire brings it back.
        """


_SEGMENTS = {
    EventKind.STEP_START: MarkerKind.SEGMENT_START,
    EventKind.STEP_END: MarkerKind.SEGMENT_END,
}
"""The markers of a segment (a doublet, a ramp, a chirp, an attitude step): not steps."""


class _Frame:
    """The arrays of one tick of a run: the state, its truth, the sensor packet and the
    packet as the wire sends it (written in place by the plant, the IMU and the wire)."""

    __slots__ = ("state", "truth", "packet", "sent")

    def __init__(self, state: PlantState, truth: Truth, imu: Imu, wire: SingleWire | None):
        self.state, self.truth = state, truth
        self.packet = imu.packet_for(state, truth)
        self.sent = self.packet if wire is None else wire.packet_for(self.packet)


class _BeforeAnswer:
    """The ``meanwhile`` of one tick: record the last tick's command (held back from
    its tick, :meth:`hold`), observe the outputs, record the plant's side."""

    __slots__ = (
        "observer", "sinks", "timed", "t_us", "state", "truth", "packet", "done", "elapsed_s",
        "held",
    )  # fmt: skip

    def __init__(self, observer: StepObserver, sinks: list[Sink], timed: bool) -> None:
        self.observer, self.sinks, self.timed = observer, sinks, timed
        self.done = False
        self.elapsed_s = 0.0
        self.held: tuple[int, PlantState, SensorPacket, ActuatorCommand] | None = None

    def hold(
        self, t_us: int, state: PlantState, packet: SensorPacket, command: ActuatorCommand
    ) -> None:
        """The command of the tick at ``t_us``, recorded by :meth:`settle`: in the next
        tick's wait for its answer, or before anything else is recorded (the arrays it
        refers to hold until the next tick's plant steps)."""
        self.held = (t_us, state, packet, command)

    def settle(self) -> None:
        """Record the command held back, if any."""
        held, self.held = self.held, None
        if held is not None:
            t_us, state, packet, command = held
            for sink in self.sinks:
                sink.record_command(t_us, state, packet, command)

    def tick(self, t_us: int, state: PlantState, truth: Truth, packet: SensorPacket) -> None:
        """Ready for the tick at ``t_us`` (one object serves a run's ticks)."""
        self.t_us, self.state, self.truth, self.packet = t_us, state, truth, packet
        self.done = False
        self.elapsed_s = 0.0

    def __call__(self) -> None:
        if self.timed:
            t0 = _perf()
        self.done = True
        if self.held is not None:
            self.settle()
        t_us, state, truth = self.t_us, self.state, self.truth
        self.observer.observe(t_us, truth.outputs, state.rates_rad_s)
        for sink in self.sinks:
            sink.record_plant(t_us, state, truth, self.packet)
        if self.timed:
            self.elapsed_s = _perf() - t0


class Clock(Protocol):
    """How the loop keeps time: as fast as it can, or paced to the wall."""

    late_ticks: int
    """Ticks that finished later than the clock allows."""
    times: list[float] | None
    """The wall time [s] at which each tick began, when kept; else None."""

    def start(self, sim_time_s: float) -> None: ...

    def wait_until(self, sim_time_s: float) -> None: ...


class SimulatedClock:
    """Does not wait: the loop runs as fast as it can."""

    late_ticks = 0
    times: list[float] | None = None

    def start(self, sim_time_s: float) -> None:
        pass

    def wait_until(self, sim_time_s: float) -> None:
        pass


class WallClock:
    """Paces the loop to the wall clock; counts ticks it could not keep up with.

    Parameters
    ----------
    tolerance_s : float
        A tick finished later than this behind the wall is counted late.
    keep_times : bool
        Keep the wall time of every tick start (``times``), for timing statistics.
    now, sleep : callables
        The time source [s] and the way to wait (``time.perf_counter``, ``time.sleep``).
    overrun_s : float
        How far behind the wall counts as not keeping up at all: ``on_overrun`` is
        called, once, with the simulation time and how far behind the loop is [s].
    spin_s : float
        The last part of each wait [s], polled on ``now`` instead of slept: a sleep
        ends late by the wakeup of a sleeping process (``hil.priority.CLOCK_SPIN_S``).
    """

    late_ticks: int
    times: list[float] | None

    def __init__(
        self,
        tolerance_s: float = 0.002,
        now: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        keep_times: bool = False,
        overrun_s: float = 0.5,
        spin_s: float = 0.0,
    ) -> None:
        self.tolerance_s = tolerance_s
        self.overrun_s = overrun_s
        self.spin_s = spin_s
        self.on_overrun: Callable[[float, float], None] | None = None
        self.late_ticks = 0
        self.times: list[float] | None = [] if keep_times else None
        """With ``keep_times``: the wall time [s] at which each tick began."""
        self._now, self._sleep = now, sleep
        self._t0 = 0.0
        self._sim0 = 0.0

    def start(self, sim_time_s: float) -> None:
        """Anchor simulation time ``sim_time_s`` to the wall clock now.

        Parameters
        ----------
        sim_time_s : float
            The simulation time that is now on the wall clock [s].
        """
        self._t0 = self._now()
        self._sim0 = sim_time_s

    def wait_until(self, sim_time_s: float) -> None:
        """Return when ``sim_time_s`` has come on the wall clock.

        A call that comes more than ``tolerance_s`` after that time counts a late tick;
        with ``keep_times``, the wall time of the return is kept.

        Parameters
        ----------
        sim_time_s : float
            The simulation time to wait for [s].
        """
        due = self._t0 + (sim_time_s - self._sim0)
        ahead = due - self._now()
        if ahead > 0:
            if ahead > self.spin_s:
                self._sleep(ahead - self.spin_s)
            if self.spin_s > 0:
                now = self._now
                while now() < due:
                    pass
        elif ahead < -self.tolerance_s:
            self.late_ticks += 1
            if ahead < -self.overrun_s and self.on_overrun is not None:
                overrun, self.on_overrun = self.on_overrun, None
                overrun(sim_time_s, -ahead)
        if self.times is not None:
            self.times.append(self._now())


@dataclass
class LoopTiming:
    """Wall time spent per part of the loop [s], and ticks run.

    The parts are timed only when the bridge is asked to (``Bridge(time_parts=True)``:
    seven clock reads a tick, a twentieth of a recorded tick); ``total_s`` always.

    Attributes
    ----------
    controller_s : float
        The flight controller's exchange, with the wire's rounding of its answer [s].
    plant_s : float
        The plant's steps, its truth and the sensor packet (with the wire's rounding of
        it) [s].
    sinks_s : float
        The step observer and the sinks (recorder) [s].
    total_s : float
        The runs' loops, whole, from each run's first tick to its end [s].
    ticks : int
        Control ticks run, over all the bridge's runs.
    compiled_ticks : int
        Of :attr:`ticks`, those run compiled (``Bridge(compiled=True)``): one call a tick,
        or one a segment.
    segments : int
        Segments of ticks run in one compiled call each (a run whose only sinks, if any,
        write from C).
    """

    controller_s: float = 0.0
    plant_s: float = 0.0
    sinks_s: float = 0.0
    total_s: float = 0.0
    ticks: int = 0
    compiled_ticks: int = 0
    segments: int = 0

    def per_tick_us(self) -> dict[str, float]:
        n = max(self.ticks, 1)
        return {
            "controller": self.controller_s / n * 1e6,
            "plant": self.plant_s / n * 1e6,
            "sinks": self.sinks_s / n * 1e6,
            "total": self.total_s / n * 1e6,
        }


@dataclass
class RunOutcome:
    """What one run (one controller flying one timeline) gave.

    Attributes
    ----------
    controller : str
        The run's label: the law's name (or ``px4``, ``bench`` where no law of ours
        flies).
    sequence : str
        The name of the timeline flown.
    run_index : int
        The run's place in the session, from 0.
    start_us, end_us : int
        The run's first tick, and the tick after its last (where the next run starts)
        [us of the session's clock].
    steps : list[StepResult]
        The figures of the steps it ended, one per step and vehicle of the batch.
    interrupted : bool
        Ctrl-C (or the bridge's ``stop``) ended it.
    final_state : PlantState or None
        A copy of the state at the last tick it flew to; None until it ends.
    aborted : str or None
        Why the run was aborted (a limit of the sequence), or None.
    abort_us : int or None
        When it was aborted [us of the session's clock], or None.
    holds : list[HoldResult]
        For a run without steps on the inner-loop outputs: how well it held its start.
    hovers : list[HoverResult]
        For a run that takes off: the altitude band of its hover after the takeoff.
    armed_ticks : int
        Ticks flown on commands of an armed flight controller.
    ticks : int
        Control ticks flown.
    lost : str or None
        How the flight controller went away, ending the run (:class:`PeerGone`), or None.
    """

    controller: str
    sequence: str
    run_index: int
    start_us: int
    end_us: int
    steps: list[StepResult] = field(default_factory=list)
    interrupted: bool = False
    final_state: PlantState | None = None
    aborted: str | None = None
    abort_us: int | None = None
    holds: list[HoldResult] = field(default_factory=list)
    hovers: list[HoverResult] = field(default_factory=list)
    armed_ticks: int = 0
    ticks: int = 0
    lost: str | None = None


class _Flight:
    """One run in flight: what the steps of :meth:`Bridge.fly` share, tick to tick
    (the loop's numbered steps, in the module docstring)."""

    # the run, as begun
    fc: FlightController
    label: str
    timeline: Timeline
    run_index: int
    start_us: int
    schedule: Schedule
    outcome: RunOutcome
    imu: Imu
    frames: tuple[_Frame, _Frame]
    wired: ActuatorCommand
    """The commands as the wire brings them back, where it rounds them."""
    wire_exact: bool
    limits: Limits | None
    watched: bool
    """A hold or a hover to observe each tick."""
    hold: HoldObserver | None
    hover: HoverObserver | None
    hover_ticks: range
    window: tuple[float, float, float] | None
    before: _BeforeAnswer
    # its compiled path (:meth:`compiled_path`)
    crossing: Crossing | None
    in_process: Callable[[int], Controller | None] | None
    segmented: bool
    special: list[int]
    writing_sinks: list[CompiledSink]
    other_sinks: list[Sink]
    written: tuple[tuple[PlantState, Truth, SensorPacket], ...]
    wait_until: Callable[[float], None] | None
    t_loop: float
    # what the ticks move on
    events: dict[int, list[Event]]
    dynamic: frozenset[int]
    n_ticks: int
    reference: Reference
    tick: int
    upcoming: int
    t_us: int
    state: PlantState
    truth: Truth
    packet: SensorPacket
    recording: list[Sink]
    answer: Controller | None
    stale: bool
    armed: bool
    land_tick: int | None
    end_on_disarm: bool
    # the parts' timing (Bridge(time_parts=True))
    t0: float
    t1: float
    t2: float
    t3: float
    controller_s: float
    plant_s: float
    sinks_s: float
    compiled_ticks: int
    segments: int

    __slots__ = tuple(__annotations__)

    def __init__(
        self, bridge: Bridge, fc: FlightController, label: str, timeline: Timeline, start_us: int
    ) -> None:
        """The run's schedule, its events by tick, its limits and hover, nothing flown."""
        rate, hover_outputs = bridge.airframe.control_rate_hz, bridge.airframe.hover_outputs
        self.fc, self.label, self.timeline, self.start_us = fc, label, timeline, start_us
        self.schedule = schedule = timeline.schedule(rate, hover_outputs)
        self.events: dict[int, list[Event]] = {}
        for e in schedule.events:
            self.events.setdefault(e.tick, []).append(e)
        self.dynamic, self.n_ticks = schedule.dynamic_ticks, schedule.n_ticks
        self.limits = timeline.limits if timeline.limits.any else None
        self.tick = self.compiled_ticks = self.segments = self.upcoming = 0
        self.controller_s = self.plant_s = self.sinks_s = 0.0  # (to Bridge.timing at the end)
        self.land_tick: int | None = None  # when the landing began, on PX4
        self.end_on_disarm = False  # an aborted flight of PX4 ends once PX4 is down
        self.armed = False  # as the last answer said
        self.answer: Controller | None = None  # the in-process law, where the crossing runs it
        self.stale = True
        self.window = window = timeline.hover_window()
        self.hover = None if window is None else HoverObserver(bridge.batch)
        self.hover_ticks = (
            range(0)
            if window is None
            else range(int(round(window[1] * rate)), int(round(window[2] * rate)))
        )

    def frames_for(self, bridge: Bridge, run_index: int) -> None:
        """The run's IMU and the two frames the ticks alternate between (module
        docstring), with the commands as the wire brings them back."""
        self.run_index = run_index
        state = bridge.plant.initial_state(bridge.batch)
        self.imu = imu = bridge._imu(run_index)
        wire, shape = bridge.wire, state.motors_pprz.shape
        empty = PlantState(*(np.empty_like(a) for a in state.arrays()))
        self.frames = (
            _Frame(state, bridge.plant.truth(state), imu, wire),
            _Frame(empty, Truth.empty(*shape), imu, wire),
        )
        self.wired = ActuatorCommand(self.start_us, np.empty(shape))
        has_steps = any(e.kind is EventKind.STEP_START for e in self.schedule.events)
        self.hold = None if has_steps else HoldObserver(state.attitude, state.position_ned_m)
        self.watched = self.hold is not None or self.hover is not None

    def compiled_path(self, bridge: Bridge) -> None:
        """The in-process flight controller's ticks in one compiled call each, or its
        segments between events in one (module docstring); a pass that times the parts
        of a tick takes them one by one."""
        fc, sinks = self.fc, bridge.sinks
        crossing = self.crossing = (
            bridge._crossing(fc, self.imu, self.frames, self.wired, self.wire_exact)
            if bridge.compiled
            else None
        )
        self.in_process = (
            fc.controller_for
            if crossing is not None and isinstance(fc, LoopbackFlightController)
            else None
        )
        clock = bridge.clock
        self.wait_until = None if isinstance(clock, SimulatedClock) else clock.wait_until
        # the sinks that write a compiled tick's records themselves (the MCAP recorder)
        self.writing_sinks: list[CompiledSink] = [
            k
            for k in sinks
            if crossing is not None and isinstance(k, CompiledSink) and k.writes_compiled
        ]
        self.other_sinks = [k for k in sinks if k not in self.writing_sinks]
        self.written = tuple((f.state, f.truth, f.sent) for f in self.frames)
        # a run with nothing to watch tick by tick, its records (if any) written from C,
        # flies the ticks between its events in segments (``Crossing.run``)
        self.segmented = (
            crossing is not None
            and len(self.writing_sinks) == len(sinks)
            and self.hold is None
            and self.hover is None
            and self.limits is None
            and self.wait_until is None
        )
        self.special = sorted(set(self.events) | set(self.dynamic)) if self.segmented else []

    def ended(self) -> str:
        """How the run ended, as its ``run_end`` marker notes it."""
        o = self.outcome
        if o.interrupted:
            return "interrupted"
        return "aborted" if o.aborted else ("flight controller lost" if o.lost else "")


class Bridge:
    """Runs flight controllers against the simulated vehicle.

    Parameters
    ----------
    airframe : Airframe
    plant_config : PlantConfig
    imu_config : ImuConfig
        The IMU's seed is combined with the run index, so every run of a log has its
        own, reproducible, noise.
    clock : Clock
    sinks : sequence of Sink
    batch : int
        Vehicles flown at once (sinks that write logs accept only one).
    stop : threading.Event, optional
        When set, the run ends at the next tick boundary as Ctrl-C ends it. Signal
        handlers set it instead of raising, so that an interruption never lands in the
        middle of a write to the log.
    wire : SingleWire, optional
        Rounds the sensor packet, the reference and the commands as MAVLink carries
        them (``hil.wire``), for every flight controller alike; ``None`` keeps double
        precision.
    time_parts : bool
        Time each part of every tick into :attr:`timing` (the benchmark's breakdown);
        without it only the whole loop is timed. A pass that times the parts takes
        them one by one, as ``compiled=False``.
    compiled : bool
        Run each tick of the in-process flight controller (armed) in one compiled
        call (``hil/_crossing.pyx``: the sample, the wire, the law, the plant's
        steps); False takes them kernel by kernel from Python, the path of a flight
        controller on a link. The same arithmetic: the same bits either way.
    """

    def __init__(
        self,
        airframe: Airframe,
        plant_config: PlantConfig | None = None,
        imu_config: ImuConfig | None = None,
        clock: Clock | None = None,
        sinks: Seq[Sink] = (),
        batch: int = 1,
        stop: threading.Event | None = None,
        wire: SingleWire | None = None,
        time_parts: bool = False,
        compiled: bool = True,
    ) -> None:
        self.airframe = airframe
        self.time_parts = time_parts
        self.compiled = compiled and not time_parts
        self.stop = stop
        self.wire = wire
        self.plant = Plant(airframe, plant_config)
        self.imu_config = imu_config or ImuConfig()
        self.clock = clock or SimulatedClock()
        self.sinks = list(sinks)
        self.batch = batch
        if batch > 1:  # a tick's arrays are large: the heap keeps what it frees
            keep_freed_memory()
        fs = airframe.control_rate_hz
        ratio = self.plant.config.rate_hz / fs
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise ConfigError(
                f"plant rate {self.plant.config.rate_hz:g} Hz must be a whole multiple of the "
                f"control rate {fs:g} Hz"
            )
        self.substeps = int(round(ratio))
        tick_us = 1e6 / fs
        if abs(tick_us - round(tick_us)) > 1e-9:
            raise ConfigError(f"control rate {fs:g} Hz must give a whole number of microseconds")
        self.tick_us = int(round(tick_us))
        self.timing = LoopTiming()
        self.observer = StepObserver(fs)
        self.interrupted_run: RunOutcome | None = None
        self._before: _BeforeAnswer | None = None  # (the run's, which holds a command)
        self.abort_hold_s = 2.0
        """After an abort, hover this long [s] before the run ends (or, on PX4 in the
        air, before it lands)."""

    def _imu(self, run_index: int) -> Imu:
        c = self.imu_config
        seed = int(np.random.SeedSequence([c.seed, run_index]).generate_state(1)[0])
        return Imu(replace(c, seed=seed))

    def _sent(self, reference: Reference) -> Reference:
        """``reference`` as the flight controller gets it (the wire's rounding)."""
        return reference if self.wire is None else self.wire.reference(reference)

    def _hover_reference(self) -> Reference:
        return self._sent(Reference(self.airframe.hover_outputs.copy(), np.zeros(4, dtype=bool)))

    def _abort(self, f: _Flight, cause: str) -> None:
        """A limit was breached at ``f.tick``: no step more; the reference of hover, the
        run ends after ``abort_hold_s`` of hover, and no event is left.

        A flight of PX4 (a sequence that takes off), armed at the last tick, holds its
        position, then lands: the run goes on for the sequence's landing segment (15 s
        without one), and ends once PX4 says it is disarmed. One that was landing
        already (``f.land_tick``) goes on landing.
        """
        outcome, timeline, t_us = f.outcome, f.timeline, f.t_us
        outcome.aborted, outcome.abort_us = cause, t_us
        self.observer.abandon()
        f.dynamic, f.events = frozenset(), {}
        f.reference = self._hover_reference()
        self._emit(self._marker(f, MarkerKind.ABORT, note=cause))
        hold = f.tick + int(round(self.abort_hold_s * 1e6 / self.tick_us))
        f.n_ticks = hold
        f.end_on_disarm = flies_px4 = timeline.flies_px4 and f.armed
        if not flies_px4:
            return
        land = next((a for a in timeline.actions if a.kind == ActionKind.LAND), None)
        duration_s = land.duration_s if land is not None else ABORT_LANDING_S
        landing = int(round(duration_s * 1e6 / self.tick_us))
        if f.land_tick is not None:
            f.n_ticks = max(hold, f.land_tick + landing)
            return
        f.fc.maneuver("hold")
        action = Action(hold * self.tick_us * 1e-6, ActionKind.LAND, 0.0, duration_s)
        f.n_ticks = hold + landing
        f.events = {hold: [Event(hold, EventKind.LAND, -1, None, action)]}

    def _crossing(
        self,
        fc: FlightController,
        imu: Imu,
        frames: tuple[_Frame, _Frame],
        wired: ActuatorCommand,
        wire_exact: bool,
    ) -> Crossing | None:
        """The compiled tick of a run (``hil/_crossing.pyx``) where the flight
        controller is the in-process one, else None."""
        if not isinstance(fc, LoopbackFlightController) or imu.config.navigation:
            return None
        wire = self.wire
        return _crossing.Crossing(
            self.plant.kernel,
            self.substeps,
            imu.kernel_arguments(self.batch),
            tuple((f.state, f.truth, f.packet, f.sent) for f in frames),
            None if wire is None else wire.constants,
            None if wire is None or wire_exact else wired.u_pprz,
        )

    def _emit(self, marker: Marker) -> None:
        if self._before is not None:  # (the last tick's command first)
            self._before.settle()
        for sink in self.sinks:
            sink.marker(marker)

    def _marker(self, f: _Flight, kind: MarkerKind, **details: Any) -> Marker:
        """A marker of the run at ``f.t_us``, with the reference it flies."""
        return Marker(f.t_us, kind, f.label, f.timeline.name, f.run_index, f.reference, **details)

    def _take_events(self, f: _Flight) -> None:
        """The schedule's events at ``f.tick`` (if any): the reference of the tick, then
        each event's marker and what it does (arm, disarm, a maneuver, a step's start,
        which the step observer opens, or its end, which it closes)."""
        events = f.events.get(f.tick)
        if events is None:
            return
        f.reference = self._sent(f.schedule.reference(f.tick))
        if any(e.kind is EventKind.LAND for e in events):
            f.land_tick = f.tick
        f.stale = True  # (an event may have armed or disarmed the flight controller)
        for e in events:
            if e.step is None:  # arm, disarm, takeoff, land
                self._emit(self._marker(f, MarkerKind(e.kind)))
                if e.kind in (EventKind.ARM, EventKind.DISARM):
                    f.fc.set_armed(e.kind is EventKind.ARM)
                else:
                    f.fc.maneuver(e.kind.value, e.action.height_m if e.action else 0.0)
            else:
                self._step_event(f, e)

    def _step_event(self, f: _Flight, e: Event) -> None:
        """A step's start or end. Steps are step_start / step_end; other shapes
        segment_start / segment_end, with the shape in the note: the step analysis
        reads only steps (of the outputs and the body rates: attitude steps are
        segments). A step's end carries its count of ticks at a limit (one vehicle)."""
        step = e.step
        assert step is not None
        is_step = step.shape == Shape.STEP and step.axis in STEPPED_AXES
        marker_kind = MarkerKind(e.kind) if is_step else _SEGMENTS[e.kind]
        note = step.label if is_step else " ".join(x for x in (step.shape, step.label) if x)
        ended = (
            self.observer.step_ended(e.step_index)
            if is_step and e.kind is EventKind.STEP_END
            else []
        )
        f.outcome.steps.extend(ended)
        counted = ended[0] if len(ended) == 1 else None
        self._emit(
            self._marker(
                f,
                marker_kind,
                axis=step.axis,
                amplitude=step.amplitude,
                step_index=e.step_index,
                note=note,
                ticks=None if counted is None else counted.ticks,
                ticks_at_limit=None if counted is None else counted.ticks_at_limit,
            )
        )
        if is_step and e.kind is EventKind.STEP_START:
            self.observer.step_started(
                f.t_us, e.step_index, step.axis, step.amplitude, f.label, f.timeline.name,
                f.truth.outputs, f.state.rates_rad_s,
            )  # fmt: skip

    def fly(
        self,
        fc: FlightController,
        kind: LawName,
        timeline: Timeline,
        start_us: int = 0,
        run_index: int = 0,
        progress: Callable[[int], None] | None = None,
    ) -> RunOutcome:
        """Fly ``timeline`` once with the law ``kind``, from hover; return its figures.

        ``progress``, when given, is told of every 100 ticks done (it is called with
        100, the ticks since its last call). Ctrl-C ends the run with a ``run_end``
        marker noted ``interrupted`` and is raised again.

        Parameters
        ----------
        fc : FlightController
            The flight controller that flies the run.
        kind : LawName
            The law it flies (selected at the start); its name labels the run's markers
            and its :class:`RunOutcome`.
        timeline : Timeline
            The sequence flown.
        start_us : int
            Time of the run's first tick [us of the session's clock].
        run_index : int
            The run's place in the session, from 0: with the IMU's seed, it seeds the
            run's sensor noise; the run's markers carry it.
        progress : Callable[[int], None] or None
            Called with 100 each time another 100 ticks of the run are done; None: not
            told.
        """
        f = self._begin(fc, kind, timeline, start_us, run_index)
        try:
            self._ticks(f, progress)
            # steps that end with the timeline end here, on the final state
            self._at_tick(f)
            self.observer.observe(f.t_us, f.truth.outputs, f.state.rates_rad_s)
            self._take_events(f)
        except KeyboardInterrupt:
            f.outcome.interrupted = True
            self.interrupted_run = f.outcome
            raise
        except PeerGone as gone:
            f.outcome.lost = str(gone)
            self.interrupted_run = f.outcome
            raise
        finally:
            try:
                f.before.settle()  # (the last tick's command, however the run ended)
            finally:
                self._land(f)  # (and the run's end, even if a sink failed there)
        return f.outcome

    def _begin(
        self,
        fc: FlightController,
        kind: LawName,
        timeline: Timeline,
        start_us: int,
        run_index: int,
    ) -> _Flight:
        """A run ready for its first tick: its schedule, frames and observers, the law
        selected, its ``run_start`` marked, the clock started."""
        label = str(kind)
        f = _Flight(self, fc, label, timeline, start_us)
        f.frames_for(self, run_index)
        fc.select(kind)
        f.outcome = RunOutcome(label, timeline.name, run_index, start_us, start_us)
        f.reference = self._sent(f.schedule.reference(0))
        f.t_us = start_us
        self._emit(self._marker(f, MarkerKind.RUN_START))
        # a flight controller that answers in wire units needs no second rounding
        f.wire_exact = fc.answers_in_wire_units
        self.clock.start(start_us * 1e-6)
        f.t_loop = _perf()
        f.before = self._before = _BeforeAnswer(self.observer, self.sinks, self.time_parts)
        f.compiled_path(self)
        return f

    def _at_tick(self, f: _Flight) -> None:
        """``f`` at its tick: the time, and the state and truth it reads."""
        tick = f.tick
        f.t_us = f.start_us + tick * self.tick_us
        frame = f.frames[tick & 1]
        f.state, f.truth = frame.state, frame.truth

    def _ticks(self, f: _Flight, progress: Callable[[int], None] | None) -> None:
        """The run's ticks, each as the module docstring numbers its steps; what is
        rare (events, aborts, a segment, an exchange over a link) in the calls."""
        stop, tick_us, frames, outcome = self.stop, self.tick_us, f.frames, f.outcome
        observe, limited = self.observer.observe, self.observer.command
        u_min, u_max, plant = self.airframe.u_min, self.airframe.u_max, self.plant
        rounds, wired, limits = self.wire is not None and not f.wire_exact, f.wired, f.limits
        watched, substeps, before = f.watched, self.substeps, f.before
        while (tick := f.tick) < f.n_ticks:
            if stop is not None and stop.is_set():
                raise KeyboardInterrupt
            t_us = f.t_us = f.start_us + tick * tick_us
            frame = frames[tick & 1]
            state, truth = f.state, f.truth = frame.state, frame.truth
            if watched:
                self._watch(f)  # 1. a hold, a hover
            if limits is not None and outcome.aborted is None:  # 1. the abort limits
                cause = limits.breach(*plant.extremes(state, truth), t_us * 1e-6)
                if cause is not None:  # stop stepping: hover for a while, then end
                    self._abort(f, cause)
            if f.stale or tick in f.events or tick in f.dynamic:
                self._schedule(f)  # 1. the reference, the events, the law bound anew
            answer, crossing = f.answer, f.crossing
            if answer is not None and crossing is not None:
                if before.held is not None:  # (a command held from a tick on a link)
                    before.settle()
                if f.segmented and tick > 0:
                    self._segment(f, progress)
                    continue
                crossing.tick(tick & 1, t_us, f.reference)  # 2, 3 and 5 in one call
                packet = frame.sent
                observe(t_us, truth.outputs, state.rates_rad_s)
                for sink in f.other_sinks:
                    sink.record_plant(t_us, state, truth, packet)
                command = answer.answered(t_us)
                f.compiled_ticks += 1
            else:
                packet, command = self._exchange(f, frame)  # 2 and 3
            if rounds:  # (the answer as the wire brings it)
                wired.time_us, wired.armed = command.time_us, command.armed
                wired.internals = command.internals
                command = wired
            limited(command.u_pprz, u_min, u_max)
            outcome.armed_ticks += command.armed
            f.armed = command.armed
            if f.end_on_disarm and f.land_tick is not None and tick > f.land_tick:
                if not command.armed:  # (an aborted flight of PX4, down)
                    f.n_ticks = tick + 1
            timed = self.time_parts and self._timed(f, 2)
            if answer is None:  # 4. (recorded while the next answer is computed); 5.
                before.hold(t_us, state, packet, command)
                timed, into = timed and self._timed(f, 3), frames[(tick & 1) ^ 1]
                plant.advance_into(state, command.u_pprz, substeps, into.state, into.truth)
            else:  # 4. (the compiled tick's writers have, and 5.)
                for sink in f.other_sinks:
                    sink.record_command(t_us, state, packet, command)
            if timed:
                self._timed(f, 4)
            self._pace(f, tick, progress)  # 6.
            f.tick = tick + 1

    def _watch(self, f: _Flight) -> None:
        """1. the observers of a hold and a hover (after an abort: the abort's hold)."""
        state = f.state
        if f.hold is not None:
            f.hold.observe(state.attitude, state.position_ned_m)
        if f.hover is not None and f.tick in f.hover_ticks and f.outcome.aborted is None:
            f.hover.observe(state.position_ned_m)

    def _schedule(self, f: _Flight) -> None:
        """1. the reference at the tick and the schedule's events; the in-process law
        bound anew where an event may have armed or disarmed it."""
        if f.tick in f.dynamic:
            f.reference = self._sent(f.schedule.reference(f.tick))
        if f.tick in f.events:
            self._take_events(f)
        if f.stale:  # the in-process law that answers from now on, if armed
            self._bind(f)

    def _exchange(self, f: _Flight, frame: _Frame) -> tuple[SensorPacket, ActuatorCommand]:
        """2. the IMU samples the state; 3. the flight controller answers (what is known
        before the answer recorded while the far side computes), kernel by kernel."""
        state, truth, wire, t_us = frame.state, frame.truth, self.wire, f.t_us
        if self.time_parts:
            f.t0 = _perf()
        packet = f.imu.sample_into(state, truth, t_us, frame.packet)
        if wire is not None:
            packet = wire.packet(packet, frame.sent)
        if self.time_parts:
            f.t1 = _perf()
        before = f.before
        before.tick(t_us, state, truth, packet)
        command = f.fc.exchange(packet, f.reference, before)
        if not before.done:
            before()
        if wire is not None and not f.wire_exact:  # (the answer's way back)
            wire.command(command.u_pprz, f.wired.u_pprz)
        return packet, command

    def _timed(self, f: _Flight, part: int) -> bool:
        """The clock read after the answer (2), after the records (3), after the plant's
        steps (4), the parts of the tick added up at the last (``Bridge(time_parts=True)``:
        the records written during the exchange count as the sinks')."""
        now = _perf()
        if part == 2:
            f.t2 = now
        elif part == 3:
            f.t3 = now
        else:
            before = f.before
            f.controller_s += f.t2 - f.t1 - before.elapsed_s
            f.plant_s += (f.t1 - f.t0) + (now - f.t3)
            f.sinks_s += f.t3 - f.t2 + before.elapsed_s
        return True

    def _pace(self, f: _Flight, tick: int, progress: Callable[[int], None] | None) -> None:
        """6. the clock waits, if it paces to the wall; the progress every 100 ticks."""
        if tick == 0:
            # the wall clock starts after the first tick: the one-off start of a run (a
            # flight controller's first answer) is not a late tick
            self.clock.start((f.t_us + self.tick_us) * 1e-6)
        elif f.wait_until is not None:
            f.wait_until((f.t_us + self.tick_us) * 1e-6)
        if progress is not None and tick % 100 == 99:
            progress(100)

    def _bind(self, f: _Flight) -> None:
        """The in-process law that answers from the tick on (None where disarmed), bound
        to the compiled tick with the writers of its records."""
        f.answer = answer = None if f.in_process is None else f.in_process(self.batch)
        f.stale = False
        if answer is None or f.crossing is None:
            return
        recorded = answer.answered(f.t_us)
        if self.wire is not None and not f.wire_exact:  # (as the wire brings it)
            recorded = ActuatorCommand(f.t_us, f.wired.u_pprz, recorded.armed, recorded.internals)
        writers = tuple(k.tick_writer(f.written, recorded) for k in f.writing_sinks)
        f.crossing.bind(answer.kernel, *answer.outputs, writers)

    def _segment(self, f: _Flight, progress: Callable[[int], None] | None) -> None:
        """The ticks up to the next event, dynamic reference or hundredth tick in one
        compiled call, each observed as a tick alone is."""
        crossing, tick, special = f.crossing, f.tick, f.special
        assert crossing is not None
        while f.upcoming < len(special) and special[f.upcoming] <= tick:
            f.upcoming += 1
        end = min(f.n_ticks, (tick // 100 + 1) * 100)
        if f.upcoming < len(special):
            end = min(end, special[f.upcoming])
        count = end - tick
        observed = self.observer.segment(self.batch, self.airframe.u_min, self.airframe.u_max)
        try:
            crossing.run(tick & 1, f.t_us, self.tick_us, count, f.reference, observed)
        except BaseException:  # (a write failed, a second Ctrl-C): what flew
            f.tick += crossing.done
            f.compiled_ticks += crossing.done
            raise
        self.observer.segment_done(count, f.t_us + (count - 1) * self.tick_us)
        f.outcome.armed_ticks += count
        f.armed = True
        f.compiled_ticks += count
        f.segments += 1
        f.tick = end
        if progress is not None and end % 100 == 0:
            progress(100)

    def _land(self, f: _Flight) -> None:
        """The run's end, however it came: its timing added to the bridge's, its
        outcome's ticks, final state, holds and hovers, its ``run_end`` marked."""
        timing, tick, outcome = self.timing, f.tick, f.outcome
        timing.total_s += _perf() - f.t_loop
        timing.controller_s += f.controller_s
        timing.plant_s += f.plant_s
        timing.sinks_s += f.sinks_s
        timing.ticks += tick
        timing.compiled_ticks += f.compiled_ticks
        timing.segments += f.segments
        outcome.end_us = f.t_us = f.start_us + tick * self.tick_us
        outcome.ticks = tick
        state = f.frames[tick & 1].state  # the state at tick `tick`, the last flown to
        outcome.final_state = state.copy()
        if f.hold is not None and tick > 0:
            f.hold.observe(state.attitude, state.position_ned_m)
            outcome.holds = f.hold.results(f.label, f.timeline.name, tick * self.tick_us * 1e-6)
        if f.hover is not None and f.window is not None and f.hover.ticks:
            self._hovered(f)
        self.observer.abandon()
        self._emit(self._marker(f, MarkerKind.RUN_END, note=f.ended()))

    def _hovered(self, f: _Flight) -> None:
        """The hover after a takeoff, as flown (an abort, an interruption or a lost
        flight controller cuts it short)."""
        outcome, hover, window = f.outcome, f.hover, f.window
        assert hover is not None and window is not None
        cut = None
        if hover.ticks < len(f.hover_ticks):
            if outcome.aborted:
                cut = "abort"
            elif outcome.interrupted:
                cut = "interruption"
            elif outcome.lost:
                cut = "flight controller's loss"
        rate = self.airframe.control_rate_hz
        outcome.hovers = hover.results(
            f.label, window[0], window[1], hover.ticks / rate, len(f.hover_ticks) / rate, cut
        )
