"""Imports of large modules that live as long as the process, without collections.

A large import makes objects by the ten thousand (modules, classes, functions, their
code), none of them garbage; each time the count of new objects passes the
collector's threshold it walks the newest, every tenth time the older ones too, and a
full collection walks every object of the process. :func:`imported` imports with the
collector off; in the command line's process it then freezes what the process holds
(``gc.freeze``: no later collection walks it), as the command line's own start does
(``vsqp_link/_entry.py``).
``scipy.signal`` (84,000 objects), imported where an analysis first filters, spent 27
to 43 ms of its import in some 130 collections, and 68 to 72 ms in ``vsqp-link logs
analyze``, where one of them was a full collection (docs/performance.md).
"""

from __future__ import annotations

import gc
import importlib
import sys
from types import ModuleType

__all__ = ["imported"]


def imported(name: str, freeze: bool | None = None) -> ModuleType:
    """The module ``name``, imported (the first time) with no collection during it.

    Parameters
    ----------
    name : str
        The module, as ``importlib.import_module`` takes it.
    freeze : bool or None
        Freeze what the process holds once the module is imported. None: where the
        process froze its objects before (the command line, which froze its own
        imports), not in a library's caller, whose cyclic garbage of that moment would
        otherwise be kept until exit. With the collector already off (a real-time
        run's loop), the module is imported as it is.
    """
    module = sys.modules.get(name)
    if module is not None:
        return module
    if not gc.isenabled():
        return importlib.import_module(name)
    if freeze is None:
        freeze = gc.get_freeze_count() > 0
    gc.disable()
    try:
        return importlib.import_module(name)
    finally:
        if freeze:
            gc.freeze()
        gc.enable()
