"""Imports of large modules that live as long as the process, without collections.

A large import makes objects by the ten thousand (modules, classes, functions, their
code), none of them garbage; each time the count of new objects passes the
collector's threshold it walks the newest, every tenth time the older ones too, and a
full collection walks every object of the process. :func:`imported` imports with the
collector off, then freezes what the process holds (``gc.freeze``: no later collection
walks it), as the command line's own start does (``vsqp_link/_entry.py``).
``scipy.signal`` (84,000 objects), imported where an analysis first filters, spent 27
to 43 ms of its import in some 130 collections, and 68 ms in ``vsqp-link logs
analyze``, where one of them was a full collection (docs/performance.md).
"""

from __future__ import annotations

import gc
import importlib
import sys
from types import ModuleType

__all__ = ["imported"]


def imported(name: str) -> ModuleType:
    """The module ``name``, imported (the first time) with no collection during it.

    What the process holds at that moment is frozen with the module's objects: an
    object of the caller's that becomes cyclic garbage later is freed only at exit
    (reference counting frees the rest as before). With the collector already off (a
    real-time run's loop), the module is imported as it is.
    """
    module = sys.modules.get(name)
    if module is not None:
        return module
    if not gc.isenabled():
        return importlib.import_module(name)
    gc.disable()
    try:
        return importlib.import_module(name)
    finally:
        gc.freeze()
        gc.enable()
