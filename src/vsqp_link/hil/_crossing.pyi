# The typed face of the compiled tick of loopback (_crossing.pyx); tests/test_kernels.py
# holds every name and parameter here to the compiled module's own.
from collections.abc import Callable

import numpy as np

from vsqp_link._wire import TickWriter
from vsqp_link.control._kernel import ControlKernel
from vsqp_link.plant._kernel import PlantKernel
from vsqp_link.signals import Reference

class Crossing:
    @property
    def done(self) -> int:
        """The ticks the last :meth:`run` flew (all of them, unless it raised)."""
    def __init__(
        self,
        plant: PlantKernel,
        substeps: int,
        imu: tuple[
            np.ndarray, np.ndarray, bool, np.ndarray, float, Callable[[int, int], np.ndarray]
        ],
        frames: tuple[tuple[object, object, object, object], ...],
        wire: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
        wired: np.ndarray | None,
    ) -> None: ...
    def bind(
        self,
        law: ControlKernel,
        u_c: np.ndarray,
        internals: np.ndarray,
        writers: tuple[TickWriter, ...] = (),
    ) -> None: ...
    def tick(self, parity: int, time_us: int, reference: Reference) -> None: ...
    def run(
        self,
        parity: int,
        time_us: int,
        tick_us: int,
        ticks: int,
        reference: Reference,
        observer: tuple[object, ...],
    ) -> None: ...
