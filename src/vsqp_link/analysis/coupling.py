"""Closed-loop transfer functions of the three laws, and the coupling they predict.

Two models of the loop from the desired outputs ``y_d`` (ANDI) or ``nu`` (INDI,
LL-INDI) to the achieved outputs ``y = [a_z, p_dot, q_dot, r_dot]``:

*continuous* (:func:`continuous_loop`): the closed loop of docs/math.md, ``F_udot = 0``, no
    filters, no delays. INDI ``T = G A(s) G^+``, ANDI ``diag(eps_y/(s + eps_y))``,
    LL-INDI ``e1/(s + e1) I`` for the VSQP; built as state space, so any number of
    actuators works.
*discrete* (:func:`discrete_loop`): the loop the code runs, at the control rate: the
    measurement pipeline with its Butterworth, the zero-order-hold actuator model, the
    one-sample delays (differentiated gyro, ``F_udot`` term, previous command), the
    allocation (pseudo-inverse) and LL-INDI's filter, closed around the plant sampled
    exactly. Linearised at hover, outer loops off. It is written here a second time, as
    linear maps, independently of the time-stepping code: that the two agree is a test.

Frequency responses are shaped (outputs, inputs, frequencies), as python-control does.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
from scipy import optimize

from vsqp_link._imports import imported
from vsqp_link.airframe import OUTPUTS, Airframe, acting, slowest_acting
from vsqp_link.control import LawName, law_of
from vsqp_link.control.laws import ActuatorGain, ControllerKind, LawConfig
from vsqp_link.control.pipeline import FilterForm
from vsqp_link.errors import ConfigError
from vsqp_link.workers import run, split

__all__ = [
    "DECOUPLED",
    "Bandwidth",
    "CouplingReport",
    "coupling_report",
    "heterogeneity_sweep",
    "Loop",
    "Peak",
    "closed_form_peak",
    "continuous_loop",
    "discrete_loop",
    "find_bandwidth",
    "find_peak",
    "frequency_grid",
    "frequency_response",
]

DECOUPLED = 1e-9
"""Off-diagonal peaks below this magnitude are reported as decoupled."""


@dataclass(frozen=True)
class Loop:
    """A closed loop as state space ``x' = A x + B r, y = C x`` (``dt`` None: continuous).

    Attributes
    ----------
    kind : LawName
        The law's name.
    A : numpy.ndarray
        State matrix, shape (nx, nx).
    B : numpy.ndarray
        Input matrix, shape (nx, 4): the reference ``r``, ``y_d`` (ANDI) or ``nu``
        (INDI, LL-INDI), on the outputs.
    C : numpy.ndarray
        Output matrix, shape (4, nx): the achieved outputs ``y``.
    dt : float or None
        The sample period of a discrete loop (the control period) [s]; None: continuous.
    """

    kind: LawName
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    dt: float | None = None

    @property
    def nyquist_rad_s(self) -> float:
        return np.inf if self.dt is None else np.pi / self.dt


def _check_square_rank(G: np.ndarray, what: str) -> None:
    if np.linalg.matrix_rank(G) < G.shape[0]:
        raise ConfigError(
            f"{what}: the effectiveness matrix is singular, the loop cannot be formed"
        )


def continuous_loop(airframe: Airframe, kind: LawName) -> Loop:
    """The continuous closed loop of ``kind`` (docs/math.md) (``F_udot = 0``, no filters).

    Parameters
    ----------
    airframe : Airframe
        The vehicle; its ``F_u`` of full row rank (a ``ConfigError`` else).
    kind : LawName
        The law, by name (:func:`~vsqp_link.control.laws.law_of`).
    """
    G = airframe.F_u
    _check_square_rank(G, airframe.name)
    e = airframe.eps_u
    E = np.diag(e)
    n = len(e)
    law = law_of(kind)
    kind = law.name
    if law.inverts_actuators:
        # u' = E du, du = (G E)^+ eps_y (y_d - G u)
        K = E @ np.linalg.pinv(G @ E) @ np.diag(airframe.eps_y)
        return Loop(kind, -K @ G, K, G)
    Gp = np.linalg.pinv(G)
    if not law.lead_lag:
        # u' = E (u_c - u), u_c - u = G^+ (nu - G u)
        return Loop(kind, -E @ Gp @ G, E @ Gp, G)
    # LL-INDI: H_n = (e1/e_n)(1 + (e_n - e1)/(s + e1)) on every command, then E
    e1 = e.min()
    h = e1 / e
    # states [u, xf]: xf' = -e1 xf + u_c, command out = h (u_c + (e - e1) xf)
    # u_c = u + Gp (nu - G u) = (I - Gp G) u + Gp nu
    M = np.eye(n) - Gp @ G
    A = np.block(
        [
            [E @ (np.diag(h) @ M - np.eye(n)), E @ np.diag(h * (e - e1))],
            [M, -e1 * np.eye(n)],
        ]
    )
    B = np.vstack([E @ np.diag(h) @ Gp, Gp])
    C = np.hstack([G, np.zeros((G.shape[0], n))])
    return Loop(kind, A, B, C)


class _Lin:
    """A linear map of the stacked vector [states; reference], shape (rows, nz)."""

    __slots__ = ("M",)
    __array_ufunc__ = None  # let numpy hand ``K @ lin`` to __rmatmul__

    def __init__(self, M: np.ndarray) -> None:
        self.M = M

    def __add__(self, other: _Lin) -> _Lin:
        return _Lin(self.M + other.M)

    def __sub__(self, other: _Lin) -> _Lin:
        return _Lin(self.M - other.M)

    def scale(self, v: np.ndarray | float) -> _Lin:
        """Elementwise scaling of the rows (a diagonal matrix)."""
        return _Lin(np.asarray(v, dtype=float).reshape(-1, 1) * self.M)

    def __rmatmul__(self, K: np.ndarray) -> _Lin:
        return _Lin(K @ self.M)

    def __getitem__(self, rows: slice) -> _Lin:
        return _Lin(self.M[rows])

    @staticmethod
    def stack(*parts: _Lin) -> _Lin:
        return _Lin(np.vstack([p.M for p in parts]))


def discrete_loop(airframe: Airframe, config: LawConfig) -> Loop:
    """The loop the code runs, at the control rate, as a discrete state space.

    The law is ``config`` (pseudo-inverse allocation; the WLS active set is not
    linear). The plant is the airframe's true one, first-order motors, sampled exactly.

    Parameters
    ----------
    airframe : Airframe
        The vehicle and its control rate; its ``F_u`` of full row rank (a
        ``ConfigError`` else).
    config : LawConfig
        The law and its settings: its pipeline, ANDI's gain, the actuator model and the
        inversion it believes (one each, not a batch). Its allocation is not read.
    """
    G, Gd = airframe.F_u, airframe.F_udot
    _check_square_rank(G, airframe.name)
    m, n = G.shape
    fs = airframe.control_rate_hz
    Tc = 1.0 / fs
    law = law_of(config.kind)
    e_true = airframe.eps_u
    e = e_true if config.eps_u_model is None else np.asarray(config.eps_u_model, dtype=float)
    if e.ndim != 1:
        raise ConfigError("the discrete analysis takes one actuator model, not a batch")
    pipe = config.pipeline

    # state layout
    sizes = {"u": n, "w": 3, "c": n, "g": 3, "m": n, "mp": n, "cp": n, "dp": n}
    filtered = pipe.cutoff_hz is not None
    nf = 2 * m if pipe.form is FilterForm.COMPLEMENTARY else m + n
    if filtered:
        sizes |= {"s1": nf, "s2": nf}
    if law.lead_lag:
        sizes |= {"lx": n, "ly": n}
    offsets, nx = {}, 0
    for name, size in sizes.items():
        offsets[name] = slice(nx, nx + size)
        nx += size
    nz = nx + m

    def var(name: str) -> _Lin:
        M = np.zeros((sizes[name], nz))
        M[np.arange(sizes[name]), np.arange(nz)[offsets[name]]] = 1.0
        return _Lin(M)

    r = _Lin(np.hstack([np.zeros((m, nx)), np.eye(m)]))
    u, w, c = var("u"), var("w"), var("c")
    g, mm, mp, cp, dp = var("g"), var("m"), var("mp"), var("cp"), var("dp")

    # measured outputs: accelerometer z now, gyro differentiated over the last sample
    y_meas = _Lin.stack(G[:1] @ u, (w - g).scale(fs))
    # the controller's actuator model (ZOH-exact, corner frequencies it believes)
    phi = 1.0 - np.exp(-e * Tc)
    mean_frac = (e * Tc - phi) / (e * Tc)
    u_mean = mp + (cp - mp).scale(mean_frac)
    u_dot = (cp - mm).scale(e)
    if pipe.form is FilterForm.COMPLEMENTARY:
        y_model = G @ mm + Gd @ u_dot
        gyro_rows = np.arange(m) >= 1
        Gm, Gi = np.where(gyro_rows[:, None], G, 0), np.where(gyro_rows[:, None], 0, G)
        Gdm, Gdi = np.where(gyro_rows[:, None], Gd, 0), np.where(gyro_rows[:, None], 0, Gd)
        y_model_meas = Gm @ u_mean + Gi @ mm + Gdm @ (mm - mp).scale(fs) + Gdi @ u_dot
        x_f = _Lin.stack(y_meas, y_model_meas)
    else:
        x_f = _Lin.stack(y_meas, mm)
    nxt: dict[str, _Lin] = {}
    if pipe.cutoff_hz is not None:
        signal = imported("scipy.signal")  # (here: scipy.signal takes a second to import)

        if not 0 < pipe.cutoff_hz < fs / 2:
            raise ConfigError(
                f"the pipeline's cut-off {pipe.cutoff_hz:g} Hz is not below the Nyquist "
                f"frequency {fs / 2:g} Hz of the control rate {fs:g} Hz"
            )
        sos = signal.butter(2, pipe.cutoff_hz, btype="low", fs=fs, output="sos")[0]
        b0, b1, b2 = sos[:3] / sos[3]
        a1, a2 = sos[4:] / sos[3]
        s1, s2 = var("s1"), var("s2")
        f = x_f.scale(b0) + s1
        nxt["s1"] = x_f.scale(b1) - f.scale(a1) + s2
        nxt["s2"] = x_f.scale(b2) - f.scale(a2)
    else:
        f = x_f
    if pipe.form is FilterForm.COMPLEMENTARY:
        y_used, u_used = y_model + f[:m] - f[m:], mm
    else:
        y_used, u_used = f[:m], f[m:]

    # what the law inverts (a belief of the inversion, or the airframe)
    F_inv = G if config.inversion_F_u is None else np.asarray(config.inversion_F_u, float)
    Fd_inv = Gd if config.inversion_F_udot is None else np.asarray(config.inversion_F_udot, float)
    e_inv = e if config.inversion_eps_u is None else np.asarray(config.inversion_eps_u, float)
    if F_inv.ndim != 2 or Fd_inv.ndim != 2 or e_inv.ndim != 1:
        raise ConfigError("the discrete analysis takes one belief, not a batch")
    Fd_fs = Fd_inv * fs
    if law.inverts_actuators:
        phi_inv = 1.0 - np.exp(-e_inv * Tc)
        eps_a = phi_inv * fs if config.andi_gain is ActuatorGain.ZOH else e_inv
        P = np.linalg.pinv((F_inv + Fd_fs) * eps_a)  # (5)
        eps_y = slowest_acting(G, e_inv)
        rhs = (r - y_used).scale(eps_y) + Fd_fs @ dp.scale(eps_a)
    else:
        P = np.linalg.pinv(F_inv + Fd_fs)  # (10)
        rhs = (r - y_used) + Fd_fs @ dp
    du = P @ rhs
    uc = u_used + du
    if law.lead_lag:
        a_n, a_s = np.exp(-e * Tc), np.exp(-e.min() * Tc)
        lx, ly = var("lx"), var("ly")
        uc_f = (uc - lx.scale(a_n)).scale((1 - a_s) / (1 - a_n)) + ly.scale(a_s)
        nxt["lx"], nxt["ly"] = uc, uc_f
        uc = uc_f
    nxt |= {"g": w, "mp": mm, "cp": uc, "m": mm + (uc - mm).scale(phi), "dp": du}

    # the plant over one control period, command held, sampled exactly
    a = np.exp(-e_true * Tc)
    mf = (1.0 - a) / (e_true * Tc)
    u_next = uc + (u - uc).scale(a)
    mean = uc + (u - uc).scale(mf)
    nxt["u"] = u_next
    nxt["w"] = w + G[1:] @ mean.scale(Tc) + Gd[1:] @ (u_next - u)
    nxt["c"] = uc

    AB = np.vstack([nxt[name].M for name in sizes])
    # truth outputs at the sample: y = G u + F_udot u_dot, u_dot = e (c - u)
    y = G @ u + Gd @ (c - u).scale(e_true)
    return Loop(law.name, AB[:, :nx], AB[:, nx:], y.M[:, :nx], dt=Tc)


def frequency_response(loop: Loop, w_rad_s: np.ndarray) -> np.ndarray:
    """``T(jw)`` (continuous) or ``T(exp(jw dt))`` (discrete), shape (outputs, inputs, F).

    Parameters
    ----------
    loop : Loop
        The closed loop.
    w_rad_s : numpy.ndarray
        The frequencies [rad/s], shape (F,) (a scalar is one frequency).
    """
    w = np.atleast_1d(np.asarray(w_rad_s, dtype=float))
    s = 1j * w if loop.dt is None else np.exp(1j * w * loop.dt)
    nx = loop.A.shape[0]
    M = s[:, None, None] * np.eye(nx) - loop.A
    X = np.linalg.solve(M, np.broadcast_to(loop.B, (len(w), *loop.B.shape)))
    T = loop.C @ X
    out: np.ndarray = np.moveaxis(T, 0, -1)
    return out


@dataclass(frozen=True)
class Peak:
    """Largest magnitude of one entry, where it is, and the closed form beside it.

    Attributes
    ----------
    controller : str
        The law's name.
    input, output : str
        The entry: the reference's output and the achieved output (names of ``OUTPUTS``).
    magnitude : float
        The largest ``|T[output, input]|`` (:func:`find_peak`).
    frequency_rad_s : float
        Where it is [rad/s].
    predicted_magnitude, predicted_frequency_rad_s : float or None
        The closed form's peak and its frequency [rad/s] (:func:`closed_form_peak`);
        None where there is none (a law other than INDI, or where it does not apply).
    """

    controller: str
    input: str
    output: str
    magnitude: float
    frequency_rad_s: float
    predicted_magnitude: float | None = None
    predicted_frequency_rad_s: float | None = None

    @property
    def decoupled(self) -> bool:
        return self.magnitude < DECOUPLED

    def as_json(self) -> dict[str, object]:
        return asdict(self)


def frequency_grid(loop: Loop, lo: float = 0.01, hi: float = 1e4, points: int = 2000) -> np.ndarray:
    """Log-spaced frequencies [rad/s] from ``lo`` to ``hi``, below Nyquist for a discrete loop.

    Parameters
    ----------
    loop : Loop
        The closed loop, for its Nyquist frequency.
    lo, hi : float
        The first and last frequency [rad/s]; a ``hi`` at or above a discrete loop's
        Nyquist frequency is taken just below it.
    points : int
        How many frequencies.
    """
    return np.geomspace(lo, min(hi, loop.nyquist_rad_s * 0.999999), points)


def find_peak(
    loop: Loop,
    output: int,
    input: int,
    lo: float = 0.01,
    hi: float = 1e4,
    points: int = 2000,
    response: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[float, float]:
    """``(magnitude, frequency)`` of the largest ``|T[output, input]|``.

    Found on a log grid from ``lo`` to ``hi`` (or Nyquist) and refined between the grid
    points around the maximum.

    Parameters
    ----------
    loop : Loop
        The closed loop.
    output, input : int
        The entry: its row and its column of ``T`` (indices of ``OUTPUTS``).
    lo, hi : float
        The grid's first and last frequency [rad/s] (:func:`frequency_grid`).
    points : int
        How many frequencies the grid holds.
    response : tuple[numpy.ndarray, numpy.ndarray] or None
        ``(grid, T)`` already computed (:func:`frequency_grid`,
        :func:`frequency_response`): then ``lo``, ``hi`` and ``points`` are not used;
        ``None``: computed here.
    """
    grid, T = response if response is not None else _response_on_grid(loop, lo, hi, points)
    mag = np.abs(T[output, input])
    i = int(np.argmax(mag))
    if mag[i] < DECOUPLED:
        return float(mag[i]), float(grid[i])
    lo_i, hi_i = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]

    def neg(logw: float) -> float:
        return -float(np.abs(frequency_response(loop, np.exp(logw))[output, input, 0]))

    res = optimize.minimize_scalar(
        neg, bounds=(np.log(lo_i), np.log(hi_i)), method="bounded", options={"xatol": 1e-10}
    )
    if -res.fun >= mag[i]:
        return float(-res.fun), float(np.exp(res.x))
    return float(mag[i]), float(grid[i])


def _response_on_grid(
    loop: Loop, lo: float = 0.01, hi: float = 1e4, points: int = 2000
) -> tuple[np.ndarray, np.ndarray]:
    grid = frequency_grid(loop, lo, hi, points)
    return grid, frequency_response(loop, grid)


def closed_form_peak(airframe: Airframe, output: int, input: int) -> tuple[float, float] | None:
    """(26)-(27) for INDI, generalised to any entry of a square two-motor-type airframe.

    With two corner frequencies ``e1 < e2``, ``T_ij(s) = c1 e1/(s+e1) + c2 e2/(s+e2)``
    where ``c_t`` sums ``G[i,n] G^-1[n,j]`` over the motors of type ``t``; off the diagonal
    ``c1 + c2 = 0``, so ``T_ij = c1 (e1 - e2) s / ((s+e1)(s+e2))`` (22): peak
    ``|c1 (e1 - e2)| / (e1 + e2)`` at ``sqrt(e1 e2)``. ``None`` where it does not apply.

    Parameters
    ----------
    airframe : Airframe
        The vehicle: a square ``F_u`` and motors of two corner frequencies, or no peak.
    output, input : int
        The entry ``T[output, input]`` (indices of ``OUTPUTS``), off the diagonal.
    """
    G = airframe.F_u
    if G.shape[0] != G.shape[1] or output == input:
        return None
    types = np.unique(airframe.eps_u)
    if len(types) != 2:
        return None
    e1, e2 = types
    Ginv = np.linalg.inv(G)
    slow = airframe.eps_u == e1
    c1 = float(G[output, slow] @ Ginv[slow, input])
    return float(abs(c1 * (e1 - e2)) / (e1 + e2)), float(np.sqrt(e1 * e2))


@dataclass(frozen=True)
class Bandwidth:
    """-3 dB bandwidth of a diagonal entry, and INDI's first-order bounds (Fig. 4).

    Attributes
    ----------
    controller : str
        The law's name.
    output : str
        The entry's output (a name of ``OUTPUTS``).
    bandwidth_rad_s : float or None
        The bandwidth [rad/s] (:func:`find_bandwidth`); None where the grid holds none.
    slowest_actuator_rad_s, fastest_actuator_rad_s : float
        The smallest and largest corner frequency of the actuators that act on the
        output [rad/s].
    between_first_orders : bool or None
        INDI's: whether the bandwidth lies between those two and ``|T_ii|`` between
        their two first orders (below half the Nyquist frequency); None for the other
        laws.
    """

    controller: str
    output: str
    bandwidth_rad_s: float | None
    slowest_actuator_rad_s: float
    fastest_actuator_rad_s: float
    between_first_orders: bool | None

    def as_json(self) -> dict[str, object]:
        return asdict(self)


def find_bandwidth(
    loop: Loop, output: int, response: tuple[np.ndarray, np.ndarray] | None = None
) -> float | None:
    """Frequency where ``|T_ii|`` first falls 3 dB below its low-frequency value.

    Parameters
    ----------
    loop : Loop
        The closed loop.
    output : int
        The entry ``T[output, output]`` (an index of ``OUTPUTS``).
    response : tuple[numpy.ndarray, numpy.ndarray] or None
        ``(grid, T)`` already computed (:func:`frequency_grid`,
        :func:`frequency_response`); ``None``: computed here, on the default grid.
    """
    grid, T = response if response is not None else _response_on_grid(loop)
    mag = np.abs(T[output, output])
    target = mag[0] / np.sqrt(2.0)
    below = np.nonzero(mag < target)[0]
    if len(below) == 0 or below[0] == 0:
        return None
    j = below[0]

    def f(logw: float) -> float:
        return float(np.abs(frequency_response(loop, np.exp(logw))[output, output, 0]) - target)

    return float(np.exp(optimize.brentq(f, np.log(grid[j - 1]), np.log(grid[j]), xtol=1e-12)))


def acting_corner_frequencies(airframe: Airframe, output: int) -> np.ndarray:
    """Corner frequencies of the actuators that act on ``output``."""
    out: np.ndarray = airframe.eps_u[acting(airframe.F_u)[output]]
    return out


@dataclass(frozen=True)
class CouplingReport:
    """Peaks of every off-diagonal entry and bandwidths of every diagonal one.

    Attributes
    ----------
    airframe : str
        The airframe's name.
    discrete : bool
        Whether the loops are the ones the code runs (:func:`discrete_loop`), not the
        continuous ones (:func:`continuous_loop`).
    rate_hz : float or None
        The control rate of the discrete loops [Hz]; None for continuous ones.
    peaks : tuple of Peak
        Every off-diagonal entry's peak, law by law.
    bandwidths : tuple of Bandwidth
        Every diagonal entry's bandwidth, law by law.
    loops : dict[str, Loop]
        The loops, by law name.
    """

    airframe: str
    discrete: bool
    rate_hz: float | None
    peaks: tuple[Peak, ...]
    bandwidths: tuple[Bandwidth, ...]
    loops: dict[str, Loop]

    def strongest(self, controller: str) -> Peak:
        return max((p for p in self.peaks if p.controller == controller), key=lambda p: p.magnitude)

    def as_json(self) -> dict[str, object]:
        return {
            "airframe": self.airframe,
            "discrete": self.discrete,
            "rate_hz": self.rate_hz,
            "peaks": [p.as_json() for p in self.peaks],
            "bandwidths": [b.as_json() for b in self.bandwidths],
        }


def off_diagonal_peaks(
    airframe: Airframe,
    loop: Loop,
    response: tuple[np.ndarray, np.ndarray] | None = None,
) -> list[Peak]:
    """The peak of every off-diagonal entry; INDI's with its closed form beside it."""
    response = response if response is not None else _response_on_grid(loop)
    m = loop.C.shape[0]
    peaks = []
    for i in range(m):
        for j in range(m):
            if i == j:
                continue
            mag, freq = find_peak(loop, i, j, response=response)
            pred = closed_form_peak(airframe, i, j) if loop.kind == ControllerKind.INDI else None
            peaks.append(
                Peak(
                    str(loop.kind),
                    OUTPUTS[j],
                    OUTPUTS[i],
                    mag,
                    freq,
                    None if pred is None else pred[0],
                    None if pred is None else pred[1],
                )
            )
    return peaks


def coupling_report(
    airframe: Airframe,
    discrete: bool = False,
    laws: dict[LawName, LawConfig] | None = None,
) -> CouplingReport:
    """Analyse the three laws on ``airframe``, continuous or as implemented.

    Parameters
    ----------
    airframe : Airframe
        The vehicle.
    discrete : bool
        Analyse the loops the code runs (:func:`discrete_loop`), not the continuous ones.
    laws : dict[LawName, LawConfig] or None
        In the discrete analysis, each law's settings by name; a law it leaves out (all,
        for ``None``) takes the defaults of :class:`~vsqp_link.control.laws.LawConfig`.
        Not read by the continuous one.
    """
    peaks: list[Peak] = []
    bands: list[Bandwidth] = []
    loops: dict[str, Loop] = {}
    m = airframe.n_outputs
    for kind in (ControllerKind.INDI, ControllerKind.ANDI, ControllerKind.LL_INDI):
        if discrete:
            law = (laws or {}).get(kind, LawConfig(kind=kind))
            loop = discrete_loop(airframe, law)
        else:
            loop = continuous_loop(airframe, kind)
        loops[kind.value] = loop
        response = _response_on_grid(loop)
        peaks += off_diagonal_peaks(airframe, loop, response)
        grid, T = response
        for i in range(m):
            acting = acting_corner_frequencies(airframe, i)
            lo_e, hi_e = float(acting.min()), float(acting.max())
            bw = find_bandwidth(loop, i, response=response)
            between = None
            if kind == ControllerKind.INDI:
                mag = np.abs(T[i, i])
                slow = np.abs(lo_e / (1j * grid + lo_e))
                fast = np.abs(hi_e / (1j * grid + hi_e))
                band = grid < 0.5 * loop.nyquist_rad_s
                between = bool(
                    bw is not None
                    and lo_e * (1 - 1e-6) <= bw <= hi_e * (1 + 1e-6)
                    and np.all(mag[band] >= slow[band] * (1 - 1e-6) - 1e-12)
                    and np.all(mag[band] <= fast[band] * (1 + 1e-6) + 1e-12)
                )
            bands.append(Bandwidth(kind.value, OUTPUTS[i], bw, lo_e, hi_e, between))
    rate = airframe.control_rate_hz if discrete else None
    return CouplingReport(airframe.name, discrete, rate, tuple(peaks), tuple(bands), loops)


def heterogeneity_sweep(
    airframe: Airframe,
    ratios: np.ndarray,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
) -> list[tuple[float, Peak]]:
    """The strongest INDI coupling as the fast motors get faster, ``e2 = ratio e1``.

    The slowest motors keep their corner frequency; every faster motor is set to
    ``ratio`` times it (continuous analysis). The ratios are shared among ``workers``
    processes; ``progress`` is told of each ratio done.

    Parameters
    ----------
    airframe : Airframe
        The vehicle swept.
    ratios : numpy.ndarray
        The ratios ``e2 / e1``, shape (R,).
    workers : int
        Processes, at least 1 (1: this one).
    progress : Callable[[int], None] or None
        Called with the count of ratios just done; ``None``: not told.
    """
    pieces = [(airframe, ratios[rows]) for rows in split(len(ratios), workers)]
    return [row for rows in run(_sweep_piece, pieces, workers, progress) for row in rows]


def _sweep_piece(
    piece: tuple[Airframe, np.ndarray], count: Callable[[int], None]
) -> list[tuple[float, Peak]]:
    airframe, ratios = piece
    e = airframe.eps_u
    slow = e == e.min()
    out = []
    for ratio in ratios:
        swept = airframe.with_corner_frequencies(np.where(slow, e, e.min() * ratio))
        loop = continuous_loop(swept, ControllerKind.INDI)
        best = max(off_diagonal_peaks(swept, loop), key=lambda p: p.magnitude)
        out.append((float(ratio), best))
        count(1)
    return out
