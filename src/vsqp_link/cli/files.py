"""The commands on files: ``airframe show``, ``sequence list``, ``check`` and ``show``,
``layout``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table
from rich.text import Text

from vsqp_link.airframe import (
    OUTPUTS,
)
from vsqp_link.cli._common import (
    _airframe,
    _count,
    _figure_path,
    _kinds,
    _print_timeline,
    _save_figure,
    out,
)
from vsqp_link.cli._paths import JSON_TEXT, PARAMS_FILE, output_file, write_output
from vsqp_link.plans import BUILTIN_PLANS, plan_to_toml, resolve_plan
from vsqp_link.usertext import shown


def airframe_show(
    file: Annotated[Path | None, typer.Argument(help="Airframe TOML (default: VSQP).")] = None,
    as_json: Annotated[bool, typer.Option("--json")] = False,
) -> None:
    """Print the airframe, its effectiveness matrices, eps_y and hover trim."""
    af, _ = _airframe(file)
    names = [m.name for m in af.motors]
    if as_json:
        print(
            json.dumps(
                {
                    "name": af.name,
                    "mass_kg": af.mass_kg,
                    "inertia_kg_m2": af.inertia_kg_m2.tolist(),
                    "motors": names,
                    "outputs": list(OUTPUTS),
                    "F_u": af.F_u.tolist(),
                    "F_udot": af.F_udot.tolist(),
                    "eps_u": af.eps_u.tolist(),
                    "eps_y": af.eps_y.tolist(),
                    "hover_trim_pprz": af.hover_trim.tolist(),
                }
            )
        )
        return
    out.print(Text.assemble((shown(af.name), "bold"), "  ", shown(af.description)))
    out.print(
        f"mass {af.mass_kg:g} kg, inertia {af.inertia_kg_m2.tolist()} kg m^2, "
        f"control rate {af.control_rate_hz:g} Hz"
    )
    for title, matrix, fmt in (("F_u", af.F_u, "{:+.4e}"), ("F_udot", af.F_udot, "{:+.4e}")):
        table = Table(title=f"{title} (rows: outputs, columns: motors)")
        table.add_column("output")
        for n in names:
            table.add_column(n, justify="right")
        for name, row in zip(OUTPUTS, matrix, strict=True):
            table.add_row(name, *(fmt.format(v) for v in row))
        out.print(table)
    table = Table(title="motors")
    for col in ("motor", "eps_u (rad/s)", "hover trim (pprz)", "range (pprz)"):
        table.add_column(col, justify="right")
    for m, e, u in zip(af.motors, af.eps_u, af.hover_trim, strict=True):
        table.add_row(m.name, f"{e:g}", f"{u:.0f}", f"{m.min_pprz:g}..{m.max_pprz:g}")
    out.print(table)
    out.print(
        "eps_y (rad/s): " + ", ".join(f"{n} {e:g}" for n, e in zip(OUTPUTS, af.eps_y, strict=True))
    )


def sequence_list() -> None:
    """The built-in sequences (`vsqp-link sequence show NAME` prints one)."""
    table = Table()
    for col in ("name", "runs", "duration (s)", "segments", "description"):
        table.add_column(col)
    for p in BUILTIN_PLANS.all():
        segments = "; ".join(
            f"{s.kind.value}" + (f" {s.axis} {s.amplitude:+g}" if s.axis else "")
            for s in p.segments[:4]
        ) + (" ..." if len(p.segments) > 4 else "")
        runs = p.runs()
        total = sum(seq.duration_s for _, seq in runs)
        table.add_row(p.name, str(len(runs)), f"{total:g}", segments, p.description)
    out.print(table)


def sequence_check(
    file: Annotated[str, typer.Argument(help="Sequence file (or a built-in name).")],
    airframe: Annotated[
        Path | None, typer.Option("--airframe", "-a", help="Check amplitudes against it.")
    ] = None,
) -> None:
    """Validate a sequence file: every error names the file, line and key."""
    af, _ = _airframe(airframe)
    plan = resolve_plan(file, af)
    runs = plan.runs()
    if plan.flies_px4:
        from vsqp_link.hil.offboard import check_px4_sequence

        for _, seq in runs:
            check_px4_sequence(seq)
    total = sum(seq.duration_s for _, seq in runs)
    out.print(
        f"{file}: ok: {plan.name}, {_count(len(plan.segments), 'segment')} x "
        f"{_count(plan.repetitions, 'repetition')}, {_count(len(runs), 'run')}, {total:g} s"
    )


def sequence_show(
    file: Annotated[str, typer.Argument(help="Sequence file or built-in name.")],
    controller: Annotated[
        list[str] | None, typer.Option("--controller", "-c", help="Override the laws.")
    ] = None,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Draw the references over time (PNG).")
    ] = None,
    airframe: Annotated[Path | None, typer.Option("--airframe", "-a")] = None,
    toml: Annotated[bool, typer.Option("--toml", help="Print the sequence as TOML.")] = False,
) -> None:
    """The timeline as a table: segment, axis, start, duration, amplitude, controller."""
    af, _ = _airframe(airframe)
    plan = resolve_plan(file, af)
    kinds = _kinds(controller) if controller else None
    if plot is not None:  # before drawing
        _figure_path(plot, "--plot", [Path(file), airframe])
    if toml:
        print(plan_to_toml(plan), end="")
        return
    _print_timeline(plan, kinds)
    if plot is not None:
        from vsqp_link.analysis.plots import reference_figure

        figure = reference_figure(plan.runs(kinds), af)
        written = _save_figure(figure, plot, 120, "--plot", [Path(file), airframe])
        out.print(f"references drawn to {written}")


def airframe_px4_params(
    file: Annotated[Path | None, typer.Argument(help="Airframe TOML (default: VSQP).")] = None,
    output: Annotated[
        Path | None, typer.Option("--output", "-o", help="Write here (default: stdout).")
    ] = None,
    target: Annotated[
        str, typer.Option(help="sitl (PWM_MAIN_FUNCn outputs) or hitl (HIL_ACT_FUNCn).")
    ] = "sitl",
) -> None:
    """The airframe as PX4 v1.16 parameters, a QGroundControl .params file.

    Its control allocation, outputs and gains; load it with `vsqp-link param load`."""
    from vsqp_link.px4_params import px4_parameters, write_params

    af, _ = _airframe(file)
    if output is not None:
        output_file(output, "--output", PARAMS_FILE, [file])
    text = write_params(
        px4_parameters(af, target),
        f"vsqp-link airframe px4-params: airframe {af.name} ({file or 'built-in'}), {target}",
    )
    if output is None:
        print(text, end="")
        return
    write_output(output, text.encode("utf-8"), "--output")
    out.print(f"wrote {output}")


def layout_command(
    output: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Layout file to write (default: print it)."),
    ] = None,
    airframe: Annotated[
        Path | None, typer.Option("--airframe", "-a", help="Airframe TOML (default: VSQP).")
    ] = None,
) -> None:
    """Write the Foxglove layout of the paper's views (live view and recorded logs).

    In Foxglove: Layouts > Import from file; then open a log, or Open connection >
    Foxglove WebSocket on the address of `vsqp-link hil --live`.
    """
    from vsqp_link.logs.layout import layout

    af, _ = _airframe(airframe)
    if output is not None:
        output_file(output, "--out", JSON_TEXT, [airframe])
    text = json.dumps(layout(af.n_actuators), indent=2) + "\n"
    if output is None:
        print(text, end="")
        return
    write_output(output, text.encode("utf-8"), "--out")
    out.print(f"wrote {output}: open it in Foxglove with Layouts > Import from file")
