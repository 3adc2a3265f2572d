"""Text a user wrote, read within bounds and shown as written.

* :func:`shown`: text for a terminal, the characters a terminal acts on (escapes,
  carriage returns, bidirectional overrides, ...) written as their Python escapes, so
  a name or message from a file can neither move the cursor nor hide itself.
* :func:`load_toml`: :mod:`tomllib` after a scan of the text that bounds its nesting
  and its keys. tomllib recurses once per nested array or inline table (500 of them
  overflow the stack) and copies a dotted key's prefix at each of its parts (one key of
  20,000 parts takes a minute and gigabytes); the scan is one pass over the text's
  tokens and refuses either, naming the line, before tomllib sees it.
* :func:`toml_string`, :func:`toml_comment`: text written back into TOML that reads
  back to the same text.
"""

from __future__ import annotations

import re
import tomllib
from typing import Any

from vsqp_link.errors import VsqpLinkError

__all__ = [
    "MAX_TOML_DEPTH",
    "MAX_TOML_KEY_CHARS",
    "MAX_TOML_KEY_PARTS",
    "load_toml",
    "shown",
    "toml_comment",
    "toml_string",
]

# C0 and C1 controls (with DEL), the line and paragraph separators, the bidirectional
# marks, embeddings, overrides and isolates, and lone surrogates (which no terminal
# encoding can write)
_ACTED_ON = re.compile(
    "[\x00-\x1f\x7f-\x9f\u061c\u200e\u200f\u2028-\u202e\u2066-\u2069\ud800-\udfff]"
)


def _escape(match: re.Match[str]) -> str:
    return match.group().encode("unicode_escape").decode("ascii")


def shown(text: str) -> str:
    """``text`` as a terminal should show it: each character a terminal acts on rather
    than shows written as its Python escape (ESC as ``\\x1b``, a newline as ``\\n``,
    U+202E as ``\\u202e``); every other character as it is."""
    return _ACTED_ON.sub(_escape, text)


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string: quotes and backslashes escaped, and each
    character a terminal acts on (:func:`shown`) as a ``\\u`` escape, so that the file
    reads back to ``text`` and prints as it is written."""
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif _ACTED_ON.match(ch):
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_comment(text: str) -> str:
    """``text`` as TOML comment lines (``# ...``), one per line of it, with the
    characters a comment may not hold (controls) written as escapes."""
    return "\n".join(f"# {shown(line)}" if line else "#" for line in text.splitlines())


MAX_TOML_DEPTH = 32
"""The deepest nesting of arrays and inline tables a TOML file may have."""


MAX_TOML_KEY_PARTS = 32
"""The most dotted parts a TOML key may have (``a.b.c`` has 3)."""


MAX_TOML_KEY_CHARS = 256
"""The longest TOML key, in characters, quotes and dots included."""


# the tokens of TOML that matter to nesting and keys: strings (whose brackets, dots and
# quotes are text), comments, newlines and punctuation; what is between them (bare keys,
# numbers, dates, spaces) is passed over. A quote that opens no string is "open": the
# scan stops there, and tomllib says what is wrong.
_TOKEN = re.compile(
    r'''
      (?P<string> """(?:[^"\\]|\\.|"(?!""))*+"{3,5}
                | \'\'\'(?:[^']|'(?!''))*+'{3,5}
                | "(?:[^"\\\n]|\\.)*+"
                | '[^'\n]*+' )
    | (?P<comment> \#[^\n]*+ )
    | (?P<newline> \n )
    | (?P<punct> [\[\]{}=,.] )
    | (?P<open> ["'] )
    ''',
    re.VERBOSE | re.DOTALL,
)


_OPENED_BY = {"]": "[", "}": "{"}


def _check_bounds(text: str, source: str, error: type[VsqpLinkError]) -> None:
    """Refuse, naming the line, nesting deeper than :data:`MAX_TOML_DEPTH` and keys of
    more than :data:`MAX_TOML_KEY_PARTS` parts or :data:`MAX_TOML_KEY_CHARS`
    characters; one pass over the tokens.

    A key is what stands before ``=`` at a line's start or in an inline table, or in a
    table's header (``[a.b]``, whose brackets nest nothing).
    """
    stack: list[str] = []  # the arrays ("[") and inline tables ("{") open
    in_key = True
    parts = chars = 0
    line, after = 1, 0
    for m in _TOKEN.finditer(text):
        kind, token = m.lastgroup, m.group()
        passed, after = (after, m.start()), m.end()  # (the characters passed over)
        if kind == "open":
            return  # not TOML here: tomllib says what
        if kind == "newline":
            line += 1
            if not stack:
                in_key, parts, chars = True, 0, 0
        elif kind == "comment":
            pass
        elif in_key:
            chars += len(text[passed[0] : passed[1]].strip())
            chars += len(token) if kind == "string" else 0
            parts += token == "."
            if parts >= MAX_TOML_KEY_PARTS:
                raise error(
                    f"{source}: line {line}: a key of more than {MAX_TOML_KEY_PARTS} dotted parts"
                )
            if chars > MAX_TOML_KEY_CHARS:
                raise error(
                    f"{source}: line {line}: a key longer than {MAX_TOML_KEY_CHARS} characters"
                )
            if token == "=":
                in_key = False
            elif token == "}" and stack and stack[-1] == "{":  # an empty inline table
                stack.pop()
                in_key = False
        elif token in _OPENED_BY.values():
            stack.append(token)
            if len(stack) > MAX_TOML_DEPTH:
                raise error(
                    f"{source}: line {line}: arrays and inline tables nested deeper than "
                    f"{MAX_TOML_DEPTH}"
                )
            if token == "{":
                in_key, parts, chars = True, 0, 0
        elif token in _OPENED_BY and stack and stack[-1] == _OPENED_BY[token]:
            stack.pop()
        elif token == "," and stack and stack[-1] == "{":
            in_key, parts, chars = True, 0, 0
        elif kind == "string":
            line += token.count("\n")  # (a multi-line string)


def load_toml(text: str, source: str, error: type[VsqpLinkError]) -> dict[str, Any]:
    """The TOML document ``text``; anything invalid or beyond the bounds (nesting,
    key parts and length) raises ``error`` in one line that names ``source``."""
    _check_bounds(text, source, error)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{source}: invalid TOML: {exc}") from None
    except RecursionError:  # (the scan bounds the nesting: never, but never a traceback)
        raise error(f"{source}: nested too deeply") from None
