"""A motor test bench: step commands of several magnitudes, the vehicle clamped.

The paper identifies its actuators this way (section 4): step commands of several
magnitudes into the ESC-motor assembly, the motor speed measured by an optical probe.
:func:`motor_step_test` builds the schedule; :class:`MotorBench` is the flight
controller that plays it, open loop, through the ordinary bridge (with
``PlantConfig(bench=True)`` and the motor-speed sensor's noise from ``ImuConfig``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vsqp_link.airframe import Airframe
from vsqp_link.control import LawName
from vsqp_link.hil.loopback import InProcess
from vsqp_link.signals import ActuatorCommand, Reference, SensorPacket
from vsqp_link.timeline import MotorStepTest

__all__ = ["BENCH_LABEL", "MotorBench", "MotorStepTest", "motor_step_test"]

BENCH_LABEL = "bench"
"""What flies a motor test, as its log's markers name it: no control law."""


def motor_step_test(
    airframe: Airframe,
    magnitudes_pprz: tuple[float, ...] = (500.0, 1000.0, 1500.0),
    hold_s: float = 0.6,
    base_fraction: float = 0.45,
) -> MotorStepTest:
    """Up and down steps of each magnitude from a base level, all motors at once."""
    base = airframe.u_min + base_fraction * (airframe.u_max - airframe.u_min)
    levels = [base]
    for m in magnitudes_pprz:
        levels += [base + m, base, base - m, base]
    commands = np.array([np.clip(level, airframe.u_min, airframe.u_max) for level in levels])
    start = np.arange(len(levels)) * hold_s
    return MotorStepTest(start, commands, len(levels) * hold_s)


class MotorBench(InProcess):
    """The flight controller of the bench: plays a :class:`MotorStepTest`, open loop."""

    def __init__(self, test: MotorStepTest) -> None:
        self.test = test

    def select(self, kind: LawName) -> None:
        pass  # no control law on a bench

    def set_armed(self, armed: bool) -> None:
        pass  # the bench plays its commands, armed or not

    def exchange(
        self,
        packet: SensorPacket,
        reference: Reference,
        meanwhile: Callable[[], None] | None = None,
    ) -> ActuatorCommand:
        if meanwhile is not None:
            meanwhile()
        t = packet.time_us * 1e-6
        i = int(np.searchsorted(self.test.start_s, t + 1e-9, side="right")) - 1
        u = np.broadcast_to(
            self.test.commands[max(i, 0)], packet.accel.shape[:1] + (self.test.commands.shape[1],)
        )
        return ActuatorCommand(packet.time_us, np.array(u), True, None)
