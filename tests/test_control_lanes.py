"""A batch's control tick runs four vehicles a block (``control/_inner4.h``); each
vehicle's commands and internals are, to the bit, those of the same vehicle flown
alone (the scalar path, ``ControlKernel._inner``), whatever block it falls in."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from vsqp_link.airframe import load_airframe
from vsqp_link.analysis.montecarlo import beliefs, parse_parameters
from vsqp_link.control import (
    Allocation,
    Controller,
    ControllerConfig,
    ControllerKind,
    FilterForm,
    LawConfig,
    PipelineConfig,
)
from vsqp_link.control.outer import OuterLoopConfig
from vsqp_link.signals import Reference, SensorPacket

TICKS = 60


def _inputs(airframe, batch: int, seed: int):
    """``TICKS`` packets of ``batch`` vehicles near hover, each vehicle its own walk,
    and the references: a step on r_dot and a_z halfway, released later."""
    rng = np.random.default_rng(seed)
    hover = np.array([1.0, 0.0, 0.0, 0.0])
    packets = []
    for t in range(TICKS):
        q = hover + 0.02 * rng.standard_normal((batch, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        packets.append(
            SensorPacket(
                time_us=t * 2000,
                accel=np.array([0.0, 0.0, -9.81]) + 0.5 * rng.standard_normal((batch, 3)),
                gyro=0.2 * rng.standard_normal((batch, 3)),
                attitude=q,
                position_ned_m=0.1 * rng.standard_normal((batch, 3)),
                velocity_ned_m_s=0.1 * rng.standard_normal((batch, 3)),
            )
        )
    refs = []
    for t in range(TICKS):
        values = airframe.hover_outputs.copy()
        active = np.zeros(4, dtype=bool)
        if TICKS // 3 <= t < 2 * TICKS // 3:
            values[3] += 1.5
            values[0] -= 0.5
            active[[0, 3]] = True
        refs.append(Reference(values, active))
    return packets, refs


def _row(packet: SensorPacket, b: int) -> SensorPacket:
    return SensorPacket(
        packet.time_us,
        packet.accel[b : b + 1].copy(),
        packet.gyro[b : b + 1].copy(),
        packet.attitude[b : b + 1].copy(),
        packet.position_ned_m[b : b + 1].copy(),
        packet.velocity_ned_m_s[b : b + 1].copy(),
    )


def _law(kind, form, cutoff, believed, b=None, allocation=Allocation.PINV):
    kw = {}
    if believed is not None:
        pick = (lambda a: a) if b is None else (lambda a: a[b : b + 1])
        kw = {
            "inversion_eps_u": pick(believed.eps_u),
            "inversion_F_u": pick(believed.F_u),
            "inversion_F_udot": pick(believed.F_udot),
        }
    pipe = PipelineConfig(form=form, cutoff_hz=cutoff)
    return ControllerConfig(LawConfig(kind=kind, pipeline=pipe, allocation=allocation, **kw))


def _each_is_alone(airframe, kind, form, cutoff, believed, batch: int, seed: int) -> None:
    """A batch's commands and internals, each vehicle's to the bit those of that vehicle
    flown alone (with its own beliefs, where ``believed`` gives them)."""
    packets, refs = _inputs(airframe, batch, seed=seed)
    together = Controller(airframe, _law(kind, form, cutoff, believed), batch)
    alone = [Controller(airframe, _law(kind, form, cutoff, believed, b), 1) for b in range(batch)]
    for packet, ref in zip(packets, refs, strict=True):
        command = together.update(packet, ref)
        u, internals = command.u_pprz.copy(), command.internals.packed.copy()
        for b, single in enumerate(alone):
            mine = single.update(_row(packet, b), ref)
            np.testing.assert_array_equal(u[b], mine.u_pprz[0])
            np.testing.assert_array_equal(internals[b], mine.internals.packed[0])


@pytest.mark.parametrize("kind", list(ControllerKind))
@pytest.mark.parametrize("form", list(FilterForm))
@pytest.mark.parametrize("cutoff", [None, 20.0])
@pytest.mark.parametrize("beliefs_differ", [False, True], ids=["shared", "per-vehicle"])
def test_each_vehicle_of_a_batch_is_that_vehicle_alone_to_the_bit(
    vsqp, kind, form, cutoff, beliefs_differ
):
    batch = 9  # two blocks of four and one vehicle on the scalar path
    believed = None
    if beliefs_differ:
        parsed = parse_parameters(vsqp, ["e1", "e2", "k1"])
        factors = 1 + np.random.default_rng(5).uniform(-0.3, 0.3, size=(batch, len(parsed)))
        believed = beliefs(vsqp, parsed, factors)
    _each_is_alone(vsqp, kind, form, cutoff, believed, batch, seed=11)


def _fly_apart(vsqp, cfg, batch: int, seed: int) -> None:
    """A batch with ``cfg`` against each of its vehicles alone: the same commands."""
    packets, refs = _inputs(vsqp, batch, seed=seed)
    together = Controller(vsqp, cfg, batch)
    alone = [Controller(vsqp, cfg, 1) for _ in range(batch)]
    for packet, ref in zip(packets, refs, strict=True):
        u = together.update(packet, ref).u_pprz.copy()
        for b, single in enumerate(alone):
            np.testing.assert_array_equal(u[b], single.update(_row(packet, b), ref).u_pprz[0])


@pytest.mark.parametrize("batch", [4, 5, 6, 7, 8])
def test_a_batch_that_does_not_fill_its_last_block_keeps_its_vehicles_apart(vsqp, batch):
    _fly_apart(vsqp, _law(ControllerKind.ANDI, FilterForm.COMPLEMENTARY, 20.0, None), batch, batch)


def test_wls_allocation_in_a_batch_is_each_vehicle_alone(vsqp):
    # (WLS stays a vehicle at a time: its active set iterates per vehicle)
    cfg = _law(ControllerKind.ANDI, FilterForm.COMPLEMENTARY, 20.0, None, allocation=Allocation.WLS)
    _fly_apart(vsqp, cfg, batch=5, seed=3)


@pytest.mark.parametrize("kind", list(ControllerKind))
@pytest.mark.parametrize("beliefs_differ", [False, True], ids=["shared", "per-vehicle"])
def test_a_law_of_other_sizes_keeps_each_vehicle_alone_to_the_bit(kind, beliefs_differ):
    """The lanes run a law of four outputs and four actuators with its sizes known to
    the compiler; the hexacopter's six actuators take the lanes' general path, whose
    vehicles are each the same vehicle alone too."""
    hexa = load_airframe(Path(__file__).resolve().parents[1] / "docs" / "examples" / "hexa.toml")
    assert hexa.n_actuators == 6
    batch = 9
    believed = None
    if beliefs_differ:  # each vehicle believes its own corner frequencies
        factors = 1 + np.random.default_rng(7).uniform(-0.3, 0.3, size=(batch, 6))
        believed = SimpleNamespace(
            eps_u=hexa.eps_u * factors,
            F_u=np.repeat(hexa.F_u[None], batch, axis=0),
            F_udot=np.repeat(hexa.F_udot[None], batch, axis=0),
        )
    _each_is_alone(hexa, kind, FilterForm.SYNCHRONOUS, 20.0, believed, batch, seed=13)


def _outer_inputs(airframe, batch: int, seed: int):
    """Packets whose rates now pass the demands' limits and now sit below the heading's
    capture rate (each vehicle its own), and references that step the inner loop and
    then the outer loops' attitude and yaw rate, each released in turn."""
    rng = np.random.default_rng(seed)
    hover = np.array([1.0, 0.0, 0.0, 0.0])
    spread = np.geomspace(1e-3, 3.0, batch)[:, None]  # some vehicles' rates tiny, some large
    packets, refs = [], []
    for t in range(100):
        q = hover + 0.05 * rng.standard_normal((batch, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        packets.append(
            SensorPacket(
                time_us=t * 2000,
                accel=np.array([0.0, 0.0, -9.81]) + 0.5 * rng.standard_normal((batch, 3)),
                gyro=spread * rng.standard_normal((batch, 3)),
                attitude=q,
                position_ned_m=0.3 * rng.standard_normal((batch, 3)),
                velocity_ned_m_s=0.3 * rng.standard_normal((batch, 3)),
            )
        )
        values = airframe.hover_outputs.copy()
        active = np.zeros(4, dtype=bool)
        outer = np.zeros(6)
        outer_active = np.zeros(6, dtype=bool)
        if 20 <= t < 40:  # the inner loop's a_z and r_dot, released at 40
            values[[0, 3]] += [-0.5, 1.5]
            active[[0, 3]] = True
        if 60 <= t < 80:  # a roll angle and a yaw rate, released at 80
            outer[[0, 5]] = [0.1, 0.5]
            outer_active[[0, 5]] = True
        refs.append(Reference(values, active, outer, outer_active))
    return packets, refs


@pytest.mark.parametrize("attitude", [True, False], ids=["attitude", "no-attitude"])
@pytest.mark.parametrize("altitude", [True, False], ids=["altitude", "no-altitude"])
def test_the_outer_loops_of_a_batch_are_each_vehicle_alone_to_the_bit(vsqp, attitude, altitude):
    """The outer loops' demand runs four lanes at a time (``_inner4.h``'s
    ``vsqp_outer4``) where no outer-loop reference is active: headings captured at each
    vehicle's own tick, the yaw loop braking, demands clipped, the altitude loop, each
    vehicle's equal to it alone (the scalar ``ControlKernel._demand``)."""
    batch = 11  # two blocks and three vehicles on the scalar path
    outer = OuterLoopConfig(attitude=attitude, altitude=altitude)
    cfg = ControllerConfig(LawConfig(kind=ControllerKind.ANDI), outer=outer)
    packets, refs = _outer_inputs(vsqp, batch, seed=17)
    together = Controller(vsqp, cfg, batch)
    alone = [Controller(vsqp, cfg, 1) for _ in range(batch)]
    clipped = 0
    for packet, ref in zip(packets, refs, strict=True):
        y_d = together.update(packet, ref).internals.y_desired.copy()
        clipped += int(np.sum(np.abs(y_d[:, 1:]) == together.outer.max_angular_accel))
        for b, single in enumerate(alone):
            mine = single.update(_row(packet, b), ref).internals.y_desired[0]
            np.testing.assert_array_equal(y_d[b], mine)
    if attitude:  # (the inputs reach the limits: the test sees the clip)
        assert clipped > 0
