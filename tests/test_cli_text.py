"""What a user wrote is printed as text: a sequence, airframe, marker or message holding
rich markup (``[/bold]``, ``[deg/s]``), emoji codes, control characters and terminal
escapes prints as written, those characters escaped, and no command fails on it."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from helpers import acts_on_terminal, as_shown, toml_basic
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from mcap.writer import Writer

from vsqp_link.airframe import default_airframe_text
from vsqp_link.cli import main
from vsqp_link.cli._common import out

MARKUP = "oops [/bold] test"
"""The name of the issue: rich read it as a closing tag and failed."""

_FRAGMENTS = (
    "[/bold]",
    "[bold]",
    "[deg/s]",
    "[red]x[/red]",
    "[",
    "]",
    "\\[",
    ":smile:",
    "\x1b[31m",
    "\x1b]0;title\x07",
    "\x9b2J",
    "\r",
    "\n",
    "\t",
    "\x00",
    "\x7f",
    "\u202e",
    "\u2028",
)
_TEXT = st.lists(
    st.one_of(
        st.sampled_from(_FRAGMENTS),
        st.characters(codec="utf-8", exclude_categories=("Cs",)),
    ),
    min_size=1,
    max_size=6,
).map("".join)
_NAME = _TEXT.filter(lambda t: t.strip())  # (a sequence's name may not be blank)


def _squeezed(text: str) -> str:
    """Without whitespace: a table's title is wrapped to the table's width."""
    return re.sub(r"\s+", "", text)


def _assert_printed_as_text(stdout: str, *texts: str) -> None:
    """Nothing a terminal acts on reaches it, and each text is there, escaped."""
    assert not [c for c in stdout.replace("\n", "") if acts_on_terminal(c)], stdout
    for text in texts:
        assert _squeezed(as_shown(text)) in _squeezed(stdout), (text, stdout)


@pytest.fixture
def wide(monkeypatch):
    """Room for every column: what is asserted is each text whole, not a table's
    wrapping of a narrow cell."""
    monkeypatch.setattr(out, "width", 10_000)


def _sequence(path: Path, name: str, segment: str, description: str = "") -> Path:
    path.write_text(
        f"name = {toml_basic(name)}\n"
        f"description = {toml_basic(description)}\n"
        'lead = "0.2 s"\nrest = "0.2 s"\n'
        "[[segments]]\n"
        f'kind = "step"\nname = {toml_basic(segment)}\naxis = "r_dot"\n'
        'amplitude = "1 rad/s^2"\nduration = "0.2 s"\n',
        encoding="utf-8",
    )
    return path


_SETTINGS = settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@_SETTINGS
@example(MARKUP, "[deg/s]", "[bold]")
@example("\x1b[2J\x1b[H", "\u202eevil", "a\nb\rc")
@given(_NAME, _NAME, _TEXT)
def test_sequence_check_and_show_print_names_and_descriptions_as_written(
    tmp_path, capsys, wide, name, segment, description
):
    seq = _sequence(tmp_path / "s.toml", name, segment, description)
    assert main(["sequence", "check", str(seq)]) == 0
    checked = capsys.readouterr()
    assert checked.err == ""
    _assert_printed_as_text(checked.out, name)
    assert main(["sequence", "show", str(seq)]) == 0
    showed = capsys.readouterr()
    assert showed.err == ""
    _assert_printed_as_text(showed.out, name, segment, description)


@_SETTINGS
@example(MARKUP, "[deg/s] rate", "[/]")
@given(_TEXT, _TEXT, _TEXT)
def test_airframe_show_prints_names_as_written(tmp_path, capsys, wide, name, description, motor):
    text = default_airframe_text()
    text = text.replace('name = "vsqp"', f"name = {toml_basic(name)}", 1)
    described = f"description = {toml_basic(description)}"
    text = re.sub(r'^description = ".*"$', lambda _: described, text, count=1, flags=re.M)
    text = text.replace('name = "front"', f"name = {toml_basic(motor)}", 1)
    path = tmp_path / "af.toml"
    path.write_text(text, encoding="utf-8")
    assert main(["airframe", "show", str(path)]) == 0
    shown = capsys.readouterr()
    assert shown.err == ""
    _assert_printed_as_text(shown.out, name, description, motor)


def _log(path: Path, text: dict[str, str]) -> Path:
    """A log written with the mcap library: markers, a warning, metadata and a foreign
    channel, each carrying one of ``text``'s values."""
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        markers = w.register_channel("/vsqp/markers", "json", w.register_schema("m", "", b""))
        events = w.register_channel(
            "/vsqp/events", "json", w.register_schema("foxglove.Log", "jsonschema", b"{}")
        )
        foreign = w.register_channel(
            text["topic"], "json", w.register_schema(text["schema"], "jsonschema", b"{}")
        )
        marker = {
            "kind": text["kind"],
            "controller": text["controller"],
            "sequence": text["sequence"],
            "axis": "r_dot",
            "amplitude": 1.0,
            "note": text["note"],
        }
        w.add_message(markers, log_time=1_000_000, data=json.dumps(marker).encode(), publish_time=0)
        warning = {"level": 3, "message": text["message"]}
        w.add_message(events, log_time=2_000_000, data=json.dumps(warning).encode(), publish_time=0)
        w.add_message(foreign, log_time=3_000_000, data=b"{}", publish_time=0)
        w.add_metadata(text["metadata"], {text["key"]: "value"})
        w.finish()
    return path


_FIELDS = (
    "kind",
    "controller",
    "sequence",
    "note",
    "message",
    "topic",
    "schema",
    "metadata",
    "key",
)


@_SETTINGS
@example(dict.fromkeys(_FIELDS, MARKUP))
@example({f: f"[{f}] \x1b[1m{f}\x1b[0m \u202e" for f in _FIELDS})
@given(st.fixed_dictionaries(dict.fromkeys(_FIELDS, _TEXT)))
def test_logs_info_prints_what_a_log_holds_as_written(tmp_path, capsys, wide, text):
    log = _log(tmp_path / "foreign.mcap", text)
    assert main(["logs", "info", str(log)]) == 0
    info = capsys.readouterr()
    assert info.err == ""
    _assert_printed_as_text(info.out, *text.values())


def test_a_flight_of_a_sequence_named_with_markup_and_escapes_prints_its_summary(tmp_path, capsys):
    """The issue's crash came after flying, at the summary's title; its log's markers
    carry the name to `logs info`."""
    name = f"{MARKUP} \x1b[31m[deg/s]"
    seq = _sequence(tmp_path / "s.toml", name, "yaw [1]")
    log = tmp_path / "named.mcap"
    assert main(["hil", "-s", str(seq), "-c", "indi", "--out", str(log)]) == 0
    flown = capsys.readouterr()
    _assert_printed_as_text(flown.out + flown.err, name)
    assert main(["logs", "info", str(log)]) == 0
    _assert_printed_as_text(capsys.readouterr().out, name, "yaw [1]")


def test_an_error_quoting_user_text_is_one_line_with_its_escapes_shown(tmp_path, capsys):
    """(Whitespace, a newline among it, is one space: the line is one line.)"""
    bad = tmp_path / "bad.toml"
    bad.write_text(f"name = {toml_basic('x')}\nrepetitions = 0\n[[segments]]\nkind = 1\n")
    odd = tmp_path / "odd\x1b[2J\u202e[bold]name.toml"
    bad.rename(odd)
    assert main(["sequence", "check", str(odd)]) == 2
    said = capsys.readouterr().err
    assert said.count("\n") == 1
    assert not [c for c in said[:-1] if acts_on_terminal(c)]
    assert f"{as_shown(str(odd))}:2: repetitions" in said
