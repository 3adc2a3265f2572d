"""Find the benchmarks: ``benchmarks/`` of the source checkout the package is installed
from (``pip install -e .``)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

from vsqp_link.errors import ConfigError


def load_benchmarks() -> ModuleType:
    here = Path(__file__).resolve().parent
    for folder in (here.parent / "benchmarks",):
        main = folder / "bench_loop.py"
        if main.is_file():
            spec = importlib.util.spec_from_file_location("vsqp_link_benchmarks", main)
            assert spec is not None and spec.loader is not None
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            return module
    raise ConfigError("benchmarks not found: run from a source checkout (pip install -e .)")
