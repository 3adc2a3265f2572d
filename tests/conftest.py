"""Shared fixtures: the standard airframe and the standard runs."""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

from vsqp_link.airframe import Airframe, default_airframe
from vsqp_link.control import ControllerConfig, ControllerKind, LawConfig, PipelineConfig
from vsqp_link.control.outer import OuterLoopConfig
from vsqp_link.hil.bridge import Bridge
from vsqp_link.hil.loopback import LoopbackFlightController
from vsqp_link.hil.trace import Trace
from vsqp_link.sequences import BUILTIN_SEQUENCES, Sequence

INNER_ONLY = OuterLoopConfig(attitude=False, altitude=False)

# Property tests draw the same examples on every machine, so CI is reproducible; set
# HYPOTHESIS_PROFILE=explore to search afresh.
settings.register_profile("default", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


@pytest.fixture(scope="session")
def vsqp() -> Airframe:
    return default_airframe()


def fly(airframe: Airframe, config: ControllerConfig, sequence: Sequence, **bridge_kwargs):
    """Fly one law, return (outcome, trace)."""
    trace = Trace()
    bridge = Bridge(airframe, sinks=[trace], **bridge_kwargs)
    fc = LoopbackFlightController(airframe, {config.kind: config})
    outcome = bridge.fly(fc, config.kind, sequence)
    return outcome, trace


@pytest.fixture(scope="session")
def paper_runs(vsqp):
    """The built-in yaw and roll steps for each law, nominal plant, default settings."""
    runs = {}
    for seq in ("yaw-step", "roll-step"):
        for kind in ControllerKind:
            outcome, _ = fly(vsqp, ControllerConfig(LawConfig(kind=kind)), BUILTIN_SEQUENCES[seq])
            runs[seq, kind] = outcome.steps[0]
    return runs


def ideal_inner_loop(kind: ControllerKind, **law) -> ControllerConfig:
    """Inner loop only, no filter, complementary pipeline (exact with perfect sensors)."""
    pipeline = PipelineConfig(cutoff_hz=None)
    return ControllerConfig(LawConfig(kind=kind, pipeline=pipeline, **law), INNER_ONLY)


def isa_pressure_hpa(altitude_m):
    """The ISA troposphere from its physical constants (not the code's rounded ones)."""
    p0, t0, lapse = 1013.25, 288.15, 0.0065
    g, molar, r = 9.80665, 0.0289644, 8.3144598
    return p0 * (1.0 - lapse * altitude_m / t0) ** (g * molar / (r * lapse))
