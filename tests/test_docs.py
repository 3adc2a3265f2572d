"""The figures the README and the docs state, made by the commands that print them, and
the docs' tables held against what the code records.

Each figure is read from the command's own output as the command prints it (its table,
its summary line), rounded to the digits the README gives it, and the README's text must
be that: a README figure the command no longer prints fails here."""

from __future__ import annotations

import dataclasses
import enum
import json
import re
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

import pytest
from helpers import run_cli

from vsqp_link.logs.schemas import CDR_TOPICS, TOPICS

ROOT = Path(__file__).parents[1]
README = (ROOT / "README.md").read_text()


def _computed(first_cell: str) -> tuple[str, str]:
    """The (figure, where) cells of the README's "What it computes" row ``first_cell``."""
    section = README[README.index("## What it computes") :]
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0] == first_cell:
            return cells[1], cells[2]
    raise AssertionError(f"no row {first_cell!r} in the README's table")


def _command(where: str) -> list[str]:
    """The arguments of the command a row names (`vsqp-link ...`)."""
    match = re.fullmatch(r"`vsqp-link ([^`]*)`", where)
    assert match, where
    return match.group(1).split()


def _rounded(printed: str, places: int) -> str:
    """A printed figure to ``places`` decimals, as a person rounds the printed digits."""
    quantum = Decimal(1).scaleb(-places)
    text = str(Decimal(printed).quantize(quantum, rounding=ROUND_HALF_UP))
    return ("+" + text) if printed.startswith("+") else text


def _rows(out: str) -> list[list[str]]:
    """The body rows of the tables in a command's output, as cells."""
    return [
        [c.strip() for c in line.strip().strip("│").split("│")]
        for line in out.splitlines()
        if line.startswith("│")
    ]


@pytest.fixture
def wide(monkeypatch):
    """A terminal wide enough for every table uncut (the console the commands print
    on, writing to the captured standard output)."""
    from rich.console import Console

    from vsqp_link.cli import _common, analyses, hil

    console = Console(width=200)
    for module in (_common, analyses, hil):
        monkeypatch.setattr(module, "out", console)


def test_the_monte_carlo_figure_is_what_montecarlo_prints(capsys, wide):
    figure, where = _computed("ANDI worst / INDI peak a_z, e2 uncertain in the inversion")
    argv = _command(where)
    assert argv == ["montecarlo"]
    at25, at5, n = re.fullmatch(
        r"(\S+) at 25 %, (\S+) at 5 % \((\d+) realisations\)", figure
    ).groups()  # type: ignore[union-attr]
    printed = {}
    for pct, extra in ((25, []), (5, ["--uncertainty", "0.05"])):
        code, out, err = run_cli(capsys, *argv, *extra)
        assert code == 0, err
        # the documented command's own conditions: 500 realisations, e2 at 25 % or 5 %
        assert f"{n} ANDI realisations, e2 +/- {pct}% in the inversion" in " ".join(out.split())
        printed[pct] = re.search(r"worst ANDI / INDI: (\S+);", out).group(1)  # type: ignore[union-attr]
    assert (at25, at5) == (printed[25], printed[5])


def test_the_monte_carlo_table_of_the_analysis_notes_is_what_montecarlo_prints(capsys, wide):
    text = (ROOT / "docs" / "analysis.md").read_text()
    for pct, extra in ((5, ["--uncertainty", "0.05"]), (25, [])):
        code, out, err = run_cli(capsys, "montecarlo", *extra)
        assert code == 0, err
        cells = {row[0]: row[1] for row in _rows(out) if len(row) == 2}
        ratio, worse = re.search(
            r"worst ANDI / INDI: (\S+); realisations worse than INDI: (\S+)%", out
        ).groups()  # type: ignore[union-attr]
        worse = "0" if Decimal(worse) == 0 else worse  # (the notes write 0 %, not 0.0 %)
        peaks = [cells[k].lstrip("+") for k in ("INDI", "ANDI nominal", "ANDI worst realisation")]
        want = f"| {pct} % | {' | '.join(peaks)} | {ratio} | {worse} % |"
        assert want in text, want


def test_the_quick_start_table_is_what_hil_prints(capsys, wide, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # `vsqp-link hil` as the README runs it: logs/ here
    block = README[README.index("and prints:") :].split("```")[1]
    code, out, err = run_cli(capsys, "hil")
    assert code == 0, err
    (log,) = (tmp_path / "logs").iterdir()
    assert re.fullmatch(r"yaw-step-\d{8}-\d{6}\.mcap", log.name)  # logs/yaw-step-<time>.mcap
    readme_rows = [line.split() for line in block.strip().splitlines()[2:]]
    assert readme_rows == _rows(out)[: len(readme_rows)]
    assert len(readme_rows) == 3


def test_the_yaw_and_roll_step_figures_are_what_hil_prints(capsys, wide, tmp_path):
    figure, where = _computed("yaw-step")
    code, out, err = run_cli(capsys, *_command(where), "--out", str(tmp_path / "y.mcap"))
    assert code == 0, err
    rows = {r[0]: r for r in _rows(out)}
    rises = [Decimal(rows[c][3]) for c in ("andi", "indi", "ll-indi")]
    ratios = {rows[c][5] for c in ("andi", "ll-indi")}
    assert len(ratios) == 1
    assert figure == (
        f"INDI peak a_z {_rounded(rows['indi'][4], 3)} m/s^2; ANDI and LL-INDI below 1e-5 "
        f"(ratio {ratios.pop()}); rise times {_rounded(str(min(rises)), 0)} to "
        f"{_rounded(str(max(rises)), 0)} ms"
    )
    code, out, _ = run_cli(capsys, "hil", "--json", "--out", str(tmp_path / "j.mcap"))
    peaks = {r["controller"]: r["peak_az"] for r in json.loads(out)["results"]}
    assert abs(peaks["andi"]) < 1e-5 and abs(peaks["ll-indi"]) < 1e-5

    figure, where = _computed("roll-step")
    code, out, err = run_cli(capsys, *_command(where), "--out", str(tmp_path / "r.mcap"))
    assert code == 0, err
    rows = {r[0]: r for r in _rows(out)}
    andi, indi, ll = (rows[c][3] for c in ("andi", "indi", "ll-indi"))
    times = Decimal(ll) / Decimal(andi)
    assert figure == (
        f"rise time ANDI {andi} ms, INDI {indi} ms, LL-INDI {ll} ms "
        f"({_rounded(str(times), 2)} times ANDI's)"
    )


def test_the_filtering_study_figures_are_what_study_filtering_prints(capsys, wide):
    synchronous, where = _computed("ANDI/INDI a_z peak, synchronous filter")
    complementary, where_too = _computed("same, complementary filter")
    assert where == where_too
    code, out, err = run_cli(capsys, *_command(where))
    assert code == 0, err
    ratio = {(r[0], r[1], r[2]): r[5] for r in _rows(out) if len(r) == 6}
    cuts = ("5", "10", "20", "50")
    assert synchronous == (
        ", ".join(_rounded(ratio["zoh", "synchronous", c], 2) for c in cuts)
        + f" at {', '.join(cuts)} Hz"
    )
    zoh = {ratio["zoh", "complementary", c] for c in (*cuts, "-")}
    continuous = {ratio["continuous", "complementary", c] for c in (*cuts, "-")}
    assert len(zoh) == len(continuous) == 1
    assert complementary == (
        f"{zoh.pop()} ({continuous.pop()} with the paper's literal continuous gain)"
    )


def test_the_coupling_figures_are_what_coupling_prints(capsys, wide):
    for first, places in (
        ("INDI coupling peak, yaw to a_z", None),
        ("same, the discrete loop as implemented", (3, 1)),
    ):
        figure, where = _computed(first)
        code, out, err = run_cli(capsys, *_command(where))
        assert code == 0, err
        (row,) = [r for r in _rows(out) if r[:3] == ["indi", "r_dot", "a_z"]]
        peak, at = row[3], row[4]
        if places is not None:
            peak, at = _rounded(peak, places[0]), _rounded(at, places[1])
        assert figure.startswith(f"{peak} at {at} rad/s"), (figure, peak, at)
    figure, where = _computed("strongest INDI coupling at e2/e1 = 2, 5, 10")
    code, out, err = run_cli(capsys, *_command(where))
    assert code == 0, err
    peaks = {r[0]: r[2] for r in _rows(out) if len(r) == 5}
    assert figure == ", ".join(_rounded(peaks[k], 2) for k in ("2.00", "5.00", "10.00"))


def test_the_saturation_figures_are_what_study_saturation_prints(capsys, wide):
    figure, where = _computed("saturating yaw step (2.5 rad/s^2), WLS")
    code, out, err = run_cli(capsys, *_command(where))
    assert code == 0, err
    rows = {r[0]: r for r in _rows(out) if len(r) == 4}

    def short(printed: str) -> str:  # 9.61e-06 as the README writes it: 9.6e-6
        mantissa, exponent = printed.split("e")
        if int(exponent) >= -2:
            return _rounded(str(Decimal(printed)), 3)
        return f"{_rounded(mantissa, 1)}e{int(exponent)}"

    errors = {k: short(rows[k][1]) for k in ("andi", "indi", "ll-indi")}
    times = ", ".join(rows[k][2] for k in ("andi", "indi", "ll-indi"))
    assert figure == (
        f"max abs(a_z - demand) ANDI {errors['andi']}, INDI {errors['indi']}, LL-INDI "
        f"{errors['ll-indi']} m/s^2; 95 % of the attainable yaw in {times} ms"
    )


def test_the_logs_channel_table_lists_every_channel_a_log_can_have():
    """docs/logs.md's table of topics: every channel the recorder declares (the JSON ones
    and the CDR ones), each once."""
    text = (ROOT / "docs" / "logs.md").read_text()
    table = text[text.index("| topic | schema | rate | what |") : text.index("Metadata records:")]
    listed = re.findall(r"^\| `(/[\w/]+)` \| `([^`]+)`", table, flags=re.M)
    assert sorted(t for t, _ in listed) == sorted({**TOPICS, **CDR_TOPICS})
    assert {t: s for t, s in listed} == {**TOPICS, **CDR_TOPICS}


def test_the_api_reference_refuses_a_docstring_that_leaves_a_parameter_out():
    """``docs/api/conf.py``'s check, on docstrings as napoleon writes them for Sphinx: a
    function names every parameter of its signature under Parameters, a dataclass every
    field under Attributes, an enum is exempt (``.ci/run`` builds the reference with
    warnings as errors)."""
    pytest.importorskip("sphinx")
    import importlib.util
    import inspect

    from sphinx.ext.napoleon import Config
    from sphinx.ext.napoleon.docstring import NumpyDocstring

    conf = Path(__file__).resolve().parents[1] / "docs" / "api" / "conf.py"
    spec = importlib.util.spec_from_file_location("vsqp_api_conf", conf)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)

    def fly(airframe, law, seconds=1.0, *rest, **options):
        """Fly.

        Parameters
        ----------
        airframe, law : str
            What flies.
        """

    lines = NumpyDocstring(inspect.cleandoc(fly.__doc__), Config(napoleon_use_param=True)).lines()
    assert module._documented(lines) == {"airframe", "law"}
    assert module._parameters(fly) == ["airframe", "law", "seconds"]
    warned: list[str] = []
    module._log = type("Log", (), {"warning": staticmethod(warned.append)})()
    module._check_parameters(None, "function", "x.fly", fly, None, lines)
    assert warned == ["x.fly: parameters not in its docstring: seconds"]
    warned.clear()
    fly.__doc__ = fly.__doc__.replace("airframe, law : str", "airframe, law, seconds : str")
    lines = NumpyDocstring(inspect.cleandoc(fly.__doc__), Config(napoleon_use_param=True)).lines()
    module._check_parameters(None, "function", "x.fly", fly, None, lines)
    assert warned == []

    def land(height_m):
        """Land, from a docstring with no Parameters section at all."""

    lines = NumpyDocstring(inspect.cleandoc(land.__doc__), Config(napoleon_use_param=True)).lines()
    module._check_parameters(None, "function", "x.land", land, None, lines)
    assert warned == ["x.land: parameters not in its docstring: height_m"]
    warned.clear()

    @dataclasses.dataclass
    class Hold:
        """A hold.

        Attributes
        ----------
        start_s, duration_s : float
            When.
        """

        start_s: float
        duration_s: float
        height_m: float = 0.0

    lines = NumpyDocstring(inspect.cleandoc(Hold.__doc__), Config(napoleon_use_param=True)).lines()
    module._check_parameters(None, "class", "x.Hold", Hold, None, lines)
    assert warned == ["x.Hold: parameters not in its docstring: height_m"]
    warned.clear()

    class Gear(enum.Enum):
        """An enum: its signature is the enum machinery's, its members are its doc."""

        UP = "up"

    module._check_parameters(None, "class", "x.Gear", Gear, None, ["An enum."])
    assert warned == []
