# The typed face of the compiled control tick (_kernel.pyx); tests/test_kernels.py holds
# every name and parameter here to the compiled module's own.
from enum import IntEnum
from typing import TypedDict

import numpy as np

class Law(IntEnum):
    ANDI = 0
    INDI = 1

class Form(IntEnum):
    SYNCHRONOUS = 0
    COMPLEMENTARY = 1

class Allocator(IntEnum):
    PINV = 0
    WLS = 1

class PipelineArguments(TypedDict):
    """The measurement pipeline's constants (``PipelineConfig``)."""

    form: Form
    filtered: bool
    lpf: np.ndarray
    F_u: np.ndarray
    F_udot: np.ndarray
    fs: float

class LawArguments(TypedDict):
    """The law's constants (``InnerLoop``), each per-vehicle one (B, .) or (1, .)."""

    kind: Law
    eps: np.ndarray
    phi: np.ndarray
    mean_fraction: np.ndarray
    eps_a: np.ndarray
    eps_y: np.ndarray
    F_udot_fs: np.ndarray
    allocation: Allocator
    P: np.ndarray
    A_wls: np.ndarray
    wv: np.ndarray
    max_iter: int
    ll_gain: np.ndarray | None
    ll_zero: np.ndarray | None
    ll_pole: np.ndarray | None
    u_min: np.ndarray
    u_max: np.ndarray
    u0: np.ndarray

class OuterArguments(TypedDict):
    """The outer loops' gains (``OuterLoops``)."""

    attitude: bool
    altitude: bool
    kp_att: np.ndarray
    kd_att: np.ndarray
    max_angular_accel: np.ndarray
    kp_alt: float
    kd_alt: float
    capture_rate: float
    hover: np.ndarray
    gravity: float

def biquad_block(
    coefficients: np.ndarray,
    s1: np.ndarray,
    s2: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    reset: bool,
) -> None: ...
def model_block(
    phi: np.ndarray,
    eps: np.ndarray,
    fraction: np.ndarray,
    u: np.ndarray,
    u_prev: np.ndarray,
    u_c_prev: np.ndarray,
    u_c: np.ndarray,
    u_mean: np.ndarray,
    u_dot: np.ndarray,
) -> None: ...
def lead_lag_block(
    gain: np.ndarray,
    zero: np.ndarray,
    pole: np.ndarray,
    x_prev: np.ndarray,
    y_prev: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
) -> None: ...
def wls_solve_into(
    A: np.ndarray,
    b: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    x: np.ndarray,
    max_iter: int,
) -> int: ...

class ControlKernel:
    def __init__(
        self,
        *,
        kind: Law,
        form: Form,
        filtered: bool,
        lpf: np.ndarray,
        F_u: np.ndarray,
        F_udot: np.ndarray,
        fs: float,
        eps: np.ndarray,
        phi: np.ndarray,
        mean_fraction: np.ndarray,
        eps_a: np.ndarray,
        eps_y: np.ndarray,
        F_udot_fs: np.ndarray,
        allocation: Allocator,
        P: np.ndarray,
        A_wls: np.ndarray,
        wv: np.ndarray,
        max_iter: int,
        ll_gain: np.ndarray | None,
        ll_zero: np.ndarray | None,
        ll_pole: np.ndarray | None,
        u_min: np.ndarray,
        u_max: np.ndarray,
        u0: np.ndarray,
        attitude: bool,
        altitude: bool,
        kp_att: np.ndarray,
        kd_att: np.ndarray,
        max_angular_accel: np.ndarray,
        kp_alt: float,
        kd_alt: float,
        capture_rate: float,
        hover: np.ndarray,
        gravity: float,
    ) -> None: ...
    def update(
        self,
        accel_: np.ndarray,
        gyro_: np.ndarray,
        attitude_: np.ndarray,
        position_: np.ndarray,
        velocity_: np.ndarray,
        ref_values_: np.ndarray,
        ref_active_: np.ndarray,
        outer_: np.ndarray,
        outer_active_: np.ndarray,
        u_c_: np.ndarray,
        internals_: np.ndarray,
    ) -> None: ...
