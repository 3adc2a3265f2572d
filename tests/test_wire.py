"""MAVLink's single precision, as the wire rounds it (``hil/wire.py``)."""

from __future__ import annotations

import numpy as np

from vsqp_link.airframe import default_airframe
from vsqp_link.hil.protocol import (
    mavlink,
)
from vsqp_link.hil.wire import SingleWire


# -- the wire ------------------------------------------------------------------------
def test_wire_rounding_is_what_the_mavlink_round_trip_gives():
    af = default_airframe()
    wire = SingleWire(af)
    rng = np.random.default_rng(3)
    u = rng.uniform(0, 9600, size=(50, 4))
    controls = wire.controls(u)
    # pack and unpack through pymavlink: float32 on the wire
    mav = mavlink.MAVLink(None)
    for row_u, row_c in zip(u, controls, strict=True):
        msg = mav.hil_actuator_controls_encode(1, af.controls_from_pprz(row_u[None])[0], 128, 0)
        (back,) = mavlink.MAVLink(None).parse_buffer(msg.pack(mav))
        np.testing.assert_array_equal(np.array(back.controls), row_c)
    # applying the wire twice changes nothing
    once = wire.command(u)
    np.testing.assert_array_equal(wire.command(once), once)
    assert np.max(np.abs(once - u)) < 9600 * 2**-24
