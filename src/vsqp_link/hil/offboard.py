"""PX4 flown through offboard setpoints: arm, take off, hold, rate steps, land, disarm.

The pilot talks to PX4 on an API link of PX4's own (SITL streams its "onboard"
MAVLink instance to UDP 14540, where MAVSDK and companion computers listen), as a
companion computer would: it never touches the simulator link. Everything it sends is
timed on the simulation's clock (the bridge's ticks), which is PX4's clock in
lockstep, so PX4's timeouts see the same stream however fast the simulation runs.
Facts from PX4 v1.16's source:

- Offboard needs a setpoint stream: ``offboard_control_mode`` older than
  ``COM_OF_LOSS_T`` (1 s by default) is "offboard control signal lost"
  (``HealthAndArmingChecks/checks/offboardCheck.cpp``), and PX4 leaves offboard for
  its failsafe. Switching to offboard is refused until a setpoint has come. The pilot
  sends one every :data:`SETPOINT_PERIOD_US` from the arm segment to the land
  segment.
- ``SET_POSITION_TARGET_LOCAL_NED`` with velocity and acceleration ignored holds a
  position and heading (``MavlinkReceiver::handle_message_set_position_target_local_ned``);
  ``SET_ATTITUDE_TARGET`` with the attitude ignored flies body rates and a normalised
  thrust (``thrust_body[2] = -thrust`` for a multicopter).
- ``MAV_CMD_DO_SET_MODE`` with ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` and PX4's main mode
  6 is offboard; ``MAV_CMD_NAV_LAND`` is AUTO.LAND; PX4 disarms by itself
  ``COM_DISARM_LAND`` seconds after it detects the landing. ``HEARTBEAT.custom_mode``
  carries the main mode in bits 16-23 and the sub mode in 24-31 (``px4_custom_mode.h``).

- Commander publishes ``vehicle_control_mode`` at 2 Hz, or at once when the navigation
  state changes (``Commander.cpp``: "publish states ... at 2 Hz or immediately when
  changed"), not when the kind of offboard setpoint changes: a body-rate setpoint
  after a position hold is followed by PX4's rate controller up to 0.5 s after it
  came, its attitude controller writing its own rate setpoint until then. So the
  pilot flies body rates at zero :data:`RATE_LEAD_US` before each rate step and after
  it: the step starts on PX4's rate controller, and its return to zero ends on it.

A rate step's thrust is PX4's hover thrust as ``vsqp-link airframe px4-params`` derives
it (``MPC_THR_HOVER``): PX4's rate mode holds no altitude, so the collective stays at
hover and what a_z does during the step is the coupling the step causes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vsqp_link.airframe import Airframe
from vsqp_link.errors import ConfigError, LinkError
from vsqp_link.hil.link import Link
from vsqp_link.hil.protocol import FC_COMPONENT, FC_SYSTEM, mavlink, text
from vsqp_link.px4_params import hover_thrust
from vsqp_link.signals import OUTER_AXES, Reference
from vsqp_link.timeline import ActionKind, Step, Timeline

__all__ = [
    "OFFBOARD_URL",
    "check_px4_sequence",
    "RATE_AXES",
    "RATE_LEAD_US",
    "Px4Pilot",
    "SETPOINT_PERIOD_US",
    "px4_mode_name",
]

OFFBOARD_URL = "udpin:127.0.0.1:14540"
"""Where PX4 SITL's API ("onboard") MAVLink instance streams."""

SETPOINT_PERIOD_US = 50_000
"""A setpoint every 50 ms of simulated time (20 Hz): twenty within PX4's default
``COM_OF_LOSS_T``."""
HEARTBEAT_PERIOD_US = 500_000
RATE_LEAD_US = 600_000
"""Body rates at zero this long before a rate step and after it [us of simulated
time]: commander's 2 Hz publication of the control mode (0.5 s, on its 10 ms loop),
and margin."""
RESEND_US = 500_000
"""A command not acknowledged is sent again after this much simulated time."""
MODE_AFTER_US = 300_000
"""The switch to offboard is asked once setpoints have streamed this long."""
ARM_TRIES_US = 30_000_000
"""PX4 denies arming while its estimator settles: the pilot asks again, every second,
for this long before it gives up."""

PX4_MAIN_MODES = {
    1: "manual",
    2: "altitude",
    3: "position",
    4: "auto",
    5: "acro",
    6: "offboard",
    7: "stabilized",
    8: "rattitude",
    9: "termination",
}
PX4_AUTO_MODES = {
    1: "ready",
    2: "takeoff",
    3: "hold",
    4: "mission",
    5: "return",
    6: "land",
    8: "follow",
    9: "precision land",
}
OFFBOARD = 6
_POSITION_MASK = 0b0000_1101_1111_1000  # use x, y, z and yaw; ignore the rest
_RATES_MASK = 0b1000_0000  # use body rates and thrust; ignore the attitude
RATE_AXES = ("p", "q", "r")
"""What a sequence steps on PX4: the body rates of ``SET_ATTITUDE_TARGET``."""
_RATE_INDEX = [OUTER_AXES.index(a) for a in RATE_AXES]


def check_px4_sequence(seq: Timeline) -> None:
    """Refuse, in one line (:class:`ConfigError`), a sequence the pilot cannot fly on
    PX4: a step of another axis than the body rates, or a rate step within
    :data:`RATE_LEAD_US` of the end of a takeoff or of a landing, where the pilot's body
    rates at zero would cut into the maneuver."""
    inner = [s for s in seq.steps if s.axis not in RATE_AXES]
    if inner:
        raise ConfigError(
            f"sequence {seq.name} steps {inner[0].axis}: PX4 is stepped in body "
            f"rates ({', '.join(RATE_AXES)}), through offboard setpoints"
        )
    lead = RATE_LEAD_US * 1e-6
    for step in seq.steps:
        for a in seq.actions:
            if (
                a.kind == ActionKind.TAKEOFF
                and a.time_s <= step.start_s < a.time_s + a.duration_s + lead
            ):
                gap, where = step.start_s - a.time_s - a.duration_s, "after the takeoff ends"
            elif a.kind == ActionKind.LAND and step.start_s < a.time_s < step.end_s + lead:
                gap, where = a.time_s - step.end_s, "before the landing"
            else:
                continue
            raise ConfigError(
                f"sequence {seq.name}: the {step.axis} step at {step.start_s:g} s is "
                f"{gap:.2f} s {where}; PX4 flies body rates from {lead:g} s before a rate "
                f"step to {lead:g} s after it (its commander takes a new kind of setpoint "
                f"at 2 Hz): hold {lead:g} s or more between them"
            )


def px4_mode_name(custom_mode: int) -> str:
    """PX4's flight mode from ``HEARTBEAT.custom_mode``: "offboard", "auto.land", ..."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    name = PX4_MAIN_MODES.get(main, f"mode {main}")
    if main == 4:
        name += "." + PX4_AUTO_MODES.get(sub, str(sub))
    return name


@dataclass
class _Command:
    """A ``COMMAND_LONG`` waiting for its acknowledgement."""

    what: str
    command: int
    params: tuple[float, ...]
    sent_us: int = -(10**12)
    tries: int = 0
    until_us: int | None = None
    """Denied before this time, it is asked again (arming while PX4 settles)."""


class Px4Pilot:
    """Flies PX4 through offboard setpoints on ``link``, on the simulation's clock.

    ``steps`` are the sequence's steps: around those on body rates the pilot flies body
    rates (:data:`RATE_LEAD_US`).

    ``event(time_us, text, level)`` records what happens (the log's events). A failure
    PX4 reports, or a flight the pilot cannot go on with, is raised as
    :class:`LinkError` from :meth:`tick`.
    """

    def __init__(
        self,
        link: Link,
        airframe: Airframe,
        event: Callable[[int, str, int], None] | None = None,
        fc_system: int = FC_SYSTEM,
        fc_component: int = FC_COMPONENT,
        steps: Sequence[Step] = (),
    ) -> None:
        self.link = link
        self.mav = link.mav
        self.fc_system, self.fc_component = fc_system, fc_component
        self.thrust = hover_thrust(airframe)
        self._event = event or (lambda t, s, level: None)
        self.armed = False
        self.mode = ""
        self.position_ned: np.ndarray | None = None
        self.yaw_rad: float | None = None
        self.streaming = False
        self.stream_since_us: int | None = None
        self.target_ned: np.ndarray | None = None
        self.target_yaw: float | None = None
        self.ground_z: float | None = None
        self._rate_windows = [
            (round(s.start_s * 1e6) - RATE_LEAD_US, round(s.end_s * 1e6) + RATE_LEAD_US)
            for s in steps
            if s.axis in RATE_AXES
        ]
        """Where the pilot flies body rates [us]: each rate step and its leads."""
        self._kind: tuple[bool, ...] = (False, False, False, False)
        """What the last setpoint was: body rates, and which axes stepped."""
        self._next_setpoint_us = 0
        self._next_beat_us = 0
        self._pending: list[_Command] = []
        self._said = ""
        self._want_offboard = False
        self._asked_offboard = False
        self._offboard_taken = False
        self._failure: str | None = None
        self._t_us = 0

    # -- what the sequence asks ------------------------------------------------------------
    def arm(self, t_us: int) -> None:
        """Stream a hold of where PX4 is, switch to offboard, arm."""
        self.streaming = True
        self.stream_since_us = self._next_setpoint_us = t_us
        self._want_offboard = True
        self._pending.append(
            _Command(
                "arming",
                mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                (1.0,),
                until_us=t_us + ARM_TRIES_US,
            )
        )

    def disarm(self, t_us: int) -> None:
        """Disarm, unless PX4 already did after landing, or is landing still: it refuses
        a disarm until its land detector sees it down ("Disarming denied: not landed",
        ``Commander::disarm``), then disarms itself."""
        if self.armed and self.mode == "auto.land":
            self._event(t_us, "PX4 is landing still: it disarms itself once down", 2)
        elif self.armed:
            self._pending.append(
                _Command("disarming", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,))
            )
        self.streaming = False

    def takeoff(self, t_us: int, height_m: float) -> None:
        """Hold ``height_m`` above where PX4 armed (its local frame's z, NED)."""
        if not self.armed:
            self._fail(f"takeoff at {t_us * 1e-6:.2f} s, but PX4 is not armed{self._because()}")
            return
        if self.position_ned is None:
            self._fail(f"takeoff at {t_us * 1e-6:.2f} s: PX4 sends no LOCAL_POSITION_NED")
            return
        ground = self.ground_z if self.ground_z is not None else float(self.position_ned[2])
        self.target_ned = np.array([self.position_ned[0], self.position_ned[1], ground - height_m])
        self._event(t_us, f"offboard: take off to {height_m:g} m", 2)

    def hold(self, t_us: int) -> None:
        """An abort: no rate step more; hold the position PX4 has now, and its heading.

        Flying body rates, PX4 goes on following the last rate setpoint until commander
        next publishes the control mode: the pilot sends body rates at zero for
        :data:`RATE_LEAD_US` first (they take at once), then the hold."""
        flying_rates = self._kind[0]
        self._rate_windows = [(t_us, t_us + RATE_LEAD_US)] if flying_rates else []
        if self.position_ned is not None:
            self.target_ned = self.position_ned.copy()
        if not flying_rates:
            self.target_yaw = self.yaw_rad  # (after rates: the heading they leave, in tick)
        self._event(t_us, "offboard: hold where PX4 is", 2)

    def land(self, t_us: int) -> None:
        """AUTO.LAND: PX4 lands where it is and disarms itself."""
        self._pending.append(_Command("landing", mavlink.MAV_CMD_NAV_LAND, ()))
        self.streaming = False
        self._want_offboard = False

    # -- every tick --------------------------------------------------------------------
    def tick(self, t_us: int, reference: Reference) -> None:
        """Read PX4, send what is due at ``t_us``; raise :class:`LinkError` on failure."""
        self._t_us = t_us
        for m in self.link.poll(0.0):
            self._handle(m)
        if self._failure is not None:
            failure, self._failure = self._failure, None
            raise LinkError(failure)
        if t_us >= self._next_beat_us:
            self._next_beat_us = t_us + HEARTBEAT_PERIOD_US
            self.link.send(
                self.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
            )
        if self.streaming and self.position_ned is not None:
            active = reference.outer_active[_RATE_INDEX]
            rates = bool(active.any()) or any(a <= t_us < b for a, b in self._rate_windows)
            kind = (rates, *active.tolist())
            if kind != self._kind:
                # a step's start or end, or a switch of mode, goes at once, and the grid
                # starts again from it: PX4 sees the step on the tick it starts
                if self._kind[0] and not rates:
                    self.target_yaw = None  # after body rates: hold the heading they left
                self._kind = kind
                self._next_setpoint_us = t_us + SETPOINT_PERIOD_US
                self._setpoint(t_us, reference, rates)
            elif t_us >= self._next_setpoint_us:
                # on a fixed grid, so that ticks of another period do not stretch it
                self._next_setpoint_us = max(
                    self._next_setpoint_us + SETPOINT_PERIOD_US, t_us - SETPOINT_PERIOD_US // 2
                )
                self._setpoint(t_us, reference, rates)
        if (
            self._want_offboard
            and not self._asked_offboard
            and self.stream_since_us is not None
            and t_us - self.stream_since_us >= MODE_AFTER_US
        ):
            self._asked_offboard = True
            self._pending.insert(
                0,
                _Command(
                    "offboard",
                    mavlink.MAV_CMD_DO_SET_MODE,
                    (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(OFFBOARD)),
                ),
            )
        self._commands(t_us)

    def _setpoint(self, t_us: int, reference: Reference, body_rates: bool) -> None:
        assert self.position_ned is not None
        if body_rates:
            active = reference.outer_active[_RATE_INDEX]
            rates = np.where(active, reference.outer[_RATE_INDEX], 0.0)
            self.link.send(
                self.mav.set_attitude_target_encode(
                    t_us // 1000,
                    self.fc_system,
                    self.fc_component,
                    _RATES_MASK,
                    [1.0, 0.0, 0.0, 0.0],
                    float(rates[0]),
                    float(rates[1]),
                    float(rates[2]),
                    self.thrust,
                )
            )
        else:
            if self.target_yaw is None:
                # at first, or after body rates: hold the heading PX4 has
                self.target_yaw = self.yaw_rad if self.yaw_rad is not None else 0.0
            if self.target_ned is None:
                self.target_ned = self.position_ned.copy()
            x, y, z = (float(v) for v in self.target_ned)
            self.link.send(
                self.mav.set_position_target_local_ned_encode(
                    t_us // 1000,
                    self.fc_system,
                    self.fc_component,
                    mavlink.MAV_FRAME_LOCAL_NED,
                    _POSITION_MASK,
                    x,
                    y,
                    z,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    float(self.target_yaw),
                    0.0,
                )
            )

    def _commands(self, t_us: int) -> None:
        if not self._pending:
            return
        c = self._pending[0]
        if c.what == "arming" and not self._offboard_taken:
            return  # armed in offboard, once PX4 has switched
        if t_us - c.sent_us < RESEND_US:
            return
        if c.tries >= 6 and (c.until_us is None or t_us >= c.until_us):
            self._pending.pop(0)
            self._fail(f"PX4 did not acknowledge {c.what} ({c.tries} tries){self._because()}")
            return
        c.sent_us = t_us
        c.tries += 1
        params = (*c.params, *([0.0] * (7 - len(c.params))))
        self.link.send(
            self.mav.command_long_encode(
                self.fc_system, self.fc_component, c.command, c.tries - 1, *params
            )
        )

    # -- what PX4 says -------------------------------------------------------------------
    def _handle(self, m: Any) -> None:
        kind = m.get_type()
        if m.get_srcSystem() != self.fc_system:
            return
        if kind == "HEARTBEAT" and m.get_srcComponent() == self.fc_component:
            armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            mode = px4_mode_name(int(m.custom_mode))
            if armed != self.armed:
                self._event(self._t_us, f"PX4 {'armed' if armed else 'disarmed'}", 2)
                if armed and self.position_ned is not None:
                    self.ground_z = float(self.position_ned[2])
            if mode != self.mode:
                self._event(self._t_us, f"PX4 mode: {mode}", 2)
            # once it took offboard, any other mode is PX4 leaving it (its failsafe)
            if mode != "offboard" and self._offboard_taken and self._want_offboard:
                self._offboard_taken = False
                self._fail(
                    f"PX4 left offboard for {mode} at {self._t_us * 1e-6:.2f} s of "
                    f"simulated time{self._because()}"
                )
            self.armed, self.mode = armed, mode
        elif kind == "LOCAL_POSITION_NED":
            self.position_ned = np.array([m.x, m.y, m.z], dtype=float)
        elif kind == "ATTITUDE":
            self.yaw_rad = float(m.yaw)
        elif kind == "STATUSTEXT":
            self._said = text(m.text)
        elif kind == "COMMAND_ACK" and self._pending and m.command == self._pending[0].command:
            c = self._pending[0]
            result = int(m.result)
            if result == mavlink.MAV_RESULT_IN_PROGRESS:
                return
            if result == mavlink.MAV_RESULT_ACCEPTED:
                self._pending.pop(0)
                if c.what == "offboard":
                    self._offboard_taken = True
                self._event(self._t_us, f"PX4 accepted {c.what}", 2)
                return
            entry = mavlink.enums["MAV_RESULT"].get(result)
            name = entry.name if entry else str(result)
            if c.until_us is not None and self._t_us < c.until_us:
                return  # asked again after RESEND_US
            self._pending.pop(0)
            self._fail(f"PX4 refused {c.what}: {name}{self._because()}")

    def _because(self) -> str:
        return f' (PX4 said last: "{self._said}")' if self._said else ""

    def _fail(self, why: str) -> None:
        self._event(self._t_us, why, 4)
        if self._failure is None:
            self._failure = why
