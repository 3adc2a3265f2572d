"""``vsqp-link logs analyze``: step statistics over repetitions, read from a log.

Reads the step markers, then only the ticks inside each step's window (the indexed
reader skips the chunks outside them), and of each only the outputs' floats; a step's
count of ticks with a command at a limit comes from its ``step_end`` marker, not from
the commands. Groups the steps by controller, sequence, axis and amplitude, and hands
each group to :func:`vsqp_link.analysis.repetitions.step_statistics`.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from vsqp_link.airframe import OUTPUTS
from vsqp_link.analysis.repetitions import (
    Repetition,
    StepStatistics,
    against_indi,
    indi_peaks,
    peak_az_ratios,
    step_statistics,
)
from vsqp_link.analysis.steps import STEPPED_AXES
from vsqp_link.errors import ConfigError, RecorderError
from vsqp_link.logs.cdr import CdrLayout
from vsqp_link.logs.reader import TICK, open_log, read_markers

__all__ = ["analyze_log", "read_repetitions"]

TRUTH = "/vsqp/truth"
MARKERS = "/vsqp/markers"


def read_repetitions(
    path: str | Path,
    pre_s: float = 0.1,
    post_s: float = 0.0,
    axis: str | None = None,
    controller: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[Repetition], float]:
    """Every step of the log as a :class:`Repetition`, and the sample rate [Hz].

    ``progress``, when given, is called with (steps read, steps in all) after each step.

    A window runs from ``pre_s`` before the step start to ``post_s`` after its end; by
    default it stops at the end, so that what the outer loops do after a step (and the
    zero-phase filter would smear backwards) stays out of the step's figures.
    """
    if axis is not None and axis not in STEPPED_AXES:
        raise ConfigError(
            f"--axis: unknown axis {axis!r} (expected one of {', '.join(STEPPED_AXES)})"
        )
    with open_log(path) as reader:
        summary = reader.get_summary()
        if summary is None:
            raise RecorderError(
                f"{path}: no summary (a truncated log? run `vsqp-link logs recover`)"
            )
        channels = {c.topic: c for c in summary.channels.values()}
        topic = TICK if TICK in channels else TRUTH  # format 2, or 1 (logs.schemas)
        if topic not in channels or MARKERS not in channels:
            raise ConfigError(f"{path}: no {TICK} or {MARKERS} channel: not a vsqp-link log")
        pick = _outputs(CdrLayout(summary.schemas[channels[topic].schema_id].data.decode()))
        markers = read_markers(reader)
        runs_end = {body["run_index"]: t for t, body in markers if body["kind"] == "run_end"}
        open_steps: dict[tuple[int, int | None], tuple[int, dict]] = {}
        windows = []
        for t, body in markers:
            key = (body["run_index"], body.get("step_index"))
            if body["kind"] == "step_start":
                open_steps[key] = (t, body)
            elif body["kind"] == "step_end" and key in open_steps:
                start, start_body = open_steps.pop(key)
                windows.append((start, t, start_body, runs_end.get(body["run_index"]), body))
        if not windows:
            raise ConfigError(f"{path}: no complete step (step_start and step_end markers)")
        windows = [
            w
            for w in windows
            if (axis is None or w[2]["axis"] == axis)
            and (controller is None or w[2]["controller"] == controller)
        ]
        if not windows:
            what = " ".join(x for x in (controller, axis) if x)
            raise ConfigError(f"{path}: no {what} step in the log")
        reps = []
        rate = None
        for done, (start, end, body, run_end, end_body) in enumerate(windows, 1):
            lo = max(start - int(pre_s * 1e9), 0)
            hi = end + int(post_s * 1e9)
            if run_end is not None:
                hi = min(hi, run_end)
            times, rows = [], []
            for _, _, m in reader.iter_messages(topics=[topic], starting_at=lo, ending_at=hi):
                times.append(m.log_time)
                rows.append(pick(m.data))
            t_rel = (np.array(times, dtype=np.int64) - start) * 1e-9
            if rate is None and len(t_rel) > 1:
                rate = 1.0 / float(np.median(np.diff(t_rel)))
            reps.append(
                Repetition(
                    body["controller"],
                    body["sequence"],
                    body["axis"],
                    float(body["amplitude"]),
                    (end - start) * 1e-9,
                    t_rel,
                    np.array(rows, dtype=float),
                    end_body.get("ticks"),
                    end_body.get("ticks_at_limit"),
                )
            )
            if progress is not None:
                progress(done, len(windows))
    return reps, rate or 500.0


def _outputs(layout: CdrLayout) -> Callable[[bytes], np.ndarray]:
    """The controlled outputs ``[a_z, p_dot, q_dot, r_dot]`` and the body rates
    ``[p, q, r]`` (:data:`~vsqp_link.analysis.steps.STEPPED_AXES`) of a tick's bytes, read
    from the floats the schema places them at; of a format-1 truth message, the outputs
    (its logs step no rate)."""
    if "outputs" in layout.slices:  # format 1: the truth message has them
        start, _ = layout.slices["outputs"]
        index = np.arange(start, start + len(OUTPUTS))
    else:
        force, _ = layout.slices["truth.specific_force_m_s2"]
        accel, _ = layout.slices["truth.angular_accel_rad_s2"]
        rates, _ = layout.slices["truth.rates_rad_s"]
        index = np.array([force + 2, accel, accel + 1, accel + 2, rates, rates + 1, rates + 2])
    return lambda data: layout.floats(data)[index]


def analyze_log(
    path: str | Path,
    cutoff_rad_s: float | None = 40.0,
    axis: str | None = None,
    controller: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    compare: str | Path | None = None,
) -> list[StepStatistics]:
    """Statistics per controller x sequence x step, with peaks relative to INDI's (in
    this log, or else, on the same axis and amplitude, in the log ``compare``)."""
    indi = None if compare is None else indi_peaks(analyze_log(compare, cutoff_rad_s, axis, "indi"))
    reps, rate = read_repetitions(path, axis=axis, controller=controller, progress=progress)
    groups: dict[tuple[str, str, str, float], list[Repetition]] = defaultdict(list)
    for r in reps:
        groups[r.controller, r.sequence, r.axis, r.amplitude].append(r)
    stats = [step_statistics(g, rate, cutoff_rad_s) for g in groups.values()]
    ratios = peak_az_ratios(
        {(s.controller, s.axis, (s.sequence, s.amplitude)): s.peak_az_mean for s in stats}
    )
    return [
        replace(
            s,
            peak_az_ratio_to_indi=against_indi(
                ratios[s.controller, s.axis, (s.sequence, s.amplitude)],
                s.controller,
                s.axis,
                s.amplitude,
                s.peak_az_mean,
                indi,
            ),
        )
        for s in stats
    ]
