"""The analyses without a log: ``coupling``, ``montecarlo``, ``study`` and
``motor-test``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer
from rich.table import Table

from vsqp_link.airframe import (
    OUTPUTS,
    Airframe,
)
from vsqp_link.cli._common import (
    _RATE_HZ,
    _advancing,
    _airframe,
    _cutoff,
    _fail,
    _figure_path,
    _fits_in_memory,
    _fmt,
    _in_range,
    _optional,
    _progress,
    _save_figure,
    _with_rate,
    _workers,
    _WorkersOption,
    err,
    out,
)
from vsqp_link.cli._paths import MCAP_LOG, output_file, output_folder
from vsqp_link.control import (
    ActuatorGain,
    ControllerKind,
)
from vsqp_link.errors import ConfigError
from vsqp_link.plant import ActuatorModel, ImuConfig

if TYPE_CHECKING:
    from vsqp_link.analysis.coupling import CouplingReport


def study_filtering(
    airframe: Annotated[Path | None, typer.Option("--airframe", "-a")] = None,
    cutoffs: Annotated[
        str, typer.Option(help="Comma-separated cut-offs [Hz]; 'none' = off.")
    ] = "5,10,20,50,none",
    workers: _WorkersOption = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """ANDI/INDI a_z peak on a unit yaw step, per filter form, cut-off and ANDI gain."""
    from vsqp_link.control import FilterForm
    from vsqp_link.studies import filtering_study

    af, _ = _airframe(airframe)
    cuts = [_cutoff(c.strip()) for c in cutoffs.split(",")]
    forms = tuple(FilterForm)
    gains = [gain for gain in ActuatorGain for _ in forms for _ in cuts]
    with _progress(quiet=as_json, thread=False) as bar:
        found = filtering_study(
            af,
            cuts,
            forms,
            laws=[{"andi_gain": gain} for gain in ActuatorGain],
            workers=_workers(workers),
            progress=_advancing(bar, "filter forms and cut-offs", len(gains)),
        )
    rows = list(zip(gains, found, strict=True))
    if as_json:
        print(
            json.dumps(
                {
                    "airframe": af.name,
                    "rows": [
                        {
                            "andi_gain": gain.value,
                            "form": r.form,
                            "cutoff_hz": r.cutoff_hz,
                            "indi_peak_az": r.indi_peak_az,
                            "andi_peak_az": r.andi_peak_az,
                            "ratio": r.ratio,
                        }
                        for gain, r in rows
                    ],
                }
            )
        )
        return
    table = Table(title="|ANDI/INDI| a_z peak: unit yaw step, perfect sensors, inner loop")
    for col in ("ANDI gain", "form", "cut-off Hz", "INDI a_z", "ANDI a_z", "ratio"):
        table.add_column(col, justify="right", no_wrap=True)
    for gain, r in rows:
        table.add_row(
            gain.value,
            r.form,
            _fmt(r.cutoff_hz, 1, "g"),
            f"{r.indi_peak_az:+.4f}",
            f"{r.andi_peak_az:+.5f}",
            f"{r.ratio:.3f}",
        )
    out.print(table)


def study_saturation(
    airframe: Annotated[Path | None, typer.Option("--airframe", "-a")] = None,
    amplitude: Annotated[
        float, typer.Option(help="Yaw step \\[rad/s^2].", callback=_in_range(-1e3, 1e3))
    ] = 2.5,
    workers: _WorkersOption = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """A yaw step that saturates the fast motors, WLS allocation weighted to a_z."""
    from vsqp_link.studies import ATTAIN_FRACTION, SATURATION_LAWS, saturation_study
    from vsqp_link.timeline import Step, Timeline

    af, _ = _airframe(airframe)
    seq = Timeline("yaw-step-saturating", 3.0, (Step("r_dot", amplitude, 1.0, 0.5),))
    with _progress(quiet=as_json, thread=False) as bar:
        r = saturation_study(
            af,
            seq,
            workers=_workers(workers),
            progress=_advancing(bar, "laws", len(SATURATION_LAWS)),
        )
    if as_json:
        print(
            json.dumps(
                {
                    "amplitude": r.amplitude,
                    "attainable": r.attainable,
                    "max_az_error": r.max_az_error,
                    "time_to_attain_s": r.time_to_attain_s,
                    "saturated_fraction": r.saturated_fraction,
                }
            )
        )
        return
    table = Table(
        title=f"yaw step {amplitude:+g} rad/s^2, WLS allocation; the motors allow "
        f"{r.attainable:+.3f} rad/s^2 at hover"
    )
    for col in (
        "controller",
        "max |a_z - demand| (m/s^2)",
        f"to {ATTAIN_FRACTION:.0%} of attainable r_dot (ms)",
        "ticks with a motor at a limit",
    ):
        table.add_column(col, justify="right")
    for k, v in r.max_az_error.items():
        attained = r.time_to_attain_s[k]
        table.add_row(
            k,
            f"{v:.2e}",
            _optional(None if attained is None else attained * 1e3, ".0f"),
            f"{r.saturated_fraction[k]:.0%}",
        )
    out.print(table)


def _parse_sweep(text: str) -> np.ndarray:
    """``e2/e1=LO:HI`` or ``e2/e1=LO:HI:POINTS`` into the ratios to sweep."""
    match = re.fullmatch(r"\s*e2/e1\s*=\s*([0-9.]+)\s*:\s*([0-9.]+)(?:\s*:\s*([0-9]+))?\s*", text)
    if not match:
        raise ConfigError(f"--sweep: expected e2/e1=LO:HI[:POINTS], e.g. e2/e1=1:10, got {text!r}")
    lo, hi = float(match.group(1)), float(match.group(2))
    points = int(match.group(3) or 19)
    if not (1.0 <= lo < hi) or points < 2:
        raise ConfigError(f"--sweep: need 1 <= LO < HI and at least 2 points, got {text!r}")
    return np.linspace(lo, hi, points)


def coupling(
    airframe: Annotated[Path | None, typer.Option("--airframe", "-a")] = None,
    rate: Annotated[
        float | None,
        typer.Option(
            help="Control rate [Hz] for --discrete (default: airframe's).", callback=_RATE_HZ
        ),
    ] = None,
    discrete: Annotated[
        bool, typer.Option("--discrete", help="The loop as implemented, with filters and delays.")
    ] = False,
    plot: Annotated[Path | None, typer.Option(help="Folder for Bode plots (PNG).")] = None,
    sweep: Annotated[
        str | None, typer.Option(help="Strongest INDI coupling over e2/e1=LO:HI[:POINTS].")
    ] = None,
    workers: _WorkersOption = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Closed-loop coupling of INDI, ANDI and LL-INDI, predicted from the airframe."""
    from vsqp_link.analysis.coupling import coupling_report

    af, _ = _airframe(airframe)
    if rate is not None:
        af = _with_rate(af, rate)
    if plot is not None:
        _figures_folder(plot, [airframe])
    if sweep is not None:
        _coupling_sweep(af, _parse_sweep(sweep), _workers(workers), plot, as_json)
        return
    report = coupling_report(af, discrete=discrete)
    if plot is not None:
        _coupling_figures(report, af, plot)
    if as_json:
        print(json.dumps(report.as_json()))
    else:
        _print_coupling(report, af, discrete)


def _figures_folder(plot: Path, read: list[Path | None]) -> None:
    """``--plot``: a folder for the figures, made (refused: a file name, a folder that
    cannot be made or would hold what the command reads)."""
    if plot.suffix.lower() in (".png", ".pdf", ".svg", ".jpg"):
        raise ConfigError(
            f"--plot: a folder for the figures (there are several), got the file name {plot}"
        )
    output_folder(plot, "--plot", read)
    try:
        plot.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--plot {plot}: cannot make it: {exc.strerror}") from None


def _coupling_sweep(
    af: Airframe, ratios: np.ndarray, workers: int, plot: Path | None, as_json: bool
) -> None:
    """``coupling --sweep``: INDI's strongest coupling as e2/e1 grows, on every core."""
    from vsqp_link.analysis.coupling import heterogeneity_sweep

    with _progress(quiet=as_json, thread=False) as bar:
        rows = heterogeneity_sweep(
            af, ratios, workers, _advancing(bar, "e2/e1 ratios", len(ratios))
        )
    if plot is not None:
        from vsqp_link.analysis import plots  # matplotlib only when plotting

        fig = plots.sweep(rows, f"{af.name}: strongest INDI coupling")
        err.print(f"figure written to {_save_figure(fig, plot / 'sweep.png', 110)}")
    if as_json:
        sweep = [{"ratio": r, **p.as_json()} for r, p in rows]
        print(json.dumps({"airframe": af.name, "sweep": sweep}))
        return
    table = Table(title=f"{af.name}: strongest INDI coupling as e2/e1 grows (e1 kept)")
    for col in ("e2/e1", "entry", "peak", "at (rad/s)", "closed form"):
        table.add_column(col, justify="right")
    for r, p in rows:
        table.add_row(
            f"{r:.2f}",
            "decoupled" if p.decoupled else f"{p.input} to {p.output}",
            f"{p.magnitude:.4g}",
            f"{p.frequency_rad_s:.2f}",
            _optional(p.predicted_magnitude, ".4g"),
        )
    out.print(table)


def _coupling_figures(report: CouplingReport, af: Airframe, plot: Path) -> None:
    """The Bode matrices of each loop, and INDI's diagonal between its first orders and
    its strongest coupling (the paper's Fig. 4 and 5), into ``plot``."""
    from vsqp_link.analysis import plots  # matplotlib only when plotting

    names: list[str] = []

    def save(fig: Any, name: str) -> None:
        _save_figure(fig, plot / name, 110)
        names.append(name)

    for name, loop in report.loops.items():
        save(plots.bode_matrix(loop, f"{name}: closed loop, {af.name}"), f"bode-{name}.png")
    strongest = report.strongest(ControllerKind.INDI)
    loop = report.loops[ControllerKind.INDI]
    j = OUTPUTS.index(strongest.input)
    band = next(
        b
        for b in report.bandwidths
        if b.controller == ControllerKind.INDI and b.output == strongest.input
    )
    title = f"INDI {strongest.input}: between first orders (paper Fig. 4)"
    fastest = band.fastest_actuator_rad_s
    fig4 = plots.diagonal_vs_first_orders(loop, j, band.slowest_actuator_rad_s, fastest, title)
    save(fig4, "fig4-diagonal.png")
    title = f"INDI {strongest.input} to {strongest.output} (paper Fig. 5)"
    save(plots.off_diagonal_peak(loop, strongest, title), "fig5-coupling.png")
    err.print(f"figures written to {plot}: {', '.join(names)}")


def _print_coupling(report: CouplingReport, af: Airframe, discrete: bool) -> None:
    """The off-diagonal peaks (against their closed forms), how many entries each law
    decouples, and the diagonal's bandwidths."""
    mode = f"discrete, {af.control_rate_hz:g} Hz" if discrete else "continuous"
    table = Table(title=f"{af.name}: off-diagonal peaks ({mode})")
    for col in ("controller", "input", "output", "peak", "at (rad/s)", "closed form", "at"):
        table.add_column(col, justify="right")
    for p in report.peaks:
        if p.decoupled:
            continue
        table.add_row(
            p.controller,
            p.input,
            p.output,
            f"{p.magnitude:.4g}",
            f"{p.frequency_rad_s:.2f}",
            _optional(p.predicted_magnitude, ".4g"),
            _optional(p.predicted_frequency_rad_s, ".2f"),
        )
    out.print(table)
    for name in dict.fromkeys(p.controller for p in report.peaks):
        n_dec = sum(1 for p in report.peaks if p.controller == name and p.decoupled)
        n_all = sum(1 for p in report.peaks if p.controller == name)
        out.print(f"{name}: {n_dec} of {n_all} off-diagonal entries decoupled (< 1e-9)")
    table = Table(title="diagonal: -3 dB bandwidth (rad/s)")
    for col in ("controller", "output", "bandwidth", "slowest", "fastest", "between (Fig. 4)"):
        table.add_column(col, justify="right")
    for b in report.bandwidths:
        between = (
            "-" if b.between_first_orders is None else ("yes" if b.between_first_orders else "no")
        )
        table.add_row(
            b.controller,
            b.output,
            _optional(b.bandwidth_rad_s, ".2f"),
            f"{b.slowest_actuator_rad_s:g}",
            f"{b.fastest_actuator_rad_s:g}",
            between,
        )
    out.print(table)


def montecarlo(
    parameter: Annotated[
        list[str] | None,
        typer.Option("--parameter", "-p", help="Uncertain: e1, e2, k1, k2, tau1, ...; repeat."),
    ] = None,
    uncertainty: Annotated[
        float,
        typer.Option(help="Relative, uniform +/- (0 to 1).", callback=_in_range(above=0, below=1)),
    ] = 0.25,
    n: Annotated[
        int,
        typer.Option("--n", help="Realisations.", callback=_in_range(1, 100_000_000)),
    ] = 500,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the draws.")] = 0,
    airframe: Annotated[Path | None, typer.Option("--airframe", "-a")] = None,
    plot: Annotated[Path | None, typer.Option(help="Envelope figure (PNG), like Fig. 8.")] = None,
    workers: _WorkersOption = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """ANDI with an uncertain actuator model inverted: yaw step, a_z peaks (Fig. 8)."""
    from vsqp_link.studies import UNIT_YAW_STEP, monte_carlo, monte_carlo_memory_bytes

    _fits_in_memory(f"--n {n}", monte_carlo_memory_bytes(n))
    af, _ = _airframe(airframe)
    names = [p for item in (parameter or ["e2"]) for p in item.split(",") if p.strip()]
    total = int(round(UNIT_YAW_STEP.duration_s * af.control_rate_hz))
    if plot is not None:
        _figure_path(plot, "--plot", [airframe])  # before the realisations, not after
    with _progress(quiet=as_json, thread=False) as bar:
        advance = _advancing(bar, f"{n} realisations", total * n)
        run = monte_carlo(af, names, uncertainty, n, seed, advance, _workers(workers))
    s = run.summary
    if plot is not None:
        from vsqp_link.analysis import plots  # matplotlib only when plotting

        fig = plots.envelope(
            run.t_s,
            run.indi_az,
            run.andi_nominal_az,
            run.andi_az,
            f"{af.name}: yaw step, {', '.join(names)} +/- {uncertainty:.0%}",
        )
        err.print(f"envelope drawn to {_save_figure(fig, plot, 110, '--plot', [airframe])}")
    if as_json:
        print(json.dumps(s.as_json()))
        return
    table = Table(
        title=f"{af.name}: {n} ANDI realisations, {', '.join(names)} +/- "
        f"{uncertainty:.0%} in the inversion, seed {seed}"
    )
    table.add_column("figure")
    table.add_column("peak a_z (m/s^2)", justify="right")
    table.add_row("INDI", f"{s.indi_peak_az:+.4f}")
    table.add_row("ANDI nominal", f"{s.andi_nominal_peak_az:+.4f}")
    table.add_row("ANDI worst realisation", f"{s.andi_worst_peak_az:+.4f}")
    for k, v in s.percentiles.items():
        table.add_row(f"ANDI |peak|, {k}", f"{v:.4f}")
    out.print(table)
    out.print(
        f"worst ANDI / INDI: {abs(s.andi_worst_peak_az) / abs(s.indi_peak_az):.2f}; "
        f"realisations worse than INDI: {s.fraction_worse_than_indi:.1%}"
    )


def motor_test(
    airframe: Annotated[Path | None, typer.Option("--airframe", "-a")] = None,
    out_path: Annotated[Path | None, typer.Option("--out", "-o", help="MCAP file.")] = None,
    actuators: Annotated[
        ActuatorModel, typer.Option(help="Motors: first-order or realistic.")
    ] = ActuatorModel.REALISTIC,
    noise_pprz: Annotated[
        float,
        typer.Option(help="Motor-speed sensor noise \\[pprz].", callback=_in_range(0, 1e4)),
    ] = 20.0,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the sensor noise.")] = 0,
) -> None:
    """A motor test bench: step commands of several magnitudes, the vehicle clamped."""
    from vsqp_link.hil.motorbench import MotorBench, motor_step_test
    from vsqp_link.hil.runs import BenchSession, default_log_path, run_bench

    af, af_text = _airframe(airframe)
    test = motor_step_test(af)
    path = output_file(
        out_path or default_log_path("motor-test"), "--out", MCAP_LOG, [airframe], make_folders=True
    )
    session = BenchSession(
        af, af_text, test, path, actuators, ImuConfig(motor_noise_pprz=noise_pprz, seed=seed)
    )
    result = run_bench(session, MotorBench(test))
    out.print(
        f"{test.duration_s:g} s of motor steps recorded to {result.log} "
        f"({result.messages} messages); identify with: vsqp-link logs identify "
        f"{result.log}"
    )
    if result.error is not None:
        _fail(result.error)
        raise typer.Exit(2)
