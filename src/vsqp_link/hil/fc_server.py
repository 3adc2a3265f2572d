"""``vsqp-link fc``: the loopback control laws served over MAVLink, as a firmware would.

The server is the flight-controller side of docs/protocol.md: it answers each
``HIL_SENSOR`` with one ``HIL_ACTUATOR_CONTROLS`` (same ``time_usec``), takes the law
from ``MAV_CMD_DO_SET_MODE``, arms and disarms on ``MAV_CMD_COMPONENT_ARM_DISARM``,
takes the step reference from ``DEBUG_FLOAT_ARRAY`` ``VSQP_REF`` (and acknowledges each
with ``NAMED_VALUE_INT`` ``VSQP_RACK``: in lockstep the bridge sends a tick whose
reference changed only once its reference is acknowledged), serves parameters
(``PARAM_REQUEST_LIST``, ``PARAM_REQUEST_READ``, ``PARAM_SET``) and sends a heartbeat
once a second. A sensor packet not newer than the last one answered gets the same
answer again without running the law (a repeated packet must not step the filters
twice). Armed, the law runs on a sensor packet only with the state of the same tick
(``ATTITUDE_QUATERNION`` and ``LOCAL_POSITION_NED`` stamped with its millisecond): a
tick whose state was lost gets no answer, as if its ``HIL_SENSOR`` were lost, and the
bridge sends it again. A law flown on the state of another tick, or on no state at all
before the first one arrives, would hold a wrong altitude.
"""

from __future__ import annotations

import json
import threading
import time
from collections import Counter
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, replace
from operator import attrgetter
from typing import TYPE_CHECKING, Any

import numpy as np

from vsqp_link.airframe import Airframe
from vsqp_link.control import (
    LAWS,
    Allocation,
    Controller,
    ControllerConfig,
    FilterForm,
    LawName,
    PipelineConfig,
)
from vsqp_link.errors import VsqpLinkError
from vsqp_link.hil.link import ConnectionClosed, Link
from vsqp_link.hil.protocol import (
    ARMED,
    GpsFix,
    decode_reference,
    frame_problem,
    law_mode,
    law_modes,
    mavlink,
    mode_law,
    reference_ack,
    text,
)
from vsqp_link.hil.telemetry import Mode, Telemetry, VehicleView, throttle
from vsqp_link.logs.cdr import TICK_ARRAYS, TickParts
from vsqp_link.logs.recorder import LogLevel, TickPacker, event_body, pose_text
from vsqp_link.logs.schemas import EVENTS, POSE, TICK
from vsqp_link.signals import ActuatorCommand, Reference, SensorPacket

if TYPE_CHECKING:
    from vsqp_link.logs.live import LiveServer

__all__ = ["FcParameters", "FlightControllerServer", "PARAMETERS"]


class _LawModes(Collection[float]):
    """The laws' custom modes, as the registry holds them when asked (a law registered
    after this module was imported is one of them)."""

    def __contains__(self, value: object) -> bool:
        return any(law.mode == value for law in LAWS.values())

    def __iter__(self) -> Iterator[float]:
        return iter([float(law.mode) for law in LAWS.values()])

    def __len__(self) -> int:
        return len(LAWS)


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    description: str
    choices: Collection[float] | None = None
    minimum: float | None = None


PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec("VSQP_LAW", "control law: its custom mode (control.LAWS)", _LawModes()),
    ParameterSpec("VSQP_FILT", "measurement pipeline: 0 synchronous, 1 complementary", (0, 1)),
    ParameterSpec("VSQP_CUTOFF", "Butterworth cut-off [Hz]; 0: none", minimum=0.0),
    ParameterSpec("VSQP_ALLOC", "allocation: 0 pseudo-inverse, 1 WLS", (0, 1)),
    ParameterSpec("VSQP_OUT_ATT", "attitude hold: 0 off, 1 on", (0, 1)),
    ParameterSpec("VSQP_OUT_ALT", "altitude hold: 0 off, 1 on", (0, 1)),
)
"""The server's parameters (all ``MAV_PARAM_TYPE_REAL32``)."""


def _constant(n: int) -> Callable[[TickParts], np.ndarray]:
    """An array a flight controller does not know: NaN, ``n`` of them."""
    nan = np.full((1, n), np.nan)
    return lambda parts: nan


_FORMS = (FilterForm.SYNCHRONOUS, FilterForm.COMPLEMENTARY)
_ALLOCS = (Allocation.PINV, Allocation.WLS)


class FcParameters:
    """The parameters as values, and the controller settings they stand for.

    ``check``, when given, is tried on the settings a new value would give (a
    controller built from them): a value it refuses is not taken (a cut-off above the
    laws' Nyquist frequency, say), so no later packet finds the laws unbuildable.
    """

    def __init__(
        self,
        config: ControllerConfig,
        check: Callable[[ControllerConfig], object] | None = None,
    ) -> None:
        law = config.law
        self.base = config
        self._check = check
        self.values: dict[str, float] = {
            "VSQP_LAW": float(law_mode(law.kind)),
            "VSQP_FILT": float(_FORMS.index(law.pipeline.form)),
            "VSQP_CUTOFF": float(law.pipeline.cutoff_hz or 0.0),
            "VSQP_ALLOC": float(_ALLOCS.index(law.allocation)),
            "VSQP_OUT_ATT": float(config.outer.attitude),
            "VSQP_OUT_ALT": float(config.outer.altitude),
        }

    def set(self, name: str, value: float, check: bool = True) -> str | None:
        """Set a parameter; return why it cannot be set, or None (``check``: try the
        settings it gives on the laws first; a law chosen by its mode needs not)."""
        spec = next((p for p in PARAMETERS if p.name == name), None)
        if spec is None:
            return f"unknown parameter {name}"
        if not np.isfinite(value):
            return f"{name} must be finite"
        if spec.choices is not None and value not in spec.choices:
            return f"{name} must be one of {', '.join(f'{c:g}' for c in spec.choices)}"
        if spec.minimum is not None and value < spec.minimum:
            return f"{name} must be at least {spec.minimum:g}"
        old, self.values[name] = self.values[name], float(value)
        if check and self._check is not None:
            try:
                self._check(self.config())
            except (ValueError, VsqpLinkError) as exc:
                self.values[name] = old
                return f"{name} {value:g}: {exc}"
        return None

    def message(self, mav: Any, name: str) -> Any:
        """The ``PARAM_VALUE`` of parameter ``name`` (every one a REAL32)."""
        names = [p.name for p in PARAMETERS]
        return mav.param_value_encode(
            name.encode(),
            self.values[name],
            mavlink.MAV_PARAM_TYPE_REAL32,
            len(names),
            names.index(name),
        )

    @staticmethod
    def asked_for(msg: Any) -> str:
        """The name a ``PARAM_REQUEST_READ`` (or ``PARAM_SET``) asks for: its
        ``param_id``, or the name at its ``param_index`` when the id is empty."""
        name = text(msg.param_id)
        index = getattr(msg, "param_index", -1)
        if name == "" and 0 <= index < len(PARAMETERS):
            name = PARAMETERS[index].name
        return name

    @property
    def kind(self) -> LawName:
        kind = mode_law(int(self.values["VSQP_LAW"]))
        assert kind is not None
        return kind

    def config(self) -> ControllerConfig:
        v = self.values
        cutoff = v["VSQP_CUTOFF"] or None
        law = replace(
            self.base.law,
            kind=self.kind,
            pipeline=PipelineConfig(form=_FORMS[int(v["VSQP_FILT"])], cutoff_hz=cutoff),
            allocation=_ALLOCS[int(v["VSQP_ALLOC"])],
        )
        outer = replace(
            self.base.outer, attitude=bool(v["VSQP_OUT_ATT"]), altitude=bool(v["VSQP_OUT_ALT"])
        )
        return ControllerConfig(law, outer)


class FlightControllerServer:
    """Serves the loopback control laws on a MAVLink link until stopped.

    Parameters
    ----------
    link : Link
    airframe : Airframe
    config : ControllerConfig
        Settings of the laws (the law itself follows the mode the bridge selects).
    idle_exit_s : float, optional
        Stop after this long without a frame, once something was heard.
    stop : threading.Event, optional
    warn : callable, optional
        Told once, in a line, when sensor packets come without the state of their tick,
        and once when they come at another rate than the laws are discretised for.
    """

    def __init__(
        self,
        link: Link,
        airframe: Airframe,
        config: ControllerConfig | None = None,
        idle_exit_s: float | None = None,
        stop: threading.Event | None = None,
        now: Callable[[], float] = time.monotonic,
        warn: Callable[[str], None] | None = None,
        live: LiveServer | None = None,
    ) -> None:
        self.link = link
        self.airframe = airframe
        self.params = FcParameters(
            config or ControllerConfig(), check=lambda c: Controller(airframe, c)
        )
        self.idle_exit_s = idle_exit_s
        self.stop = stop or threading.Event()
        self._now = now
        self._warn_line = warn
        self._warn = self._warning if warn is not None or live is not None else None
        self.armed = False
        self.controller: Controller | None = None
        self.hover = Reference(airframe.hover_outputs.copy(), np.zeros(4, dtype=bool))
        self.reference = self.hover
        self._attitude = np.array([[1.0, 0.0, 0.0, 0.0]])
        self._position = np.zeros((1, 3))
        self._velocity = np.zeros((1, 3))
        # the millisecond stamps of the state received last (None: none yet)
        self._attitude_ms: int | None = None
        self._position_ms: int | None = None
        self._last_time_us: int | None = None
        self._last_reply: Any = None
        # the answer made as its frame (no pymavlink message object; the same bytes)
        self._encode_controls = (
            link.frames.encoder("HIL_ACTUATOR_CONTROLS") or link.mav.hil_actuator_controls_encode
        )
        self.answered = 0
        self.incomplete = 0
        """Sensor packets left unanswered for want of their tick's state."""
        self.closed_by_peer = False
        self.dropped: Counter[str] = Counter()
        """Frames dropped for a value no flight controller should take, by message."""
        self.stale: Counter[str] = Counter()
        """Frames older than what they would replace (duplicated, reordered), by message."""
        self._reference_us = -1
        self._off_rate = 0  # consecutive packets at a step other than the laws' period
        self._rate_warned = False
        self._signature_warned = False
        self.peers: set[tuple[int, int]] = set()
        self.live = live
        """Where the laws' view streams live (``vsqp-link fc --live``): a tick message a
        sensor packet, NaN for what a flight controller does not know (the plant's
        accelerations, the motors' state), and the events (law, arming, warnings)."""
        self._packer = packer = TickPacker.for_airframe(airframe.n_actuators)
        # the tick's arrays in the schema's order (logs/cdr.py's TICK_ARRAYS): those a
        # flight controller knows from what it has, NaN for the plant's own
        layout = packer.layout
        arrays = {a.path: a.known for a in TICK_ARRAYS}
        self._tick_getters = tuple(
            _constant(layout.slices[p][1]) if (known := arrays[p]) is None else attrgetter(known)
            for p in layout.row_order(arrays)
        )
        self._t_us = 0
        self._live_ticks = 0
        self._gps: GpsFix | None = None
        self._view_us: int | None = None  # the time of the last packet answered
        self._gyro = np.zeros(3)
        self._u = airframe.u_min[None, :]
        # what the telemetry sends goes out with the next reply, in one write: on UDP one
        # datagram, so that the bridge wakes once a tick, not once more for each message
        self._outbox: list[Any] = []
        self.telemetry = Telemetry(
            link.mav,
            self._outbox.append,
            [Mode(label, mode) for label, mode in law_modes()],
            source=self._view,
        )
        """What a ground station is sent, from what this flight controller knows: the
        state and GPS fix it is sent, the rates its gyro measured (docs/protocol.md)."""

    # -- the live view ------------------------------------------------------------------
    def _event(self, message: str, level: int = LogLevel.INFO) -> None:
        if self.live is not None:
            body = json.dumps(event_body(self._t_us, message, level)).encode()
            self.live.publish(EVENTS, self._t_us * 1000, body)

    def _warning(self, line: str) -> None:
        self._event(line, LogLevel.WARNING)
        if self._warn_line is not None:
            self._warn_line(line)

    def _publish_tick(self, packet: SensorPacket, u: np.ndarray, internals: Any) -> None:
        assert self.live is not None
        command = ActuatorCommand(packet.time_us, np.ascontiguousarray(u, dtype=float))
        packed = self._packer.no_internals if internals is None else internals.packed
        parts = TickParts(None, None, packet, command, None, packed)
        arrays = tuple(get(parts) for get in self._tick_getters)
        law = str(self.params.kind) if self.armed else ""
        data = self._packer.pack(packet.time_us, arrays, False, self.armed, law)
        self.live.publish(TICK, packet.time_us * 1000, data)
        if self._live_ticks % 10 == 0:  # the pose at 50 Hz, as the bridge's log has it
            text = pose_text(
                packet.time_us, packet.position_ned_m[0].tolist(), packet.attitude[0].tolist()
            )
            self.live.publish(POSE, packet.time_us * 1000, text.encode())
        self._live_ticks += 1

    # -- replies ------------------------------------------------------------------------
    def _heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_HIL_ENABLED
        if self.armed:
            base |= ARMED
        self.link.send(
            self.link.mav.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR,
                mavlink.MAV_AUTOPILOT_GENERIC,
                base,
                law_mode(self.params.kind),
                mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY,
            )
        )

    def _param_value(self, name: str) -> Any:
        return self.params.message(self.link.mav, name)

    def _ack(self, msg: Any, result: int) -> None:
        self.link.send(
            self.link.mav.command_ack_encode(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    def _for_us(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.link.mav.srcSystem) and tc in (0, self.link.mav.srcComponent)

    # -- handling -----------------------------------------------------------------------
    def _drop(self, name: str, why: str, stale: bool = False) -> None:
        """A frame not taken: counted by message; the first of each kind said once."""
        counts = self.stale if stale else self.dropped
        counts[name] += 1
        if counts[name] == 1 and self._warn is not None:
            what = "stale" if stale else "bad"
            self._warn(
                f"dropped a {what} {name} ({why}); every such frame is dropped and counted, "
                "and the last good values fly"
            )

    def handle(self, msg: Any) -> None:
        """Act on one frame (what it has the telemetry say, at once)."""
        self._handle(msg)
        if self._outbox:
            self.link.send(*self._outbox)
            self._outbox.clear()

    def _handle(self, msg: Any) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if peer not in self.peers:
            self.peers.add(peer)
            self._heartbeat()  # who we are, at once: the bridge tells its dialect by it
        name = msg.get_type()
        why = frame_problem(msg)
        if why is not None:
            self._drop(name, why)
            return
        if name == "HIL_SENSOR":
            self._sensor(msg)
        elif name == "ATTITUDE_QUATERNION":
            if self._attitude_ms is not None and msg.time_boot_ms < self._attitude_ms:
                self._drop(name, "older than the state held", stale=True)
                return
            self._attitude = np.array([[msg.q1, msg.q2, msg.q3, msg.q4]])
            self._attitude_ms = msg.time_boot_ms
        elif name == "LOCAL_POSITION_NED":
            if self._position_ms is not None and msg.time_boot_ms < self._position_ms:
                self._drop(name, "older than the state held", stale=True)
                return
            self._position = np.array([[msg.x, msg.y, msg.z]])
            self._velocity = np.array([[msg.vx, msg.vy, msg.vz]])
            self._position_ms = msg.time_boot_ms
        elif name == "DEBUG_FLOAT_ARRAY":
            ref = decode_reference(msg)
            if ref is None:
                return
            if msg.time_usec < self._reference_us:
                # a copy of an older reference, late (duplicated, reordered): the newer
                # one holds
                self._drop(name, "a reference older than the one held", stale=True)
                return
            self.reference, self._reference_us = ref, int(msg.time_usec)
            # every copy: a lost acknowledgement is made good by the next one
            self.link.send(reference_ack(self.link.mav, msg))
        elif name == "HIL_GPS":
            self._gps = GpsFix.from_hil_gps(msg)
        elif self.telemetry.handle(msg, self._for_us(msg)):
            pass
        elif name in ("COMMAND_LONG", "COMMAND_INT") and self._for_us(msg):
            self._command(msg)
        elif name == "PARAM_REQUEST_LIST" and self._for_us(msg):
            for p in PARAMETERS:
                self.link.send(self._param_value(p.name))
        elif name == "PARAM_REQUEST_READ" and self._for_us(msg):
            pname = self.params.asked_for(msg)
            if pname in self.params.values:
                self.link.send(self._param_value(pname))
        elif name == "PARAM_SET" and self._for_us(msg):
            pname = text(msg.param_id)
            refused = self.params.set(pname, float(msg.param_value))
            if refused is None:
                self.controller = None  # new settings from the next packet on
                self._event(f"parameter {pname} set to {float(msg.param_value):g}")
            elif pname in self.params.values:
                # the old value is echoed (as PX4 does), and why in PARAM_ERROR
                self._event(f"parameter {refused}: refused", LogLevel.WARNING)
                index = [p.name for p in PARAMETERS].index(pname)
                self.link.send(
                    self.link.mav.param_error_encode(
                        msg.get_srcSystem(),
                        msg.get_srcComponent(),
                        pname.encode(),
                        index,
                        mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
                    )
                )
            if pname in self.params.values:
                self.link.send(self._param_value(pname))

    def _command(self, msg: Any) -> None:
        if msg.command == mavlink.MAV_CMD_DO_SET_MODE:
            kind = mode_law(int(msg.param2))
            if kind is None:
                self._ack(msg, mavlink.MAV_RESULT_DENIED)
                return
            # (any law builds from settings that were taken: no controller is tried)
            self.params.set("VSQP_LAW", float(law_mode(kind)), check=False)
            self.controller = None
            self.reference, self._reference_us = self.hover, -1
            self._last_time_us = None
            self._attitude_ms = self._position_ms = None  # a new run's clock starts again
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
            self._event(f"law {kind} selected")
        elif msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 > 0.5
            self._ack(msg, mavlink.MAV_RESULT_ACCEPTED)
            self._event("armed" if self.armed else "disarmed")
        else:
            self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)

    def _sensor(self, msg: Any) -> None:
        t_us = int(msg.time_usec)
        if self._last_time_us is not None and t_us <= self._last_time_us:
            if t_us == self._last_time_us and self._last_reply is not None:
                # the answer was lost: a stream parser on the far side may be stuck
                self.link.resync()
                self.link.send(self._last_reply)  # packed again: a new sequence number
            return
        if self._last_time_us is not None:
            self._check_rate(t_us - self._last_time_us)
        ms = (t_us // 1000) & 0xFFFFFFFF
        if self.armed and not (self._attitude_ms == ms and self._position_ms == ms):
            self.incomplete += 1  # no answer: the bridge sends the tick again
            if self.incomplete == 1 and self._warn is not None:
                self._warn(
                    f"HIL_SENSOR at {t_us} us came without the ATTITUDE_QUATERNION and "
                    "LOCAL_POSITION_NED of its tick: not answered until they come "
                    "(docs/protocol.md)"
                )
            return
        packet = SensorPacket(
            time_us=t_us,
            accel=np.array([[msg.xacc, msg.yacc, msg.zacc]]),
            gyro=np.array([[msg.xgyro, msg.ygyro, msg.zgyro]]),
            attitude=self._attitude,
            position_ned_m=self._position,
            velocity_ned_m_s=self._velocity,
        )
        internals = None
        if self.armed:
            if self.controller is None:
                self.controller = Controller(self.airframe, self.params.config())
            command = self.controller.update(packet, self.reference)
            u, internals = command.u_pprz, command.internals
        else:
            self.controller = None
            u = self.airframe.u_min[None, :]
        self._t_us = t_us
        if self.live is not None:
            self._publish_tick(packet, u, internals)
        self._view_us, self._gyro, self._u = t_us, packet.gyro[0], u
        self.telemetry.tick(t_us, law_mode(self.params.kind))
        controls = self.airframe.control_row(u[0].tolist())
        mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (ARMED if self.armed else 0)
        reply = self._encode_controls(t_us, controls, mode, 0)
        self.link.send(reply, *self._outbox)  # (the answer first)
        self._outbox.clear()
        self._last_time_us, self._last_reply = t_us, reply
        self.answered += 1

    def _view(self) -> VehicleView | None:
        """What this flight controller knows of itself, at the last packet answered."""
        if self._view_us is None:
            return None
        return VehicleView(
            self._view_us,
            self._attitude[0],
            self._gyro,
            self._position[0],
            self._velocity[0],
            self.armed,
            law_mode(self.params.kind),
            self._gps,
            landed=not self.armed,
            thrust=throttle(self.airframe, self._u),
        )

    def _check_rate(self, step_us: int) -> None:
        """Warn once when packets keep coming at a step the laws are not discretised for.

        A lost packet doubles one step; ten in a row at another step is another rate.
        """
        period_us = 1e6 / self.airframe.control_rate_hz
        self._off_rate = self._off_rate + 1 if abs(step_us - period_us) > 0.05 * period_us else 0
        if self._off_rate == 10 and not self._rate_warned and self._warn is not None:
            self._rate_warned = True
            self._warn(
                f"sensor packets come every {step_us / 1e3:g} ms, but the laws are "
                f"discretised for {self.airframe.control_rate_hz:g} Hz "
                f"({period_us / 1e3:g} ms): give the bridge and `vsqp-link fc` one --rate"
            )

    # -- the loop -----------------------------------------------------------------------
    def serve(self) -> None:
        """Answer until ``stop`` is set (or idle for ``idle_exit_s`` after traffic, or
        until the peer of a TCP connection closes it: :attr:`closed_by_peer`)."""
        last_beat = -1e9
        heard: float | None = None
        while not self.stop.is_set():
            now = self._now()
            if now - last_beat >= 1.0:
                last_beat = now
                self._heartbeat()
            try:
                msgs = self.link.poll(0.1)
            except ConnectionClosed:
                self.closed_by_peer = True
                return
            if msgs:
                heard = self._now()
            for m in msgs:
                self.handle(m)
            if self.link.stats.signature_rejected and not self._signature_warned:
                self._signature_warned = True
                if self._warn is not None:
                    self._warn(
                        "frames from the bridge fail the signature check and are dropped: "
                        "the two sides' signing keys differ (or one side has none)"
                    )
            if (
                self.idle_exit_s is not None
                and heard is not None
                and self._now() - heard > self.idle_exit_s
            ):
                break
