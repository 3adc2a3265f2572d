"""``vsqp-link logs analyze``: step statistics over repetitions, read from a log.

Reads the step markers, then only the ticks inside each step's window (the indexed
reader skips the chunks outside them), and of each only the outputs' floats; a step's
count of ticks with a command at a limit comes from its ``step_end`` marker, not from
the commands. Groups the steps by controller, sequence, axis and amplitude, and hands
each group to :func:`vsqp_link.analysis.repetitions.step_statistics`.

A flight controller's own log (a PX4 ULog, imported: :mod:`vsqp_link.logs.ulog`) has
no ticks: its figures are measured on what the flight controller logged, the body
rates and their derivative (``/vsqp/rates``) at their times, with a_z
(``/vsqp/specific_force``) interpolated linearly onto them. Both must be sampled at
:data:`~vsqp_link.analysis.repetitions.RATE_PER_CUTOFF` times the post-filter's cut-off
or faster, or the step is refused in one line that says what to log.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel

from vsqp_link.airframe import OUTPUTS
from vsqp_link.analysis.repetitions import (
    RATE_PER_CUTOFF,
    Repetition,
    StepAccumulator,
    StepStatistics,
    against_indi,
    indi_peaks,
    peak_az_ratios,
)
from vsqp_link.analysis.steps import STEPPED_AXES
from vsqp_link.errors import ConfigError
from vsqp_link.logs.cdr import CdrLayout
from vsqp_link.logs.reader import OpenLog, open_indexed
from vsqp_link.logs.schemas import MARKERS, RATES, TICK, TRUTH
from vsqp_link.logs.schemas import SPECIFIC_FORCE as FORCE
from vsqp_link.signals import MarkerKind

__all__ = ["analyze_log", "analyze_pair", "iter_repetitions", "read_repetitions"]


def read_repetitions(
    path: str | Path,
    pre_s: float = 0.1,
    post_s: float = 0.0,
    axis: str | None = None,
    controller: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    cutoff_rad_s: float | None = 40.0,
) -> tuple[list[Repetition], float]:
    """Every step of the log as a :class:`Repetition`, in the order of the steps, and
    the sample rate [Hz] (:func:`iter_repetitions`, gathered)."""
    found = sorted(
        iter_repetitions(path, pre_s, post_s, axis, controller, progress, cutoff_rad_s),
        key=lambda x: x[1],
    )
    reps = [x[0] for x in found]
    return reps, _rate(reps)


def _rate(reps: list[Repetition]) -> float:
    """The sample rate of the first repetition with two samples [Hz] (500 without)."""
    for r in reps:
        if len(r.t_s) > 1:
            return 1.0 / float(np.median(np.diff(r.t_s)))
    return 500.0


def iter_repetitions(
    path: str | Path,
    pre_s: float = 0.1,
    post_s: float = 0.0,
    axis: str | None = None,
    controller: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    cutoff_rad_s: float | None = 40.0,
) -> Iterator[tuple[Repetition, int, tuple[str, str, str, float], int, int]]:
    """Every step of the log as ``(repetition, its index among the steps, its group
    (controller, sequence, axis, amplitude), the repetitions of that group, the
    samples of its group's shortest)``, each as soon as its window is read: a caller
    that takes each into a group's :class:`StepAccumulator` holds a window at a time,
    not the log. The lengths come from a first read of the windows (a count).

    ``cutoff_rad_s`` is the post-filter's the figures will be taken with: a flight
    controller's log sampled too coarsely for it is refused (:func:`_fine_enough`).

    ``progress``, when given, is called with (steps read, steps in all) after each step.

    A window runs from ``pre_s`` before the step start to ``post_s`` after its end; by
    default it stops at the end, so that what the outer loops do after a step (and the
    zero-phase filter would smear backwards) stays out of the step's figures.
    """
    if axis is not None and axis not in STEPPED_AXES:
        raise ConfigError(
            f"--axis: unknown axis {axis!r} (expected one of {', '.join(STEPPED_AXES)})"
        )
    with open_indexed(path) as log:
        reader = log.reader
        channels = log.channels()
        topic = TICK if TICK in channels else TRUTH  # format 2, or 1 (logs.schemas)
        flight = topic not in channels and RATES in channels and FORCE in channels
        if (topic not in channels and not flight) or MARKERS not in channels:
            raise ConfigError(f"{path}: no {TICK} or {MARKERS} channel: not a vsqp-link log")
        if flight:
            meta = log.metadata(["import"])
            layouts = {t: _layout(path, t, channels[t][1]) for t in (RATES, FORCE)}
        else:
            offsets, dtype = _outputs(path, topic, channels[topic][1])
        runs_end: dict[int, int] = {}
        open_steps: dict[tuple[int, int | None], tuple[int, dict[str, Any]]] = {}
        windows = []
        groups: dict[tuple[Any, ...], tuple[Any, ...]] = {}
        for t, body in log.markers():  # one at a time: a log may hold 60,000
            lacking = sorted(_MARKER_KEYS - set(body) if isinstance(body, dict) else _MARKER_KEYS)
            if lacking:
                raise ConfigError(
                    f"{path}: {MARKERS} holds a message without {', '.join(lacking)}: "
                    "not vsqp-link's markers"
                )
            key = (body["run_index"], body.get("step_index"))
            if body["kind"] == MarkerKind.RUN_END:
                runs_end[body["run_index"]] = t
            elif body["kind"] == MarkerKind.STEP_START:
                open_steps[key] = (t, body)
            elif body["kind"] == MarkerKind.STEP_END and key in open_steps:
                start, start_body = open_steps.pop(key)
                # what the figures need of the two markers, not the markers
                group = tuple(start_body[k] for k in ("controller", "sequence", "axis"))
                group = (*group, float(start_body["amplitude"]))
                group = groups.setdefault(group, group)  # one tuple per group, shared
                counts = (body.get("ticks"), body.get("ticks_at_limit"))
                windows.append((start, t, group, body["run_index"], counts))
        del open_steps
        windows = [(s, e, b, runs_end.get(run), c) for s, e, b, run, c in windows]
        if not windows:
            raise ConfigError(f"{path}: no complete step (step_start and step_end markers)")
        windows = [
            w
            for w in windows
            if (axis is None or w[2][2] == axis) and (controller is None or w[2][0] == controller)
        ]
        if not windows:
            what = " ".join(x for x in (controller, axis) if x)
            raise ConfigError(f"{path}: no {what} step in the log")
        spans = []
        for start, end, _body, run_end, _end_body in windows:
            lo = max(start - int(pre_s * 1e9), 0)
            hi = end + int(post_s * 1e9)
            spans.append((lo, hi if run_end is None else min(hi, run_end)))
        if flight:  # a flight controller's log: few steps, each read by the index
            read = [
                (i, *_flight_window(path, reader, layouts, meta, lo, hi, cutoff_rad_s))
                for i, (lo, hi) in enumerate(spans)
            ]
            lengths = [len(times) for _, times, _ in read]
            samples: Iterator[tuple[int, np.ndarray, np.ndarray]] = iter(read)
        else:
            lengths = _lengths(log, channels[topic][0], spans)
            samples = _sweep(log, channels[topic][0], offsets, dtype, spans)
        keys = [group for _, _, group, _, _ in windows]
        sizes: dict[tuple[str, str, str, float], int] = defaultdict(int)
        shortest: dict[tuple[str, str, str, float], int] = {}
        for group, length in zip(keys, lengths, strict=True):
            sizes[group] += 1
            shortest[group] = min(shortest.get(group, length), length)
        for done, (i, times, outputs) in enumerate(samples, 1):
            start, end, (law, sequence, stepped, amplitude), _, (ticks, at_limit) = windows[i]
            rep = Repetition(
                law,
                sequence,
                stepped,
                amplitude,
                (end - start) * 1e-9,
                (times - start) * 1e-9,
                outputs,
                ticks,
                at_limit,
                measured=flight,
            )
            yield rep, i, keys[i], sizes[keys[i]], shortest[keys[i]]
            if progress is not None:
                progress(done, len(windows))


def _lengths(log: OpenLog, channel: Channel, spans: list[tuple[int, int]]) -> list[int]:
    """The ticks in each span ``[lo, hi]``: one pass over the channel's times (its
    message indexes, where the log has them)."""
    counts = [0] * len(spans)
    if not spans:
        return counts
    los = np.array([lo for lo, _ in spans], dtype=np.int64)
    his = np.array([hi for _, hi in spans], dtype=np.int64)
    for batch in log.batches(channel, int(los.min()), int(his.max()), with_data=False):
        if not len(batch.times):
            continue
        first, last = int(batch.times[0]), int(batch.times[-1])
        for i in np.flatnonzero((los <= last) & (his >= first)):
            lo = np.searchsorted(batch.times, los[i], side="left")
            hi = np.searchsorted(batch.times, his[i], side="right")
            counts[i] += int(hi - lo)
    return counts


def _sweep(
    log: OpenLog,
    channel: Channel,
    offsets: np.ndarray,
    dtype: str,
    spans: list[tuple[int, int]],
) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """Each span's ticks ``[lo, hi]`` as ``(its index, times [ns], signals)``, as soon
    as the span is over, in one pass over the channel in time order: linear in the log,
    however many steps it holds. Of each tick only the signals' floats are read (at
    their ``offsets`` in its data), a run of chunks at a time."""
    if not spans:
        return
    order = sorted(range(len(spans)), key=lambda i: spans[i])
    los = np.array([spans[i][0] for i in order], dtype=np.int64)
    his = np.array([spans[i][1] for i in order], dtype=np.int64)
    parts: dict[int, tuple[list[np.ndarray], list[np.ndarray]]] = {}
    k = 0  # spans opened so far (in ``order``)

    def close(j: int) -> tuple[int, np.ndarray, np.ndarray]:
        times, values = parts.pop(j)
        data = np.concatenate(values) if values else np.empty((0, len(offsets)))
        t = np.concatenate(times) if times else np.empty(0, np.int64)
        return order[j], t, data.astype(float)

    for batch in log.batches(channel, int(los.min()), int(his.max())):
        if not len(batch.times):
            continue
        first, last = int(batch.times[0]), int(batch.times[-1])
        for j in sorted(parts):  # spans over before this batch
            if his[j] < first:
                yield close(j)
        while k < len(order) and los[k] <= last:
            parts[k] = ([], [])
            k += 1
        if not parts:
            continue
        values = batch.values(offsets, dtype)
        for j in sorted(parts):
            lo = np.searchsorted(batch.times, los[j], side="left")
            hi = np.searchsorted(batch.times, his[j], side="right")
            if hi > lo:
                parts[j][0].append(batch.times[lo:hi])
                parts[j][1].append(values[lo:hi])
            if his[j] <= last:
                yield close(j)
    while k < len(order):  # spans the channel's messages never reached
        parts[k] = ([], [])
        k += 1
    for j in sorted(parts):
        yield close(j)


def _flight_window(
    path: str | Path,
    reader: Any,
    layouts: dict[str, CdrLayout],
    meta: dict[str, dict[str, str]],
    lo: int,
    hi: int,
    cutoff_rad_s: float | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Log times [ns] and the signals of :data:`STEPPED_AXES` in ``[lo, hi]`` of a
    flight controller's log: at the rates' times, a_z interpolated onto them."""
    got: dict[str, tuple[list[int], list[np.ndarray]]] = {RATES: ([], []), FORCE: ([], [])}
    for _, channel, m in reader.iter_messages(topics=[RATES, FORCE], starting_at=lo, ending_at=hi):
        times, rows = got[channel.topic]
        times.append(m.log_time)
        rows.append(layouts[channel.topic].floats(m.data))
    for topic, (times, _) in got.items():
        _fine_enough(path, meta, topic, np.array(times, dtype=np.int64), cutoff_rad_s)
    t_rates = np.array(got[RATES][0], dtype=np.int64)
    rates = np.array(got[RATES][1], dtype=float)  # p, q, r, p_dot, q_dot, r_dot
    t_force = np.array(got[FORCE][0], dtype=np.int64)
    a_z = np.interp(t_rates, t_force, np.array(got[FORCE][1], dtype=float)[:, 2])
    return t_rates, np.column_stack([a_z, rates[:, 3:], rates[:, :3]])


def _fine_enough(
    path: str | Path,
    meta: dict[str, dict[str, str]],
    topic: str,
    times_ns: np.ndarray,
    cutoff_rad_s: float | None,
) -> None:
    """Refuse, in one line, a channel sampled too coarsely for the figures (and say
    what to log instead, where the log is PX4's)."""
    from vsqp_link.logs.ulog import px4_topic_of
    from vsqp_link.px4_params import LOG_PROFILE

    what = "a_z" if topic == FORCE else "the body rates"
    if len(times_ns) < 2:
        raise ConfigError(f"{path}: {topic} ({what}) has no samples in a step's window")
    cutoff = 40.0 if cutoff_rad_s is None else cutoff_rad_s
    rate = 1e9 / float(np.median(np.diff(times_ns)))
    need = RATE_PER_CUTOFF * cutoff
    if rate >= need * (1.0 - 1e-3):
        return
    px4 = px4_topic_of(meta, topic)
    fix = (
        f"; PX4 logged it as {px4}: SDLOG_PROFILE {LOG_PROFILE} (default + system "
        "identification + high rate) logs it at the rate loop's rate, and `vsqp-link "
        "airframe px4-params` sets it"
        if px4
        else ""
    )
    raise ConfigError(
        f"{path}: {topic} ({what}) is logged at {rate:.0f} Hz, too coarse for step "
        f"figures at a {cutoff:g} rad/s post-filter (they need {need:.0f} Hz){fix}"
    )


_MARKER_KEYS = {"kind", "run_index", "controller", "sequence"}
"""What every marker of vsqp-link's carries (``vsqp_link.Marker``)."""
_TICK_FIELDS = ("truth.specific_force_m_s2", "truth.angular_accel_rad_s2", "truth.rates_rad_s")
"""Where a tick holds the outputs and the body rates (a_z is the force's z, then p_dot,
q_dot, r_dot; p, q, r): what :func:`analyze_log` reads of it."""


def _layout(path: str | Path, topic: str, schema: Any) -> CdrLayout:
    """The CDR layout of a channel's schema, or one line: the channel is not ours."""
    try:
        return CdrLayout(schema.data.decode())
    except (AttributeError, ValueError, UnicodeDecodeError) as exc:
        raise ConfigError(
            f"{path}: {topic} is not vsqp-link's (its schema: {exc or 'none'})"
        ) from None


def _outputs(path: str | Path, topic: str, schema: Any) -> tuple[np.ndarray, str]:
    """Where in a tick's data (byte offsets) and of which type the controlled outputs
    ``[a_z, p_dot, q_dot, r_dot]`` and the body rates ``[p, q, r]``
    (:data:`~vsqp_link.analysis.steps.STEPPED_AXES`) lie, from the floats the schema
    places them at; of a format-1 truth message, the outputs (its logs step no rate).
    A channel of that name whose schema lacks them is refused in one line (another
    tool's log)."""
    layout = _layout(path, topic, schema)
    if "outputs" not in layout.slices and not all(f in layout.slices for f in _TICK_FIELDS):
        lacking = [f for f in _TICK_FIELDS if f not in layout.slices]
        raise ConfigError(f"{path}: {topic} is not vsqp-link's (no {', '.join(lacking)})")
    if "outputs" in layout.slices:  # format 1: the truth message has them
        start, _ = layout.slices["outputs"]
        index = np.arange(start, start + len(OUTPUTS))
    else:
        force, accel, rates = (layout.slices[f][0] for f in _TICK_FIELDS)
        index = np.array([force + 2, accel, accel + 1, accel + 2, rates, rates + 1, rates + 2])
    return layout.float_offset + index * np.dtype(layout.dtype).itemsize, layout.dtype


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
    return analyze_pair(path, compare, cutoff_rad_s, axis, controller, progress)[0]


def analyze_pair(
    path: str | Path,
    compare: str | Path | None,
    cutoff_rad_s: float | None = 40.0,
    axis: str | None = None,
    controller: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[StepStatistics], list[StepStatistics]]:
    """:func:`analyze_log` of ``path``, and of ``compare`` (every controller; none
    without it): the second's INDI steps are what the first's peaks are held against
    where the first has none."""
    other = [] if compare is None else analyze_pair(compare, None, cutoff_rad_s, axis)[0]
    indi = indi_peaks(other) if compare is not None else None
    # each repetition into its group's accumulator as it is read: a window at a time
    groups: dict[tuple[str, str, str, float], tuple[int, StepAccumulator]] = {}
    done: list[tuple[int, StepStatistics]] = []
    rate = None
    for rep, index, key, size, shortest in iter_repetitions(
        path, axis=axis, controller=controller, progress=progress, cutoff_rad_s=cutoff_rad_s
    ):
        if rate is None:
            rate = _rate([rep])
        if key not in groups:
            groups[key] = (index, StepAccumulator(shortest, rate, cutoff_rad_s))
        first, acc = groups[key]
        acc.add(rep)
        if acc.count == size:
            done.append((first, acc.result()))
            del groups[key]
    stats = [s for _, s in sorted(done, key=lambda x: x[0])]  # in the order of the steps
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
    ], other
