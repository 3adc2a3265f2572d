"""The commands that talk to a flight controller over MAVLink: ``fc`` (serve the
laws as one), ``param``, ``arm`` and ``disarm``.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated

import typer

from vsqp_link.cli._common import (
    _BAUD,
    _RATE_HZ,
    _SECONDS,
    _SYSID,
    _airframe,
    _AllocationOption,
    _AndiGainOption,
    _CutoffOption,
    _FcRtPriorityOption,
    _FilterOption,
    _in_range,
    _kinds,
    _law_config,
    _live_server,
    _LiveOption,
    _OuterLoopsOption,
    _progress,
    _spin_s,
    _SpinOption,
    _stop_on_signals,
    _url,
    _with_rate,
    err,
    out,
)
from vsqp_link.control import (
    ActuatorGain,
    Allocation,
    Controller,
    ControllerKind,
    FilterForm,
)
from vsqp_link.hil.gcs import GroundStation
from vsqp_link.hil.link import load_signing_key


def fc_command(
    port: Annotated[
        str,
        typer.Option("--port", "-p", help="Where to serve: udpin:/udpout:/tcp:/tcpin: or serial."),
    ],
    controller: Annotated[
        str, typer.Option("--controller", "-c", help="Law until the bridge selects one.")
    ] = ControllerKind.ANDI.value,
    airframe: Annotated[
        Path | None, typer.Option("--airframe", "-a", help="Airframe TOML (default: VSQP).")
    ] = None,
    baud: Annotated[int, typer.Option(help="Serial baud rate.", callback=_BAUD)] = 921600,
    rate: Annotated[
        float | None,
        typer.Option(help="Control rate [Hz]; default: the airframe's.", callback=_RATE_HZ),
    ] = None,
    filter_form: _FilterOption = FilterForm.COMPLEMENTARY,
    cutoff: _CutoffOption = "20",
    allocation: _AllocationOption = Allocation.PINV,
    andi_gain: _AndiGainOption = ActuatorGain.ZOH,
    outer_loops: _OuterLoopsOption = True,
    signing_key: Annotated[Path | None, typer.Option(help="MAVLink 2 signing key file.")] = None,
    sysid: Annotated[int, typer.Option(help="Our system id.", callback=_SYSID)] = 1,
    idle_exit: Annotated[
        float | None,
        typer.Option(help="Exit after this long without traffic \\[s].", callback=_SECONDS),
    ] = None,
    rt_priority: _FcRtPriorityOption = 10,
    spin_us: _SpinOption = None,
    live: _LiveOption = None,
) -> None:
    """Serve the control laws over MAVLink, as a flight controller in HIL mode would.

    With --live, the laws' view streams to Foxglove: a tick message per sensor packet
    (what came in, what went out, the law's internals), and the events.
    """
    from vsqp_link.hil.fc_server import FlightControllerServer
    from vsqp_link.hil.link import open_link
    from vsqp_link.hil.priority import realtime_priority
    from vsqp_link.hil.protocol import FC_COMPONENT

    af, _ = _airframe(airframe)
    if rate is not None:
        af = _with_rate(af, rate)
    kind = _kinds([controller])[0]
    config = _law_config(kind, filter_form, cutoff, allocation, andi_gain, outer_loops)
    Controller(af, config)  # a bad setting fails here, before the port opens
    key = None if signing_key is None else load_signing_key(signing_key)
    live_server = _live_server(live, af.n_actuators)
    try:
        link = open_link(
            port,
            baud,
            system=sysid,
            component=FC_COMPONENT,
            signing_key=key,
            spin_s=_spin_s(spin_us),
        )
    except BaseException:
        if live_server is not None:
            live_server.close()
        raise
    err.print(
        f"vsqp-link fc: serving {kind} for {af.name} at {af.control_rate_hz:g} Hz on "
        f"{port}{' (signed)' if key else ''}; Ctrl-C stops"
    )
    try:
        with _stop_on_signals() as stop, realtime_priority(rt_priority) as scheduling:
            if scheduling.refused is not None:
                err.print(f"vsqp-link fc: warning: {scheduling.refused}; answers may be late")
            server = FlightControllerServer(
                link,
                af,
                config,
                idle_exit_s=idle_exit,
                stop=stop,
                warn=lambda line: err.print(f"vsqp-link fc: warning: {line}"),
                live=live_server,
            )
            server.serve()
    finally:
        link.close()
        if live_server is not None:
            err.print(f"vsqp-link fc: {live_server.close().describe()}")
    incomplete = (
        f", left {server.incomplete} without their state unanswered" if server.incomplete else ""
    )
    if server.closed_by_peer:
        err.print(f"vsqp-link fc: {port}: the other side closed the connection")
    rejected = link.stats.signature_rejected
    refused = f", rejected {rejected} frames for their signature" if rejected else ""
    err.print(f"vsqp-link fc: answered {server.answered} sensor packets{incomplete}{refused}")


_PortOption = Annotated[
    str, typer.Option("--port", "-p", help="Serial device or MAVLink URL.", callback=_url)
]


_BaudOption = Annotated[int, typer.Option(help="Serial baud rate.", callback=_BAUD)]


_KeyOption = Annotated[Path | None, typer.Option(help="MAVLink 2 signing key file.")]


_SysidOption = Annotated[
    int, typer.Option(help="The flight controller's system id.", callback=_SYSID)
]


_WaitOption = Annotated[
    float,
    typer.Option(
        "--timeout",
        help="How long to wait for the flight controller's answer \\[s].",
        callback=_in_range(0.1, 3600),
    ),
]


@contextlib.contextmanager
def _ground_station(
    port: str, baud: int, signing_key: Path | None, fc_sysid: int, timeout_s: float
) -> Iterator[GroundStation]:
    from vsqp_link.hil.link import open_link

    key = None if signing_key is None else load_signing_key(signing_key)
    link = open_link(port, baud, peer_system=fc_sysid, signing_key=key)
    try:
        yield GroundStation(link, fc_system=fc_sysid, timeout_s=timeout_s)
    finally:
        link.close()


def param_list(
    port: _PortOption,
    baud: _BaudOption = 921600,
    signing_key: _KeyOption = None,
    fc_sysid: _SysidOption = 1,
    timeout: _WaitOption = 5.0,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Every parameter of the flight controller."""
    with _ground_station(port, baud, signing_key, fc_sysid, timeout) as gs:
        values = gs.param_list()
    if as_json:
        print(json.dumps(values))
        return
    for name, value in values.items():
        out.print(f"{name:<16} {value:g}")


def param_get(
    name: Annotated[str, typer.Argument(help="Parameter name.")],
    port: _PortOption,
    baud: _BaudOption = 921600,
    signing_key: _KeyOption = None,
    fc_sysid: _SysidOption = 1,
    timeout: _WaitOption = 5.0,
) -> None:
    """One parameter of the flight controller."""
    with _ground_station(port, baud, signing_key, fc_sysid, timeout) as gs:
        out.print(f"{name} {gs.param_get(name):g}")


# a negative value ("-5") is the value, not an unknown option
def param_set(
    name: Annotated[str, typer.Argument(help="Parameter name.")],
    value: Annotated[float, typer.Argument(help="New value.", callback=_in_range())],
    port: _PortOption,
    baud: _BaudOption = 921600,
    signing_key: _KeyOption = None,
    fc_sysid: _SysidOption = 1,
    timeout: _WaitOption = 5.0,
) -> None:
    """Set a parameter; prints the value the flight controller reports back."""
    with _ground_station(port, baud, signing_key, fc_sysid, timeout) as gs:
        out.print(f"{name} {gs.param_set(name, value):g}")


def param_load(
    file: Annotated[Path, typer.Argument(help="QGroundControl .params file.")],
    port: _PortOption,
    baud: _BaudOption = 921600,
    signing_key: _KeyOption = None,
    fc_sysid: _SysidOption = 1,
    timeout: _WaitOption = 5.0,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Upload a .params file and read each value back; exit 1 if any did not take.

    `vsqp-link airframe px4-params` writes one. Each parameter the flight controller
    refused or does not know is reported."""
    from vsqp_link.px4_params import read_params

    params = [(p.name, p.value, p.type) for p in read_params(file)]
    with (
        _ground_station(port, baud, signing_key, fc_sysid, timeout) as gs,
        _progress(quiet=as_json) as bar,
    ):
        task = bar.add_task(f"loading {file.name}", total=None)
        report = gs.load(params, lambda done, total: bar.update(task, completed=done, total=total))
    if as_json:
        print(json.dumps({"file": str(file), **report.as_json()}))
    else:
        out.print(f"{len(report.taken)} of {len(params)} parameters set and read back equal")
        for name, why in report.refused.items():
            out.print(f"refused  {name}: {why}")
        for name in report.unknown:
            hint = report.hints.get(name)
            out.print(f"unknown  {name}" + (f" (did you mean {hint}?)" if hint else ""))
    if not report.ok:
        raise typer.Exit(1)


def _arming(on: bool) -> Callable[..., None]:
    """The command that arms (``on``) or disarms the flight controller."""
    word = "armed" if on else "disarmed"

    def command(
        port: _PortOption,
        baud: _BaudOption = 921600,
        signing_key: _KeyOption = None,
        fc_sysid: _SysidOption = 1,
        timeout: _WaitOption = 5.0,
    ) -> None:
        with _ground_station(port, baud, signing_key, fc_sysid, timeout) as gs:
            gs.arm(on)
        out.print(word)

    command.__doc__ = f"{'Arm' if on else 'Disarm'} the flight controller."
    return command


arm_command = _arming(True)
disarm_command = _arming(False)
