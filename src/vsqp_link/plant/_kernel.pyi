# The typed face of the compiled plant kernel (_kernel.pyx); tests/test_kernels.py holds
# every name and parameter here to the compiled module's own.
import numpy as np

class PlantKernel:
    def __init__(
        self,
        dt: float,
        gravity: float,
        k_over_m: np.ndarray,
        inv_inertia: np.ndarray,
        gyro_coeff: np.ndarray,
        moment_u: np.ndarray,
        moment_udot: np.ndarray,
        a_up: np.ndarray,
        a_down: np.ndarray,
        m_up: np.ndarray,
        m_down: np.ndarray,
        e_up: np.ndarray,
        e_down: np.ndarray,
        rate_limit: np.ndarray,
        u_min: np.ndarray,
        u_max: np.ndarray,
        realistic: bool,
        bench: bool,
    ) -> None: ...
    def advance(
        self,
        p_: np.ndarray,
        v_: np.ndarray,
        q_: np.ndarray,
        w_: np.ndarray,
        u_: np.ndarray,
        u_cmd_: np.ndarray,
        was_on_ground_: np.ndarray,
        steps: int,
    ) -> tuple[np.ndarray, ...]: ...
    def step(
        self,
        p_: np.ndarray,
        v_: np.ndarray,
        q_: np.ndarray,
        w_: np.ndarray,
        u_: np.ndarray,
        u_cmd_: np.ndarray,
        was_on_ground_: np.ndarray,
        p_new_: np.ndarray,
        v_new_: np.ndarray,
        q_new_: np.ndarray,
        w_new_: np.ndarray,
        u_new_: np.ndarray,
        target_: np.ndarray,
        on_ground_: np.ndarray,
        steps: int = 1,
        force_: np.ndarray | None = None,
        alpha_: np.ndarray | None = None,
        u_dot_: np.ndarray | None = None,
        outputs_: np.ndarray | None = None,
    ) -> None: ...
    def truth(
        self,
        q_: np.ndarray,
        w_: np.ndarray,
        u_: np.ndarray,
        target_: np.ndarray,
        on_ground_: np.ndarray,
        force_: np.ndarray,
        alpha_: np.ndarray,
        u_dot_: np.ndarray,
        outputs_: np.ndarray,
    ) -> None: ...
    def extremes(
        self, q_: np.ndarray, w_: np.ndarray, p_: np.ndarray, f_: np.ndarray
    ) -> tuple[float, float, float, float]: ...

def imu_sample(
    force_: np.ndarray,
    w_: np.ndarray,
    u_: np.ndarray,
    accel_bias_: np.ndarray,
    gyro_bias_: np.ndarray,
    draws_: np.ndarray,
    imu_noisy: bool,
    sigma_: np.ndarray,
    motor_sigma: float,
    accel_: np.ndarray | None = None,
    gyro_: np.ndarray | None = None,
    motors_: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
def navigation_sample(
    q_: np.ndarray,
    p_: np.ndarray,
    v_: np.ndarray,
    draws_: np.ndarray,
    sigma_: np.ndarray,
    mag_ned_: np.ndarray,
    home_: np.ndarray,
) -> tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray
]: ...
def geodetic(p_: np.ndarray, home_: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
