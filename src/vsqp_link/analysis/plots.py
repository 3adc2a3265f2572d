"""Figures of the analyses, as matplotlib Figures (the caller saves them).

Uses the non-interactive Agg canvas, so nothing here needs a display.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from vsqp_link.airframe import OUTPUTS, Airframe
from vsqp_link.analysis.coupling import Loop, Peak, frequency_grid, frequency_response
from vsqp_link.analysis.repetitions import StepStatistics
from vsqp_link.analysis.steps import STEPPED_AXES, STEPPED_UNITS
from vsqp_link.control.laws import ControllerKind

if TYPE_CHECKING:
    from vsqp_link.timeline import Timeline

__all__ = [
    "bode_matrix",
    "diagonal_vs_first_orders",
    "envelope",
    "off_diagonal_peak",
    "reference_figure",
    "repetitions",
    "sweep",
]


def _grid(loop: Loop) -> np.ndarray:
    return frequency_grid(loop, 0.1, 1e3, 800)


def bode_matrix(loop: Loop, title: str) -> Figure:
    """Magnitude of every entry of the loop's transfer-function matrix."""
    w = _grid(loop)
    T = np.abs(frequency_response(loop, w))
    m = T.shape[0]
    fig = Figure(figsize=(11, 9), layout="constrained")
    axes = fig.subplots(m, m, sharex=True)
    for i in range(m):
        for j in range(m):
            ax = axes[i, j]
            mag = np.maximum(T[i, j], 1e-12)
            ax.semilogx(w, 20 * np.log10(mag), color="C0" if i == j else "C3")
            ax.set_ylim(-80, 5) if i == j else ax.set_ylim(
                -80, max(0.0, 20 * np.log10(mag.max()) + 5)
            )
            ax.grid(True, which="both", alpha=0.3)
            if i == m - 1:
                ax.set_xlabel(f"rad/s\ninput {OUTPUTS[j]}")
            if j == 0:
                ax.set_ylabel(f"{OUTPUTS[i]}\ndB")
    fig.suptitle(title)
    return fig


def diagonal_vs_first_orders(
    loop: Loop, output: int, slow: float, fast: float, title: str
) -> Figure:
    """The paper's Fig. 4: a diagonal entry between first orders at the slow and fast motors."""
    w = _grid(loop)
    T = np.abs(frequency_response(loop, w)[output, output])
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.subplots()
    ax.semilogx(w, 20 * np.log10(T), label=f"{loop.kind}: {OUTPUTS[output]} / demand")
    ax.semilogx(
        w, 20 * np.log10(np.abs(slow / (1j * w + slow))), "--", label=f"first order, {slow:g} rad/s"
    )
    ax.semilogx(
        w, 20 * np.log10(np.abs(fast / (1j * w + fast))), ":", label=f"first order, {fast:g} rad/s"
    )
    ax.set_xlabel("frequency (rad/s)")
    ax.set_ylabel("magnitude (dB)")
    ax.set_ylim(-40, 3)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title(title)
    return fig


def off_diagonal_peak(loop: Loop, peak: Peak, title: str) -> Figure:
    """The paper's Fig. 5: an off-diagonal entry, its peak and the closed form."""
    w = _grid(loop)
    i, j = OUTPUTS.index(peak.output), OUTPUTS.index(peak.input)
    T = np.abs(frequency_response(loop, w)[i, j])
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.subplots()
    ax.semilogx(w, T, label=f"{peak.controller}: {peak.input} to {peak.output}")
    ax.plot(
        [peak.frequency_rad_s],
        [peak.magnitude],
        "o",
        label=f"peak {peak.magnitude:.4f} at {peak.frequency_rad_s:.2f} rad/s",
    )
    if peak.predicted_magnitude is not None and peak.predicted_frequency_rad_s is not None:
        ax.plot(
            [peak.predicted_frequency_rad_s],
            [peak.predicted_magnitude],
            "x",
            ms=10,
            label=f"closed form (26)-(27): {peak.predicted_magnitude:.4f}",
        )
    ax.set_xlabel("frequency (rad/s)")
    ax.set_ylabel("magnitude (output unit / input unit)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title(title)
    return fig


def sweep(rows: Sequence[tuple[float, Peak]], title: str) -> Figure:
    """Strongest INDI coupling against the actuator heterogeneity ``e2/e1``."""
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.subplots()
    ratios = [r for r, _ in rows]
    ax.plot(ratios, [p.magnitude for _, p in rows], "o-", label="strongest off-diagonal peak")
    ax.set_xlabel("e2 / e1")
    ax.set_ylabel("peak magnitude")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(title)
    return fig


def envelope(
    t_s: np.ndarray,
    indi: np.ndarray,
    andi_nominal: np.ndarray,
    andi_batch: np.ndarray,
    title: str,
) -> Figure:
    """The paper's Fig. 8: a_z after a yaw step, INDI, nominal ANDI and uncertain ANDI."""
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.subplots()
    for k, row in enumerate(andi_batch.T):
        ax.plot(
            t_s,
            row,
            color="m",
            alpha=0.08,
            lw=0.8,
            label="ANDI, uncertain realisations" if k == 0 else None,
        )
    ax.fill_between(t_s, andi_batch.min(axis=1), andi_batch.max(axis=1), color="m", alpha=0.15)
    ax.plot(t_s, indi, color="b", lw=2, label="INDI")
    ax.plot(t_s, andi_nominal, color="m", lw=2, label="ANDI, nominal")
    ax.set_xlabel("time after the step (s)")
    ax.set_ylabel("a_z deviation (m/s^2, positive down)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(title)
    return fig


_UNITS = dict(zip(STEPPED_AXES, STEPPED_UNITS, strict=True))
_COLOURS = {
    ControllerKind.ANDI: "m",
    ControllerKind.INDI: "b",
    ControllerKind.LL_INDI: "g",
    "px4": "tab:orange",
}


def repetitions(stats: Sequence[StepStatistics], title: str) -> Figure:
    """The paper's Fig. 6, 7, 10, 11: mean with a +/- 1 std band per controller.

    Two panels: the stepped axis and a_z (or roll, when a_z is the stepped one).
    """
    stepped = stats[0].axis
    coupled = "a_z" if stepped != "a_z" else "p_dot"
    fig = Figure(figsize=(8, 6), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for ax, name in zip(axes, (stepped, coupled), strict=True):
        i = STEPPED_AXES.index(name)  # a rate step's figure too (PX4's, yaw-rate-step)
        for s in stats:
            colour = _COLOURS.get(s.controller, None)
            mean, std = s.mean[:, i], s.std[:, i]
            ax.plot(s.t_s, mean, color=colour, label=f"{s.controller} ({s.repetitions})")
            ax.fill_between(s.t_s, mean - std, mean + std, color=colour, alpha=0.2, lw=0)
        ax.set_ylabel(f"{name} deviation ({_UNITS[name]})")
        ax.grid(True, alpha=0.3)
    axes[0].legend()
    axes[1].set_xlabel("time from the step start (s)")
    fig.suptitle(title)
    return fig


def reference_figure(runs: Sequence[tuple[str, Timeline]], airframe: Airframe) -> Figure:
    """The demanded outputs over the session: one panel per output, the stepped parts
    (the reference) drawn over hover, each run's controller named."""
    rate = airframe.control_rate_hz
    hover = airframe.hover_outputs
    times, values, active = [], [], []
    starts: list[tuple[float, str]] = []
    t0 = 0.0
    for kind, seq in runs:
        schedule = seq.schedule(rate, hover)
        starts.append((t0, str(getattr(kind, "value", kind))))
        for tick in range(schedule.n_ticks):
            ref = schedule.reference(tick)
            times.append(t0 + tick / rate)
            values.append(ref.values - hover)
            active.append(ref.active)
        t0 += schedule.n_ticks / rate
    t = np.array(times)
    v = np.where(np.array(active), np.array(values), np.nan)
    fig = Figure(figsize=(11, 8), layout="constrained")
    axes = fig.subplots(len(OUTPUTS), 1, sharex=True)
    units = ("m/s^2", "rad/s^2", "rad/s^2", "rad/s^2")
    for i, ax in enumerate(axes):
        ax.plot(t, v[:, i], lw=1.0)
        ax.axhline(0.0, color="0.7", lw=0.5)
        ax.set_ylabel(f"{OUTPUTS[i]} ({units[i]})")
        for start, name in starts:
            ax.axvline(start, color="0.85", lw=0.5)
            if i == 0:
                ax.annotate(
                    name, (start, 1.0), xycoords=("data", "axes fraction"), fontsize=7, va="bottom"
                )
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("references, offset from hover (blank: held by the outer loops)")
    return fig
