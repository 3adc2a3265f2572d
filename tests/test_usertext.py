"""Text a user wrote: TOML read within bounds (nesting, key parts and length) with one
line naming the file and line; TOML strings written back read as they were; text
shown with the characters a terminal acts on escaped."""

from __future__ import annotations

import subprocess
import sys
import tomllib

import pytest
from helpers import acts_on_terminal, as_shown, toml_basic
from hypothesis import example, given, settings
from hypothesis import strategies as st

from vsqp_link.errors import SequenceError
from vsqp_link.usertext import (
    MAX_TOML_DEPTH,
    MAX_TOML_KEY_CHARS,
    MAX_TOML_KEY_PARTS,
    load_toml,
    shown,
    toml_comment,
    toml_string,
)

# -- what a user may write: any TOML within the bounds reads as tomllib reads it ---------

_TEXT = st.text(
    st.one_of(
        st.sampled_from("[]{}=,.\"'#\\\n\t"),
        st.characters(codec="utf-8", exclude_categories=("Cs",)),
    ),
    max_size=12,
)


def _string(text: str, form: int) -> str:
    """``text`` as one of TOML's four string forms where it can be one."""
    if form == 1 and "'" not in text and "\n" not in text and text.isprintable():
        return f"'{text}'"
    if form == 2 and '"""' not in text and "\\" not in text and text.isprintable():
        return f'"""\n{text}"""'  # (one or two quotes may end it, inside the closing ones)
    if form == 3 and "'''" not in text and text.isprintable():
        return f"'''{text}'''"
    return toml_basic(text)


_KEY = st.one_of(
    st.from_regex(r"[A-Za-z0-9_-]{1,8}", fullmatch=True),
    st.builds(toml_basic, _TEXT),
)


def _values(depth: int):
    leaf = st.one_of(
        st.integers(-(10**6), 10**6),
        st.floats(allow_nan=False, allow_infinity=False, width=32).map(float),
        st.booleans(),
        st.tuples(_TEXT, st.integers(0, 3)),
    )
    if depth == 0:
        return leaf
    inner = _values(depth - 1)
    return st.one_of(
        leaf,
        st.lists(inner, max_size=3),
        st.dictionaries(_KEY, inner, max_size=3),
    )


def _dump(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, tuple):
        return _string(*value)
    if isinstance(value, list):
        return "[" + ", ".join(_dump(v) for v in value) + "]"
    return "{" + ", ".join(f"{k} = {_dump(v)}" for k, v in value.items()) + "}"


def _nest(depth: int, kind: str) -> str:
    if kind == "arrays":
        return "[" * depth + "1" + "]" * depth
    return "{a = " * depth + "1" + "}" * depth


@settings(max_examples=300, deadline=None)
# escaped quotes and backslashes before brackets, quotes of the other kind inside each
# form of string
@example({"k": ('a \\"[', 0), '"[\\"{"': [('\\" ]', 0), ("\\", 0)]}, ["t"], "arrays")
@example(
    {"k": ("[[ '", 2), "m": ('"[', 1), "n": ("'' [", 3), "o": ('[""', 2), "p": ('["', 2)},
    ["t"],
    "tables",
)
@given(
    st.dictionaries(_KEY, _values(3), min_size=1, max_size=4),
    st.lists(st.from_regex(r"[a-z]{1,4}", fullmatch=True), min_size=1, max_size=4),
    st.sampled_from(("arrays", "tables")),
)
def test_toml_within_the_bounds_reads_as_tomllib_reads_it(document, header, deepest):
    """Strings holding brackets, quotes, dots and comment signs, in every form TOML
    has; dotted table headers; and a value nested exactly as deep as the bound. One
    level deeper on the next line is refused, at that line: the scan read each string
    as a string, and counted the lines of multi-line ones."""
    lines = [f"{k} = {_dump(v)}" for k, v in document.items()]
    lines += [f"[{'.'.join(header)}]  # [[[", f"deep = {_nest(MAX_TOML_DEPTH, deepest)}"]
    text = "\n".join(lines) + "\n"
    try:
        expected = tomllib.loads(text)
    except tomllib.TOMLDecodeError:  # (a key drawn twice)
        with pytest.raises(SequenceError, match="^doc.toml: invalid TOML"):
            load_toml(text, "doc.toml", SequenceError)
    else:
        assert load_toml(text, "doc.toml", SequenceError) == expected
    deeper = text + f"deeper = {_nest(MAX_TOML_DEPTH + 1, deepest)}\n"
    line = text.count("\n") + 1
    with pytest.raises(SequenceError, match=f"^doc.toml: line {line}: .* deeper than"):
        load_toml(deeper, "doc.toml", SequenceError)


# -- beyond the bounds: one line, the file and line named, before tomllib recurses -------

_BEYOND = {
    "500 nested arrays": "x = " + "[" * 500 + "]" * 500,
    "2,000 nested inline tables": "x = " + "{a = " * 2000 + "1" + "}" * 2000,
    "a 40 KB dotted key": "a" + ".a" * 20_000 + " = 1",
    "a 40 KB dotted table header": "[" + "a." * 20_000 + "a]",
    "a 40 KB key": "a" * 40_000 + " = 1",
    "a 40 KB dotted key in an inline table": "x = {" + "a." * 20_000 + "a = 1}",
}


@pytest.mark.parametrize("text", list(_BEYOND.values()), ids=list(_BEYOND))
def test_toml_beyond_the_bounds_is_refused_naming_file_and_line(text):
    text = 'name = "s"\n# a comment [[[[\n' + text + "\n"
    with pytest.raises(SequenceError, match=r"^s\.toml: line 3: ") as refused:
        load_toml(text, "s.toml", SequenceError)
    said = str(refused.value)
    assert "\n" not in said
    assert any(f" {n}" in said for n in (MAX_TOML_DEPTH, MAX_TOML_KEY_PARTS, MAX_TOML_KEY_CHARS))


def test_the_bounds_are_where_they_say():
    just = {
        "nested": "x = " + _nest(MAX_TOML_DEPTH, "arrays"),
        "parts": ".".join(["a"] * MAX_TOML_KEY_PARTS) + " = 1",
        "chars": "a" * MAX_TOML_KEY_CHARS + " = 1",
    }
    for text in just.values():
        assert load_toml(text, "f", SequenceError) == tomllib.loads(text)
    beyond = {
        "nested": "x = " + _nest(MAX_TOML_DEPTH + 1, "tables"),
        "parts": ".".join(["a"] * (MAX_TOML_KEY_PARTS + 1)) + " = 1",
        "chars": '"' + "a" * (MAX_TOML_KEY_CHARS - 1) + '" = 1',  # quotes count
    }
    for text in beyond.values():
        with pytest.raises(SequenceError, match="^f: line 1: "):
            load_toml(text, "f", SequenceError)


@pytest.mark.parametrize(
    ("command", "what"),
    [(["sequence", "check"], "sequence"), (["airframe", "show"], "airframe")],
)
@pytest.mark.parametrize("case", ["500 nested arrays", "a 40 KB dotted key"])
def test_the_commands_refuse_deep_toml_in_one_line(tmp_path, command, what, case):
    """In a process of its own (a RecursionError's traceback took 15 s, the dotted key a
    minute and 1.6 GB): it ends by itself, exit 2, one line naming the file."""
    path = tmp_path / f"deep-{what}.toml"
    path.write_text('name = "deep"\n' + _BEYOND[case] + "\n")
    done = subprocess.run(
        [sys.executable, "-m", "vsqp_link", *command, str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr[-400:]
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert done.stderr.startswith(f"vsqp-link: error: {path}: line 2: ")


# -- text written back and shown ---------------------------------------------------------

_ANY_TEXT = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=40)


@settings(max_examples=300, deadline=None)
@given(_ANY_TEXT, _ANY_TEXT)
def test_toml_strings_and_comments_read_back_as_written(text, comment):
    doc = toml_comment(comment) + "\n" + f"name = {toml_string(text)}\n"
    assert tomllib.loads(doc) == {"name": text}


@settings(max_examples=300, deadline=None)
@given(st.text(st.characters(), max_size=40))
def test_shown_text_escapes_what_a_terminal_acts_on_and_keeps_the_rest(text):
    out = shown(text)
    assert not any(acts_on_terminal(c) for c in out)
    assert out == as_shown(text)


def test_a_lone_surrogate_is_shown_escaped():
    # (JSON in a log can hold one; no terminal encoding can write it)
    assert shown("a\ud800b") == "a\\ud800b"
