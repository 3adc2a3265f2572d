# The typed face of the step observer's compiled statistics (_kernel.pyx);
# tests/test_kernels.py holds every name and parameter here to the compiled module's own.
import numpy as np

def observe(
    outputs_: np.ndarray,
    y0_: np.ndarray,
    peak_: np.ndarray,
    rise_: np.ndarray,
    target_: np.ndarray,
    prev_y_: np.ndarray,
    j: int,
    sign: float,
    prev_t: float,
    t: float,
    start: float,
) -> None: ...
def count_at_limit(
    u_: np.ndarray, lower_: np.ndarray, upper_: np.ndarray, counts_: np.ndarray
) -> None: ...
def remember(
    rings: tuple[np.ndarray, ...], time_us: int, outputs_: np.ndarray, rates_: np.ndarray | None
) -> None: ...
