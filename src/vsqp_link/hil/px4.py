"""The bridge as PX4's simulator: PX4 SITL over TCP, PX4 HITL over USB serial.

PX4 runs its own estimator and controllers; the bridge is the vehicle and its sensors,
as PX4's ``simulator_mavlink`` module expects of a simulator (PX4 v1.16,
``src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp``, and the lockstep
scheduler in ``platforms/common/lockstep_scheduler``):

- PX4 SITL connects to the simulator (TCP port 4560), sends one ``HEARTBEAT``
  (autopilot ``MAV_AUTOPILOT_PX4``) and asks for ``HIL_STATE_QUATERNION`` every 5 ms
  (``MAV_CMD_SET_MESSAGE_INTERVAL``); it sends no ``COMMAND_ACK`` and takes no command
  on this link. The simulator streams at once.
- ``HIL_SENSOR`` id 0 sets PX4's clock to its ``time_usec``
  (``handle_message_hil_sensor``): 0 is "no data", and a time that does not increase
  is rejected by PX4's IMU (``vehicle_imu``: "timestamp error"). Every step the bridge
  sends has a new, larger time; a step PX4 did not answer is followed by the next one,
  never sent again with its old time.
- PX4 answers with ``HIL_ACTUATOR_CONTROLS`` when its outputs update
  (``SimulatorMavlink::send``), stamped with its clock, so with the time of the step it
  answers; controls are 0 while disarmed, the armed bit is in ``mode``. Its rate loop
  runs on the gyro's samples up to ``IMU_GYRO_RATEMAX`` (400 Hz): at the 250 Hz SITL is
  made for it answers every step, faster it skips some.
- Lockstep: before PX4's first answer (while it boots) the plant steps at wall pace;
  from then on it steps once per answer, waiting for each only a few times PX4's usual
  answer time (a skipped step is not worth a stall).
- Real time (HITL: PX4 on hardware with ``SYS_HITL`` 1, on its own clock): the wall
  clock paces the plant, and each tick flies the newest answer.

STATUSTEXT from PX4 (preflight failures, arming denied) goes to the log's events and,
from "notice" up, to the user.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from vsqp_link.airframe import Airframe
from vsqp_link.control import LawName
from vsqp_link.errors import LinkError
from vsqp_link.hil.link import Link
from vsqp_link.hil.mavlink_fc import EventSink, HilSettings, MavlinkFlightController
from vsqp_link.hil.offboard import Px4Pilot
from vsqp_link.hil.priority import ClockMode
from vsqp_link.hil.protocol import Dialect, SensorMessages, mavlink
from vsqp_link.signals import ActuatorCommand, Reference, SensorPacket
from vsqp_link.timeline import Step

__all__ = ["PX4_LABEL", "Px4FlightController", "wait_for_heartbeat"]

PX4_LABEL = "px4"
"""What a run flown by PX4's own controllers is called in the log and the summary."""

_MIN_WAIT_S = 0.002
_MAX_WAIT_S = 0.05
_WAIT_FACTOR = 4.0
"""Locked, a step waits for its answer ``_WAIT_FACTOR`` times the 90th percentile of
PX4's recent answer times, within ``_MIN_WAIT_S`` .. ``_MAX_WAIT_S`` [s]: long enough
for nine answers in ten with a wide margin, short enough that the steps PX4 skips cost
little. An answer slower than that is flown when it comes (counted late)."""


def wait_for_heartbeat(
    link: Link,
    settings: HilSettings,
    now: Callable[[], float] = time.monotonic,
    waiting: Callable[[str], None] | None = None,
) -> tuple[Any, list[Any]]:
    """The first ``HEARTBEAT`` of the flight controller's component on ``link``, and the
    other frames heard until then (PX4 may ask for ``HIL_STATE_QUATERNION`` first).

    Our ground-station heartbeat goes out five times a second meanwhile (a flight
    controller listening on UDP learns where we are from it). ``waiting`` is told once,
    in a line, that we wait. Raises :class:`LinkError` after ``connect_timeout_s``.
    """
    beat = link.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    start = last = now()
    told = False
    before: list[Any] = []
    link.send(beat)
    while now() - start < settings.connect_timeout_s:
        heartbeat = None
        for m in link.poll(0.05):
            if (
                heartbeat is None
                and m.get_type() == "HEARTBEAT"
                and m.get_srcComponent() == settings.fc_component
            ):
                heartbeat = m
            else:
                before.append(m)  # (also those read with it, after it)
        if heartbeat is not None:
            return heartbeat, before
        if link.signed and link.stats.signature_rejected and not link.stats.frames_in:
            raise LinkError(
                f"the flight controller on {link.url} answers, but none of its "
                f"{link.stats.signature_rejected} frames is signed with our key: "
                "a wrong --signing-key, or none on its side?"
            )
        if now() - last >= 0.2:
            last = now()
            link.send(beat)
        if not told and waiting is not None and now() - start > 2.0:
            told = True
            waiting(
                f"waiting for a flight controller on {link.url} "
                f"(up to {settings.connect_timeout_s:g} s)"
            )
    raise LinkError(
        f"no HEARTBEAT from a flight controller (system {settings.fc_system}, component "
        f"{settings.fc_component}) on {link.url} within {settings.connect_timeout_s:g} s "
        "(is it running, on this port?)"
    )


class Px4FlightController(MavlinkFlightController):
    """PX4 on the far side of the link, with the bridge as its simulator.

    Parameters are those of :class:`MavlinkFlightController`; ``utc_start_us`` is the
    UTC time of simulation time 0 [us since 1970] (``HIL_GPS`` carries UTC).
    ``offboard``, when given, is PX4's API link: a :class:`Px4Pilot` on it flies the
    sequence's arm, takeoff, land and disarm segments and its rate ``steps``.
    """

    dialect = Dialect.PX4

    def __init__(
        self,
        link: Link,
        airframe: Airframe,
        settings: HilSettings | None = None,
        log: EventSink | None = None,
        gcs: Link | None = None,
        now: Callable[[], float] = time.monotonic,
        warn: Callable[[str], None] | None = None,
        utc_start_us: int | None = None,
        offboard: Link | None = None,
        steps: Sequence[Step] = (),
        clock_mode: ClockMode = ClockMode.SIMULATED,
    ) -> None:
        super().__init__(link, airframe, settings, log, gcs, now, warn, clock_mode)
        self.pilot = (
            None
            if offboard is None
            else Px4Pilot(
                offboard,
                airframe,
                lambda t, text, level: self._event(t, text, level),
                self.settings.fc_system,
                self.settings.fc_component,
                steps,
            )
        )
        if utc_start_us is None:
            utc_start_us = int(time.time() * 1e6)
        self.builder = SensorMessages(
            link.mav,
            self.settings.rates,
            state_messages=False,
            utc_start_us=utc_start_us,
            frames=link.frames,
        )
        self.want_armed = False  # PX4 arms on its own ground-station link, not here
        self._last_u = self.u_min.copy()  # PX4 boots disarmed
        self._last_time_us = 0
        self._sent_us: deque[int] = deque(maxlen=64)
        self._answer_s: deque[float] = deque(maxlen=256)
        self._wait_s = _MAX_WAIT_S
        self._first_send: float | None = None

    # -- the FlightController protocol --------------------------------------------------
    def select(self, kind: LawName) -> None:
        """PX4 flies its own controllers: nothing to select, nothing to arm."""
        self.kind = None

    def set_armed(self, armed: bool) -> None:
        """By the pilot on PX4's API link; without one, not at all (PX4 takes no
        command on the simulator link)."""
        if self.pilot is not None:
            (self.pilot.arm if armed else self.pilot.disarm)(self._t_us)
            return
        self._event(
            self._t_us,
            f"{'arm' if armed else 'disarm'}: PX4 is armed and disarmed on its "
            "ground-station link, not on the simulator's",
        )

    def maneuver(self, kind: str, height_m: float = 0.0) -> None:
        """``takeoff`` to ``height_m``, ``hold`` or ``land``, by the pilot."""
        if self.pilot is None:
            raise LinkError(f"{kind}: PX4 is flown through its API link (--offboard)")
        if kind == "takeoff":
            self.pilot.takeoff(self._t_us, height_m)
        elif kind == "hold":
            self.pilot.hold(self._t_us)
        else:
            self.pilot.land(self._t_us)

    def _exchange(
        self,
        packet: SensorPacket,
        reference: Reference,
        meanwhile: Callable[[], None] | None,
    ) -> ActuatorCommand:
        t = self._t_us = packet.time_us
        if t <= self._last_time_us:
            raise LinkError(
                f"PX4 needs sensor times above 0 that increase; tick at {t} us after "
                f"{self._last_time_us} us"
            )
        self._last_time_us = t
        self._send_tick(packet, [], meanwhile)
        sent = self._now()
        self._sent_us.append(t)
        if self._first_send is None:
            self._first_send = sent
        if self.lockstep:
            u, armed = self._step(t, sent)
        else:
            u, armed = self._newest(t)
        if self.pilot is not None:
            self.pilot.tick(t, reference)
        self._flush_out(t)
        self._flush_in(t)
        return ActuatorCommand(t, u, armed)

    # -- answers ------------------------------------------------------------------------
    def _held(self) -> tuple[np.ndarray, bool]:
        return self._last_u, self._last_armed

    def _booting(self, t_us: int) -> None:
        """Before PX4's first answer: fail after ``connect_timeout_s`` of wall time."""
        assert self._first_send is not None
        if self._now() - self._first_send > self.settings.connect_timeout_s:
            raise LinkError(
                f"PX4 on {self.link.url} sent no HIL_ACTUATOR_CONTROLS within "
                f"{self.settings.connect_timeout_s:g} s of sensor data "
                f"({self.describe_peer()}); is it in HIL or SITL mode?"
            )

    def _step(self, t_us: int, sent: float) -> tuple[np.ndarray, bool]:
        """Lockstep: the answer to the step at ``t_us``, or the command held.

        Booting (not locked yet), a step waits one tick period of wall time: the plant
        steps at wall pace. Locked, it waits a few times PX4's recent answer times; an
        answer to an earlier step that comes meanwhile is flown (late).
        """
        wait = self.period_s if not self._locked else self._wait_s
        deadline = sent + wait
        earlier = None
        while True:
            remaining = deadline - self._now()
            if remaining <= 0:
                break
            for m in self._receive(remaining):
                if m.time_usec == t_us:
                    self._took(self._now() - sent)
                    if not self._locked:
                        self._locked = True
                        self.counters.locked_at_us = t_us
                    if earlier is not None:
                        self.counters.superseded += 1
                    return self._answer(t_us, m)
                if m.time_usec in self._sent_us:
                    if earlier is not None:
                        self.counters.superseded += 1
                    earlier = m
                else:
                    self.counters.unmatched += 1
        if earlier is not None:
            self.counters.late += 1
            return self._answer(t_us, earlier)
        if not self._locked:
            self._booting(t_us)
            return self._held()
        self.counters.unanswered += 1
        if self._now() - self._last_answer_wall > self.settings.timeout_s:
            return self._failsafe(t_us)
        return self._held()

    def _took(self, answer_s: float) -> None:
        """Note how long an answer took; every 32 answers, the wait follows them."""
        self._answer_s.append(answer_s)
        if len(self._answer_s) % 32 == 0 or len(self._answer_s) < 32:
            p90 = float(np.percentile(self._answer_s, 90))
            self._wait_s = min(max(_WAIT_FACTOR * p90, _MIN_WAIT_S), _MAX_WAIT_S)

    def _newest(self, t_us: int) -> tuple[np.ndarray, bool]:
        """Real time: fly the newest answer that came since the last tick (PX4 on
        hardware stamps its answers with its own clock); none: the command held."""
        answers = self._receive(0.0)
        if not answers:
            self.counters.missing += 1
            if not self._locked:
                self._booting(t_us)
                return self._held()
            if self._now() - self._last_answer_wall > self.settings.timeout_s:
                return self._failsafe(t_us)
            return self._held()
        if not self._locked:
            self._locked = True
            self.counters.locked_at_us = t_us
        self.counters.superseded += len(answers) - 1
        return self._answer(t_us, answers[-1])
