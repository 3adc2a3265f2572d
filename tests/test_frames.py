"""The lockstep tick's frames, packed and split without pymavlink's machinery, are
pymavlink's own: the same bytes out, the same message objects in."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vsqp_link.hil.frames import HOT_MESSAGES, Frames, Packed
from vsqp_link.hil.protocol import mavlink

FRAMES = Frames(mavlink)
CLASSES = {cls.msgname: cls for cls in mavlink.mavlink_map.values()}

_INTS = {"Q": 2**64 - 1, "I": 2**32 - 1, "H": 2**16 - 1, "B": 255}
_SIGNED = {"q": 2**63, "i": 2**31, "h": 2**15, "b": 128}


def _value(code: str, finite: bool) -> st.SearchStrategy:
    if code == "f":  # float32 values, zeros often (the payload's trailing zeros)
        floats = st.floats(width=32, allow_nan=not finite, allow_infinity=not finite)
        return st.one_of(st.just(0.0), floats)
    if code == "d":
        return st.one_of(st.just(0.0), st.floats(allow_nan=not finite, allow_infinity=not finite))
    if code in _INTS:
        return st.one_of(st.just(0), st.integers(0, _INTS[code]))
    return st.integers(-_SIGNED[code], _SIGNED[code] - 1)


def _codes(cls) -> list[str]:
    """The struct code of each field of ``cls.ordered_fieldnames`` (an array's once)."""
    out, i, fmt = [], 0, cls.unpacker.format.lstrip("<")
    while i < len(fmt):
        j = i
        while fmt[j].isdigit():
            j += 1
        out.append(fmt[j])
        i = j + 1
    return out


@st.composite
def hot_message(draw, finite: bool = True):
    name = draw(st.sampled_from(HOT_MESSAGES))
    cls = CLASSES[name]
    codes = dict(zip(cls.ordered_fieldnames, _codes(cls), strict=True))
    arrays = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args = []
    for field in cls.fieldnames:
        value = _value(codes[field], finite)
        args.append(draw(st.lists(value, min_size=arrays[field], max_size=arrays[field]))
                    if arrays[field] else draw(value))  # fmt: skip
    return cls(*args)


def _mav(seq: int, system: int, component: int):
    mav = mavlink.MAVLink(None, system, component)
    mav.seq = seq
    return mav


ids = st.tuples(st.integers(0, 255), st.integers(1, 255), st.integers(0, 255))


@settings(max_examples=300, deadline=None)
@given(hot_message(finite=False), ids)
def test_a_hot_frame_is_the_bytes_pymavlink_packs(msg, seq_ids):
    ours = FRAMES.pack(msg, _mav(*seq_ids))
    assert ours == bytes(msg.pack(_mav(*seq_ids)))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(hot_message(), ids), min_size=1, max_size=5))
def test_a_datagram_of_hot_frames_splits_into_pymavlinks_messages(frames):
    data = b"".join(bytes(m.pack(_mav(*i))) for m, i in frames)
    theirs, ours = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None, 1, 1)
    expected = theirs.parse_buffer(data)
    got = FRAMES.split(data, ours)
    assert got is not None and len(got) == len(expected)
    for a, b in zip(got, expected, strict=True):
        assert type(a) is type(b)
        fields_a, fields_b = vars(a), vars(b)
        assert fields_a.keys() == fields_b.keys()
        for key in fields_a:
            if key == "_header":
                assert vars(a._header) == vars(b._header)
            else:
                assert fields_a[key] == fields_b[key], key
        assert a.get_seq() == b.get_seq() and a.get_srcSystem() == b.get_srcSystem()
        assert a.get_msgbuf() == b.get_msgbuf() and a == b
    assert ours.total_packets_received == theirs.total_packets_received
    assert ours.total_bytes_received == theirs.total_bytes_received


def _arguments(msg):
    """The arguments ``msg``'s ``*_encode`` took (its constructor's, in that order)."""
    return [getattr(msg, name) for name in type(msg).fieldnames]


@settings(max_examples=300, deadline=None)
@given(hot_message(finite=False), ids)
def test_a_message_made_as_its_frame_is_pymavlinks_own(msg, seq_ids):
    packed = FRAMES.encoder(msg.msgname)(*_arguments(msg))
    assert isinstance(packed, Packed)
    assert packed.get_msgId() == msg.get_msgId() and packed.get_type() == msg.get_type()
    assert FRAMES.pack(packed, _mav(*seq_ids)) == bytes(msg.pack(_mav(*seq_ids)))
    made = packed.message()
    assert type(made) is type(msg)
    assert [repr(v) for v in _arguments(made)] == [repr(v) for v in _arguments(msg)]
    signing = _mav(*seq_ids)
    signing.signing.secret_key = b"k" * 32
    signing.signing.sign_outgoing = True
    reference = _mav(*seq_ids)
    reference.signing.secret_key = b"k" * 32
    reference.signing.sign_outgoing = True
    # a signed link packs it through pymavlink (the signature's timestamps move alike)
    assert FRAMES.pack(packed, signing) is None
    assert packed.pack(signing) == bytes(msg.pack(reference))


def test_an_extension_field_left_out_takes_pymavlinks_default():
    mav, theirs = _mav(9, 1, 1), _mav(9, 1, 1)
    args = (12, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3)  # no repr_offset_q
    packed = FRAMES.encoder("ATTITUDE_QUATERNION")(*args)
    assert FRAMES.pack(packed, mav) == bytes(theirs.attitude_quaternion_encode(*args).pack(theirs))
    with pytest.raises(TypeError):
        FRAMES.encoder("ATTITUDE_QUATERNION")(*args[:-1])


def test_a_message_frames_do_not_pack_has_no_encoder():
    assert FRAMES.encoder("HEARTBEAT") is None and FRAMES.encoder("HIL_GPS") is None


def _sensor():
    return mavlink.MAVLink_hil_sensor_message(
        7, 0.1, -0.2, -9.8, 0.01, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.0, 0.0, 1.0, 15.0, 0x1FFF, 0
    )


def test_what_it_cannot_split_alike_it_leaves_to_pymavlink():
    mav = _mav(3, 1, 1)
    sensor = bytes(_sensor().pack(mav))
    heartbeat = bytes(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav))
    corrupt = bytearray(sensor)
    corrupt[20] ^= 0x40
    signed_mav = _mav(3, 1, 1)
    signed_mav.signing.secret_key = b"k" * 32
    signed_mav.signing.sign_outgoing = True
    signed = bytes(_sensor().pack(signed_mav))
    v1 = bytes(_sensor().pack(mav, force_mavlink1=True))
    for data in (
        sensor + heartbeat,  # another message beside
        bytes(corrupt),  # a CRC that fails
        sensor[:-3],  # cut short
        b"\x00\x00" + sensor,  # bytes before the frame
        signed,  # signed
        v1,  # MAVLink 1
    ):
        assert FRAMES.split(data, _mav(0, 2, 2)) is None


def test_a_signing_link_packs_through_pymavlink():
    mav = _mav(0, 1, 1)
    mav.signing.secret_key = b"k" * 32
    mav.signing.sign_outgoing = True
    assert FRAMES.pack(_sensor(), mav) is None


def test_an_all_zero_message_keeps_one_payload_byte():
    msg = mavlink.MAVLink_local_position_ned_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    frame = FRAMES.pack(msg, _mav(0, 1, 1))
    assert frame is not None and frame[1] == 1 and frame == bytes(msg.pack(_mav(0, 1, 1)))
    (back,) = FRAMES.split(frame, _mav(0, 2, 2))
    assert back.x == 0.0 and not math.isnan(back.vz)


@pytest.mark.parametrize("name", HOT_MESSAGES)
def test_every_hot_message_is_in_the_projects_dialect(name):
    assert name in CLASSES
