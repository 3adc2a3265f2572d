"""Discrete filters used by the control laws: their design, and one sample at a time.

Each filter works on arrays of shape ``(B, c)``: a batch of vehicles, ``c`` channels.
Design is scipy's (``scipy.signal.butter``'s operations, without its import) and the
closed forms below; the stepping equations are in the compiled control kernel
(``control/_kernel.pyx``), which runs them inside a control tick and, through the
``step`` methods here, one filter at a time (the tests hold each against scipy).
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from vsqp_link.kernels import argument, compiled

if TYPE_CHECKING:
    from vsqp_link.control import _kernel as _compiled
else:
    _compiled = compiled("vsqp_link.control._kernel")

__all__ = ["Butterworth2", "FirstOrderActuatorModel", "LeadLag"]


@lru_cache(maxsize=64)
def _butter2_sos(cutoff_hz: float, fs_hz: float) -> tuple[float, ...]:
    """``scipy.signal.butter(2, cutoff_hz, fs=fs_hz, output="sos")[0]``, the same
    operations on the same numpy calls, so the same bits (the tests hold it to scipy
    over thousands of cut-offs and rates): importing ``scipy.signal`` takes a second,
    half of a first ``vsqp-link hil``, and this is all the run needs of it. Once per
    cut-off and rate (a Monte Carlo run builds a controller per realisation)."""
    # iirfilter: the cut-off over Nyquist, pre-warped for the bilinear map on fs = 2
    wn = np.asarray(cutoff_hz, dtype=np.float64) / (fs_hz / 2)
    fs = 2.0
    warped = 2 * fs * np.tan(np.pi * wn / fs)
    # buttap(2): the analog prototype's poles; lp2lp_zpk: moved to the cut-off
    m = np.arange(-2 + 1, 2, 2, dtype=np.float64)
    wo = float(warped)
    p = wo * -np.exp(1j * np.pi * m / (2 * 2))
    k = 1.0 * wo**2
    # bilinear_zpk: the poles mapped into z, the two zeros at infinity to z = -1
    fs2 = 2.0 * fs
    p_z = (fs2 + p) / (fs2 - p)
    k_z = k * np.real(np.prod(fs2 - np.zeros(0)) / np.prod(fs2 - p))
    # zpk2sos: one section; the conjugate pair averaged, the gain on the numerator
    pole = ((p_z[p_z.imag > 0] + p_z[p_z.imag < 0].conj()) / 2)[0]
    a = _poly(np.asarray([pole, pole.conj()])).real.copy()
    b = _poly(np.asarray([-1.0, -1.0]))
    sos = np.concatenate([np.multiply(1, b), a])
    sos[:3] *= k_z
    return tuple(sos.tolist())


def _poly(roots: np.ndarray) -> np.ndarray:
    """The monic polynomial of ``roots``, as scipy's ``_polyutils.poly`` builds it."""
    out = np.ones((1,), dtype=roots.dtype)
    one = np.ones_like(roots[0])
    for root in roots:
        out = np.convolve(out, np.stack((one, -root)), mode="full")
    return out


class Butterworth2:
    """Second-order low-pass Butterworth, transposed direct form II.

    Parameters
    ----------
    cutoff_hz : float
        -3 dB frequency [Hz].
    fs_hz : float
        Sample rate [Hz].
    """

    def __init__(self, cutoff_hz: float, fs_hz: float) -> None:
        if not 0 < cutoff_hz < fs_hz / 2:
            raise ValueError(
                f"Butterworth cut-off must be in (0, {fs_hz / 2:g}) Hz, got {cutoff_hz}"
            )
        sos = np.array(_butter2_sos(float(cutoff_hz), float(fs_hz)))
        self.b = sos[:3] / sos[3]
        self.a = sos[3:] / sos[3]
        self.coefficients = np.array([*self.b, *self.a[1:]])
        """``(b0, b1, b2, a1, a2)``, as the kernel takes them."""
        self.cutoff_hz = cutoff_hz
        self._s1: np.ndarray | None = None
        self._s2: np.ndarray | None = None

    def _step(self, x: np.ndarray, reset: bool) -> np.ndarray:
        x = np.ascontiguousarray(np.atleast_2d(x), dtype=float)
        if reset or self._s1 is None or self._s2 is None:
            self._s1, self._s2, reset = np.empty_like(x), np.empty_like(x), True
        y = np.empty_like(x)
        _compiled.biquad_block(self.coefficients, self._s1, self._s2, x, y, reset)
        return y

    def reset(self, x0: np.ndarray) -> None:
        """Start at rest at the value ``x0`` (output equals input, no transient)."""
        self._step(x0, True)  # one sample of x0 from rest at x0 leaves it at rest there

    def step(self, x: np.ndarray) -> np.ndarray:
        """One sample; the first starts at rest at its value."""
        return self._step(x, False)


class FirstOrderActuatorModel:
    """The controller's model of first-order actuators (1) under zero-order hold.

    ``u[k+1] = u[k] + (1 - exp(-e dt)) (u_c[k] - u[k])``, exact at the samples.

    Parameters
    ----------
    eps_u : numpy.ndarray, shape (n,) or (B, n)
        Corner frequencies the controller believes [rad/s].
    fs_hz : float
        Control rate [Hz].
    u0 : numpy.ndarray, shape (B, n)
        Initial state [pprz].
    """

    def __init__(self, eps_u: np.ndarray, fs_hz: float, u0: np.ndarray) -> None:
        self.eps_u = np.asarray(eps_u, dtype=float)
        self.phi = 1.0 - np.exp(-self.eps_u / fs_hz)
        dt = 1.0 / fs_hz
        # mean of u over one interval, as a fraction of the step from u[k] to u_c[k]
        self.mean_fraction = (self.eps_u * dt - self.phi) / (self.eps_u * dt)
        self.u = np.array(u0, dtype=float)
        self.u_prev = self.u.copy()
        self.u_c_prev = self.u.copy()

    def _run(self, u_c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        shape = self.u.shape
        mean, rate = np.empty(shape), np.empty(shape)
        _compiled.model_block(
            argument(self.phi, *shape),
            argument(self.eps_u, *shape),
            argument(self.mean_fraction, *shape),
            self.u,
            self.u_prev,
            self.u_c_prev,
            u_c,
            mean,
            rate,
        )
        return mean, rate

    def update(self, u_c: np.ndarray) -> None:
        """Advance one sample with the command ``u_c`` held over it."""
        self._run(argument(u_c, *self.u.shape))

    @property
    def u_mean_last_interval(self) -> np.ndarray:
        """Mean of the modelled state over the last interval (what a differentiated gyro
        sees: ``(w[k] - w[k-1]) f_s`` is the mean angular acceleration over it)."""
        return self._run(np.empty((0, self.u.shape[1])))[0]

    @property
    def u_dot(self) -> np.ndarray:
        """Rate of the modelled state just before the next command [pprz/s]."""
        return self._run(np.empty((0, self.u.shape[1])))[1]


class LeadLag:
    """LL-INDI's filter (28) in front of each actuator faster than the slowest.

    ``H(s) = e_slow/(s + e_slow) (s + e_n)/e_n``, discretised by matched poles and
    zeros with unit DC gain, ``H(z) = (1-a_s)/(1-a_n) (1 - a_n z^-1)/(1 - a_s z^-1)``
    with ``a = exp(-e dt)``, so that ``H(z) A_n(z) = A_slow(z)`` exactly for the
    zero-order-hold actuator ``A_n``: the filtered fast motor moves as a slow one.
    Identity on actuators already as slow as the slowest.
    """

    def __init__(self, eps_u: np.ndarray, fs_hz: float, u0: np.ndarray) -> None:
        eps_u = np.asarray(eps_u, dtype=float)
        a_n = np.exp(-eps_u / fs_hz)
        a_s = np.exp(-eps_u.min(axis=-1, keepdims=True) / fs_hz)
        self.gain = (1.0 - a_s) / (1.0 - a_n)
        self.zero = a_n
        self.pole = np.broadcast_to(a_s, a_n.shape).copy()
        self.x_prev = np.array(u0, dtype=float)
        self.y_prev = self.x_prev.copy()

    def step(self, x: np.ndarray) -> np.ndarray:
        shape = self.x_prev.shape
        y = np.empty(shape)
        _compiled.lead_lag_block(
            argument(self.gain, *shape),
            argument(self.zero, *shape),
            argument(self.pole, *shape),
            self.x_prev,
            self.y_prev,
            argument(x, *shape),
            y,
        )
        return y
