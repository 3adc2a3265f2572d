"""Every number the command line takes is checked as it is parsed: a value out of its
range, NaN, an infinity or a word ends in one line that names the option, exit code 2,
and nothing run."""

from __future__ import annotations

import resource
import subprocess
import sys
import textwrap
import typing
from pathlib import Path

import pytest
import typer

from vsqp_link.cli import app, main
from vsqp_link.hil.protocol import mavlink

_DUMMY = {  # values for a command's required parameters, valid as the line is parsed
    "port": ["--port", "udpin:127.0.0.1:14999"],
    "file": ["x.toml"],
    "log": ["x.mcap"],
    "source": ["x.tlog"],
    "output": ["-o", "out"],
    "name": ["NAME"],
    "value": ["1"],
}
_UNBOUNDED = {("param set", "value")}
"""Numbers any finite value of is valid: a parameter's new value."""


def _commands():
    def walk(cmd, path):
        subs = getattr(cmd, "commands", None)
        if subs:
            for name, sub in subs.items():
                yield from walk(sub, [*path, name])
        else:
            yield path, cmd

    yield from walk(typer.main.get_command(app), [])


def _annotation(cmd, param):
    """The type a command's function declares for one of its parameters (from the
    function itself: typer's own record of it is private and changes between releases)."""
    return typing.get_type_hints(cmd.callback)[param.name]


def _numeric_parameters():
    for path, cmd in _commands():
        for p in cmd.params:
            kind = _annotation(cmd, p)
            numeric = kind in (int, float, int | None, float | None) or p.name == "cutoff"
            if numeric:
                yield path, cmd, p


CASES = [(" ".join(path), p.name) for path, _, p in _numeric_parameters()]


def test_the_walk_finds_the_numbers_of_every_group():
    groups = {c.split()[0] for c, _ in CASES}
    assert {"hil", "fc", "montecarlo", "bench", "logs", "param", "coupling"} <= groups
    assert len(CASES) > 25


@pytest.mark.parametrize(("command", "name"), CASES)
def test_every_number_is_checked_as_it_is_parsed(command, name, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cmd = next(c for path, c in _commands() if " ".join(path) == command)
    param = next(p for p in cmd.params if p.name == name)
    required = []
    for p in cmd.params:
        if p.required and p.name != name:
            dummy = _DUMMY[p.name]
            # arguments in the order declared; options anywhere
            required += dummy
    positional = param.param_type_name == "argument"
    values = ["nan", "inf", "-inf", "many"]
    if (command, name) not in _UNBOUNDED:
        values += ["1e300", "-1e300"]
    for value in values:
        if positional:
            # the value stands where the argument is declared
            args = []
            for p in cmd.params:
                if p.param_type_name != "argument":
                    continue
                args += [value] if p.name == name else _DUMMY[p.name]
            opts = [
                x
                for p in cmd.params
                if p.required and p.param_type_name == "option"
                for x in _DUMMY[p.name]
            ]
            argv = [*command.split(), *args, *opts]
        else:
            flag = max(param.opts, key=len)
            argv = [*command.split(), *required, flag, value]
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 2, (argv, err)
        assert err.count("\n") == 1 and "Traceback" not in err, (argv, err)
        said = err.lower()
        names = {name, name.replace("_", "-"), {"cutoff": "cut-off"}.get(name, name)}
        assert any(n in said for n in names), (argv, err)
    assert not (tmp_path / "logs").exists()  # nothing was flown


@pytest.mark.slow
def test_a_billion_repetitions_are_refused_in_one_line_within_500_mb(tmp_path):
    """``repetitions = 1000000000``: `sequence check`, `sequence show` and `hil --dry-run`
    say the limit in one line, under an address-space limit of 500 MB; the largest plan
    accepted is summed up within the same limit."""
    plan = tmp_path / "many.toml"
    text = textwrap.dedent(
        """
        name = "many"
        repetitions = {n}
        [[segments]]
        kind = "step"
        axis = "r_dot"
        amplitude = "1 rad/s^2"
        duration = "0.5 s"
        """
    )

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (500 * 2**20, 500 * 2**20))

    for n, refused in ((1_000_000_000, True), (10_000, False)):
        plan.write_text(text.format(n=n))
        for args in (["sequence", "check"], ["sequence", "show"], ["hil", "--dry-run", "-s"]):
            done = subprocess.run(
                [sys.executable, "-m", "vsqp_link", *args, str(plan)],
                capture_output=True,
                text=True,
                timeout=120,
                preexec_fn=limit,
                cwd=tmp_path,
            )
            if refused:
                assert done.returncode == 2, (args, done.stderr[-500:])
                assert done.stderr.count("\n") == 1 and "from 1 to 10000" in done.stderr
            else:
                assert done.returncode == 0, (args, done.stderr[-500:])
                assert "45003" in done.stdout  # 10,000 x (0.5 s + 1 s rest) x 3 laws + lead


def test_a_monte_carlo_beyond_memory_is_refused_with_its_estimate(capsys):
    from vsqp_link.studies import monte_carlo_memory_bytes

    n = 50_000_000
    assert main(["montecarlo", "--n", str(n)]) == 2
    err = capsys.readouterr().err
    estimate = monte_carlo_memory_bytes(n) / 1e9
    assert err.count("\n") == 1 and f"about {estimate:.3g} GB" in err


_PATHS = ("/proc/no/such/x.png", "/dev/full", "/")
"""Where no file can be written or read: a missing folder in /proc, a full device, a
folder."""

_FLIES = {"hil", "fc", "arm", "disarm", "param list", "param get", "param set"}
"""Commands that open a link or fly: their paths are tried with ``--dry-run`` or not at
all (the link would wait for a peer)."""


def _path_cases():
    from pathlib import Path

    for path, cmd in _commands():
        command = " ".join(path)
        if command in _FLIES - {"hil"}:
            continue
        for p in cmd.params:
            if _annotation(cmd, p) in (Path, Path | None):
                yield command, p.name


@pytest.mark.parametrize(("command", "name"), list(_path_cases()))
def test_every_path_that_cannot_be_used_ends_in_one_line(command, name, capsys, tmp_path):
    """A file that cannot be written or read, wherever a command takes a path: one line,
    exit code 1 or 2 (a check's verdict), or success where the path is only read."""
    log = tmp_path / "small.mcap"
    if not log.exists():
        seq = str(Path(__file__).parent / "data" / "short-roll-step.toml")
        assert main(["hil", "-s", seq, "-c", "indi", "--out", str(log), "--json"]) == 0
        capsys.readouterr()
    tlog = tmp_path / "small.tlog"  # one heartbeat after its receive time
    heartbeat = mavlink.MAVLink(None, 1, 1).heartbeat_encode(2, 12, 0, 0, 4)
    tlog.write_bytes((1).to_bytes(8, "big") + bytes(heartbeat.pack(mavlink.MAVLink(None, 1, 1))))
    dummy = {
        "file": [str(Path(__file__).parent / "data" / "short-roll-step.toml")],
        "log": [str(log)],
        "source": [str(tlog)],
        "output": ["-o", str(tmp_path / "out")],
        # (param load reads its file before it opens the link)
        "port": ["--port", "udpout:127.0.0.1:9"],
    }
    cmd = next(c for path, c in _commands() if " ".join(path) == command)
    param = next(p for p in cmd.params if p.name == name)
    for value in _PATHS:
        if param.param_type_name == "argument":
            args = [
                value if p.name == name else dummy[p.name][0]
                for p in cmd.params
                if p.param_type_name == "argument"
            ]
            opts = [
                x
                for p in cmd.params
                if p.required and p.param_type_name == "option"
                for x in dummy[p.name]
            ]
        else:
            args = [
                x
                for p in cmd.params
                if p.required and p.param_type_name == "argument"
                for x in dummy[p.name]
            ]
            opts = [
                x
                for p in cmd.params
                if p.required and p.param_type_name == "option" and p.name != name
                for x in dummy[p.name]
            ]
            opts += [max(param.opts, key=len), value]
        argv = [*command.split(), *args, *opts] + (["--dry-run"] if command == "hil" else [])
        code = main(argv)  # an exception out of main() fails the test here
        err = capsys.readouterr().err
        assert code in (0, 1, 2), (argv, err)
        assert err.count("\n") <= 1 and "Traceback" not in err, (argv, err)


@pytest.mark.parametrize(
    "argv",
    [
        ["hil", "--port"],
        ["hil", "--gcs"],
        ["fc", "--port"],
        ["arm", "--port"],
        ["param", "list", "--port"],
    ],
    ids=["hil", "gcs", "fc", "arm", "param"],
)
@pytest.mark.parametrize(
    "url",
    ["udpin:127.0.0.1:70000", "udpout:127.0.0.1:0", "tcp:localhost:99999", "tcpin:127.0.0.1:x"],
)
def test_a_port_outside_1_to_65535_is_refused_as_the_line_is_parsed(argv, url, capsys):
    assert main([*argv, url]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and url in err and "Traceback" not in err
    assert "1..65535" in err or "HOST:PORT" in err
