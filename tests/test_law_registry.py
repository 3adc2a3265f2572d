"""A control law is one entry of the registry (``control.LAWS``): every command, the
MAVLink protocol and `vsqp-link fc` know it from there. A law added through the registry
alone flies in loopback and over MAVLink."""

from __future__ import annotations

import json
import threading

import pytest
from helpers import run_cli
from hil_peer import free_udp_port

from vsqp_link.airframe import default_airframe
from vsqp_link.control import LAWS, ControllerConfig, ControllerKind, Law, law_of, register_law
from vsqp_link.errors import ConfigError
from vsqp_link.hil.fc_server import FlightControllerServer
from vsqp_link.hil.link import open_link
from vsqp_link.hil.protocol import FC_COMPONENT, law_mode, law_modes, mode_law
from vsqp_link.logs.reader import read_topic
from vsqp_link.logs.schemas import TICK


@pytest.fixture
def twin():
    """INDI's right-hand side under a name and a mode of its own: a law the kernel
    already computes, added by its registry entry and nothing else."""
    law = register_law(Law("indi-twin", "INDI-TWIN", "INDI", False, 9, "INDI, renamed"))
    yield law
    del LAWS[law.name]


def _same_figures(doc: dict, a: str, b: str) -> None:
    """The same right-hand side from the same hover: the same peak, to the bit, and
    the same rise time (interpolated between ticks of a later clock: to 1e-12)."""
    figures = {r["controller"]: (r["rise_time_s"], r["peak_az"]) for r in doc["results"]}
    assert figures[a][1] == figures[b][1]
    assert figures[a][0] == pytest.approx(figures[b][0], rel=1e-12)


def test_the_paper_laws_are_the_registry_s_first_entries_in_its_order():
    assert list(LAWS)[:3] == [ControllerKind.ANDI, ControllerKind.INDI, ControllerKind.LL_INDI]
    assert [law_mode(k) for k in ControllerKind] == [1, 2, 3]
    assert [mode_law(m) for m in (1, 2, 3, 0, 99)] == ["andi", "indi", "ll-indi", None, None]
    assert law_of(" LL-INDI ").lead_lag and law_of("andi").kernel == "ANDI"


def test_a_name_or_mode_taken_or_a_kernel_law_there_is_not_are_refused():
    with pytest.raises(ConfigError, match="taken"):
        register_law(Law("indi", "X", "INDI", False, 42, ""))
    with pytest.raises(ConfigError, match="taken"):
        register_law(Law("other", "X", "INDI", False, 2, ""))
    with pytest.raises(ConfigError, match="kernel 'PID'"):
        register_law(Law("other", "X", "PID", False, 42, ""))
    with pytest.raises(ConfigError, match="unknown control law 'pid': expected one of andi"):
        law_of("pid")
    assert "other" not in LAWS


def test_a_law_added_to_the_registry_flies_in_loopback(twin, tmp_path, capsys):
    log = tmp_path / "twin.mcap"
    code, out, err = run_cli(
        capsys, "hil", "-c", "indi", "-c", "indi-twin", "--json", "--out", str(log)
    )
    assert code == 0, err
    doc = json.loads(out)
    _same_figures(doc, "indi-twin", "indi")
    assert [r["ended"] for r in doc["runs"]] == ["completed", "completed"]
    _, ticks = read_topic(log, TICK)
    assert {"indi", "indi-twin"} <= {m["law"] for m in ticks}
    code, out, err = run_cli(capsys, "hil", "-c", "twin", "--dry-run")
    assert code == 2 and "unknown control law 'twin': expected one of" in err
    assert "indi-twin" in err


def test_a_law_added_to_the_registry_flies_over_mavlink(twin, tmp_path, capsys):
    """`vsqp-link fc` (here its server in a thread of this process, which holds the
    registry's new entry) takes the law by its mode, offers it to a ground station, and
    flies it as the bridge asks."""
    port = free_udp_port()
    af = default_airframe()
    link = open_link(f"udpin:127.0.0.1:{port}", system=1, component=FC_COMPONENT)
    stop = threading.Event()
    server = FlightControllerServer(link, af, ControllerConfig(), idle_exit_s=30.0, stop=stop)
    assert ("INDI-TWIN", 9) in law_modes()
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    try:
        code, out, err = run_cli(
            capsys,
            "hil",
            "-c",
            "indi",
            "-c",
            "indi-twin",
            "--port",
            f"udpout:127.0.0.1:{port}",
            "--json",
            "--out",
            str(tmp_path / "twin-hil.mcap"),
        )
    finally:
        stop.set()
        thread.join(timeout=30)
        link.close()
    assert code == 0, err
    _same_figures(json.loads(out), "indi-twin", "indi")
    assert server.params.kind == "indi-twin"  # (the last law it was asked to fly)
