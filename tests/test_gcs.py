"""Ground-station duties (``hil/gcs.py``, ``vsqp-link param``, ``arm``, ``disarm``)."""

from __future__ import annotations

import json
import socket
import threading

from helpers import run_cli
from hil_peer import (
    fc_process,
    free_udp_port,
)

from vsqp_link.airframe import default_airframe, default_airframe_text
from vsqp_link.control import ControllerConfig, ControllerKind, LawConfig
from vsqp_link.hil.protocol import (
    mavlink,
)
from vsqp_link.hil.runs import HilOptions, Session, run_hil
from vsqp_link.timeline import Step, Timeline


# -- ground-station duties ------------------------------------------------------------
def test_params_arm_and_disarm_against_fc(capsys):
    port = free_udp_port()
    url = f"udpout:127.0.0.1:{port}"
    with fc_process(f"udpin:127.0.0.1:{port}"):
        code, out, err = run_cli(capsys, "param", "list", "--port", url, "--json")
        assert code == 0, err
        values = json.loads(out)
        assert values["VSQP_LAW"] == 1 and values["VSQP_CUTOFF"] == 20
        code, out, _ = run_cli(capsys, "param", "set", "VSQP_CUTOFF", "12.5", "--port", url)
        assert code == 0 and out.strip() == "VSQP_CUTOFF 12.5"
        code, out, _ = run_cli(capsys, "param", "get", "VSQP_CUTOFF", "--port", url)
        assert out.strip() == "VSQP_CUTOFF 12.5"
        code, _, err = run_cli(capsys, "param", "set", "VSQP_FILT", "7", "--port", url)
        assert code == 2 and "kept VSQP_FILT = 1" in err
        # a negative value is sent as the value (and refused), not taken for an option
        code, _, err = run_cli(capsys, "param", "set", "VSQP_CUTOFF", "-5", "--port", url)
        assert code == 2 and "kept VSQP_CUTOFF = 12.5 (refused -5)" in err
        # a name the flight controller does not know gets no answer in MAVLink's
        # parameter protocol: its list tells the name wrong, not the link silent
        wait = ("--port", url, "--timeout", "0.5")
        code, _, err = run_cli(capsys, "param", "get", "VSQP_CUTOF", *wait)
        assert code == 2
        assert err.strip().endswith("has no parameter VSQP_CUTOF; did you mean VSQP_CUTOFF?")
        code, _, err = run_cli(capsys, "param", "set", "NOPE", "1", *wait)
        assert code == 2 and "has no parameter NOPE (`vsqp-link param list` shows its 6)" in err
        # a name param_id cannot carry is refused before anything is sent
        code, _, err = run_cli(capsys, "param", "get", "X" * 17, "--port", url)
        assert code == 2 and "has 17 characters; MAVLink's param_id holds 1 to 16" in err
        assert len(err.strip().splitlines()) == 1
        assert run_cli(capsys, "arm", "--port", url)[0] == 0
        assert run_cli(capsys, "disarm", "--port", url)[0] == 0


def test_fc_traffic_is_forwarded_to_another_ground_station(tmp_path):
    port, gcs_port = free_udp_port(), free_udp_port()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    gcs.settimeout(0.2)
    seen: list[str] = []
    replies: list[str] = []
    stop = threading.Event()
    parser = mavlink.MAVLink(None, 200, 190)

    def listen() -> None:
        asked = False
        while not stop.is_set():
            try:
                data, addr = gcs.recvfrom(65536)
            except TimeoutError:
                continue
            for m in parser.parse_buffer(data) or []:
                seen.append(m.get_type())
                if m.get_type() == "PARAM_VALUE":
                    replies.append(m.param_id)
            if not asked and "HEARTBEAT" in seen:
                asked = True
                req = parser.param_request_read_encode(1, 1, b"VSQP_LAW", -1)
                gcs.sendto(bytes(req.pack(parser)), addr)

    thread = threading.Thread(target=listen, daemon=True)
    thread.start()
    af = default_airframe()
    seq = Timeline("short-yaw", 3.0, (Step("r_dot", 0.5, 1.0, 1.0),))
    configs = {ControllerKind.ANDI: ControllerConfig(LawConfig(kind=ControllerKind.ANDI))}
    session = Session(af, default_airframe_text(), seq, configs, tmp_path / "g.mcap")
    options = HilOptions(f"udpout:127.0.0.1:{port}", gcs=f"udpout:127.0.0.1:{gcs_port}")
    try:
        with fc_process(f"udpin:127.0.0.1:{port}"):
            result = run_hil(session, options)
    finally:
        stop.set()
        thread.join()
        gcs.close()
    assert result.error is None
    assert "HEARTBEAT" in seen  # the flight controller's, through the bridge
    assert "HIL_ACTUATOR_CONTROLS" not in seen  # HIL traffic stays on the HIL link
    assert any(str(r).rstrip("\x00") == "VSQP_LAW" for r in replies)
