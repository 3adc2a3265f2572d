"""Sweeps on every core: the same results as one worker, one progress count, errors
raised where the sweep was asked for."""

from __future__ import annotations

import gc
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from vsqp_link import studies
from vsqp_link import workers as pool
from vsqp_link.analysis.coupling import heterogeneity_sweep
from vsqp_link.cli import main
from vsqp_link.errors import ConfigError
from vsqp_link.hil.runs import _no_gc_pauses
from vsqp_link.studies import filtering_study, monte_carlo
from vsqp_link.workers import Shared, run, split


def _square(piece: int, count) -> tuple[int, int]:
    count(piece)
    return piece, os.getpid()


def _fails_on_three(piece: int, count) -> int:
    if piece == 3:
        raise ConfigError(f"piece {piece} is bad")
    return piece


def _held(piece: tuple[int, str, int], count) -> tuple[int, bool]:
    """Piece 0 holds its worker until every other piece has left its mark in the folder
    (or a minute has passed); the others leave their mark."""
    index, folder, n = piece
    if index == 0:
        deadline = time.monotonic() + 60
        while len(os.listdir(folder)) < n - 1 and time.monotonic() < deadline:
            time.sleep(0.005)
        return os.getpid(), len(os.listdir(folder)) == n - 1
    open(os.path.join(folder, str(index)), "w").close()
    return os.getpid(), True


def _fill(shared: Shared, piece: tuple[int, slice], count) -> int:
    """Piece ``i`` writes ``100 i + row`` into its columns of the shared array."""
    index, columns = piece
    shared.array[:, columns] = 100 * index + np.arange(len(shared.array))[:, None]
    return os.getpid()


def _fails_with(shared: Shared, piece: int, count) -> int:
    shared.array[:] = piece
    raise ConfigError(f"piece {piece} is bad")


def _slow(piece: float, count) -> float:
    time.sleep(piece)
    return piece


@pytest.mark.parametrize("n", [1, 2, 3, 7, 10])
@pytest.mark.parametrize("parts", [1, 2, 3, 4, 20])
def test_split_covers_the_range_once_in_order_nearly_equally(n, parts):
    ranges = split(n, parts)
    assert [i for r in ranges for i in r] == list(range(n))
    sizes = [len(r) for r in ranges]
    assert min(sizes) >= 1 and max(sizes) - min(sizes) <= 1
    assert len(ranges) == min(n, parts)


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_results_come_back_in_order_and_every_count_reaches_the_caller(workers):
    counted: list[int] = []
    pieces = list(range(1, 9))
    results = run(_square, pieces, workers, counted.append)
    assert [r for r, _ in results] == pieces
    assert sorted(counted) == pieces
    pids = {pid for _, pid in results}
    if workers == 1:
        assert pids == {os.getpid()}  # one worker: here, no process
    else:
        assert os.getpid() not in pids and len(pids) == workers


@pytest.mark.parametrize(("start", "n"), [("fork", 1), ("fork", 2), ("spawn", 2)])
def test_what_the_workers_write_into_a_shared_array_the_caller_reads(start, n, monkeypatch):
    # spawned workers (the other platforms') attach to a named segment, forked ones
    # inherit the mapping; one worker writes an ordinary array
    monkeypatch.setattr(pool, "_context", lambda: multiprocessing.get_context(start))
    pieces = [(i, slice(2 * i, 2 * i + 2)) for i in range(4)]
    with Shared((5, 8), n) as shared:
        named = shared._segment.name if shared._segment is not None else None
        pids = run(partial(_fill, shared), pieces, n)
        got = shared.result()
    expected = np.repeat(100 * np.arange(4), 2)[None, :] + np.arange(5)[:, None]
    np.testing.assert_array_equal(got, expected)
    assert (os.getpid() in pids) == (n == 1)
    assert (named is not None) == (start == "spawn")
    if named is not None:  # the segment is removed, its values kept
        assert not os.path.exists(f"/dev/shm/{named}")


def test_a_failed_spawned_sweep_raises_its_error_and_removes_its_segment(monkeypatch):
    monkeypatch.setattr(pool, "_context", lambda: multiprocessing.get_context("spawn"))
    with pytest.raises(ConfigError, match="piece . is bad"):
        with Shared((3, 3), 2) as shared:
            assert shared._segment is not None
            named = shared._segment.name
            run(partial(_fails_with, shared), [1, 2], 2)
    assert not os.path.exists(f"/dev/shm/{named}")


def test_a_worker_held_by_a_long_piece_leaves_the_others_to_the_rest(tmp_path):
    # pieces are handed out as workers finish: dealt out in turn, piece 0 would wait for
    # pieces dealt to its own worker after it (and time out)
    n = 9
    results = run(_held, [(i, str(tmp_path), n) for i in range(n)], 2)
    (held_by, all_done), *rest = results
    assert all_done
    assert {pid for pid, _ in rest} == {rest[0][0]} != {held_by}


def test_a_workers_error_is_raised_in_the_caller_with_its_message():
    with pytest.raises(ConfigError, match="piece 3 is bad") as info:
        run(_fails_on_three, [1, 2, 3, 4], 2)
    assert any("worker process" in note for note in info.value.__notes__)


def test_no_worker_outlives_the_sweep():
    before = set(_children())
    run(_square, list(range(6)), 3)
    assert set(_children()) <= before


def _real_time_run() -> None:
    with _no_gc_pauses(True):
        assert not gc.isenabled()


@pytest.mark.parametrize(
    "what", [lambda: run(_square, list(range(4)), 2), _real_time_run], ids=["pool", "real time"]
)
def test_a_pool_or_a_real_time_run_leaves_the_processs_frozen_objects_as_found(what):
    # the workers, and a run on the wall clock, freeze the caller's objects while they
    # run: a library's caller gets them back collectable, and the command line, which
    # froze its imports before, keeps them frozen
    gc.unfreeze()
    what()
    assert gc.get_freeze_count() == 0 and gc.isenabled()
    gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        what()
        assert gc.get_freeze_count() >= frozen > 0 and gc.isenabled()
    finally:
        gc.unfreeze()


def _python(code: str) -> list[str]:
    """What ``code`` prints, run by a Python of its own, split into words."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_the_command_lines_imports_are_frozen_before_it_runs():
    code = (
        "import gc, sys\n"
        "sys.argv = ['vsqp-link', '--version']\n"
        "from vsqp_link._entry import entry\n"
        "try:\n"
        "    entry()\n"
        "finally:\n"
        "    print(gc.get_freeze_count(), gc.isenabled())\n"
    )
    frozen, enabled = _python(code)[-2:]
    assert int(frozen) > 10_000 and enabled == "True"  # (the imports: some 90,000 objects)


def _counting_collections(folder: Path) -> str:
    """The start of a program that can import ``large_module`` (50,000 lists, which the
    collector tracks) from ``folder``, ``imported`` imported, and counts the collections
    from then on in ``collections``."""
    (folder / "large_module.py").write_text("kept = [[i] for i in range(50_000)]\n")
    return (
        "import gc, sys\n"
        "from vsqp_link._imports import imported\n"
        f"sys.path.insert(0, {str(folder)!r})\n"
        "gc.collect()\n"
        "collections = []\n"
        "gc.callbacks.append(lambda phase, info: collections.append(info['generation']))\n"
    )


@pytest.mark.parametrize(
    "before, after",
    [
        ("gc.freeze()", "frozen"),  # the command line's process: it froze its imports
        ("", "collectable"),  # a library's caller: its objects stay collectable
        ("gc.disable()", "as it was"),  # a real-time run's loop: nothing changed
    ],
)
def test_a_large_import_runs_no_collection(tmp_path, before, after):
    code = _counting_collections(tmp_path) + (
        f"{before}\n"
        "frozen = gc.get_freeze_count()\n"
        "module = imported('large_module')\n"
        "again = imported('large_module')\n"
        "print(len(collections), gc.get_freeze_count() - frozen, gc.isenabled(),\n"
        "      module is again is sys.modules['large_module'], len(module.kept))\n"
    )
    ran, newly_frozen, enabled, same, kept = _python(code)
    assert int(ran) == 0 and same == "True" and int(kept) == 50_000
    if after == "frozen":  # the module's lists frozen with it, the collector back on
        assert int(newly_frozen) >= 50_000 and enabled == "True"
    elif after == "collectable":
        assert int(newly_frozen) == 0 and enabled == "True"
    else:
        assert int(newly_frozen) == 0 and enabled == "False"


def test_a_plain_import_of_the_same_module_collects_as_it_goes(tmp_path):
    # what the test above holds to zero: without imported(), the same import collects
    code = _counting_collections(tmp_path) + "import large_module\nprint(len(collections))\n"
    (ran,) = _python(code)
    assert int(ran) > 0


def _children() -> list[int]:
    path = f"/proc/{os.getpid()}/task/{os.getpid()}/children"
    with open(path) as f:
        return [int(p) for p in f.read().split()]


def test_monte_carlo_on_any_number_of_workers_and_batches_is_one_batchs(vsqp, monkeypatch):
    one = monte_carlo(vsqp, ["e2", "k1"], 0.3, n=23, seed=4, workers=1)
    monkeypatch.setattr(studies, "MONTE_CARLO_LANES", 23)  # every realisation in one batch
    whole = monte_carlo(vsqp, ["e2", "k1"], 0.3, n=23, seed=4, workers=1)
    monkeypatch.setattr(studies, "MONTE_CARLO_LANES", 4)  # batches of 4 at most
    for workers in (1, 2, 3):
        split_run = monte_carlo(vsqp, ["e2", "k1"], 0.3, n=23, seed=4, workers=workers)
        for other in (one, whole):
            assert split_run.summary == other.summary
            np.testing.assert_array_equal(split_run.andi_az, other.andi_az)
            np.testing.assert_array_equal(split_run.indi_az, other.indi_az)
            np.testing.assert_array_equal(split_run.t_s, other.t_s)


def test_monte_carlo_counts_every_realisation_tick_once(vsqp, monkeypatch):
    monkeypatch.setattr(studies, "MONTE_CARLO_LANES", 5)
    counted: list[int] = []
    monte_carlo(vsqp, ["e2"], n=12, workers=2, progress=counted.append)
    ticks = round(studies.UNIT_YAW_STEP.duration_s * vsqp.control_rate_hz)
    # the bridge counts every 100 ticks: each batch's whole hundreds, times its lanes
    assert sum(counted) == 12 * (ticks // 100) * 100


def test_sweeps_and_studies_on_two_workers_equal_one(vsqp):
    ratios = np.linspace(1.0, 8.0, 5)
    assert heterogeneity_sweep(vsqp, ratios, 2) == heterogeneity_sweep(vsqp, ratios, 1)
    laws = ({}, {"andi_gain": "fixed"})
    assert filtering_study(vsqp, (10.0, None), laws=laws, workers=2) == filtering_study(
        vsqp, (10.0, None), laws=laws, workers=1
    )


@pytest.mark.parametrize(
    "argv",
    [
        ["montecarlo", "--n", "30", "--json"],
        ["coupling", "--sweep", "e2/e1=1:5:6", "--json"],
        ["study", "filtering", "--cutoffs", "10,none", "--json"],
        ["study", "saturation", "--json"],
    ],
    ids=["montecarlo", "coupling-sweep", "study-filtering", "study-saturation"],
)
def test_the_commands_json_is_the_same_on_one_worker_and_on_three(argv, capsys):
    outputs = []
    for workers in ("1", "3"):
        assert main([*argv, "--workers", workers]) == 0
        outputs.append(json.loads(capsys.readouterr().out))
    assert outputs[0] == outputs[1]


def test_no_workers_is_one_line_and_exit_code_2(capsys):
    assert main(["montecarlo", "--n", "3", "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert "must be at least 1" in err and "Traceback" not in err


def test_ctrl_c_stops_the_workers_and_ends_in_130():
    # a sweep long enough to be interrupted while the workers fly it
    proc = subprocess.Popen(
        [sys.executable, "-m", "vsqp_link", "montecarlo", "--n", "400000", "--workers", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # a group of its own, as a terminal's command has
    )
    # the workers are the command's children: wait until both run, as /proc says
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as f:
                workers = [int(p) for p in f.read().split()]
        except FileNotFoundError:
            break
        if len(workers) == 2:
            break
        time.sleep(0.02)
    assert len(workers) == 2, proc.communicate(timeout=60)
    os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the terminal signals the whole group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err, err[-2000:]
    for pid in workers:  # gone, not orphaned
        assert not os.path.exists(f"/proc/{pid}") or _zombie_or_gone(pid)


def _zombie_or_gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] in ("Z", "X")
    except FileNotFoundError:
        return True


def test_a_parallel_command_writes_nothing_on_stderr():
    # a worker ended while it closed its pipe printed a traceback (the caller's SIGTERM
    # handler, inherited): the workers are now joined, and their signals their own
    for _ in range(3):
        done = subprocess.run(
            [sys.executable, "-m", "vsqp_link", "montecarlo", "--n", "50", "-j", "2", "--json"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 0 and done.stderr == "", done.stderr[-2000:]
