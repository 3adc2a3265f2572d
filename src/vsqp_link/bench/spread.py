"""A figure measured several times: its median, with the least and the most beside it."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["spread", "spreads"]


def spread(name: str, values: Sequence[float]) -> dict[str, float]:
    """``name``: the median of ``values`` (what a target is judged on); ``name_min`` and
    ``name_max``: the least and the most of them, how far the host moved the figure."""
    if not values:
        raise ValueError(f"{name}: no measurement")
    return {
        name: float(np.median(values)),
        f"{name}_min": float(min(values)),
        f"{name}_max": float(max(values)),
    }


def spreads(runs: Sequence[Mapping[str, float]], names: Sequence[str]) -> dict[str, float]:
    """:func:`spread` of each of ``names`` over ``runs`` (dicts of one pass's figures)."""
    out: dict[str, float] = {}
    for name in names:
        out.update(spread(name, [run[name] for run in runs]))
    return out
