"""Results as JSON values: one helper for every ``--json`` contract."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from enum import Enum
from typing import Any

import numpy as np

__all__ = ["fields_json", "jsonable"]


def jsonable(value: Any) -> Any:
    """Dataclasses, enums and arrays as plain JSON values.

    Parameters
    ----------
    value : Any
        A dataclass (its fields by name), an enum (its value), a numpy array or scalar, a
        dict (keys as text), list or tuple (converted element by element), or a plain
        value (returned as it is).
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Enum):
        return value.value
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def fields_json(value: Any, names: Iterable[str]) -> dict[str, Any]:
    """The named attributes of ``value`` (a result), as JSON values, in that order."""
    return {name: jsonable(getattr(value, name)) for name in names}
