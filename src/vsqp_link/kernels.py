"""The compiled kernels, and the one-line error when they were not built.

``plant/_kernel.pyx`` steps the vehicles; ``control/_kernel.pyx`` runs a control tick;
``_wire.pyx`` rounds what crosses the flight-controller interface to MAVLink's
single precision and packs the log's messages (at the package's root: ``hil`` and
``logs`` both use it); ``analysis/_kernel.pyx`` keeps the step observer's statistics;
``hil/_crossing.pyx`` runs a tick of loopback in one call. Each has a stub (``.pyi``)
beside it, held to the compiled module by ``tests/test_kernels.py``.
All are Cython, compiled by ``python -m pip install -e .`` (``setup.py``); there is no
slower fallback that could run unnoticed.
"""

from __future__ import annotations

import importlib
import sys
from types import ModuleType
from typing import Any

import numpy as np

from vsqp_link.errors import BuildError

__all__ = ["KERNELS", "argument", "compiled", "keep_freed_memory", "load", "load_all"]

KERNELS = (
    "vsqp_link.plant._kernel",
    "vsqp_link.control._kernel",
    "vsqp_link._wire",
    "vsqp_link.analysis._kernel",
    "vsqp_link.hil._crossing",
)


def load(name: str) -> ModuleType:
    """The compiled module ``name``; a :class:`BuildError` in one line when missing."""
    module = sys.modules.get(name)  # (loaded: what import_module would return, sooner)
    if module is not None:
        return module
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        part = name.split(".")[1].lstrip("_")
        raise BuildError(
            f"the compiled {part} kernel is missing ({exc}): rebuild with "
            "`python -m pip install -e .` (it needs a C compiler and the Python headers)"
        ) from None


class _Compiled(ModuleType):
    """A compiled module, loaded (or said missing) at each use of one of its names."""

    def __getattr__(self, attr: str) -> Any:
        return getattr(load(self.__name__), attr)


def compiled(name: str) -> ModuleType:
    """The compiled module ``name``, as a module whose names load it when first read: a
    module of the core binds it at import, typed by the kernel's stub, thus::

        if TYPE_CHECKING:
            from vsqp_link.plant import _kernel as _compiled
        else:
            _compiled = compiled("vsqp_link.plant._kernel")

    and a kernel that was not built is a :class:`BuildError` where it is first needed,
    not an import error of every command. (A caller in a tick's path keeps what it reads
    of it, as it would keep a bound method.)"""
    return _Compiled(name)


def load_all() -> None:
    """Load every kernel: a command that writes a log calls it first, so that a kernel
    that was not built is said before anything is written."""
    for name in KERNELS:
        load(name)


def argument(x: Any, *shape: int, dtype: Any = float) -> np.ndarray:
    """``x`` as a kernel keeps it: broadcast to ``shape`` (when given), C-contiguous,
    its own writable copy (a kernel's typed attributes refuse read-only views)."""
    a = np.asarray(x, dtype=dtype)
    if not shape or a.shape == shape:
        return np.array(a, dtype=dtype, order="C")
    out = np.empty(shape, dtype=dtype)
    out[...] = a  # broadcast as numpy does (and refused where it would refuse)
    return out


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
_KEPT: list[bool] = []


def keep_freed_memory() -> bool:
    """Let glibc's malloc keep the memory a batch's tick frees, for the next tick.

    What a tick of a batch makes beside its frames (the observers' numpy work, 8
    bytes x the batch an array) it frees again. glibc gives the top of its heap back to
    the kernel once more than 128 KB of it is free (``M_TRIM_THRESHOLD``): at 1000
    vehicles, when a tick still made every array anew, every tick gave back the pages
    the next one faulted in again, 16 page faults a tick, a sixth of the loop's time.
    Here the heap keeps up to 64 MB free, and arrays up to 32 MB (glibc's own ceiling
    for the threshold it adjusts itself) come from the heap instead of a fresh mapping
    each.

    Once per process; True where it took (glibc), False elsewhere (musl, macOS), where
    it changes nothing.
    """
    if not _KEPT:
        import ctypes  # (here: a command that flies no batch does not import it)
        import ctypes.util

        ok = False
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            mallopt = libc.mallopt
        except (OSError, AttributeError):
            pass
        else:
            mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
            ok = bool(mallopt(_M_MMAP_THRESHOLD, 32 << 20)) and bool(
                mallopt(_M_TRIM_THRESHOLD, 64 << 20)
            )
        _KEPT.append(ok)
    return _KEPT[0]
