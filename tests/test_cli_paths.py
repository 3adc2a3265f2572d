"""Every path a command takes, walked from the app: an output with a name too long, in
a folder that cannot be written, that is a FIFO, a loop of symbolic links, one of the
command's own inputs or a file of another kind, and an input with a name too long,
that is a FIFO or a loop, end in one line and exit code 2, by themselves (nothing
waits on a FIFO), with every input as it was and nothing written."""

from __future__ import annotations

import hashlib
import os
import shutil
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from test_cli_input import _annotation, _commands

from vsqp_link.airframe import default_airframe_text
from vsqp_link.cli import main
from vsqp_link.hil.protocol import mavlink

DATA = Path(__file__).parent / "data"
ULOG = DATA / "px4" / "yaw-step-default-profile.ulg"

OUTPUTS = {
    ("hil", "out_path"): ".mcap",
    ("watch", "out_path"): ".mcap",
    ("motor-test", "out_path"): ".mcap",
    ("logs recover", "output"): ".mcap",
    ("logs import", "output"): ".mcap",
    ("layout", "output"): ".json",
    ("airframe px4-params", "output"): ".params",
    ("logs identify", "write_airframe"): ".toml",
    ("sequence show", "plot"): ".png",
    ("montecarlo", "plot"): ".png",
    ("coupling", "plot"): "",
    ("logs plot", "output"): "",
    ("logs export", "output"): "",
}
"""Every option that names what a command writes, and what it writes: a file of that
extension, or a folder ("")."""

TEXT_PATHS = {("hil", "sequence"), ("sequence check", "file"), ("sequence show", "file")}
"""Paths typed as text (a built-in's name, or a file)."""


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """What the commands read: a short log, an airframe, a sequence, a telemetry log,
    a signing key and a parameter file."""
    folder = tmp_path_factory.mktemp("inputs")
    log = folder / "small.mcap"
    sequence = folder / "seq.toml"
    shutil.copy(DATA / "short-roll-step.toml", sequence)
    assert main(["hil", "-s", str(sequence), "-c", "indi", "--out", str(log), "--json"]) == 0
    (folder / "af.toml").write_text(default_airframe_text())
    link = mavlink.MAVLink(None, 1, 1)
    heartbeat = link.heartbeat_encode(2, 12, 0, 0, 4).pack(link)
    (folder / "small.tlog").write_bytes((1).to_bytes(8, "big") + bytes(heartbeat))
    (folder / "key.txt").write_text("passphrase\n")
    assert main(["airframe", "px4-params", "-o", str(folder / "px4.params")]) == 0
    return folder


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def _output_argv(command: str, f: Path) -> list[str]:
    """The command with its inputs (from ``f``), without the output."""
    af, log, seq = str(f / "af.toml"), str(f / "small.mcap"), str(f / "seq.toml")
    return {
        "hil": ["hil", "-s", seq, "-a", af, "-c", "indi", "--compare", log],
        "watch": ["watch", "--port", f"udpin:127.0.0.1:{_free_port()}", "--duration", "0.2"],
        "motor-test": ["motor-test", "-a", af],
        "logs recover": ["logs", "recover", log],
        "logs import": ["logs", "import", str(f / "small.tlog")],
        "layout": ["layout", "-a", af],
        "airframe px4-params": ["airframe", "px4-params", af],
        "logs identify": ["logs", "identify", log, "-a", af],
        "sequence show": ["sequence", "show", seq, "-a", af],
        "montecarlo": ["montecarlo", "--n", "3", "-a", af],
        "coupling": ["coupling", "-a", af],
        "logs plot": ["logs", "plot", log, "-a", af],
        "logs export": ["logs", "export", log, "-a", af],
    }[command]


_OWN_INPUT = {
    "hil": "small.mcap",  # (its --compare)
    "motor-test": "af.toml",
    "logs recover": "small.mcap",
    "logs import": "small.tlog",
    "layout": "af.toml",
    "airframe px4-params": "af.toml",
    "logs identify": "small.mcap",  # the issue's: the log replaced by TOML, exit 0
    "sequence show": "seq.toml",
    "montecarlo": "af.toml",
    "coupling": "af.toml",
    "logs plot": "small.mcap",
    "logs export": "small.mcap",
}
"""The input each command is given its own path of (watch reads no file)."""


def _option(command: str, name: str) -> str:
    cmd = next(c for path, c in _commands() if " ".join(path) == command)
    return max(next(p for p in cmd.params if p.name == name).opts, key=len)


def _path_parameters() -> set[tuple[str, str]]:
    return {
        (" ".join(path), p.name)
        for path, cmd in _commands()
        for p in cmd.params
        if _annotation(cmd, p) in (Path, Path | None)
    }


def test_every_path_option_is_an_output_or_an_input_walked_below():
    paths = _path_parameters()
    assert set(OUTPUTS) <= paths
    assert paths - set(OUTPUTS) == set(INPUTS) - TEXT_PATHS
    assert len(paths) > 35


def _can_write(folder: Path) -> bool:
    """Whether this process can make a file in ``folder`` (tried, not read from the
    mode bits: root can write where they say it cannot)."""
    probe = folder / "vsqp-link-probe"
    try:
        probe.touch(exist_ok=False)
    except OSError:
        return False
    probe.unlink()
    return True


def _readonly_folder(tmp_path: Path, where: str) -> Path:
    if where == "mode 555":
        folder = tmp_path / "read-only"
        folder.mkdir()
        folder.chmod(0o555)
        if _can_write(folder):
            folder.chmod(0o755)
            pytest.skip("this user writes in a folder of mode 555 (root): held by /sys")
        return folder
    folder = Path("/sys/kernel")  # (sysfs: no file is made there, by root either)
    if not folder.is_dir() or _can_write(folder):
        pytest.skip("no folder here that root cannot write in")
    return folder


_CASES = ("long name", "mode 555", "sysfs", "under a file", "FIFO", "link loop", "own input")


def _output_case(case: str, tmp_path: Path, ext: str, inputs: Path, command: str):
    """The path given, and the words the line must have (from facts of the system)."""
    name = "out" + ext
    if case == "long name":
        name_max = os.pathconf(tmp_path, "PC_NAME_MAX")
        return tmp_path / ("x" * 300 + ext), [str(name_max)]
    if case in ("mode 555", "sysfs"):
        folder = _readonly_folder(tmp_path, case)
        return folder / f"vsqp-{os.getpid()}-{name}", [str(folder), "permission denied"]
    if case == "under a file":
        (tmp_path / "afile").write_text("a file, not a folder")
        return tmp_path / "afile" / name, ["afile", "not a folder"]
    if case == "FIFO":
        os.mkfifo(tmp_path / name)
        return tmp_path / name, ["fifo"]
    if case == "link loop":
        os.symlink(name, tmp_path / name)
        return tmp_path / name, ["loop"]
    if command not in _OWN_INPUT:
        pytest.skip(f"{command} reads no file")
    same = tmp_path / ("same" + (ext or Path(_OWN_INPUT[command]).suffix))
    os.link(inputs / _OWN_INPUT[command], same)  # the same file by another name
    return same, ["reads"]


def _run(argv: list[str], capsys, cwd: Path, own_process: bool) -> tuple[int, str]:
    if not own_process:
        code = main(argv)
        return code, capsys.readouterr().err
    # a FIFO: in a process of its own, given long enough for a slow machine; it must
    # end by itself (a blocking open would wait for a reader, deaf to Ctrl-C)
    done = subprocess.run(
        [sys.executable, "-m", "vsqp_link", *argv],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )
    return done.returncode, done.stderr


def _assert_one_line(code: int, err: str, words: list[str], argv: list[str]) -> None:
    assert code == 2, (argv, err)
    assert err.count("\n") == 1 and err.startswith("vsqp-link: error: "), (argv, err)
    assert "Traceback" not in err
    assert all(w in err.lower() for w in words), (words, err)


@pytest.mark.parametrize("case", _CASES)
@pytest.mark.parametrize(("command", "name"), list(OUTPUTS), ids=[c for c, _ in OUTPUTS])
def test_an_output_that_cannot_be_written_is_refused_in_one_line(
    command, name, case, inputs, tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    ext = OUTPUTS[(command, name)]
    path, words = _output_case(case, tmp_path, ext, inputs, command)
    before = _digest(inputs)
    around = sorted(os.listdir(path.parent)) if os.path.isdir(path.parent) else None
    argv = [*_output_argv(command, inputs), _option(command, name), str(path)]
    code, err = _run(argv, capsys, tmp_path, own_process=case == "FIFO")
    _assert_one_line(code, err, words, argv)
    assert _digest(inputs) == before  # no input changed
    if case == "FIFO":
        assert stat.S_ISFIFO(os.lstat(path).st_mode)
    if case == "link loop":
        assert os.readlink(path) == path.name
    if case == "own input":
        assert path.read_bytes() == (inputs / _OWN_INPUT[command]).read_bytes()
    if around is not None:  # nothing written beside it either
        assert sorted(os.listdir(path.parent)) == around


@pytest.mark.parametrize(
    ("command", "name"),
    [k for k, ext in OUTPUTS.items() if ext],
    ids=[c for (c, _), ext in OUTPUTS.items() if ext],
)
def test_an_existing_file_of_another_kind_is_not_replaced(
    command, name, inputs, tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    ext = OUTPUTS[(command, name)]
    # TOML where a log goes, a log where anything else goes
    other = inputs / ("af.toml" if ext == ".mcap" else "small.mcap")
    path = tmp_path / ("notes" + ext)
    shutil.copy(other, path)
    kept = path.read_bytes()
    argv = [*_output_argv(command, inputs), _option(command, name), str(path)]
    code, err = main(argv), capsys.readouterr().err
    said = "an mcap log" if other.suffix == ".mcap" else "holds text"
    _assert_one_line(code, err, [said, "replaced"], argv)
    assert path.read_bytes() == kept


def test_a_figure_in_a_folder_of_figures_is_not_written_over_another_kind(inputs, tmp_path, capsys):
    """The files a folder option writes are held to it one by one (`coupling --plot`)."""
    figures = tmp_path / "figures"
    figures.mkdir()
    (figures / "bode-andi.png").write_text("my notes, not a figure")
    assert main(["coupling", "--plot", str(figures)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds text" in err and "bode-andi.png" in err
    assert (figures / "bode-andi.png").read_text() == "my notes, not a figure"


@pytest.mark.parametrize(
    ("argv", "name", "existing"),
    [
        (["layout", "-o"], "layout.json", b"{}\n"),
        (["airframe", "px4-params", "-o"], "px4.params", b"# older\n1\t1\tMC_ROLL_P\t6.5\t9\n"),
        (["sequence", "show", "yaw-step", "--plot"], "figure.png", None),
        (["logs", "recover", "LOG", "-o"], "recovered.mcap", None),
    ],
    ids=["layout", "px4-params", "figure", "recover"],
)
def test_a_file_of_the_kind_written_is_replaced(argv, name, existing, inputs, tmp_path, capsys):
    """What the command wrote before (None: written here first), or a file of the same
    kind, is its to replace; the file keeps its permissions, and nothing is left
    beside it."""
    argv = [str(inputs / "small.mcap") if a == "LOG" else a for a in argv]
    path = tmp_path / name
    if existing is None:
        assert main([*argv, str(path)]) == 0
    else:
        path.write_bytes(existing)
    path.chmod(0o640)
    first = path.read_bytes()
    assert main([*argv, str(path)]) == 0, capsys.readouterr().err
    if existing is not None:
        assert path.read_bytes() != first
    assert stat.S_IMODE(path.stat().st_mode) == 0o640
    assert [p.name for p in tmp_path.iterdir()] == [name]


# -- inputs ------------------------------------------------------------------------------


def _tail(port: bool = False) -> list[str]:
    return ["--port", "udpout:127.0.0.1:9", "--timeout", "0.2"] if port else []


INPUTS = {
    ("hil", "airframe"): lambda x, f, t: ["hil", "--dry-run", "-a", x],
    ("hil", "signing_key"): lambda x, f, t: [
        "hil",
        "--dry-run",
        "--port",
        "udpout:127.0.0.1:9",
        "--signing-key",
        x,
    ],
    ("hil", "compare"): lambda x, f, t: ["hil", "--dry-run", "--compare", x],
    ("hil", "sequence"): lambda x, f, t: ["hil", "--dry-run", "-s", x],
    ("fc", "airframe"): lambda x, f, t: ["fc", "--port", _fc_port(), "--idle-exit", "1", "-a", x],
    ("fc", "signing_key"): lambda x, f, t: [
        "fc",
        "--port",
        _fc_port(),
        "--idle-exit",
        "1",
        "--signing-key",
        x,
    ],
    ("arm", "signing_key"): lambda x, f, t: ["arm", *_tail(True), "--signing-key", x],
    ("disarm", "signing_key"): lambda x, f, t: ["disarm", *_tail(True), "--signing-key", x],
    ("param list", "signing_key"): lambda x, f, t: [
        "param",
        "list",
        *_tail(True),
        "--signing-key",
        x,
    ],
    ("param get", "signing_key"): lambda x, f, t: [
        "param",
        "get",
        "X",
        *_tail(True),
        "--signing-key",
        x,
    ],
    ("param set", "signing_key"): lambda x, f, t: [
        "param",
        "set",
        "X",
        "1",
        *_tail(True),
        "--signing-key",
        x,
    ],
    ("param load", "file"): lambda x, f, t: ["param", "load", x, *_tail(True)],
    ("param load", "signing_key"): lambda x, f, t: [
        "param",
        "load",
        str(f / "px4.params"),
        *_tail(True),
        "--signing-key",
        x,
    ],
    ("coupling", "airframe"): lambda x, f, t: ["coupling", "-a", x],
    ("montecarlo", "airframe"): lambda x, f, t: ["montecarlo", "--n", "3", "-a", x],
    ("motor-test", "airframe"): lambda x, f, t: ["motor-test", "-o", str(t / "m.mcap"), "-a", x],
    ("layout", "airframe"): lambda x, f, t: ["layout", "-a", x],
    ("airframe show", "file"): lambda x, f, t: ["airframe", "show", x],
    ("airframe px4-params", "file"): lambda x, f, t: ["airframe", "px4-params", x],
    ("study filtering", "airframe"): lambda x, f, t: ["study", "filtering", "-a", x],
    ("study saturation", "airframe"): lambda x, f, t: ["study", "saturation", "-a", x],
    ("sequence check", "file"): lambda x, f, t: ["sequence", "check", x],
    ("sequence check", "airframe"): lambda x, f, t: ["sequence", "check", "yaw-step", "-a", x],
    ("sequence show", "file"): lambda x, f, t: ["sequence", "show", x],
    ("sequence show", "airframe"): lambda x, f, t: ["sequence", "show", "yaw-step", "-a", x],
    ("logs info", "log"): lambda x, f, t: ["logs", "info", x],
    ("logs check", "log"): lambda x, f, t: ["logs", "check", x],
    ("logs recover", "log"): lambda x, f, t: ["logs", "recover", x, "-o", str(t / "r.mcap")],
    ("logs import", "source"): lambda x, f, t: ["logs", "import", x, "-o", str(t / "i.mcap")],
    ("logs analyze", "log"): lambda x, f, t: ["logs", "analyze", x],
    ("logs analyze", "compare"): lambda x, f, t: [
        "logs",
        "analyze",
        str(f / "small.mcap"),
        "--compare",
        x,
    ],
    ("logs plot", "log"): lambda x, f, t: ["logs", "plot", x, "-o", str(t / "p")],
    ("logs export", "log"): lambda x, f, t: ["logs", "export", x, "-o", str(t / "e")],
    ("logs identify", "log"): lambda x, f, t: ["logs", "identify", x],
    # an airframe the logs commands read for a PX4 ULog only
    ("logs import", "airframe"): lambda x, f, t: [
        "logs",
        "import",
        str(ULOG),
        "-o",
        str(t / "i.mcap"),
        "-a",
        x,
    ],
    ("logs analyze", "airframe"): lambda x, f, t: ["logs", "analyze", str(ULOG), "-a", x],
    ("logs plot", "airframe"): lambda x, f, t: [
        "logs",
        "plot",
        str(ULOG),
        "-o",
        str(t / "p"),
        "-a",
        x,
    ],
    ("logs export", "airframe"): lambda x, f, t: [
        "logs",
        "export",
        str(ULOG),
        "-o",
        str(t / "e"),
        "-a",
        x,
    ],
    ("logs identify", "airframe"): lambda x, f, t: ["logs", "identify", str(ULOG), "-a", x],
}
"""Every option that names a file a command reads, and a command line that reads it
(with the other inputs from ``f``, outputs in ``t``) before anything else is done."""


def _fc_port() -> str:
    return f"udpin:127.0.0.1:{_free_port()}"


@pytest.mark.parametrize("case", ("long name", "FIFO", "link loop", "under a file"))
@pytest.mark.parametrize(("command", "name"), list(INPUTS), ids=[f"{c}-{n}" for c, n in INPUTS])
def test_an_input_that_cannot_be_read_is_refused_in_one_line(
    command, name, case, inputs, tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    if case == "long name":
        path = tmp_path / ("x" * 300)
    elif case == "FIFO":
        path = tmp_path / "fifo"
        os.mkfifo(path)
    elif case == "link loop":
        path = tmp_path / "loop"
        os.symlink("loop", path)
    else:
        (tmp_path / "afile").write_text("a file, not a folder")
        path = tmp_path / "afile" / "x"
    x = str(path)
    before = _digest(inputs)
    argv = INPUTS[(command, name)](x, inputs, tmp_path)
    code, err = _run(argv, capsys, tmp_path, own_process=case == "FIFO")
    # the line names the file (the sequence's name, as given, with its .toml)
    _assert_one_line(code, err, [], argv)
    assert path.name in err, err
    assert _digest(inputs) == before


def test_a_name_from_a_file_never_leads_a_file_out_of_its_folder(tmp_path, capsys, monkeypatch):
    """A sequence's name makes the default log's name and the figures' names of `logs
    plot`: a separator in it is no folder, and a long one fits the file system."""
    monkeypatch.chdir(tmp_path)
    text = (DATA / "short-roll-step.toml").read_text()
    seq = tmp_path / "s.toml"
    seq.write_text(text.replace('name = "short-roll-step"', 'name = "../../up"'))
    assert main(["hil", "-s", str(seq), "-c", "indi", "--json"]) == 0
    capsys.readouterr()
    (log,) = (tmp_path / "logs").iterdir()  # in logs/, named for the sequence
    assert log.name.startswith("_.._up-") and log.suffix == ".mcap"
    assert main(["logs", "plot", str(log), "-o", "figures"]) == 0
    assert "wrote figures/_.._up-p_dot.png" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figures", "logs", "s.toml"]
    seq.write_text(text.replace('name = "short-roll-step"', f'name = "{"y" * 300}"'))
    assert main(["hil", "-s", str(seq), "-c", "indi", "--json"]) == 0
    (long,) = (p for p in (tmp_path / "logs").iterdir() if p.name.startswith("y"))
    assert len(os.fsencode(long.name)) <= os.pathconf(tmp_path, "PC_NAME_MAX")


@pytest.mark.parametrize("argv", [["arm"], ["hil", "--out", "x.mcap"]], ids=["arm", "hil"])
def test_a_serial_port_with_a_name_too_long_is_one_line(argv, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main([*argv, "--port", str(tmp_path / ("x" * 300))]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "x" * 300 in err and "Traceback" not in err
