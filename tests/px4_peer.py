"""Stand-ins for PX4 v1.16 on the simulator link, written from PX4's source (tag v1.16.0), for
the HIL tests: `Px4SitlPeer` is SITL's simulator_mavlink (TCP client, lockstep) and
`Px4HitlPeer` is PX4 on a board with SYS_HITL=1 on a serial link. File references are to PX4."""

from __future__ import annotations

import functools
import math
import os
import select
import socket
import struct
import threading
import time
import tty
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

# SimulatorMavlink.hpp, enum SensorSource: a group is updated only if all its bits are set.
SENSOR_BITS = {"accel": 0b111, "gyro": 0b111000, "mag": 0b111000000, "baro": 0b1101000000000}
# DataValidator.hpp VALUE_EQUAL_COUNT_DEFAULT = 100 (voted_sensors_update, VehicleAirData);
# VehicleMagnetometer::VehicleMagnetometer calls _voter.set_equal_value_threshold(1000).
EQUAL_THRESHOLD = {"accel": 100, "gyro": 100, "mag": 1000, "baro": 100}
# SimulatorMavlink::update_sensors: accel 0 and gyro 0 are a simulated int16 FIFO.
FIFO_SCALE = {"accel": 9.80665 / 2048.0, "gyro": math.radians(2000.0 / 32768.0)}
# Commander::arm, when HealthAndArmingChecks::canArm fails (mavlink_log_critical).
ARM_DENIED = "Arming denied: Resolve system health failures first"
HIL_STATE_QUATERNION = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
ARMED, CUSTOM = mavlink.MAV_MODE_FLAG_SAFETY_ARMED, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def _f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def _round(x: float) -> int:
    """C roundf for x >= 0 (half away from zero), not Python's half-to-even."""
    return int(math.floor(x + 0.5))


class _EqualRun:
    """DataValidator::put / ::confidence: one counter shared by the 3 axes, +1 per component
    equal to the previous one (|a-b| < 1e-6), reset to 0 by any differing component, skipped
    for non-finite ones and for the very first put; STALE when the counter > threshold.
    So 100 means 100 equal *components*: 34 repeats of an all-equal 3-vector."""

    def __init__(self, threshold: int) -> None:
        self.threshold, self.count, self.max, self.stale = threshold, 0, 0, False
        self.value, self.started = [0.0, 0.0, 0.0], False

    def put(self, vals: Sequence[float]) -> None:
        for i, v in enumerate(vals):
            if math.isfinite(v):
                if self.started:
                    self.count = self.count + 1 if abs(self.value[i] - v) < 1e-6 else 0
                self.value[i] = v
        self.started = True
        self.max = max(self.max, self.count)
        self.stale = self.stale or self.count > self.threshold  # sticky here, not in PX4


class _RateThrottle:
    """VehicleAngularVelocity: the rate loop (and so one HIL_ACTUATOR_CONTROLS) per publication.
    UpdateSampleRate: once the gyro rate is known (VehicleIMU's mean interval, > 2 samples) and
    moved > 1 %, samples = roundf(interval_cfg / interval_sensor) clamped to 1..4 (FIFO queue)
    is the wake-up count and interval_min = constrain(roundf(interval_cfg - 0.5 interval_sensor),
    125, 10000) us. Run + CalibrateAndPublish: on wake-up, publish if t >= last + interval_min,
    then last = constrain(last + interval_min, t - interval_min, t). Before that: every sample."""

    def __init__(self, rate_max_hz: float) -> None:
        # VehicleAngularVelocity::ParametersUpdate constrains IMU_GYRO_RATEMAX to 50..10000.
        self.cfg_us = 1e6 / min(max(rate_max_hz, 50.0), 10_000.0)
        self.n, self.mean, self.prev = 0, 0.0, 0
        self.rate_hz = math.nan
        self.required, self.interval_min, self.pending, self.last = 1, 0, 0, 0

    def sample(self, t: int) -> bool:
        if self.prev:
            self.n += 1
            self.mean += (t - self.prev - self.mean) / self.n
        self.prev = t
        if self.n > 2 and self.mean > 0:
            rate = 1e6 / self.mean
            if 10 < rate < 10_000 and not abs(rate - self.rate_hz) / rate <= 0.01:
                self.rate_hz = rate
                self.required = min(max(_round(self.cfg_us / self.mean), 1), 4)
                self.interval_min = min(max(_round(self.cfg_us - 0.5 * self.mean), 125), 10_000)
        self.pending += 1
        if self.pending < self.required:
            return False
        self.pending = 0
        if t < self.last + self.interval_min:
            return False
        self.last = min(max(self.last + self.interval_min, t - self.interval_min), t)
        return True


@dataclass
class PeerReport:
    """A copy of a peer's counters (`report()`); times are the messages' time_usec."""

    connected: bool = False
    link_closed: bool = False
    clock_us: int = 0
    armed: bool = False
    sensors_received: int = 0
    sensors_accepted: int = 0
    other_id: int = 0
    zero_time: int = 0
    non_increasing: int = 0
    sensor_times_us: list[int] = field(default_factory=list)
    answer_times_us: list[int] = field(default_factory=list)
    stale: dict[str, bool] = field(default_factory=dict)
    max_equal_run: dict[str, int] = field(default_factory=dict)
    state_count: int = 0
    state_times_us: list[int] = field(default_factory=list)
    gps_count: int = 0
    last_gps_time_usec: int | None = None
    commands_ignored: int = 0
    acks: list[tuple[int, int]] = field(default_factory=list)
    arm_refusals: int = 0
    heartbeats_sent: int = 0
    statustexts: list[str] = field(default_factory=list)
    msg_counts: dict[str, int] = field(default_factory=dict)
    write_drops: int = 0

    @property
    def answers(self) -> int:
        return len(self.answer_times_us)


class SensorBook:
    """What both peers keep of HIL_SENSOR (id 0), HIL_GPS and HIL_STATE_QUATERNION."""

    def __init__(self, reject_bad_time: bool, fifo_quantize: bool) -> None:
        self.reject_bad_time, self.fifo_quantize = reject_bad_time, fifo_quantize
        self.runs = {k: _EqualRun(v) for k, v in EQUAL_THRESHOLD.items()}
        self.r = PeerReport()
        self.last_time = 0

    def hil_sensor(self, m: Any) -> bool:
        """True if accepted. SITL (reject_bad_time): time 0 is "no data" and a time not after
        the last one is VehicleIMU::UpdateGyro/UpdateAccel's "timestamp error" (PX4 logs it;
        this peer drops the sample). HITL: MavlinkReceiver::handle_message_hil_sensor stamps
        with hrt_absolute_time() and ignores time_usec, so bad times are only counted."""
        r, t = self.r, int(m.time_usec)
        if m.id != 0:
            r.other_id += 1
            return False
        r.sensors_received += 1
        r.zero_time += t == 0
        r.non_increasing += 0 < t <= self.last_time
        if t <= self.last_time and self.reject_bad_time:  # (t == 0 is <= too)
            return False
        self.last_time = max(self.last_time, t)
        r.sensors_accepted += 1
        r.sensor_times_us.append(t)
        for name, bits in SENSOR_BITS.items():
            if m.fields_updated & bits == bits:
                self.runs[name].put(self._values(name, m))
        return True

    def _values(self, name: str, m: Any) -> list[float]:
        if name == "baro":  # VehicleAirData::Run puts {pressure [Pa], temperature, altitude}:
            pa = _f32(_f32(m.abs_pressure) * 100.0)  # the altitude is a function of pressure
            return [pa, _f32(m.temperature), pa]
        vals = [_f32(getattr(m, c + name.replace("accel", "acc"))) for c in "xyz"]
        if self.fifo_quantize and name in FIFO_SCALE:  # C float -> int16 truncates to zero
            s = FIFO_SCALE[name]
            vals = [float(max(-32768, min(32767, math.trunc(v / s)))) * s for v in vals]
        return vals

    def other(self, m: Any) -> None:
        if m.get_type() == "HIL_GPS":  # handle_message_hil_gps: gps.time_utc_usec = time_usec
            self.r.gps_count += 1
            self.r.last_gps_time_usec = int(m.time_usec)
        elif m.get_type() == "HIL_STATE_QUATERNION":
            self.r.state_count += 1
            self.r.state_times_us.append(int(m.time_usec))

    def can_arm(self) -> bool:
        return self.r.sensors_accepted > 0 and not any(x.stale for x in self.runs.values())

    def snapshot(self) -> PeerReport:
        r = self.r
        out = PeerReport(**{k: (v.copy() if hasattr(v, "copy") else v) for k, v in vars(r).items()})
        out.stale = {k: x.stale for k, x in self.runs.items()}
        out.max_equal_run = {k: x.max for k, x in self.runs.items()}
        return out


class _Writer:
    """pymavlink's output on a non-blocking fd: a frame not out within 1 s is dropped."""

    def __init__(self, write: Callable[[Any], int], fileno: int) -> None:
        self._write, self._fd, self.drops = write, fileno, 0

    def write(self, data: bytes) -> None:
        view, end = memoryview(bytes(data)), time.monotonic() + 1.0
        while view:
            try:
                view = view[self._write(view) :]
            except (BlockingIOError, TimeoutError):
                if time.monotonic() > end:
                    self.drops += 1
                    return
                select.select([], [self._fd], [], 0.05)


class _PeerBase:
    """The thread, the lock and the report shared by both peers."""

    max_runtime_s = 300.0

    def __init__(self, sys_id: int, comp_id: int, book: SensorBook, armed_controls: Any) -> None:
        self.sys_id, self.comp_id, self.book = sys_id, comp_id, book
        self.armed_controls = [0.0] * 16 if armed_controls is None else list(armed_controls)
        assert len(self.armed_controls) == 16
        self._lock, self._stop = threading.Lock(), threading.Event()
        self._thread: threading.Thread | None = None
        self._writer: _Writer | None = None  # made by the thread once the link is open

    def start(self) -> None:
        self._thread = threading.Thread(target=self._main, name=type(self).__name__, daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 5.0) -> PeerReport:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        return self.report()

    def report(self) -> PeerReport:
        with self._lock:
            out = self.book.snapshot()
            out.write_drops = self._writer.drops if self._writer else 0
            return out

    def wait_until(self, pred: Callable[[PeerReport], bool], timeout_s: float = 5.0) -> bool:
        """Poll `pred(report())` every 1 ms until true or `timeout_s`."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not pred(self.report()):
            time.sleep(0.001)
        return pred(self.report())

    def _try_arm(self, fresh: bool = True) -> bool:
        if fresh and self.book.can_arm():
            self.book.r.armed = True
            return True
        self.book.r.arm_refusals += 1
        return False

    def _controls(self, mav: Any, t: int, mode: int, flags: int) -> None:
        armed = self.book.r.armed  # actuator_controls_from_outputs: zeros unless armed
        ctl = self.armed_controls if armed else [0.0] * 16
        mav.hil_actuator_controls_send(t, ctl, mode | (ARMED if armed else 0), flags)
        self.book.r.answer_times_us.append(t)

    def _serve(self, fd: int, write: Callable[[Any], int], read: Callable[[], bytes]) -> None:
        """Hello, then tick and parse until stop(), max_runtime_s or the link closes."""
        end = time.monotonic() + self.max_runtime_s
        try:
            self._writer = _Writer(write, fd)
            mav = mavlink.MAVLink(self._writer, srcSystem=self.sys_id, srcComponent=self.comp_id)
            mav.robust_parsing = True
            with self._lock:
                self.book.r.connected = True
                self._hello(mav)
            while not self._stop.is_set() and time.monotonic() < end:
                with self._lock:
                    wait = self._tick(mav)
                if not select.select([fd], [], [], wait)[0]:
                    continue
                try:
                    data = read()
                except BlockingIOError:
                    continue
                if not data:
                    break
                with self._lock:
                    for m in mav.parse_buffer(data) or []:
                        kind, counts = str(m.get_type()), self.book.r.msg_counts
                        counts[kind] = counts.get(kind, 0) + 1  # BAD_DATA: unparsable bytes
                        self.book.other(m)  # HIL_GPS, HIL_STATE_QUATERNION
                        self._handle(mav, m, kind)
        except OSError:  # the bridge reset the connection, or EIO: the pty's far end closed
            pass
        finally:
            with self._lock:
                self.book.r.link_closed = True

    # Each peer's own: the thread, what it sends first, its periodic sends (returning how long
    # it may wait for input), what it does with a frame.
    def _main(self) -> None: ...
    def _hello(self, mav: Any) -> None: ...
    def _tick(self, mav: Any) -> float:
        return 0.05

    def _handle(self, mav: Any, m: Any, kind: str) -> None: ...


class Px4SitlPeer(_PeerBase):
    """SimulatorMavlink (SITL, lockstep): a TCP client of the bridge. Its clock is the last
    accepted HIL_SENSOR id 0 time (handle_message_hil_sensor -> px4_clock_settime,
    LockstepScheduler::set_absolute_time); it answers a sensor step only when the rate loop
    runs (`_RateThrottle`); it sends no COMMAND_ACK and handles no command."""

    def __init__(
        self,
        port: int,
        host: str = "127.0.0.1",
        gyro_rate_max_hz: float = 400.0,
        sys_id: int = 1,
        comp_id: int = 1,
        connect_timeout_s: float = 30.0,
        armed_controls: Sequence[float] | None = None,
        max_runtime_s: float = 300.0,
        arm_at_s: float | None = None,
    ) -> None:
        super().__init__(sys_id, comp_id, SensorBook(True, True), armed_controls)
        self.host, self.port = host, port
        self.connect_timeout_s, self.max_runtime_s = connect_timeout_s, max_runtime_s
        self.throttle = _RateThrottle(gyro_rate_max_hz)
        # `commander arm` once the lockstep clock passes this (a startup script's arm, timed
        # in simulated seconds, so that where it falls does not depend on the machine)
        self._arm_at_us = None if arm_at_s is None else round(arm_at_s * 1e6)

    def arm(self) -> bool:
        """As `commander arm` from the shell: refused while a sensor is stale or none arrived."""
        with self._lock:
            return self._try_arm()

    def disarm(self) -> None:
        with self._lock:
            self.book.r.armed = False

    def _main(self) -> None:
        # SimulatorMavlink::run: socket + TCP_NODELAY + connect, retried until accepted.
        end = time.monotonic() + self.connect_timeout_s
        while not self._stop.is_set() and time.monotonic() < end:
            try:
                sock = socket.create_connection((self.host, self.port), timeout=0.5)
            except OSError:
                time.sleep(0.01)
                continue
            with sock:
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                sock.setblocking(False)
                self._serve(sock.fileno(), sock.send, functools.partial(sock.recv, 4096))
            return

    def _hello(self, mav: Any) -> None:
        # SimulatorMavlink::send_heartbeat, once, from send(): hb = {} -> type 0,
        # autopilot 12, base_mode 128 if armed, custom_mode 0, system_status 0.
        mav.heartbeat_send(0, 12, ARMED if self.book.r.armed else 0, 0, 0)
        self.book.r.heartbeats_sent += 1
        # request_hil_state_quaternion, from run() (in PX4 it races the heartbeat).
        cmd = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, HIL_STATE_QUATERNION, 5000
        mav.command_long_send(0, 0, *cmd, 0, 0, 0, 0, 0)

    def _handle(self, mav: Any, m: Any, kind: str) -> None:
        # SimulatorMavlink::handle_message: everything else, commands too, is dropped.
        if kind == "HIL_SENSOR" and self.book.hil_sensor(m):
            self.book.r.clock_us = int(m.time_usec)
            if self._arm_at_us is not None and self.book.r.clock_us > self._arm_at_us:
                self._arm_at_us = None
                self._try_arm()
            if self.throttle.sample(self.book.r.clock_us):
                # One answer per rate-loop run (PWMSim::updateOutputs publishes only on new
                # setpoints, not on MixingOutput's 50 ms backup run); send_controls and
                # actuator_controls_from_outputs: time_usec = hrt_absolute_time() (the
                # lockstep clock), mode custom | armed, flags 1 (lockstep).
                self._controls(mav, self.book.r.clock_us, CUSTOM, 1)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self.book.r.commands_ignored += 1


class Px4HitlPeer(_PeerBase):
    """PX4 on hardware, SYS_HITL=1, on a serial (USB) link, on its own clock."""

    def __init__(
        self,
        device: str,
        rate_hz: float = 250.0,
        sys_id: int = 1,
        comp_id: int = 1,
        armed_controls: Sequence[float] | None = None,
        max_runtime_s: float = 300.0,
    ) -> None:
        super().__init__(sys_id, comp_id, SensorBook(False, False), armed_controls)
        self.device, self.period_us, self.max_runtime_s = device, 1e6 / rate_hz, max_runtime_s
        self._t0, self._next_hb, self._next_act = time.monotonic(), 0.0, 0.0
        self._last_rx_us, self._text_id = -(10**9), 0
        self._on = False

    def _now(self) -> int:
        return max(1, int((time.monotonic() - self._t0) * 1e6))

    def _main(self) -> None:
        try:
            fd = os.open(self.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            return
        try:
            tty.setraw(fd)
            self._serve(fd, lambda b: os.write(fd, b), lambda: os.read(fd, 4096))
        finally:
            os.close(fd)

    def _text(self, mav: Any, severity: int, text: str) -> None:
        # streams/STATUSTEXT.hpp: 50-byte chunks, chunk_seq 0.., one id per text (from 0).
        # (PX4 sends them only while a GCS heartbeat is seen: Mavlink::is_gcs_connected.)
        data = text.encode()
        for seq, k in enumerate(range(0, len(data), 50)):
            mav.statustext_send(severity, data[k : k + 50], self._text_id, seq)
        self._text_id += 1
        self.book.r.statustexts.append(text)

    def _hello(self, mav: Any) -> None:
        # Silent until the bridge's first HEARTBEAT: it is switched on once the bridge
        # has the port open (opening a serial port drops what came before), so that its
        # STATUSTEXT at boot comes through, however long the bridge took to start.
        self._on = False

    def _switch_on(self, mav: Any) -> None:
        self._on = True
        self._t0 = time.monotonic()
        self._next_hb, self._next_act = 0.0, self.period_us
        self._text(mav, mavlink.MAV_SEVERITY_INFO, "[hitl peer] ready")

    def _tick(self, mav: Any) -> float:
        if not self._on:
            return 0.05
        now = self.book.r.clock_us = self._now()
        armed = self.book.r.armed
        if now >= self._next_hb:  # streams/HEARTBEAT.hpp at 1 Hz: custom | HIL | armed
            base = CUSTOM | mavlink.MAV_MODE_FLAG_HIL_ENABLED | (ARMED if armed else 0)
            state = mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY
            mav.heartbeat_send(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, 0, state
            )
            self.book.r.heartbeats_sent += 1
            self._next_hb = max(self._next_hb + 1e6, now + 1.0)
        if now >= self._next_act:
            # streams/HIL_ACTUATOR_CONTROLS.hpp: time_usec = actuator_outputs timestamp (own
            # clock), mode custom | HIL | armed, flags 0; PX4 configures it at 200 Hz
            # (Mavlink::set_hil_enabled), this peer at rate_hz.
            self._controls(mav, now, CUSTOM | mavlink.MAV_MODE_FLAG_HIL_ENABLED, 0)
            self._next_act = max(self._next_act + self.period_us, now + 1.0)
        return min(max((min(self._next_hb, self._next_act) - now) / 1e6, 0.0), 0.05)

    def _handle(self, mav: Any, m: Any, kind: str) -> None:
        if not self._on:
            if kind == "HEARTBEAT":
                self._switch_on(mav)
            return
        # MavlinkReceiver::handle_message: HIL_* only while HIL is enabled (SYS_HITL=1).
        if kind == "HIL_SENSOR" and self.book.hil_sensor(m):
            self._last_rx_us = self._now()
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(mav, m)

    def _command(self, mav: Any, m: Any) -> None:
        # MavlinkReceiver::handle_message_command_both: not for us -> ignored.
        if m.target_system not in (0, self.sys_id) or m.target_component not in (0, self.comp_id):
            self.book.r.commands_ignored += 1
            return
        result: int | None = mavlink.MAV_RESULT_UNSUPPORTED  # Commander::handle_command default
        if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            # Commander::handle_command: lroundf(param1); from MAVLink the checks always run
            # (arm(reason, from_external || !forced)); denied -> TEMPORARILY_REJECTED.
            p1 = m.param1 if math.isfinite(m.param1) else 2.0
            action = int(math.copysign(_round(abs(p1)), p1))
            # accelerometerCheck: sensor data younger than 1 s; and no STALE sensor.
            if action == 1 and self._try_arm(self._now() - self._last_rx_us < 1_000_000):
                result = mavlink.MAV_RESULT_ACCEPTED
                self._text(mav, mavlink.MAV_SEVERITY_INFO, "Armed by external command")
            elif action == 1:
                result = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
                self._text(mav, mavlink.MAV_SEVERITY_CRITICAL, ARM_DENIED)
            elif action == 0:
                self.book.r.armed, result = False, mavlink.MAV_RESULT_ACCEPTED
                self._text(mav, mavlink.MAV_SEVERITY_INFO, "Disarmed by external command")
            else:  # result stays UNSUPPORTED and no ack is sent
                text, result = f"Unsupported ARM_DISARM param: {m.param1:.3f}", None
                self._text(mav, mavlink.MAV_SEVERITY_CRITICAL, text)
        if result is not None:  # MavlinkReceiver::acknowledge via Commander::answer_command
            mav.command_ack_send(m.command, result, 0, 0, m.get_srcSystem(), m.get_srcComponent())
            self.book.r.acks.append((int(m.command), int(result)))


# commander/px4_custom_mode.h: main modes and AUTO's sub modes in HEARTBEAT.custom_mode.
MAIN_OFFBOARD, MAIN_AUTO, AUTO_LOITER, AUTO_LAND = 6, 4, 3, 6


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


@dataclass
class OffboardReport:
    setpoints: list[tuple[int, str, tuple[float, ...], int]] = field(default_factory=list)
    """(clock us when read, SET_POSITION_TARGET_LOCAL_NED or SET_ATTITUDE_TARGET, values,
    its own time_boot_ms)."""
    modes: list[tuple[int, int]] = field(default_factory=list)
    """(clock us, custom_mode) at each change."""
    commands: list[tuple[int, int, int]] = field(default_factory=list)
    """(clock us, command, MAV_RESULT) of each COMMAND_LONG."""
    left_offboard_us: int | None = None


# Commander::run: "publish states (armed, control_mode, vehicle_status, ...) at 2 Hz or
# immediately when changed": when now >= vehicle_status.timestamp + 500_ms, checked once a
# loop (px4_usleep(COMMANDER_MONITORING_INTERVAL), 10 ms); a change of the offboard
# setpoint's kind is not a change of nav_state, so it waits for that publication.
COMMANDER_STATE_US = 500_000
COMMANDER_LOOP_US = 10_000


def control_mode_publications(
    start_us: int, end_us: int, phase_us: int, period_us: int = COMMANDER_STATE_US
) -> list[int]:
    """When commander publishes vehicle_control_mode from ``start_us + phase_us`` to
    ``end_us``: every ``period_us``, between 500 ms and 500 ms and a loop (510 ms)."""
    assert COMMANDER_STATE_US <= period_us <= COMMANDER_STATE_US + COMMANDER_LOOP_US
    return list(range(start_us + phase_us, end_us, period_us))


def rate_controller_follows(
    setpoints: Sequence[tuple[int, str]], t_us: int, publications: Sequence[int]
) -> bool:
    """Whether PX4's rate controller follows the body-rate setpoints at ``t_us``
    (control_mode.cpp, NAVIGATION_STATE_OFFBOARD: offboard_control_mode.body_rate alone
    leaves flag_control_attitude_enabled off, so MulticopterAttitudeControl stops writing
    vehicle_rates_setpoint): the control mode last published before ``t_us`` was made
    from a SET_ATTITUDE_TARGET, the newest offboard setpoint when it was published.
    ``setpoints``: (time us, message name), in time order."""
    published = [p for p in publications if p <= t_us]
    if not published:
        return False
    made = [kind for t, kind in setpoints if t < published[-1]]
    return bool(made) and made[-1] == "SET_ATTITUDE_TARGET"


class Px4OffboardPeer:
    """PX4's API link (SITL's `mavlink start -m onboard -u 14580 -o 14540`) and the
    commander's offboard rules, on the clock of a `Px4SitlPeer` (PX4's lockstep clock):

    - offboard is available while an offboard setpoint is younger than COM_OF_LOSS_T (1 s)
      (HealthAndArmingChecks/checks/offboardCheck.cpp); a switch to it without one is
      refused (TEMPORARILY_REJECTED), and in it, a setpoint older than that leaves it for
      the failsafe's hold (AUTO.LOITER);
    - arming is taken in offboard, where the SITL peer's sensors let it arm;
    - MAV_CMD_NAV_LAND is AUTO.LAND, and the vehicle disarms COM_DISARM_LAND (2 s) after
      its land detector (here: 2 s after the command) sees it down;
    - HEARTBEAT (1 Hz, custom mode as px4_custom_mode.h), LOCAL_POSITION_NED and
      ATTITUDE (50 Hz) of the vehicle at rest at the origin, as the onboard stream sends."""

    COM_OF_LOSS_T_US = 1_000_000
    LAND_DISARM_US = 2_000_000

    def __init__(self, sitl: Px4SitlPeer, pilot_port: int, sys_id: int = 1, comp_id: int = 1):
        self.sitl, self.pilot_port = sitl, pilot_port
        self.sys_id, self.comp_id = sys_id, comp_id
        self.r = OffboardReport()
        self.custom_mode = px4_custom_mode(MAIN_AUTO, AUTO_LOITER)
        self.last_setpoint_us: int | None = None
        self.land_at_us: int | None = None
        self._lock, self._stop = threading.Lock(), threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._main, name="Px4OffboardPeer", daemon=True)
        self._thread.start()

    def stop(self) -> OffboardReport:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        return self.r

    def _clock(self) -> int:
        return self.sitl.report().clock_us

    def _set_mode(self, clock: int, mode: int) -> None:
        if mode != self.custom_mode:
            self.custom_mode = mode
            self.r.modes.append((clock, mode))

    def _main(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        dest = ("127.0.0.1", self.pilot_port)
        mav = mavlink.MAVLink(None, srcSystem=self.sys_id, srcComponent=self.comp_id)
        mav.robust_parsing = True

        def send(msg: Any) -> None:
            try:
                sock.sendto(msg.pack(mav), dest)
            except OSError:
                pass

        next_beat = next_state = -1
        try:
            while not self._stop.is_set():
                clock = self._clock()
                armed = self.sitl.report().armed
                with self._lock:
                    if (
                        self.custom_mode == px4_custom_mode(MAIN_OFFBOARD)
                        and self.last_setpoint_us is not None
                        and clock - self.last_setpoint_us > self.COM_OF_LOSS_T_US
                    ):
                        self.r.left_offboard_us = clock
                        self._set_mode(clock, px4_custom_mode(MAIN_AUTO, AUTO_LOITER))
                    if (
                        self.land_at_us is not None
                        and clock - self.land_at_us > self.LAND_DISARM_US
                    ):
                        self.sitl.disarm()
                        self.land_at_us = None
                    if clock >= next_beat or next_beat < 0:
                        next_beat = clock + 1_000_000
                        base = CUSTOM | (ARMED if armed else 0)
                        send(mav.heartbeat_encode(2, 12, base, self.custom_mode, 4))
                    if clock >= next_state:
                        next_state = clock + 20_000
                        ms = clock // 1000
                        send(mav.local_position_ned_encode(ms, 0, 0, 0, 0, 0, 0))
                        send(mav.attitude_encode(ms, 0, 0, 0, 0, 0, 0))
                if not select.select([sock], [], [], 0.002)[0]:
                    continue
                try:
                    data = sock.recv(65535)
                except BlockingIOError:
                    continue
                with self._lock:
                    for m in mav.parse_buffer(data) or []:
                        self._handle(mav, send, m, self._clock())
        finally:
            sock.close()

    def _handle(self, mav: Any, send: Callable[[Any], None], m: Any, clock: int) -> None:
        kind = m.get_type()
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            self.last_setpoint_us = clock
            self.r.setpoints.append((clock, kind, (m.x, m.y, m.z, m.yaw), m.time_boot_ms))
        elif kind == "SET_ATTITUDE_TARGET":
            self.last_setpoint_us = clock
            values = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust)
            self.r.setpoints.append((clock, kind, values, m.time_boot_ms))
        elif kind == "COMMAND_LONG":
            result = self._command(m, clock)
            self.r.commands.append((clock, m.command, result))
            send(mav.command_ack_encode(m.command, result, 0, 0, m.get_srcSystem(), 0))

    def _command(self, m: Any, clock: int) -> int:
        recent = (
            self.last_setpoint_us is not None
            and clock - self.last_setpoint_us <= self.COM_OF_LOSS_T_US
        )
        if m.command == mavlink.MAV_CMD_DO_SET_MODE and int(m.param2) == MAIN_OFFBOARD:
            if not recent:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            self._set_mode(clock, px4_custom_mode(MAIN_OFFBOARD))
            return mavlink.MAV_RESULT_ACCEPTED
        if m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 < 0.5:
                if self.land_at_us is not None:  # Commander::disarm: "not landed" yet
                    return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
                self.sitl.disarm()
                return mavlink.MAV_RESULT_ACCEPTED
            if self.custom_mode != px4_custom_mode(MAIN_OFFBOARD) or not self.sitl.arm():
                return mavlink.MAV_RESULT_DENIED
            return mavlink.MAV_RESULT_ACCEPTED
        if m.command == mavlink.MAV_CMD_NAV_LAND:
            self._set_mode(clock, px4_custom_mode(MAIN_AUTO, AUTO_LAND))
            self.land_at_us = clock
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_UNSUPPORTED
