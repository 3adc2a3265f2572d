"""The compiled kernels, and the one-line error when they were not built.

``plant/_kernel.pyx`` steps the vehicles; ``control/_kernel.pyx`` runs a control tick;
``hil/_wire.pyx`` rounds what crosses the flight-controller interface to MAVLink's
single precision; ``analysis/_kernel.pyx`` keeps the step observer's statistics.
All are Cython, compiled by ``python -m pip install -e .`` (``setup.py``); there is no
slower fallback that could run unnoticed.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

import numpy as np

from vsqp_link.errors import BuildError

__all__ = ["KERNELS", "argument", "load", "load_all"]

KERNELS = (
    "vsqp_link.plant._kernel",
    "vsqp_link.control._kernel",
    "vsqp_link.hil._wire",
    "vsqp_link.analysis._kernel",
)


def load(name: str) -> ModuleType:
    """The compiled module ``name``; a :class:`BuildError` in one line when missing."""
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise BuildError(
            f"the compiled {name.split('.')[1]} kernel is missing ({exc}): rebuild with "
            "`python -m pip install -e .` (it needs a C compiler and the Python headers)"
        ) from None


def load_all() -> None:
    """Load every kernel: a command that writes a log calls it first, so that a kernel
    that was not built is said before anything is written."""
    for name in KERNELS:
        load(name)


def argument(x: Any, *shape: int, dtype: Any = float) -> np.ndarray:
    """``x`` as a kernel keeps it: broadcast to ``shape`` (when given), C-contiguous,
    its own writable copy (a kernel's typed attributes refuse read-only views)."""
    a = np.asarray(x, dtype=dtype)
    return np.array(np.broadcast_to(a, shape) if shape else a, dtype=dtype, order="C")
