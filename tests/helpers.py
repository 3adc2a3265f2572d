"""Helpers the tests share (imported as a module: conftest holds fixtures only)."""

from __future__ import annotations

import json
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from vsqp_link.airframe import Airframe
from vsqp_link.cli import main
from vsqp_link.control import ControllerConfig, ControllerKind, LawConfig, PipelineConfig
from vsqp_link.control.outer import OuterLoopConfig
from vsqp_link.hil.bridge import Bridge
from vsqp_link.hil.loopback import LoopbackFlightController
from vsqp_link.hil.trace import Trace
from vsqp_link.logs.reader import read_topic
from vsqp_link.timeline import Timeline

INNER_ONLY = OuterLoopConfig(attitude=False, altitude=False)

LONG_HOVER = """\
name = "long-hover"
description = "A hover longer than any wait of these tests."
lead = "0 s"
rest = "0 s"

[[segments]]
kind = "hold"
duration = "600 s"
"""
"""A plan for real-time runs a test stops itself: long enough that a slow machine
cannot end it before the test is done with it."""


def wait_for_messages(path: Path, proc: Any, messages: int, timeout: float = 120.0) -> None:
    """Until the log ``proc`` writes at ``path`` holds ``messages`` whole messages (whole
    chunks, as `logs check` counts them): what the run reports of itself, on any
    machine. Fails if ``proc`` ends first."""
    from vsqp_link.logs.integrity import check

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"{proc.args[:4]} ended early: {proc.stderr.read() if proc.stderr else ''}")
        if path.exists() and check(path).recoverable_messages > messages:
            return
        time.sleep(0.05)
    proc.kill()
    pytest.fail(f"fewer than {messages} messages in {path} after {timeout} s")


def fly(airframe: Airframe, config: ControllerConfig, sequence: Timeline, **bridge_kwargs):
    """Fly one law, return (outcome, trace)."""
    trace = Trace()
    bridge = Bridge(airframe, sinks=[trace], **bridge_kwargs)
    fc = LoopbackFlightController(airframe, {config.kind: config})
    outcome = bridge.fly(fc, config.kind, sequence)
    return outcome, trace


def ideal_inner_loop(kind: ControllerKind, **law) -> ControllerConfig:
    """Inner loop only, no filter, complementary pipeline (exact with perfect sensors)."""
    pipeline = PipelineConfig(cutoff_hz=None)
    return ControllerConfig(LawConfig(kind=kind, pipeline=pipeline, **law), INNER_ONLY)


def isa_pressure_hpa(altitude_m):
    """The ISA troposphere from its physical constants (not the code's rounded ones)."""
    p0, t0, lapse = 1013.25, 288.15, 0.0065
    g, molar, r = 9.80665, 0.0289644, 8.3144598
    return p0 * (1.0 - lapse * altitude_m / t0) ** (g * molar / (r * lapse))


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def commands(path: Path) -> np.ndarray:
    _, msgs = read_topic(path, "/vsqp/actuators")
    return np.array([m["command_pprz"] for m in msgs])


def assert_same_results(a: list[dict], b: list[dict], rtol: float = 1e-6) -> None:
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        assert (x["controller"], x["axis"]) == (y["controller"], y["axis"])
        for key in ("rise_time_s", "peak_az"):
            assert y[key] == pytest.approx(x[key], rel=rtol, abs=1e-12), (x, y)


TICK_RESOLUTION: dict[str, int | None] = {
    "truth.position_ned_m": -14,
    "truth.velocity_ned_m_s": -14,
    "truth.attitude": -18,
    "truth.rates_rad_s": -14,
    "truth.specific_force_m_s2": None,
    "truth.angular_accel_rad_s2": -16,
    "truth.motors_pprz": 0,
    "imu.accel_m_s2": -8,
    "imu.gyro_rad_s": -13,
    "actuators.command_pprz": -2,
    "actuators.measured_pprz": 0,
    "controller.y_measured": -8,
    "controller.y_used": -10,
    "controller.y_desired": -10,
    "controller.pseudo_control": -8,
    "controller.du_pprz": 0,
    "controller.u_model_pprz": 0,
}
"""What ``/vsqp/tick`` keeps of each field: rounded to 2^k (None: float32 as it is),
the table of docs/logs.md."""


def logged(values, field: str, rounded: bool = True) -> list[float]:
    """What a log holds of ``values`` (float64) of a tick's ``field``: each rounded to the
    nearest multiple of its resolution, ties to even (Python's ``round``; exact, the
    resolution a power of two), then to the nearest float32 (``struct``)."""
    import struct

    k = TICK_RESOLUTION[field] if rounded else None
    out = []
    for x in np.asarray(values, float).reshape(-1).tolist():
        if k is not None and np.isfinite(x):
            x = round(x / 2.0**k) * 2.0**k
        out.append(struct.unpack("<f", struct.pack("<f", x))[0])
    return out


G_STEP = float(np.spacing(np.float32(9.80665)))
"""float32's step near g: what the log keeps of a_z, and what the law is sent of it."""


def markers_and_az(path: Path) -> tuple[list[tuple[int, dict]], list[tuple[int, float]]]:
    """A log's markers and its truth's a_z at each tick, read by the mcap library with
    its own ROS 2 decoder (no code of the project's)."""
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2Decoders()])
        markers = [
            (m.log_time, json.loads(m.data))
            for _, _, m in reader.iter_messages(topics=["/vsqp/markers"])
        ]
        ticks = [
            (m.log_time, body.truth.specific_force_m_s2[2])
            for _, _, m, body in reader.iter_decoded_messages(topics=["/vsqp/tick"])
        ]
    return markers, ticks


def indi_az_peak(path: Path) -> float:
    """INDI's peak a_z deviation in its step, from the log's ticks as the mcap library
    decodes them (no analysis code): the deviation from the step's first tick."""
    markers, ticks = markers_and_az(path)
    start = next(t for t, b in markers if b["kind"] == "step_start" and b["controller"] == "indi")
    end = next(t for t, b in markers if b["kind"] == "step_end" and b["controller"] == "indi")
    az = np.array([a for t, a in ticks if start <= t <= end])
    dev = az - az[0]
    return float(dev[np.argmax(np.abs(dev))])


INTEROP = Path(__file__).parent / "interop"
FOXGLOVE = shutil.which("node") is not None and (INTEROP / "node_modules" / "@mcap").is_dir()
"""Foxglove's readers (``npm ci --prefix tests/interop``) are here to read with."""


def foxglove_counts(path: Path) -> dict[str, int] | None:
    """Messages per topic as Foxglove's `@mcap/core` indexed reader reads ``path``,
    validating CRCs (None: it refused the file)."""
    done = subprocess.run(
        ["node", str(INTEROP / "read_mcap.mjs"), str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    return json.loads(done.stdout)["counts"] if done.returncode == 0 else None


_BIDI_CONTROLS = {"LRE", "RLE", "LRO", "RLO", "PDF", "LRI", "RLI", "FSI", "PDI"}


def acts_on_terminal(c: str) -> bool:
    """What a terminal acts on rather than shows, from the Unicode database: controls
    (C0, DEL, C1), line and paragraph separators, lone surrogates, and the bidirectional
    controls (embeddings, overrides, isolates and the marks LRM, RLM, ALM)."""
    import unicodedata

    return (
        unicodedata.category(c) in ("Cc", "Zl", "Zp", "Cs")
        or unicodedata.bidirectional(c) in _BIDI_CONTROLS
        or c in "\u200e\u200f\u061c"
    )


def as_shown(text: str) -> str:
    """``text`` as the commands must print it: each character a terminal acts on as its
    Python escape (``\\t``, ``\\n``, ``\\r``, ``\\xNN``, ``\\uNNNN``), the rest as it is."""
    short = {"\t": "\\t", "\n": "\\n", "\r": "\\r"}
    return "".join(
        (short.get(c) or (f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}"))
        if acts_on_terminal(c)
        else c
        for c in text
    )


def toml_basic(text: str) -> str:
    """``text`` as a TOML basic string, from the TOML specification's escapes."""
    body = "".join(
        "\\" + c if c in '"\\' else f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c
        for c in text
    )
    return f'"{body}"'
