"""Whatever a user hands the parsers, they answer with a result or their own error."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from vsqp_link.airframe import default_airframe_text, parse_airframe
from vsqp_link.errors import AirframeError, SequenceError
from vsqp_link.plans import parse_plan as parse_sequence

AIRFRAME_LINES = default_airframe_text().splitlines()
SEQUENCE = """name = "s"
repetitions = 2
order = "random"
lead = "1 s"
rest = "0.5 s"
[limits]
max_attitude = "30 deg"
[[segments]]
kind = "chirp"
axis = "r_dot"
amplitude = "1 rad/s^2"
duration = "1 s"
f0 = "1 Hz"
f1 = "5 Hz"
"""
VALUES = st.one_of(
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=8),
    st.just("[1, 2]"),
    st.just("{}"),
    st.just('"x"'),
)


def _render(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return {float("inf"): "inf", float("-inf"): "-inf"}.get(v, "nan" if v != v else repr(v))
    if isinstance(v, str) and not v.startswith(("[", "{", '"')):
        return '"' + v.replace("\\\\", "").replace('"', "") + '"'
    return str(v)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_never_crash_the_parsers(data):
    text = data.decode("utf-8", errors="replace")
    for parse, error in ((parse_airframe, AirframeError), (parse_sequence, SequenceError)):
        try:
            parse(text, source="fuzz.toml")
        except error as exc:
            assert str(exc).startswith("fuzz.toml")


@settings(max_examples=300, deadline=None)
@given(st.integers(0, len(AIRFRAME_LINES) - 1), VALUES, st.booleans())
def test_mutated_airframes_are_accepted_or_rejected_with_the_file_named(line, value, drop):
    _parse_mutated(AIRFRAME_LINES, line, value, drop, parse_airframe, AirframeError)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, len(SEQUENCE.splitlines()) - 1), VALUES, st.booleans())
def test_mutated_sequences_are_accepted_or_rejected_with_the_file_named(line, value, drop):
    _parse_mutated(SEQUENCE.splitlines(), line, value, drop, parse_sequence, SequenceError)


def _parse_mutated(lines, line, value, drop, parse, error):
    """Drop a line, or give a key another value; parse; only ``error`` may come out."""
    lines = list(lines)
    if drop:
        del lines[line]
    elif "=" in lines[line] and not lines[line].startswith("#"):
        key = lines[line].split("=")[0]
        lines[line] = f"{key}= {_render(value)}"
    try:
        parse("\n".join(lines), source="mutated.toml")
    except error as exc:
        assert str(exc).startswith("mutated.toml")
