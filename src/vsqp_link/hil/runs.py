"""A loopback session: each control law in turn flies a sequence, into one MCAP log.

This is what ``vsqp-link hil`` without ``--port`` runs; the CLI only parses flags and
prints. Runs follow each other in one log on one simulation clock, each from hover.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import functools
import gc
import json
import threading
from collections.abc import Callable, Iterator
from collections.abc import Sequence as Seq
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vsqp_link import __version__
from vsqp_link.airframe import Airframe
from vsqp_link.control import Controller, ControllerConfig, LawName
from vsqp_link.errors import ConfigError, LinkError, PeerGone, RecorderError
from vsqp_link.hil.bridge import (
    Bridge,
    Clock,
    FlightController,
    LoopTiming,
    RunOutcome,
    SimulatedClock,
    StopRequest,
    WallClock,
)
from vsqp_link.hil.link import Link, LinkStats, is_serial, open_link
from vsqp_link.hil.loopback import LoopbackFlightController
from vsqp_link.hil.mavlink_fc import HilCounters, HilSettings, MavlinkFlightController
from vsqp_link.hil.motorbench import BENCH_LABEL, MotorStepTest
from vsqp_link.hil.offboard import OFFBOARD_URL, check_px4_sequence
from vsqp_link.hil.priority import (
    CLOCK_SPIN_S,
    ClockMode,
    Scheduling,
    default_spin_s,
    realtime_priority,
)
from vsqp_link.hil.protocol import (
    PX4_SENSOR_HZ,
    PX4_TRUTH_HZ,
    Dialect,
    LinkBudget,
    LinkRates,
    dialect_of,
    link_budget,
)
from vsqp_link.hil.px4 import PX4_LABEL, Px4FlightController, wait_for_heartbeat
from vsqp_link.hil.served import ServedFlightController
from vsqp_link.hil.wire import SingleWire
from vsqp_link.kernels import load_all
from vsqp_link.logs.recorder import LogLevel, McapRecorder
from vsqp_link.plant import ActuatorModel, ImuConfig, Plant, PlantConfig
from vsqp_link.serialize import jsonable
from vsqp_link.timeline import Timeline

if TYPE_CHECKING:
    from vsqp_link.logs.live import LiveServer
    from vsqp_link.plans import Plan

SERVE_S = 1e6
"""How long PX4's simulator runs without a sequence: until stopped (11.6 days) [s]."""

__all__ = [
    "BenchSession",
    "check_duration",
    "check_plan_link",
    "flown_and_disarmed",
    "link_rates",
    "run_ended",
    "HilOptions",
    "HilResult",
    "HilConnection",
    "connect_hil",
    "fly_session",
    "px4_session",
    "run_hil",
    "Session",
    "SessionResult",
    "default_log_path",
    "jsonable",
    "run_bench",
    "run_loopback",
]


# -- what `vsqp-link hil` asks for, and what counts as flown -------------------------------
def check_duration(duration_s: float | None, port: str | None, sequence: str | None) -> None:
    """``--duration`` serves PX4 for that long: only with a link and no sequence.

    Parameters
    ----------
    duration_s : float or None
        ``--duration`` [s]; None: not given.
    port : str or None
        ``--port``; None: loopback.
    sequence : str or None
        ``--sequence``; None: not given.
    """
    if duration_s is not None and (port is None or sequence is not None):
        raise ConfigError("--duration is for serving PX4 without a --sequence (with --port)")


def check_plan_link(plan: Plan, port: str | None, dry_run: bool) -> None:
    """A motor test-bench plan flies in loopback only (the vehicle clamped); one that
    takes off and lands flies PX4, over a link (a dry run may print it without).

    Parameters
    ----------
    plan : Plan
        The sequence to fly.
    port : str or None
        ``--port``; None: loopback.
    dry_run : bool
        ``--dry-run``: the plan is printed, not flown.
    """
    if plan.bench and port is not None:
        raise ConfigError(
            f"{plan.name} is a motor test-bench sequence: it runs in loopback only "
            "(the vehicle clamped), without --port"
        )
    if plan.flies_px4 and port is None and not dry_run:
        raise ConfigError(
            f"{plan.name} takes off and lands: PX4 flies it, with --port to PX4 "
            "(SITL: --port tcpin:127.0.0.1:4560, then start PX4)"
        )


def link_rates(airframe: Airframe, plan: Plan) -> LinkRates:
    """The link's rates for a plan: the sensors at the tick rate, the reference at 10
    Hz, or each tick where a ramp or a chirp changes it each tick (budgeted so).

    Parameters
    ----------
    airframe : Airframe
        The vehicle, whose control rate is the tick rate.
    plan : Plan
        The sequence to fly.
    """
    rate = airframe.control_rate_hz
    return LinkRates(sensor_hz=rate, reference_hz=rate if plan.changes_every_tick else 10.0)


def flown_and_disarmed(outcomes: Seq[RunOutcome]) -> tuple[list[RunOutcome], list[RunOutcome]]:
    """The runs that flew, and those the flight controller never armed: these flew
    nothing, and their figures would be those of a vehicle falling or at rest, not of a
    law.

    Parameters
    ----------
    outcomes : Sequence[RunOutcome]
        A session's runs.
    """
    disarmed = [o for o in outcomes if o.ticks and not o.armed_ticks]
    return [o for o in outcomes if o not in disarmed], disarmed


def run_ended(outcome: RunOutcome) -> str:
    """How a run ended: interrupted, aborted, lost (its flight controller) or completed.

    Parameters
    ----------
    outcome : RunOutcome
        The run.
    """
    if outcome.interrupted:
        return "interrupted"
    return "aborted" if outcome.aborted else ("lost" if outcome.lost else "completed")


def default_log_path(sequence: str, folder: str | Path = "logs") -> Path:
    """``logs/<sequence>-<UTC time>.mcap``, not overwriting an existing file.

    Parameters
    ----------
    sequence : str
        What the file's name starts with (the sequence's name, as a file name takes it).
    folder : str or Path
        The folder of the log (relative: to the working directory).
    """
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%d-%H%M%S")
    base = Path(folder) / f"{sequence}-{stamp}"
    path = Path(f"{base}.mcap")  # (with_suffix would cut a name with a dot: "v1.2-...")
    i = 1
    while path.exists():
        path = Path(f"{base}-{i}.mcap")
        i += 1
    return path


def airframe_metadata(airframe: Airframe, text: str) -> dict[str, str]:
    """The log's ``airframe`` metadata record: name, source and the whole TOML."""
    return {"name": airframe.name, "source": airframe.source, "toml": text}


@dataclass(frozen=True)
class Session:
    """What a session flies, and how: in loopback, or over a link (with
    :class:`HilOptions`). The laws' runs, the vehicle, the sensors, the clock and the log.

    Attributes
    ----------
    airframe : Airframe
    airframe_text : str
        The TOML the airframe came from (kept in the log's metadata).
    timeline : Timeline
    controllers : dict of law names to ControllerConfig
        The laws to fly, in order, with their settings.
    out : Path
    plant : PlantConfig
    imu : ImuConfig
    clock_mode : ClockMode
        Simulated (as fast as it runs; over a link, lockstep) or paced to the wall.
    runs : tuple of (law name, Timeline) pairs, or None
        What flies, in order: a law and its timeline each (a sequence file's
        repetitions and order); None: each law of ``controllers`` flies ``timeline``.
    sequence_toml : str
        The sequence file as TOML (kept in the log's metadata).
    rt_priority : int
        On the wall's clock: the ``SCHED_FIFO`` priority of the loop's thread while it
        flies (:mod:`vsqp_link.hil.priority`); 0 for normal scheduling.
    live : LiveServer or None
        Where the log's messages also stream live as they are written (``--live``).
    spin_s : float
        On the wall's clock, in loopback: how long the end of each tick's wait polls
        instead of sleeping [s]; the wall clock polls the last ``min(spin_s,
        CLOCK_SPIN_S)`` of it (:mod:`vsqp_link.hil.priority`). Over a link,
        ``HilSettings.spin_s`` is taken instead.
    time_parts : bool
        Time each part of a tick (``LoopTiming``: the benchmark's breakdown); the whole
        tick is timed always.
    exact_log : bool
        Keep each value of the log's ticks as float32 holds it, not rounded to the
        resolutions its schema gives (``McapRecorder(rounded=False)``; docs/logs.md).
    """

    airframe: Airframe
    airframe_text: str
    timeline: Timeline
    controllers: dict[LawName, ControllerConfig]
    out: Path
    plant: PlantConfig = field(default_factory=PlantConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    clock_mode: ClockMode = ClockMode.SIMULATED
    runs: tuple[tuple[LawName, Timeline], ...] | None = None
    sequence_toml: str = ""
    rt_priority: int = 10
    live: LiveServer | None = None
    spin_s: float = field(default_factory=default_spin_s)
    time_parts: bool = False
    exact_log: bool = False

    def flights(self) -> tuple[tuple[LawName, Timeline], ...]:
        if self.runs is not None:
            return self.runs
        return tuple((k, self.timeline) for k in self.controllers)

    @property
    def n_ticks(self) -> int:
        """Control ticks of the whole session (without aborts)."""
        rate = self.airframe.control_rate_hz
        return sum(int(round(seq.duration_s * rate)) for _, seq in self.flights())

    def metadata(self) -> dict[str, dict[str, str]]:
        return {
            "airframe": airframe_metadata(self.airframe, self.airframe_text),
            "controllers": {str(k): json.dumps(jsonable(c)) for k, c in self.controllers.items()},
            "run": {
                "software": "vsqp-link",
                "version": __version__,
                "flight_controller": "loopback",
                "sequence": self.timeline.name,
                "sequence_definition": json.dumps(
                    [{"controller": str(k), "timeline": jsonable(q)} for k, q in self.flights()]
                ),
                "sequence_toml": self.sequence_toml,
                "controllers": ",".join(dict.fromkeys(str(k) for k, _ in self.flights())),
                "plant": json.dumps(jsonable(self.plant)),
                "imu": json.dumps(jsonable(self.imu)),
                "seed": str(self.imu.seed),
                "clock": self.clock_mode.value,
                "control_rate_hz": f"{self.airframe.control_rate_hz:g}",
                "started_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            },
        }


@dataclass
class SessionResult:
    """What a session gave: the log, the runs' figures, timing, and whether cut short.

    Attributes
    ----------
    log : Path
        The MCAP log written.
    outcomes : list[RunOutcome]
        The runs' figures, in the order flown (an interrupted run, or one whose flight
        controller went away, included).
    timing : LoopTiming
        Wall time spent per part of the loop, and ticks run.
    messages : int
        Messages written to the log.
    interrupted : bool
        Ctrl-C (or ``stop``) ended the session.
    late_ticks : int
        Ticks the wall clock counted late (0 on the simulated clock).
    error : str or None
        Why the log or the link ended the session (a full disk, a flight controller
        that does not answer), or None.
    aborted : str or None
        Why a limit of the sequence ended the session, or None.
    lost : str or None
        How the flight controller went away mid-run, ending the session, or None.
    """

    log: Path
    outcomes: list[RunOutcome] = field(default_factory=list)
    timing: LoopTiming = field(default_factory=LoopTiming)
    messages: int = 0
    interrupted: bool = False
    late_ticks: int = 0
    error: str | None = None
    aborted: str | None = None
    lost: str | None = None


def run_loopback(
    session: Session,
    progress: Callable[[int], None] | None = None,
    extra_sinks: Seq[Any] = (),
    stop: threading.Event | None = None,
    warn: Callable[[str], None] = lambda text: None,
    gcs: str | None = None,
) -> SessionResult:
    """Fly every controller of the session in turn; Ctrl-C ends it with a readable log.

    A log that cannot be written any more (a full disk) ends the session with
    ``error`` set; what was recorded before stays in the file.

    Parameters
    ----------
    session : Session
        What flies, and how.
    progress : Callable[[int], None] or None
        Called with the ticks done as the runs go: 100 each time a run has flown
        another 100 (the session's ticks: :attr:`Session.n_ticks`); None: not told.
    extra_sinks : sequence of Sink
        Sinks given each tick beside the log's recorder (a status line).
    stop : threading.Event or None
        When set, the run ends at the next tick boundary as Ctrl-C ends it (a
        :class:`~vsqp_link.hil.bridge.StopRequest` says what asked, in the log).
    warn : Callable[[str], None]
        Told a warning line: real-time priority refused, or a loop far behind the wall.
    gcs : str or None
        A MAVLink URL where a ground station is shown the vehicle
        (:class:`~vsqp_link.hil.served.ServedFlightController`); None: none.
    """
    fc: FlightController = LoopbackFlightController(session.airframe, session.controllers)
    clock: Clock = (
        WallClock(spin_s=min(CLOCK_SPIN_S, session.spin_s))
        if session.clock_mode is ClockMode.WALL
        else SimulatedClock()
    )
    if gcs is None:
        return fly_session(session, fc, clock, "loopback", progress, extra_sinks, stop, warn=warn)
    link = open_link(gcs)
    try:
        fc = ServedFlightController(fc, session.airframe, link)
        # the ground station is shown the GPS fix a flight controller would have
        session = dataclasses.replace(
            session, imu=dataclasses.replace(session.imu, navigation=True)
        )
        return fly_session(
            session,
            fc,
            clock,
            f"loopback, served on {gcs}",
            progress,
            extra_sinks,
            stop,
            warn=warn,
        )
    finally:
        link.close()


def _overrun(
    scheduling: Scheduling,
    rec: McapRecorder,
    warn: Callable[[str], None],
    sim_time_s: float,
    behind_s: float,
) -> None:
    """The loop is far behind the wall: real time buys it nothing; give the core back."""
    scheduling.drop()
    text = (
        f"the loop is {behind_s:.2f} s behind the wall clock: it cannot keep this rate "
        "here; real-time priority dropped"
    )
    warn(f"warning: {text}")
    rec.event(int(round(sim_time_s * 1e6)), text, LogLevel.WARNING)


@contextlib.contextmanager
def _no_gc_pauses(on: bool) -> Iterator[None]:
    """No cyclic garbage collection while the loop keeps the wall clock.

    The loop makes no reference cycles (its arrays are freed as they go); a full
    collection in the middle of a real-time run is a pause of several ticks.
    """
    if not on or not gc.isenabled():
        yield
        return
    frozen_before = gc.get_freeze_count() > 0  # (the command line's imports stay frozen)
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()
        if not frozen_before:
            gc.unfreeze()


def fly_session(
    session: Session,
    fc: FlightController,
    clock: Clock,
    what: str,
    progress: Callable[[int], None] | None = None,
    extra_sinks: Seq[Any] = (),
    stop: threading.Event | None = None,
    metadata: dict[str, dict[str, str]] | None = None,
    attach: Callable[[McapRecorder], None] | None = None,
    warn: Callable[[str], None] = lambda text: None,
    start_us: int = 0,
) -> SessionResult:
    """The one session loop: every controller of ``session`` flies, by ``fc``, into one log.

    A :class:`~vsqp_link.errors.LinkError` or a full disk ends the session with
    ``error`` set, the log finished. Paced to the wall clock, the loop runs at the
    session's real-time priority.

    Parameters
    ----------
    session : Session
        What flies, and how.
    fc : FlightController
        The flight controller that flies every run.
    clock : Clock
        The loop's clock: a :class:`~vsqp_link.hil.bridge.WallClock` paces it to the
        wall.
    what : str
        The flight controller's name in the log (its metadata and first event).
    progress : Callable[[int], None] or None
        Called with the ticks done as the runs go: 100 each time a run has flown
        another 100; None: not told.
    extra_sinks : sequence of Sink
        Sinks given each tick beside the log's recorder (a status line).
    stop : threading.Event or None
        When set, the run ends at the next tick boundary as Ctrl-C ends it (a
        :class:`~vsqp_link.hil.bridge.StopRequest` says what asked, in the log).
    metadata : dict[str, dict[str, str]] or None
        Metadata records added to the session's, by name (the HIL link's); None: none.
    attach : Callable[[McapRecorder], None] or None
        Given the recorder before the first run (the MAVLink flight controller logs
        its events and raw frames there); None: nothing is.
    warn : Callable[[str], None]
        Told a warning line: real-time priority refused, or a loop far behind the wall.
    start_us : int
        Time of the first tick [us]; each run starts where the one before ended (PX4
        takes a sensor time of 0 for no data).
    """
    # build every law and the plant once before the log is opened: a bad setting (or a
    # kernel that was not built) runs nothing
    load_all()
    for config in session.controllers.values():
        Controller(session.airframe, config)
    Plant(session.airframe, session.plant)
    wire = SingleWire(session.airframe)
    result = SessionResult(log=session.out)
    meta = session.metadata()
    meta["run"]["flight_controller"] = what
    meta.update(metadata or {})
    paced = isinstance(clock, WallClock)
    # paced to the wall: small chunks, compressed fast (a chunk's compression is a
    # pause of the loop); as fast as possible: zstd's smaller files. Chunks of 128 KB
    # (a third of a second at 500 Hz): `logs analyze` decodes whole chunks to read a
    # step's window, and takes half the time it took with 512 KB ones, for a log 0.3 %
    # larger
    chunk = 64 * 1024 if paced else 128 * 1024
    compression = "lz4" if paced else "zstd"
    n = session.airframe.n_actuators
    with (
        McapRecorder(
            session.out,
            n,
            meta,
            chunk_size=chunk,
            compression=compression,
            rounded=not session.exact_log,
        ) as rec,
        _no_gc_pauses(paced),
        realtime_priority(session.rt_priority if paced else 0) as scheduling,
    ):
        rec.live = session.live
        if attach is not None:
            attach(rec)
        if scheduling.refused is not None:
            warn(f"warning: {scheduling.refused}; ticks may be missed")
        if paced:
            rec.event(
                0,
                f"loop scheduling: {scheduling.describe()}",
                LogLevel.INFO if scheduling.refused is None else LogLevel.WARNING,
            )
        if isinstance(clock, WallClock) and scheduling.priority:
            clock.on_overrun = functools.partial(_overrun, scheduling, rec, warn)
        bridge = Bridge(
            session.airframe,
            session.plant,
            session.imu,
            clock,
            [rec, *extra_sinks],
            stop=stop,
            wire=wire,
            time_parts=session.time_parts,
        )
        rec.event(
            0,
            f"vsqp-link {__version__}: {what} session, sequence "
            f"{session.timeline.name}, controllers "
            f"{', '.join(dict.fromkeys(str(k) for k, _ in session.flights()))}",
        )
        first_us = start_us
        try:
            for i, (kind, timeline) in enumerate(session.flights()):
                outcome = bridge.fly(fc, kind, timeline, start_us, i, progress)
                result.outcomes.append(outcome)
                start_us = outcome.end_us
                if outcome.aborted is not None:
                    # a limit was breached: nothing more flies; the log is finished
                    result.aborted = outcome.aborted
                    rec.event(
                        outcome.end_us,
                        f"sequence aborted ({outcome.aborted}); the runs after it did not fly",
                        LogLevel.ERROR,
                    )
                    break
        except PeerGone as gone:
            # the flight controller went away mid-run: what was flown is the result
            result.lost = str(gone)
            if bridge.interrupted_run is not None:
                result.outcomes.append(bridge.interrupted_run)
            rec.event(first_us + bridge.timing.ticks * bridge.tick_us, str(gone), LogLevel.ERROR)
        except (RecorderError, LinkError) as exc:
            # a full disk, a flight controller that never answers: stop here; the
            # chunks written so far stay readable
            result.error = str(exc)
            if isinstance(exc, LinkError):
                with contextlib.suppress(RecorderError):
                    at_us = first_us + bridge.timing.ticks * bridge.tick_us
                    rec.event(at_us, str(exc), LogLevel.ERROR)
        except KeyboardInterrupt:
            result.interrupted = True
            if bridge.interrupted_run is not None:
                result.outcomes.append(bridge.interrupted_run)
            by = stop.reason if isinstance(stop, StopRequest) else "the user (Ctrl-C)"
            rec.event(
                first_us + bridge.timing.ticks * bridge.tick_us,
                f"interrupted by {by}",
                LogLevel.WARNING,
            )
        result.timing = bridge.timing
        result.messages = rec.messages
        result.late_ticks = clock.late_ticks
    return result


@dataclass(frozen=True)
class BenchSession:
    """A motor test bench session: the vehicle clamped, open-loop motor steps.

    Attributes
    ----------
    airframe : Airframe
    airframe_text : str
        The TOML the airframe came from (kept in the log's metadata).
    test : MotorStepTest
        The motor commands played, and when.
    out : Path
        The MCAP log to write.
    actuators : ActuatorModel
        How the plant's motors respond to the commands.
    imu : ImuConfig
    """

    airframe: Airframe
    airframe_text: str
    test: MotorStepTest
    out: Path
    actuators: ActuatorModel = ActuatorModel.REALISTIC
    imu: ImuConfig = field(default_factory=ImuConfig)

    def metadata(self) -> dict[str, dict[str, str]]:
        return {
            "airframe": airframe_metadata(self.airframe, self.airframe_text),
            "run": {
                "software": "vsqp-link",
                "version": __version__,
                "flight_controller": "motor bench (open loop)",
                "sequence": "motor-step-test",
                "plant": json.dumps(jsonable(PlantConfig(actuators=self.actuators, bench=True))),
                "imu": json.dumps(jsonable(self.imu)),
                "seed": str(self.imu.seed),
                "bench_commands_pprz": json.dumps(jsonable(self.test.commands)),
                "bench_start_s": json.dumps(jsonable(self.test.start_s)),
                "started_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            },
        }


def run_bench(session: BenchSession, bench: FlightController) -> SessionResult:
    """Play a motor step test on the clamped vehicle, through the one bridge loop.

    Parameters
    ----------
    session : BenchSession
        The test, the vehicle and the log.
    bench : FlightController
        What plays the test's commands
        (:class:`~vsqp_link.hil.motorbench.MotorBench`).
    """
    load_all()
    result = SessionResult(log=session.out)
    plant = PlantConfig(actuators=session.actuators, bench=True)
    # every value as float32 holds it: identifying a motor's lag reads the change of
    # its state tick by tick, which the log's rounding would bias (docs/logs.md)
    n = session.airframe.n_actuators
    with McapRecorder(session.out, n, session.metadata(), rounded=False) as rec:
        bridge = Bridge(session.airframe, plant, session.imu, SimulatedClock(), [rec])
        try:
            result.outcomes.append(bridge.fly(bench, BENCH_LABEL, session.test.timeline()))
        except RecorderError as exc:
            result.error = str(exc)
        except KeyboardInterrupt:
            result.interrupted = True
        result.timing = bridge.timing
        result.messages = rec.messages
    return result


@dataclass(frozen=True)
class HilOptions:
    """The MAVLink side of a HIL session (``vsqp-link hil --port``).

    Attributes
    ----------
    port : str
        Serial device or pymavlink URL.
    baud : int
        Serial baud rate (ignored on network links).
    settings : HilSettings
    signing_key : bytes, optional
        MAVLink 2 signing key (``--signing-key FILE``).
    gcs : str, optional
        URL of another ground station to forward the flight controller's traffic to.
    dialect : Dialect
        What the flight controller speaks (``--fc``); ``auto`` tells by its HEARTBEAT.
    sequence_given : bool
        The user named a sequence; with PX4 and none, the bridge serves as PX4's
        simulator for ``duration_s`` (None: until stopped).
    duration_s : float, optional
    rate_hz : float, optional
        The tick rate the user asked for (``--rate``); with PX4 and none, PX4's.
    offboard : str, optional
        PX4's API link (``--offboard``), where a sequence that takes off flies PX4
        through offboard setpoints (:class:`~vsqp_link.hil.offboard.Px4Pilot`).
    """

    port: str
    baud: int = 921600
    settings: HilSettings = field(default_factory=HilSettings)
    signing_key: bytes | None = None
    gcs: str | None = None
    dialect: Dialect = Dialect.AUTO
    sequence_given: bool = True
    duration_s: float | None = None
    rate_hz: float | None = None
    offboard: str = OFFBOARD_URL

    def budget(self, n_channels: int) -> LinkBudget:
        baud = self.baud if is_serial(self.port) else None
        return link_budget(
            self.settings.rates, n_channels, baud, self.signing_key is not None, self.dialect
        )

    def metadata(self, n_channels: int, clock_mode: ClockMode) -> dict[str, str]:
        s = self.settings
        return {
            "port": self.port,
            "dialect": self.dialect.value,
            "baud": str(self.baud) if is_serial(self.port) else "",
            "clock": "lockstep" if clock_mode is ClockMode.SIMULATED else "realtime",
            "sensor_rate_hz": f"{s.rates.sensor_hz:g}",
            "truth_rate_hz": f"{s.rates.truth_hz:g}",
            "gps_rate_hz": f"{s.rates.gps_hz:g}",
            "signing": "on" if self.signing_key is not None else "off",
            "timeout_s": f"{s.timeout_s:g}",
            "failsafe": s.failsafe.value,
            "hold_s": f"{s.hold_s:g}",
            "fc_system": str(s.fc_system),
            "fc_component": str(s.fc_component),
            "gcs": self.gcs or "",
            "offboard": self.offboard if self.dialect is Dialect.PX4 else "",
            "budget": self.budget(n_channels).describe(),
        }


@dataclass
class HilResult(SessionResult):
    """A session result with the link's counters.

    Attributes
    ----------
    log : Path
        The MCAP log written.
    outcomes : list[RunOutcome]
        The runs' figures, in the order flown (an interrupted run, or one whose flight
        controller went away, included).
    timing : LoopTiming
        Wall time spent per part of the loop, and ticks run.
    messages : int
        Messages written to the log.
    interrupted : bool
        Ctrl-C (or ``stop``) ended the session.
    late_ticks : int
        Ticks the wall clock counted late (0 on the simulated clock).
    error : str or None
        Why the log or the link ended the session (a full disk, a flight controller
        that does not answer), or None.
    aborted : str or None
        Why a limit of the sequence ended the session, or None.
    lost : str or None
        How the flight controller went away mid-run, ending the session, or None.
    counters : HilCounters
        What happened on the HIL link during the session.
    link : LinkStats
        The link's counters: frames, bytes, errors.
    tick_times_s : list[float] or None
        Real time with ``keep_times``: the wall time each tick began [s].
    dialect : Dialect
        What the flight controller spoke.
    serve : bool
        PX4's simulator without a sequence: it ran until stopped.
    fc_said : str
        What the flight controller said last (``STATUSTEXT``).
    """

    counters: HilCounters = field(default_factory=HilCounters)
    link: LinkStats = field(default_factory=LinkStats)
    tick_times_s: list[float] | None = None
    dialect: Dialect = Dialect.VSQP
    serve: bool = False
    fc_said: str = ""


@dataclass
class HilConnection:
    """An open link to a flight controller, known by its HEARTBEAT, and what flies on it
    (:func:`connect_hil`).

    Attributes
    ----------
    link : Link
        The open link to the flight controller.
    options : HilOptions
        The link's options, with the dialect told (on PX4, with PX4's rates).
    session : Session
        What flies: on PX4, the session as PX4's simulator (:func:`px4_session`).
    heartbeat : Any
        The flight controller's ``HEARTBEAT`` (a pymavlink message); None where the
        dialect was given (``--fc``), not told by it.
    serve : bool
        PX4's simulator without a sequence or ``--duration``: it runs until stopped.
    heard : list[Any]
        Frames heard before the HEARTBEAT, for the flight controller to act on.
    """

    link: Link
    options: HilOptions
    session: Session
    heartbeat: Any = None
    serve: bool = False
    heard: list[Any] = field(default_factory=list)

    def close(self) -> None:
        self.link.close()


def px4_session(session: Session, options: HilOptions) -> tuple[Session, bool]:
    """The session as PX4's simulator, and whether it runs until stopped.

    PX4 flies its own controllers: one run, named ``px4``, of a sequence of holds (one
    that steps our laws' references cannot be flown on PX4), or without a sequence
    for ``duration_s`` or until stopped. The vehicle starts at rest on the ground,
    its sensors as PX4's checks take real ones (:meth:`ImuConfig.px4`), at PX4's sensor
    rate unless ``--rate`` was given.

    Parameters
    ----------
    session : Session
        The session asked for.
    options : HilOptions
        The link's options: whether a sequence was given, ``duration_s`` and ``rate_hz``.
    """
    serve = not options.sequence_given
    if serve:
        duration = options.duration_s if options.duration_s is not None else SERVE_S
        seq = Timeline(PX4_LABEL, duration, description="PX4's simulator")
        serve = options.duration_s is None
    else:
        seq = session.timeline
        if seq.flies_px4:
            check_px4_sequence(seq)
        elif seq.steps or seq.actions:
            raise ConfigError(
                f"sequence {seq.name} steps the references of our laws (or arms them), "
                "which PX4 does not take: PX4 flies its own controllers, and a sequence "
                "for PX4 takes off (a takeoff segment, as in px4-yaw-step). Run without "
                "--sequence to serve PX4 as its simulator (--duration S to stop)"
            )
    airframe = session.airframe
    rate = options.rate_hz or PX4_SENSOR_HZ
    if rate != airframe.control_rate_hz:
        airframe = airframe.with_control_rate(rate)
    px4 = dataclasses.replace(
        session,
        airframe=airframe,
        timeline=seq,
        controllers={},
        runs=((PX4_LABEL, seq),),
        plant=dataclasses.replace(session.plant, initial_altitude_m=0.0),
        imu=ImuConfig.px4(session.imu.seed),
    )
    return px4, serve


def connect_hil(
    session: Session,
    options: HilOptions,
    warn: Callable[[str], None] = lambda text: None,
    ready: Callable[[], None] | None = None,
) -> HilConnection:
    """Open the port and learn which flight controller is on it (``auto``: from its
    HEARTBEAT); with PX4, the session becomes PX4's simulator (:func:`px4_session`).

    The link budget is checked (refused above 90 %, ``warn`` told above 50 %) before
    anything is waited for, and again for PX4's rates; ``ready``, when given, is called
    between the first check and the wait (it raises to call the session off).

    Parameters
    ----------
    session : Session
        What flies.
    options : HilOptions
        The link: its port, and the dialect (``auto``: told by the HEARTBEAT).
    warn : Callable[[str], None]
        Told a warning line: a link loaded above 50 %, and that we wait for the
        HEARTBEAT.
    ready : Callable[[], None] or None
        Called between the first budget check and the wait; None: nothing is.
    """
    link = open_link(
        options.port,
        options.baud,
        peer_system=options.settings.fc_system,
        signing_key=options.signing_key,
        spin_s=options.settings.spin_s,
    )
    try:
        heartbeat: Any = None
        heard: list[Any] = []
        dialect = options.dialect
        n_channels = int(session.airframe.channels.max()) + 1
        check_budget(options.budget(n_channels), warn)
        if ready is not None:
            ready()
        if dialect is Dialect.AUTO:
            heartbeat, heard = wait_for_heartbeat(link, options.settings, waiting=warn)
            dialect = dialect_of(heartbeat)
        serve = False
        if dialect is Dialect.PX4:
            session, serve = px4_session(session, options)
            rate = session.airframe.control_rate_hz
            settings = dataclasses.replace(
                options.settings,
                rates=LinkRates(sensor_hz=rate, truth_hz=min(PX4_TRUTH_HZ, rate)),
            )
            options = dataclasses.replace(options, settings=settings, dialect=dialect)
            check_budget(options.budget(n_channels), warn)
        options = dataclasses.replace(options, dialect=dialect)
        if dialect is not Dialect.PX4 and any(q.flies_px4 for _, q in session.flights()):
            raise ConfigError(
                f"sequence {session.timeline.name} takes off and lands: it flies PX4, and "
                f"the flight controller on {options.port} is not PX4 (its HEARTBEAT)"
            )
        return HilConnection(link, options, session, heartbeat, serve, heard)
    except BaseException:
        link.close()
        raise


def check_budget(budget: LinkBudget, warn: Callable[[str], None]) -> None:
    """Refuse a link loaded above 90 %; warn above 50 %."""
    if budget.load > 0.9:
        raise ConfigError(f"{budget.describe()}: above 90 %, lower --rate or raise --baud")
    if budget.load > 0.5:
        warn(f"warning: {budget.describe()}")


def run_hil(
    session: Session,
    options: HilOptions,
    progress: Callable[[int], None] | None = None,
    extra_sinks: Seq[Any] = (),
    stop: threading.Event | None = None,
    warn: Callable[[str], None] = lambda text: None,
    watch: Callable[[MavlinkFlightController], None] | None = None,
    keep_times: bool = False,
    confirm: Callable[[], None] | None = None,
    connection: HilConnection | None = None,
) -> HilResult:
    """Fly every controller of ``session`` by the flight controller on ``options.port``.

    Parameters
    ----------
    session : Session
        What flies, and how.
    options : HilOptions
        The MAVLink side: the port, the dialect, the link's settings.
    progress : Callable[[int], None] or None
        Called with the ticks done as the runs go: 100 each time a run has flown
        another 100; None: not told.
    extra_sinks : sequence of Sink
        Sinks given each tick beside the log's recorder (a status line).
    stop : threading.Event or None
        When set, the run ends at the next tick boundary as Ctrl-C ends it (a
        :class:`~vsqp_link.hil.bridge.StopRequest` says what asked, in the log).
    warn : Callable[[str], None]
        Told a line to show: a warning (the link's load, the loop's scheduling, the
        link's exchanges) or what the flight controller says (``STATUSTEXT``).
    watch : Callable[[MavlinkFlightController], None] or None
        Given the flight controller once it is made, before anything flies (a status
        line reads its counters); None: nothing is.
    keep_times : bool
        On the wall's clock: keep the wall time each tick began
        (:attr:`HilResult.tick_times_s`).
    confirm : Callable[[], None] or None
        Called once the port is open and the budget checked, before anything flies; it
        raises to call the session off. None: nothing is asked.
    connection : HilConnection or None
        The port already open (:func:`connect_hil`), whose session and options then
        replace these; None: it is opened here.
    """
    if connection is None:
        connection = connect_hil(session, options, warn)
    session, options, link = connection.session, connection.options, connection.link
    airframe = session.airframe
    n_channels = int(airframe.channels.max()) + 1
    px4 = options.dialect is Dialect.PX4
    gcs = offboard = None
    try:
        if confirm is not None:
            confirm()  # the port is open and the budget fits: ask before flying
        if options.gcs is not None:
            gcs = open_link(options.gcs)
        fc: MavlinkFlightController
        if px4:
            if session.timeline.flies_px4:
                offboard = open_link(options.offboard, peer_system=options.settings.fc_system)
            fc = Px4FlightController(
                link,
                airframe,
                options.settings,
                gcs=gcs,
                warn=warn,
                offboard=offboard,
                steps=session.timeline.steps,
                clock_mode=session.clock_mode,
            )
        else:
            fc = MavlinkFlightController(
                link, airframe, options.settings, gcs=gcs, warn=warn, clock_mode=session.clock_mode
            )
        fc.fc_heartbeat = connection.heartbeat
        if watch is not None:
            watch(fc)
        # real time: a tick that starts a whole period late is a missed tick
        clock: Clock = (
            SimulatedClock()
            if session.clock_mode is ClockMode.SIMULATED
            else WallClock(
                tolerance_s=fc.period_s,
                keep_times=keep_times,
                spin_s=min(CLOCK_SPIN_S, options.settings.spin_s),
            )
        )

        def attach(rec: McapRecorder) -> None:
            fc.log = rec
            rec.event(0, f"HIL link: {options.port}; {options.budget(n_channels).describe()}")
            # what it said and asked for before the log opened (and its HEARTBEAT, which
            # a ground station on --gcs is owed as much as the rest of its traffic)
            first = [] if connection.heartbeat is None else [connection.heartbeat]
            fc.handle([*first, *connection.heard])

        # the link sends the magnetometer, barometer and GPS too (and the log says so)
        session = dataclasses.replace(
            session, imu=dataclasses.replace(session.imu, navigation=True)
        )
        base = fly_session(
            session,
            fc,
            clock,
            f"mavlink {options.port}",
            progress,
            extra_sinks,
            stop,
            {"link": options.metadata(n_channels, session.clock_mode)},
            attach,
            warn,
            start_us=fc.tick_us if px4 else 0,
        )
        if not px4:
            with contextlib.suppress(LinkError):
                fc.set_armed(False)
    finally:
        link.close()
        if gcs is not None:
            gcs.close()
        if offboard is not None:
            offboard.close()
    result = HilResult(**{f.name: getattr(base, f.name) for f in dataclasses.fields(base)})
    result.counters = fc.counters
    result.link = link.stats
    result.tick_times_s = clock.times
    result.dialect = options.dialect
    result.serve = connection.serve
    result.fc_said = fc.fc_said
    return result
