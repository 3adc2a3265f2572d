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


def _functions(path: Path):
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            yield node


def test_the_command_line_parses_and_prints_in_short_functions():
    """No function of ``cli/`` has a body over 80 lines (its docstring counted; the
    signature, a command's table of options, aside): what a command decides is a named
    function of the core's, what it prints a function of its own."""
    long = [
        f"{path.relative_to(SOURCE)}:{f.lineno} {f.name}: {f.end_lineno - f.body[0].lineno + 1}"
        for path in sorted((SOURCE / "cli").rglob("*.py"))
        for f in _functions(path)
        if f.end_lineno - f.body[0].lineno + 1 > 80
    ]
    assert not long, "\n".join(long)


def test_the_bridge_loop_is_its_steps():
    """No function of ``hil/bridge.py`` is over 60 lines, signature and docstring
    counted: ``Bridge.fly`` begins a run, runs its ticks and ends it, each step a
    method of its own."""
    functions = list(_functions(SOURCE / "hil" / "bridge.py"))
    long = [f"{f.name}: {f.end_lineno - f.lineno + 1}" for f in functions]
    assert not [x for x, f in zip(long, functions, strict=True) if f.end_lineno - f.lineno > 59]
    assert "fly" in {f.name for f in functions}
