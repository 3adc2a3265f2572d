"""A log with one flipped bit or cut anywhere: no command prints a traceback, `logs check`
calls it valid only when Foxglove's own indexed reader reads every message, `logs
recover` keeps every chunk the damage did not touch, `logs analyze` and `logs export`
read nothing from a file `check` refuses."""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path

import pytest
from helpers import FOXGLOVE, foxglove_counts
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vsqp_link.airframe import default_airframe
from vsqp_link.cli import main
from vsqp_link.control import ControllerKind
from vsqp_link.errors import RecorderError
from vsqp_link.hil.bridge import Bridge
from vsqp_link.hil.loopback import LoopbackFlightController
from vsqp_link.logs.integrity import check, recover, scan
from vsqp_link.logs.recorder import McapRecorder
from vsqp_link.plans import builtin_timeline


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """A finished log of a yaw step, in chunks of 16 KB (so that damage falls between
    and inside many of them)."""
    path = tmp_path_factory.mktemp("damage") / "good.mcap"
    af = default_airframe()
    with McapRecorder(path, af.n_actuators, chunk_size=16 * 1024) as rec:
        seq = builtin_timeline("yaw-step")
        Bridge(af, sinks=[rec]).fly(LoopbackFlightController(af), ControllerKind.ANDI, seq)
    return path


def _foxglove_reads_every_message(path: Path, expected: int) -> bool:
    """Foxglove's `@mcap/core` indexed reader, validating CRCs, reads ``expected``
    messages from ``path`` (and does not fail)."""
    counts = foxglove_counts(path)
    return counts is not None and sum(counts.values()) == expected


def _run(args: list[str]) -> tuple[int, str]:
    """A command in this process: its exit code and its stderr (a traceback fails)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(args)
    return code, err.getvalue()


damage = st.one_of(
    st.tuples(st.just("flip"), st.floats(0, 1, exclude_max=True), st.integers(0, 7)),
    st.tuples(st.just("cut"), st.floats(0, 1, exclude_max=True), st.just(0)),
)


def test_the_good_log_is_valid_for_us_and_for_foxglove(log):
    assert check(log).valid
    if FOXGLOVE:
        assert _foxglove_reads_every_message(log, scan(log).message_count)


@settings(
    max_examples=int(os.environ.get("DAMAGE_EXAMPLES", "30")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@pytest.mark.slow
@given(damage)
def test_any_flipped_bit_or_cut(log, tmp_path, damage):
    kind, where, bit = damage
    good = log.read_bytes()
    at = int(where * len(good))
    bad = bytearray(good)
    if kind == "flip":
        bad[at] ^= 1 << bit
    else:
        del bad[at:]
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(bad))

    report = check(path)
    whole = scan(log)
    if report.valid and FOXGLOVE:
        assert _foxglove_reads_every_message(path, whole.message_count), (kind, at)

    # every chunk the damage did not touch is kept, with its messages
    untouched = [
        c
        for c in whole.good_chunks
        if (kind == "flip" and not c.offset <= at < c.offset + c.length)
        or (kind == "cut" and c.offset + c.length <= at)
    ]
    saved = tmp_path / "saved.mcap"
    try:
        done = recover(path, saved)
    except RecorderError:  # nothing to recover: a cut inside the header
        assert not untouched, (kind, at)
    else:
        assert done.chunks >= len(untouched), (kind, at)
        assert done.saved >= sum(c.message_count for c in untouched)
        assert check(saved).valid

    for args in (
        ["logs", "info", str(path)],
        ["logs", "check", str(path)],
        ["logs", "analyze", str(path)],
        ["logs", "export", str(path), "-o", str(tmp_path / "cols.npz"), "--format", "npz"],
        ["logs", "recover", str(path), "-o", str(tmp_path / "again.mcap")],
    ):
        code, err = _run(args)  # an exception out of main() fails the test here
        assert code in (0, 1, 2), args
        assert len(err.strip().splitlines()) <= 1, (args, err)
        if args[1] in ("export", "analyze"):  # readers: only from a whole file
            assert (code == 0) == report.valid, (kind, at, err)
        if code == 2:
            assert err.startswith("vsqp-link: error: ") and "Traceback" not in err
