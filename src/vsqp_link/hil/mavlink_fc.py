"""A flight controller on the far side of a MAVLink link (hardware, SITL or ``vsqp-link fc``).

:class:`MavlinkFlightController` is the bridge's :class:`~vsqp_link.hil.bridge.FlightController`
for HIL: each :meth:`exchange` sends the tick's sensor messages and returns the
actuator commands the flight controller answers with. Two clock modes:

- **lockstep**: the plant waits for the answer to each sensor packet (its
  ``time_usec`` is the flight controller's clock). Until the first answer of a run the
  first packet is repeated at the wall-clock tick rate (a flight controller may boot
  on the wall clock), then the loop locks. A tick whose reference changed waits, before
  it is sent, for the flight controller to acknowledge the new ``VSQP_REF``: a
  reference lost on the way is sent again, and no tick is flown on the old one.
- **real time**: the bridge's wall clock paces the plant; each tick flies the answer
  to the previous packet (a fixed one-tick transport delay). Ticks without a new
  command are *missing*, ticks flown on an older one are *late*.

Faults: a flight controller silent for ``timeout_s`` triggers the failsafe policy
(``cut``: motors to their minimum; ``hold``: the last command for ``hold_s``, then
cut), logged as an event; the loop goes on at the wall-clock rate and resumes when
answers come back, re-selecting the law and re-arming a flight controller that
restarted. Controls that are NaN or infinite are rejected (the last command stays),
controls out of range are clamped; both are counted and logged.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from vsqp_link.airframe import Airframe
from vsqp_link.control import LawName, law_of
from vsqp_link.errors import ConfigError, LinkError, PeerGone
from vsqp_link.hil.link import Link
from vsqp_link.hil.priority import ClockMode, default_spin_s
from vsqp_link.hil.protocol import (
    ARMED,
    FC_COMPONENT,
    FC_SYSTEM,
    LinkRates,
    SensorMessages,
    decode_reference_ack,
    frame_problem,
    law_mode,
    mavlink,
    text,
)
from vsqp_link.hil.relay import GroundStationRelay
from vsqp_link.hil.telemetry import DEFAULT_RATES_HZ
from vsqp_link.logs.events import LogLevel
from vsqp_link.signals import ActuatorCommand, Reference, SensorPacket

__all__ = ["Failsafe", "HilCounters", "HilSettings", "MavlinkFlightController"]


class Failsafe(StrEnum):
    """What the plant's motors get while the flight controller is silent."""

    CUT = "cut"
    HOLD = "hold"


@dataclass(frozen=True)
class HilSettings:
    """How the bridge talks to a MAVLink flight controller.

    Attributes
    ----------
    rates : LinkRates
    timeout_s : float
        Silence [s of wall time] after which the failsafe starts.
    failsafe : Failsafe
    hold_s : float
        How long ``hold`` keeps the last command before cutting [s].
    lost_after_s : float or None
        How long the failsafe waits for the flight controller to come back before the
        run ends (:class:`~vsqp_link.errors.PeerGone`) [s]; None: ``hold_s``.
    connect_timeout_s : float
        How long to wait for the flight controller to answer at all [s].
    fc_system, fc_component : int
        The flight controller's ids; frames from other systems are ignored.
    spin_s : float
        How long a wait for the flight controller polls before it sleeps [s]
        (:class:`~vsqp_link.hil.link.Link`); by default 0.5 ms, 0 on one core.
    """

    rates: LinkRates = field(default_factory=LinkRates)
    timeout_s: float = 0.5
    failsafe: Failsafe = Failsafe.CUT
    hold_s: float = 1.0
    lost_after_s: float | None = None
    connect_timeout_s: float = 10.0
    fc_system: int = FC_SYSTEM
    fc_component: int = FC_COMPONENT
    spin_s: float = field(default_factory=default_spin_s)

    def __post_init__(self) -> None:
        for name in ("timeout_s", "hold_s", "connect_timeout_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be positive, got {getattr(self, name)}")
        if not self.spin_s >= 0:
            raise ConfigError(f"spin_s must be 0 or more, got {self.spin_s}")
        if self.lost_after_s is not None and not self.lost_after_s > 0:
            raise ConfigError(f"lost_after_s must be positive, got {self.lost_after_s}")

    @property
    def lost_after(self) -> float:
        """Silence past the failsafe's start after which the run ends [s]."""
        return self.hold_s if self.lost_after_s is None else self.lost_after_s


@dataclass
class HilCounters:
    """What happened on the HIL link during a session."""

    ticks: int = 0
    answers: int = 0
    missing: int = 0
    """Real time: ticks without any new command."""
    late: int = 0
    """Real time: ticks flown on a command answering an earlier packet."""
    stale: int = 0
    """Lockstep: answers to an earlier packet (repeats), ignored."""
    resent: int = 0
    """Lockstep: ticks sent again for want of an answer (lost or corrupted frames)."""
    reference_resent: int = 0
    """Lockstep: new references sent again for want of their acknowledgement."""
    reference_late: int = 0
    """Real time: answers to a tick the flight controller computed before it had the
    tick's reference (a lost ``VSQP_REF``, made good by its 10 Hz repeat)."""
    future: int = 0
    """Answers stamped later than any tick sent (another time base): refused."""
    rejected_controls: int = 0
    clamped_controls: int = 0
    failsafes: int = 0
    resumptions: int = 0
    failsafe_ticks: int = 0
    unanswered: int = 0
    """PX4, lockstep: steps PX4 did not answer (its control loop did not run on them),
    followed by the next step; never sent again with their old time."""
    unmatched: int = 0
    """PX4, lockstep: answers whose ``time_usec`` is that of no step sent."""
    superseded: int = 0
    """PX4, real time: answers replaced by a newer one before a tick could fly them."""
    locked_at_us: int | None = None
    """Lockstep: the simulation time of the first answer [us], when the plant stopped
    stepping at wall pace and began stepping once per answer."""


class EventSink(Protocol):
    def event(self, time_us: int, message: str, level: int = LogLevel.INFO) -> None: ...

    def frames(self, time_us: int, direction: str, data: bytes, count: int) -> None: ...

    def location(
        self,
        time_us: int,
        latitude_deg: float,
        longitude_deg: float,
        altitude_m: float,
        horizontal_std_m: float,
        vertical_std_m: float,
    ) -> None: ...


_SAY_PER_S = 5
"""STATUSTEXT lines of the flight controller on stderr per second, at most."""

_ACK_PROBE_S = 0.5
"""How long the first reference of a session waits for its ``VSQP_RACK`` before the
flight controller is taken for one that does not acknowledge references [s]."""


class MavlinkFlightController:
    """The bridge's side of the HIL link.

    Parameters
    ----------
    link : Link
        Its ``tap`` is taken over, to log raw frames.
    airframe : Airframe
        Channel map and control ranges.
    settings : HilSettings
    log : EventSink, optional
        Gets events (failsafe, resumption, bad controls) and the raw frames per tick.
    gcs : Link, optional
        Another ground station: the flight controller's non-HIL traffic goes there,
        numbered afresh per sender (:class:`~vsqp_link.hil.relay.GroundStationRelay`),
        and its traffic to the flight controller.
    now : callable
        Wall clock [s].
    warn : callable, optional
        Told, in one line, what the user should know of the link (a flight controller
        that does not acknowledge references).
    clock_mode : ClockMode
        The session's clock: simulated (lockstep, each tick waits for its answer) or
        the wall's (real time).
    """

    def __init__(
        self,
        link: Link,
        airframe: Airframe,
        settings: HilSettings | None = None,
        log: EventSink | None = None,
        gcs: Link | None = None,
        now: Callable[[], float] = time.monotonic,
        warn: Callable[[str], None] | None = None,
        clock_mode: ClockMode = ClockMode.SIMULATED,
    ) -> None:
        self.link = link
        self._warn = warn
        self.airframe = airframe
        self.settings = settings or HilSettings()
        self.lockstep = clock_mode is ClockMode.SIMULATED
        """Each tick waits for its answer (the session's clock is simulated)."""
        self.log = log
        self.gcs = gcs
        self._relay = GroundStationRelay(gcs, warn) if gcs is not None else None
        self._streams_off = False
        self._now = now
        self.counters = HilCounters()
        self.builder = SensorMessages(link.mav, self.settings.rates, frames=link.frames)
        self.period_s = 1.0 / self.settings.rates.sensor_hz
        self.tick_us = round(1e6 * self.period_s)
        self._answers: dict[int, Any] = {}
        self._flown_us: int | None = None
        self.kind: LawName | None = None
        self.want_armed = True
        self._reference: Reference | None = None
        self._reference_us = 0
        self._reference_msg: Any = None
        self._reference_acked: int | None = None  # the array_id acknowledged last
        self._acks_references: bool | None = None  # None: not known yet
        self._late_answers = 0  # answers before the acknowledgement of the reference
        self._late_warned = False
        self._tick = 0
        self._locked = False
        self._last_u = airframe.hover_trim[None, :].copy()
        self._last_answer_wall = now()
        self._failsafe_since: float | None = None
        self._last_heartbeat = -1e9
        self._last_rearm = -1e9
        self._bad_kind: str | None = None
        self._acks: list[Any] = []
        self._out = bytearray()
        self._in = bytearray()
        self._n_in = 0
        self._n_out = 0
        self.fc_heartbeat: Any = None
        """The flight controller's last ``HEARTBEAT``."""
        self.fc_said = ""
        self._said_since = -1e9
        self._said_lines = 0
        self._unsaid = 0
        """The text of the flight controller's last ``STATUSTEXT``."""
        self._last_armed = False
        self._t_us = 0
        self._answered_us = 0  # the tick of the last answer
        self._at_answer = (0, 0, 0, 0)  # what :meth:`_heard` read then
        link.tap = self._tap
        self.u_min = airframe.u_min[None, :]
        c_min = [m.control_min for m in airframe.motors]
        c_max = [m.control_max for m in airframe.motors]
        self._c_lo = [min(a, b) for a, b in zip(c_min, c_max, strict=True)]
        self._c_hi = [max(a, b) for a, b in zip(c_min, c_max, strict=True)]
        self._channels = airframe.channels.tolist()
        # Airframe.pprz_from_controls, on the used channels only, float by float (numpy
        # on a (1, n) array is 2 us of a lockstep tick's critical path)
        self._c_min = c_min
        self._u_lo = airframe.u_min.tolist()
        self._scale = (
            (airframe.u_max - airframe.u_min) / (np.array(c_max) - np.array(c_min))
        ).tolist()

    # -- bookkeeping --------------------------------------------------------------------
    def _tap(self, direction: str, data: bytes, frames: int) -> None:
        if direction == "out":
            self._out += data
            self._n_out += frames
        else:
            self._in += data

    def _flush_out(self, time_us: int) -> None:
        if self._out and self.log is not None:
            self.log.frames(time_us, "to_fc", bytes(self._out), self._n_out)
        self._out.clear()
        self._n_out = 0

    def _flush_in(self, time_us: int) -> None:
        if self._in and self.log is not None:
            self.log.frames(time_us, "from_fc", bytes(self._in), self._n_in)
        self._in.clear()
        self._n_in = 0

    def _event(self, time_us: int, message: str, level: int = LogLevel.WARNING) -> None:
        if self.log is not None:
            self.log.event(time_us, message, level)

    def heartbeat(self) -> None:
        """Send our ground-station heartbeat if one is due (1 Hz of wall time)."""
        now = self._now()
        if now - self._last_heartbeat >= 1.0 / self.settings.rates.heartbeat_hz:
            self._last_heartbeat = now
            self.link.send(
                self.link.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
            )

    # -- receiving ------------------------------------------------------------------------
    def _receive(self, timeout_s: float) -> list[Any]:
        """Frames within ``timeout_s``; actuator messages returned, the rest handled."""
        return self.handle(self.link.poll(timeout_s))

    def handle(self, msgs: list[Any]) -> list[Any]:
        """Act on frames received (also those heard before this object was made, such
        as PX4's request for ``HIL_STATE_QUATERNION``); return the actuator messages."""
        actuators = []
        self._n_in += len(msgs)
        for m in msgs:
            name = m.get_type()
            if name == "HIL_ACTUATOR_CONTROLS":
                # its acknowledgement comes before the answer to the reference's tick
                if self._unacknowledged() and m.time_usec >= self._reference_us:
                    self._late_answers += 1
                actuators.append(m)
                continue
            if name == "COMMAND_ACK":
                self._acks.append(m)
            elif name == "NAMED_VALUE_INT":
                acked = decode_reference_ack(m)
                if acked is not None:
                    self._acknowledged(acked)
            elif name == "HEARTBEAT" and m.get_srcComponent() == self.settings.fc_component:
                self.fc_heartbeat = m
            elif name == "STATUSTEXT":
                said = text(m.text)
                self.fc_said = said
                # MAV_SEVERITY 0..7 (emergency..debug) as the log's levels 1..5 (debug..fatal)
                level = (5, 5, 5, 4, 3, 3, 2, 1)[min(int(m.severity), 7)]
                self._event(self._t_us, f"flight controller: {said}", level)
                if self._warn is not None and m.severity <= mavlink.MAV_SEVERITY_NOTICE:
                    self._say(said)
            elif name == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                if frame_problem(m) is None:  # (a parameter that is no number: dropped)
                    self._set_interval(m)
            if self._relay is not None:
                self._relay.forward(m)
        if self.gcs is not None:
            try:
                from_gcs = self.gcs.poll(0.0)
            except LinkError:
                from_gcs = []  # (a ground station gone: the relay says so)
            for m in from_gcs:
                self.link.write(bytes(m.get_msgbuf()))
        return actuators

    def _say(self, said: str) -> None:
        """A flight controller's STATUSTEXT on stderr: at most ``_SAY_PER_S`` lines a
        second; the rest counted, and said with the next line (all are in the log)."""
        now = self._now()
        if now - self._said_since >= 1.0:
            self._said_since, self._said_lines = now, 0
        if self._said_lines >= _SAY_PER_S:
            self._unsaid += 1
            return
        self._said_lines += 1
        more = f" (and {self._unsaid} lines more, in the log)" if self._unsaid else ""
        self._unsaid = 0
        assert self._warn is not None
        self._warn(f"flight controller: {said}{more}")

    def _set_interval(self, msg: Any) -> None:
        """``MAV_CMD_SET_MESSAGE_INTERVAL`` (PX4 asks for ``HIL_STATE_QUATERNION`` at
        200 Hz on connecting): honoured for the messages the bridge streams, and
        acknowledged (PX4's simulator link reads no acknowledgement; others may)."""
        taken = self.builder.set_interval(int(msg.param1), float(msg.param2))
        if taken:
            self._event(
                self._t_us,
                f"the flight controller asks for message {int(msg.param1)} every "
                f"{msg.param2:g} us: so sent (on the tick due, {self.period_s * 1e6:g} us apart)",
                2,
            )
        result = mavlink.MAV_RESULT_ACCEPTED if taken else mavlink.MAV_RESULT_UNSUPPORTED
        self.link.send(
            self.link.mav.command_ack_encode(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def describe_peer(self) -> str:
        """What is known of the flight controller on the link, for a message: its
        autopilot, armed or not, and what it said last."""
        hb = self.fc_heartbeat
        if hb is None:
            return "nothing heard from it"
        autopilot = mavlink.enums["MAV_AUTOPILOT"].get(hb.autopilot)
        name = autopilot.name.removeprefix("MAV_AUTOPILOT_") if autopilot else str(hb.autopilot)
        armed = "armed" if hb.base_mode & ARMED else "disarmed"
        said = f"; it said last: {self.fc_said!r}" if self.fc_said else ""
        return f"connected: autopilot {name}, {armed}{said}"

    def _command_msg(self, command: int, *params: float) -> Any:
        """A ``COMMAND_LONG`` to the flight controller, params padded to seven."""
        s = self.settings
        p = [*params, *[0.0] * (7 - len(params))]
        return self.link.mav.command_long_encode(s.fc_system, s.fc_component, command, 0, *p)

    def _command(self, command: int, *params: float) -> Any:
        """Send a ``COMMAND_LONG`` until it is acknowledged; return the ack."""
        s = self.settings
        msg = self._command_msg(command, *params)
        start = self._now()
        while self._now() - start < s.connect_timeout_s:
            self.heartbeat()
            self.link.send(msg)
            sent = self._now()
            while self._now() - sent < 0.25:
                self._receive(0.05)
                for ack in self._acks:
                    if ack.command == command:
                        self._acks.clear()
                        return ack
        if self.fc_heartbeat is not None:
            raise LinkError(
                f"the flight controller on {self.link.url} does not acknowledge "
                f"{mavlink.enums['MAV_CMD'][command].name} within {s.connect_timeout_s:g} s "
                f"({self.describe_peer()}); if it is PX4, pass --fc px4"
            )
        rejected = self.link.stats.signature_rejected
        if rejected:
            raise LinkError(
                f"the flight controller on {self.link.url} answers, but {rejected} of its "
                "frames failed the signature check: the two sides' signing keys differ "
                "(or one side has none)"
            )
        raise LinkError(
            f"no answer from the flight controller on {self.link.url} within "
            f"{s.connect_timeout_s:g} s (is it running, in HIL mode, on this port?)"
        )

    # -- the FlightController protocol --------------------------------------------------
    def select(self, kind: LawName) -> None:
        """Select the law (``MAV_CMD_DO_SET_MODE``) and arm; both acknowledged."""
        kind = law_of(kind).name
        self.kind = kind
        self.want_armed = True
        self._acks.clear()
        if self.gcs is None and not self._streams_off:
            self._telemetry_off()
        self._send_mode_and_arm(wait=True)
        self._locked = False
        self._reference = None
        self._answers.clear()
        self._flown_us = None
        self._last_answer_wall = self._now()

    def _telemetry_off(self) -> None:
        """No ground station on ``--gcs``: nobody reads the flight controller's
        telemetry streams on this link, so they are turned off
        (``MAV_CMD_SET_MESSAGE_INTERVAL`` -1, each; a flight controller that does not
        stream them answers UNSUPPORTED). The loop then parses and logs only the HIL
        traffic, a frame a tick."""
        self._streams_off = True
        for mid in DEFAULT_RATES_HZ:
            self.link.send(self._command_msg(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mid, -1))

    def _send_mode_and_arm(self, wait: bool) -> None:
        assert self.kind is not None
        mode = law_mode(self.kind)
        steps = (
            (
                mavlink.MAV_CMD_DO_SET_MODE,
                (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode)),
                f"control law {self.kind}",
            ),
            (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), "arming"),
        )
        for command, params, what in steps:
            if not wait:
                self.link.send(self._command_msg(command, *params))
                continue
            ack = self._command(command, *params)
            if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                name = mavlink.enums["MAV_RESULT"].get(ack.result)
                raise LinkError(
                    f"the flight controller on {self.link.url} refused {what}: "
                    f"{name.name if name else ack.result}"
                )

    def set_armed(self, armed: bool) -> None:
        """Arm or disarm (not waited for; the answers' mode shows it). Disarmed on
        purpose, a flight controller is not re-armed when it answers disarmed."""
        self.want_armed = armed
        self.link.send(
            self._command_msg(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if armed else 0.0)
        )

    def maneuver(self, kind: str, height_m: float = 0.0) -> None:
        """Takeoff and land are flown by PX4 (its offboard setpoints), not here."""
        raise ConfigError(f"a {kind} segment flies on PX4 only (hil --port to PX4)")

    answers_in_wire_units = True
    """Commands come decoded from float32 controls: the bridge rounds nothing again."""

    def exchange(
        self,
        packet: SensorPacket,
        reference: Reference,
        meanwhile: Callable[[], None] | None = None,
    ) -> ActuatorCommand:
        """One tick. A link that fails once the loop is locked (a connection the flight
        controller closed, a serial device unplugged, a pty closed) ends the run:
        :class:`~vsqp_link.errors.PeerGone`, as silence past the failsafe does."""
        try:
            return self._exchange(packet, reference, meanwhile)
        except PeerGone:
            raise
        except LinkError as exc:
            if not self.counters.answers:  # never answered: not gone, never there
                raise
            raise PeerGone(
                f"the flight controller on {self.link.url} went away at "
                f"{self._t_us / 1e6:.3f} s ({exc}): the run ends there"
            ) from None

    def _exchange(
        self,
        packet: SensorPacket,
        reference: Reference,
        meanwhile: Callable[[], None] | None,
    ) -> ActuatorCommand:
        t = self._t_us = packet.time_us
        msgs = []
        delivered = False
        if reference is not self._reference:
            self._reference = reference
            self._reference_us = t
            self._reference_msg = self.builder.reference(t, reference)
            if self.lockstep:
                delivered = self._deliver_reference(t)
        if not delivered and (
            self._reference_us == t or self._tick % self.builder.reference_every == 0
        ):
            # on change (unless acknowledged already), and again at 10 Hz: in real
            # time, a lost reference is not lost for long
            msgs.append(self._reference_msg)
        msgs = self._send_tick(packet, msgs, meanwhile)
        if self.lockstep:
            u, armed = self._lockstep(t, msgs)
        else:
            u, armed = self._realtime(t)
        self._flush_out(t)
        self._flush_in(t)
        return ActuatorCommand(t, u, armed)

    def _send_tick(
        self, packet: SensorPacket, msgs: list[Any], meanwhile: Callable[[], None] | None
    ) -> list[Any]:
        """Send the tick's sensor messages after ``msgs``, in one write; call
        ``meanwhile`` while the far side computes; return what was sent."""
        t = packet.time_us
        assert packet.rates_rad_s is not None and packet.specific_force_m_s2 is not None, (
            "HIL_STATE_QUATERNION needs the packet's ground truth"
        )
        assert packet.navigation is not None, "HIL_SENSOR and HIL_GPS need ImuConfig.navigation"
        row = (
            packet.accel[0].tolist(),
            packet.gyro[0].tolist(),
            packet.attitude[0].tolist(),
            packet.position_ned_m[0].tolist(),
            packet.velocity_ned_m_s[0].tolist(),
            packet.rates_rad_s[0].tolist(),
            packet.specific_force_m_s2[0].tolist(),
        )
        msgs = msgs + self.builder.tick(t, row, packet.navigation)
        self._tick += 1
        self.counters.ticks += 1
        self.heartbeat()
        data = b"".join([self.link.pack(m) for m in msgs])
        self.link.write(data, len(msgs))
        # while the far side computes: the bridge's records (the last tick's command
        # first), then ours of the fix and of the frames sent
        if meanwhile is not None:
            meanwhile()
        if self.log is not None:
            for m in msgs:
                if m.get_msgId() == mavlink.MAVLINK_MSG_ID_HIL_GPS:  # the fix, as sent
                    self.log.location(
                        t, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, m.eph / 100, m.epv / 100
                    )
        self._flush_out(t)
        return msgs

    def _unacknowledged(self) -> bool:
        """The flight controller acknowledges references, and not yet the current one."""
        return bool(
            self._acks_references
            and self._reference_msg is not None
            and self._reference_acked != self._reference_msg.array_id
        )

    def _acknowledged(self, array_id: int) -> None:
        was_waiting = self._unacknowledged()
        self._reference_acked = array_id
        self._acks_references = True
        if was_waiting and not self._unacknowledged() and self._late_answers:
            n, self._late_answers = self._late_answers, 0
            self.counters.reference_late += n
            note = (
                f"the flight controller computed {n} answers before it had their "
                f"reference (from {self._reference_us / 1e6:.3f} s; a VSQP_REF lost on "
                "the way, made good by its 10 Hz repeat): what they fly is late by as much"
            )
            self._event(self._t_us, note)
            if self._warn is not None and not self._late_warned:
                self._late_warned = True
                self._warn(f"warning: {note} (in lockstep, each tick waits for its reference)")

    def _deliver_reference(self, t_us: int) -> bool:
        """Lockstep: send the new reference alone until the flight controller
        acknowledges it (``VSQP_RACK``), before the tick it applies to; True once it has.

        A flight controller silent for the timeout gets the tick anyway (with the
        reference in it), whose wait starts the failsafe; in the failsafe nothing
        waits. One that never acknowledges the first reference of the session is taken
        for one that does not, with a warning: its references then go with their tick,
        as in real time.
        """
        if self._acks_references is False or self._failsafe_since is not None:
            return False
        want = self._reference_msg.array_id
        limit = _ACK_PROBE_S if self._acks_references is None else self.settings.timeout_s
        resend_s = max(5 * self.period_s, 0.01)
        start = self._now()
        sent_before = False
        while self._now() - start < limit:
            if sent_before:
                self.counters.reference_resent += 1
                if self._locked:
                    self.link.resync()
            self.heartbeat()
            self.link.send(self._reference_msg)
            sent_before = True
            sent = self._now()
            while True:
                if self._reference_acked == want:
                    self._acks_references = True
                    return True
                wait = min(sent + resend_s, start + limit) - self._now()
                if wait <= 0:
                    break
                self.counters.stale += len(self._receive(wait))  # answers to a resend
        if self._acks_references is None:
            self._acks_references = False
            note = (
                "the flight controller does not acknowledge VSQP_REF with VSQP_RACK: a "
                "reference lost on the way is held until its 10 Hz repeat (docs/protocol.md)"
            )
            self._event(t_us, note)
            if self._warn is not None:
                self._warn(f"warning: {note}")
        return False

    # -- answers ------------------------------------------------------------------------
    def _controls(self, t_us: int, msg: Any) -> tuple[np.ndarray, bool] | None:
        """Motor commands of one ``HIL_ACTUATOR_CONTROLS``; None if rejected."""
        armed = bool(msg.mode & ARMED)
        controls = msg.controls
        c = [controls[i] for i in self._channels]
        # one event when a run of bad controls starts (or changes kind), counted always
        if not all(map(math.isfinite, c)):
            self.counters.rejected_controls += 1
            if self._bad_kind != "rejected":
                self._event(t_us, f"rejected non-finite controls {c}; holding")
            self._bad_kind = "rejected"
            return None
        clipped = [min(max(x, lo), hi) for x, lo, hi in zip(c, self._c_lo, self._c_hi, strict=True)]
        if clipped != c:
            self.counters.clamped_controls += 1
            if self._bad_kind != "clamped":
                self._event(t_us, f"clamped controls out of range {c}")
            self._bad_kind = "clamped"
        else:
            self._bad_kind = None
        if not armed:
            return self.u_min.copy(), False
        u = [
            lo + (x - c0) * s
            for x, lo, c0, s in zip(clipped, self._u_lo, self._c_min, self._scale, strict=True)
        ]
        return np.array([u]), True

    def _heard(self) -> tuple[int, int, int, int]:
        st = self.link.stats
        return (st.frames_in, st.crc_errors, st.signature_rejected, self.counters.future)

    def silence(self) -> str:
        """What came instead of answers since the last one: the cause of a silence,
        named with its counts (answers on another time base, bad signatures, corrupt
        frames, other traffic, or nothing at all)."""
        frames, crc, signatures, future = (
            now - then for now, then in zip(self._heard(), self._at_answer, strict=True)
        )
        causes = []
        if future:
            causes.append(f"{future} answers stamped later than any tick sent (another time base)")
        if signatures:
            causes.append(f"{signatures} frames failed the signature check (the keys differ)")
        if crc:
            causes.append(f"{crc} corrupt frames (CRC errors)")
        if causes:
            return "; ".join(causes)
        if frames:
            return f"{frames} frames heard, none an answer"
        return "nothing at all heard"

    def _answer(self, t_us: int, msg: Any) -> tuple[np.ndarray, bool]:
        self.counters.answers += 1
        self._answered_us = t_us
        self._at_answer = self._heard()
        now = self._now()
        self._last_answer_wall = now
        if self._failsafe_since is not None:
            self.counters.resumptions += 1
            self._event(
                t_us,
                f"flight controller back after {now - self._failsafe_since:.2f} s; failsafe ends",
                2,
            )
            self._failsafe_since = None
        decoded = self._controls(t_us, msg)
        if decoded is None:
            return self._last_u, True
        u, armed = decoded
        self._last_armed = armed
        if not armed and self.want_armed and self.kind is not None and now - self._last_rearm > 0.5:
            # a flight controller that restarted comes back disarmed, in its default law
            self._last_rearm = now
            self._event(t_us, "flight controller is disarmed: selecting the law and arming")
            if self.gcs is None:
                self._telemetry_off()  # (a restarted one streams again)
            self._send_mode_and_arm(wait=False)
            # and its reference, which selecting the law resets to hover: sent as new
            # with the next tick (in lockstep, acknowledged before it)
            self._reference = None
        self._last_u = u
        return u, armed

    def _failsafe(self, t_us: int) -> tuple[np.ndarray, bool]:
        s = self.settings
        now = self._now()
        self.counters.failsafe_ticks += 1
        if self._failsafe_since is None:
            self._failsafe_since = now
            self.counters.failsafes += 1
            policy = (
                "motors cut"
                if s.failsafe is Failsafe.CUT
                else f"holding the last command for {s.hold_s:g} s"
            )
            self._event(
                t_us,
                f"flight controller silent for {now - self._last_answer_wall:.2f} s "
                f"({self.silence()}): failsafe, {policy}",
                4,
            )
        silent = now - self._last_answer_wall
        if silent >= s.timeout_s + s.lost_after:
            raise PeerGone(
                f"the flight controller on {self.link.url} went silent at "
                f"{self._answered_us / 1e6:.3f} s (simulated) and did not come back within "
                f"{silent:.1f} s ({self.silence()}): the run ends there"
            )
        if s.failsafe is Failsafe.HOLD and now - self._failsafe_since < s.hold_s:
            return self._last_u, True
        return self.u_min.copy(), False

    def _lockstep(self, t_us: int, msgs: list[Any]) -> tuple[np.ndarray, bool]:
        """Wait for the answer to ``t_us``, sending the tick again when it is slow.

        A lost or corrupted frame costs a resend, not a failsafe: the tick's frames go
        again every ``resend_s`` (the flight controller answers a repeated packet
        without stepping its law twice). Until the first answer the first packet is
        repeated at the tick rate. Once locked, a resend on a byte stream starts with
        :meth:`Link.resync`: a tick sent again has the shape it had, so a parser that
        misread it once misreads it again the same way, for good. Resent frames are
        packed again, with new sequence numbers.
        """
        s = self.settings
        start = self._now()
        if not self._locked:
            limit = s.connect_timeout_s
        elif self._failsafe_since is not None:
            limit = self.period_s  # paced to the wall until answers come back
        else:
            limit = s.timeout_s
        resend_s = self.period_s if not self._locked else max(5 * self.period_s, 0.01)
        last_send = start
        while True:
            now = self._now()
            remaining = start + limit - now
            if remaining <= 0:
                break
            for m in self._receive(min(remaining, resend_s)):
                if m.time_usec == t_us:
                    self._locked = True
                    return self._answer(t_us, m)
                if m.time_usec > t_us:
                    self.counters.future += 1
                else:
                    self.counters.stale += 1
            if self._now() - last_send >= resend_s:
                last_send = self._now()
                self.heartbeat()
                if self._locked:  # (not at the tick rate while connecting)
                    self.link.resync()
                self.link.send(*msgs)
                self.counters.resent += 1
        if not self._locked:
            raise LinkError(
                f"no HIL_ACTUATOR_CONTROLS from the flight controller on {self.link.url} "
                f"within {s.connect_timeout_s:g} s ({self.silence()}; {self.describe_peer()})"
            )
        return self._failsafe(t_us)

    def _realtime(self, t_us: int) -> tuple[np.ndarray, bool]:
        """Fly the answer to the previous packet: a fixed one-tick transport delay.

        Waiting for the answer to this tick's packet would make the delay depend on
        how fast the flight controller is that tick (0 or 1 tick); fixed, it is the
        same in every run. An older answer is flown when that one is not there (late);
        with no new answer at all the last command stays (missing).
        """
        s = self.settings
        for m in self._receive(0.0):
            if m.time_usec > t_us:
                # an answer to a tick not sent yet: a flight controller on another time
                # base; refused, so that nothing keyed by time grows
                self.counters.future += 1
                continue
            self._answers[m.time_usec] = m
        if len(self._answers) > 64:  # (answers never flown: the oldest go)
            for k in sorted(self._answers)[:-64]:
                del self._answers[k]
        target = t_us - self.tick_us
        usable = [k for k in self._answers if k <= target]
        if not usable or max(usable) == self._flown_us:
            self.counters.missing += 1
            if self._now() - self._last_answer_wall > s.timeout_s:
                return self._failsafe(t_us)
            return self._last_u, True
        key = max(usable)
        if key != target:
            self.counters.late += 1
        msg = self._answers[key]
        self._flown_us = key
        for k in usable:
            if k < key:
                del self._answers[k]
        return self._answer(t_us, msg)
