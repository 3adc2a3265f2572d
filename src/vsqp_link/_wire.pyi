# The typed face of the compiled wire (_wire.pyx); tests/test_kernels.py holds every
# name and parameter here to the compiled module's own.
from collections.abc import Callable

import numpy as np

from vsqp_link.plant.rigid_body import PlantState

def rounded(
    sources: tuple[np.ndarray, ...], into: tuple[np.ndarray, ...] | None = None
) -> tuple[np.ndarray, ...]: ...
def round_command(
    u_: np.ndarray, c_min_: np.ndarray, scale_: np.ndarray, u_min_: np.ndarray, out_: np.ndarray
) -> None: ...
def float32_message(
    header: bytes,
    time_us: int,
    sources: tuple[np.ndarray, ...],
    count: int,
    tail: bytes,
    scales: np.ndarray | None = None,
) -> bytes: ...
def pose_json(
    template: bytes, sec: int, nsec: int, position_: np.ndarray, attitude_: np.ndarray
) -> bytes | None: ...

class TickWriter:
    def __init__(
        self,
        rows: tuple[tuple[np.ndarray, ...], ...],
        grounds: tuple[np.ndarray, ...],
        positions: tuple[np.ndarray, ...],
        attitudes: tuple[np.ndarray, ...],
        header: bytes,
        count: int,
        tails: tuple[bytes, bytes],
        scales: np.ndarray | None,
        template: bytes,
        pose_every: int,
        ticks: np.ndarray,
        topics: tuple[str, str],
        logs: tuple[Callable[[bytes, int], object], Callable[[bytes, int], object]],
        written: Callable[[], object],
        live: object,
        fallback: Callable[[int, PlantState], bytes],
        frames: tuple[PlantState, ...],
    ) -> None: ...
    def write(self, parity: int, time_us: int) -> None: ...
