"""Shared fixtures: the standard airframe, the standard runs, the loopback references
of the HIL tests (helpers the tests share are in ``helpers.py``)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from helpers import commands, fly
from hypothesis import settings

from vsqp_link.airframe import Airframe, default_airframe
from vsqp_link.cli import main
from vsqp_link.control import ControllerConfig, ControllerKind, LawConfig
from vsqp_link.plans import builtin_timeline

# Property tests draw the same examples on every machine, so CI is reproducible; set
# HYPOTHESIS_PROFILE=explore to search afresh.
settings.register_profile("default", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

_SLOW = ("realtime", "interop", "packaging")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A test that keeps the wall clock, runs another implementation or builds the wheel
    is slow too (``-m "not slow"`` leaves them out); those that keep the wall clock run
    one after another on one worker, so none is another's load."""
    for item in items:
        if any(item.get_closest_marker(m) for m in _SLOW):
            item.add_marker(pytest.mark.slow)
        if item.get_closest_marker("realtime"):
            item.add_marker(pytest.mark.xdist_group("wall-clock"))


def pytest_report_header() -> str:
    import vsqp_link

    return f"vsqp_link under test: {os.path.dirname(vsqp_link.__file__)}"


@pytest.fixture(scope="session")
def vsqp() -> Airframe:
    return default_airframe()


@pytest.fixture(scope="session")
def paper_runs(vsqp):
    """The built-in yaw and roll steps for each law, nominal plant, default settings."""
    runs = {}
    for seq in ("yaw-step", "roll-step"):
        for kind in ControllerKind:
            outcome, _ = fly(vsqp, ControllerConfig(LawConfig(kind=kind)), builtin_timeline(seq))
            runs[seq, kind] = outcome.steps[0]
    return runs


@pytest.fixture(scope="session")
def loopback_indi_peak_az() -> float:
    """INDI's ``peak_az`` on the built-in yaw step, flown in-process (the reference a
    HIL run against ``vsqp-link fc`` should reproduce)."""
    from vsqp_link.studies import fly

    airframe = default_airframe()
    config = ControllerConfig(LawConfig(kind=ControllerKind.INDI))
    peak, _ = fly(airframe, config, builtin_timeline("yaw-step"))
    assert peak > 0.01  # INDI's coupling, clearly there
    return peak


@pytest.fixture(scope="session")
def loopback_indi(tmp_path_factory) -> tuple[list[dict], np.ndarray]:
    """The results and the actuator commands of ``vsqp-link hil --controller indi``
    in-process: what a lockstep HIL run against ``vsqp-link fc`` must give, lost or
    corrupted frames or not."""
    import contextlib
    import io

    log = tmp_path_factory.mktemp("loopback") / "indi.mcap"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["hil", "--controller", "indi", "--json", "--out", str(log)])
    assert code == 0
    return json.loads(out.getvalue())["results"], commands(log)
