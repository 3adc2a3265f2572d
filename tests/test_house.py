"""How the code is kept: each decision written in one place (checked on the source)."""

from __future__ import annotations

import ast
from pathlib import Path

import vsqp_link
from vsqp_link.logs import schemas

SOURCE = Path(vsqp_link.__file__).parent


def _strings(path: Path):
    """Every string constant of a module, with its line (f-strings' parts included)."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            yield node.lineno, node.value


def test_a_topic_is_written_in_one_place():
    """The log's channel names are constants of ``logs/schemas.py``; every other module
    takes them from there (its prose may name them)."""
    topics = {
        value
        for name in schemas.__all__
        if isinstance(value := getattr(schemas, name), str) and value.startswith("/vsqp/")
    }
    assert len(topics) == 17
    for kind in (schemas.TOPICS, schemas.CDR_TOPICS, schemas.FLIGHT_TOPICS, schemas.FORMAT_1_PARTS):
        assert set(kind) <= topics
    found = [
        f"{path.relative_to(SOURCE)}:{line}: {text!r}"
        for path in sorted(SOURCE.rglob("*.py"))
        if path != Path(schemas.__file__)
        for line, text in _strings(path)
        if text.startswith("/vsqp/")
    ]
    assert not found, "\n".join(found)
