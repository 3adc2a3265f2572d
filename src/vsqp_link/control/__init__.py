"""Control laws (ANDI, INDI, LL-INDI), their filters and allocators, and outer loops.

A :class:`Controller` is what a flight controller runs: outer loops that hold hover,
and one inner-loop law. Its one method, :meth:`Controller.update`, turns a sensor
packet and a step reference into actuator commands. To add a law, see
``control/README.md``.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from vsqp_link.airframe import Airframe
from vsqp_link.control.allocation import WlsWeights
from vsqp_link.control.laws import (
    LAWS,
    ActuatorGain,
    Allocation,
    ControllerKind,
    InnerLoop,
    Law,
    LawConfig,
    LawName,
    law_of,
    register_law,
)
from vsqp_link.control.outer import OuterLoopConfig, OuterLoops
from vsqp_link.control.pipeline import FilterForm, PipelineConfig
from vsqp_link.kernels import compiled
from vsqp_link.signals import ActuatorCommand, ControllerInternals, Reference, SensorPacket

if TYPE_CHECKING:
    from vsqp_link.control import _kernel as _compiled
else:
    _compiled = compiled("vsqp_link.control._kernel")

__all__ = [
    "LAWS",
    "ActuatorGain",
    "Allocation",
    "Controller",
    "ControllerConfig",
    "ControllerKind",
    "FilterForm",
    "Law",
    "LawConfig",
    "LawName",
    "OuterLoopConfig",
    "PipelineConfig",
    "WlsWeights",
    "law_of",
    "register_law",
]


@dataclass(frozen=True)
class ControllerConfig:
    """Everything that defines a controller: the law and the outer loops.

    Attributes
    ----------
    law : LawConfig
        The inner-loop law and its settings.
    outer : OuterLoopConfig
        The outer loops that hold hover around it.
    """

    law: LawConfig = field(default_factory=LawConfig)
    outer: OuterLoopConfig = field(default_factory=OuterLoopConfig)

    @property
    def kind(self) -> LawName:
        return self.law.kind


_Design = tuple[InnerLoop, OuterLoops, dict[str, Any]]

_Key = tuple[int, "ControllerConfig", Law, int]
_DESIGNS: OrderedDict[_Key, tuple[Airframe, _Design]]
_DESIGNS = OrderedDict()
"""The designs of the last controllers built, by airframe (the object itself, which each
design holds), configuration, law and batch: a script that flies the same law again and
again, or a run that restarts its law at each arming, designs it once (its filters,
pseudo-inverse and gains were two thirds of a 0.1 ms controller's construction)."""
_DESIGNS_KEPT = 8


def _design(airframe: Airframe, config: ControllerConfig, batch: int) -> _Design:
    """The inner loop, the outer loops and the control kernel's arguments of a
    controller: the last design of this airframe, configuration and batch, or a new one
    (always new for a configuration that holds arrays, a Monte Carlo's beliefs: it has
    no hash)."""
    # (the law itself too: a law registered again under its name is another law)
    key: _Key | None = (id(airframe), config, law_of(config.law.kind), batch)
    try:
        hash(key)
    except TypeError:
        key = None
    if key is not None:
        # (the airframe kept beside its design: its id names no other while it is kept)
        kept = _DESIGNS.get(key)
        if kept is not None:
            _DESIGNS.move_to_end(key)
            return kept[1]
    inner = InnerLoop(airframe, config.law, batch)
    outer = OuterLoops(config.outer, airframe.hover_outputs, airframe.authority)
    arguments = {
        **inner.pipeline.kernel_arguments(),
        **inner.kernel_arguments(),
        **outer.kernel_arguments(),
    }
    design = (inner, outer, arguments)
    if key is not None:
        _DESIGNS[key] = (airframe, design)
        while len(_DESIGNS) > _DESIGNS_KEPT:
            _DESIGNS.popitem(last=False)
    return design


class Controller:
    """Outer loops plus one inner-loop law, for a batch of vehicles.

    The constants are designed by :class:`~vsqp_link.control.laws.InnerLoop` and
    :class:`~vsqp_link.control.outer.OuterLoops`; a tick runs in the compiled control
    kernel (``control/_kernel.pyx``), every vehicle of the batch in one call.

    Parameters
    ----------
    airframe : Airframe
        The vehicle the law is designed for.
    config : ControllerConfig
        The law and the outer loops.
    batch : int
        Vehicles controlled at once.
    """

    def __init__(self, airframe: Airframe, config: ControllerConfig, batch: int = 1) -> None:
        self.config = config
        self.inner, self.outer, arguments = _design(airframe, config, batch)
        self.batch = batch
        self.n = airframe.n_actuators
        self.m = self.inner.pipeline.m
        # (the kernel copies the initial state it is given, and only reads the constants)
        self.kernel = _compiled.ControlKernel(**arguments)
        # what a tick writes: the same arrays and command every tick
        self._u_c = np.empty((batch, self.n))
        self._internals = np.empty((batch, 4 * self.m + 2 * self.n))
        self._command = ActuatorCommand(
            0, self._u_c, True, ControllerInternals(self._internals, self.m)
        )

    def update(self, packet: SensorPacket, reference: Reference) -> ActuatorCommand:
        """One control tick: sensor packet and reference in, actuator commands out.

        The command is the controller's own, written again by the next tick: what
        keeps it past the tick copies it.

        Parameters
        ----------
        packet : SensorPacket
            The tick's sensor samples, one row per vehicle of the batch; the outer loops
            read its ground-truth attitude, position and velocity.
        reference : Reference
            The outputs and outer-loop axes stepped, and their demands; the others hold
            hover.
        """
        args = (
            packet.accel,
            packet.gyro,
            packet.attitude,
            packet.position_ned_m,
            packet.velocity_ned_m_s,
            reference.values,
            reference.active,
            reference.outer,
            reference.outer_active,
        )
        try:
            self.kernel.update(*args, self._u_c, self._internals)
        except ValueError:  # a packet decoded into other layouts: contiguous copies
            a, g, q, p, v, values, active, outer, outer_active = (
                np.ascontiguousarray(x, dtype=bool if x.dtype == bool else float) for x in args
            )
            self.kernel.update(
                a, g, q, p, v, values, active, outer, outer_active, self._u_c, self._internals
            )
        return self.answered(packet.time_us)

    @property
    def outputs(self) -> tuple[np.ndarray, np.ndarray]:
        """The arrays a tick writes: the commands (B, n) and the internals (B, 4 m + 2
        n), for a caller that runs :attr:`kernel` itself (the bridge's compiled tick)."""
        return self._u_c, self._internals

    def answered(self, time_us: int) -> ActuatorCommand:
        """The command of the tick the kernel has just computed, stamped ``time_us``.

        Parameters
        ----------
        time_us : int
            Time of the sensor packet the command answers [us].
        """
        command = self._command
        command.time_us = time_us
        return command
