"""The inner-loop control laws: INDI (10), ANDI (5)/(9) and LL-INDI (28).

All three share :class:`~vsqp_link.control.pipeline.MeasurementPipeline` and the
first-order actuator model, and hand their allocation problem to the same allocators.
Nothing here assumes four actuators or four outputs beyond the pipeline's mapping of
outputs to sensors.

Discrete time at ``f_s`` (the airframe's control rate). ``z^-1`` is one sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

from vsqp_link.airframe import Airframe, slowest_acting
from vsqp_link.control.allocation import PseudoInverse, WeightedLeastSquares, WlsWeights
from vsqp_link.control.filters import FirstOrderActuatorModel, LeadLag
from vsqp_link.control.pipeline import MeasurementPipeline, PipelineConfig
from vsqp_link.errors import ConfigError
from vsqp_link.kernels import argument, compiled

if TYPE_CHECKING:
    from vsqp_link.control import _kernel as _compiled
    from vsqp_link.control._kernel import LawArguments
else:
    _compiled = compiled("vsqp_link.control._kernel")

__all__ = [
    "LAWS",
    "ActuatorGain",
    "Allocation",
    "ControllerKind",
    "InnerLoop",
    "Law",
    "LawConfig",
    "LawName",
    "law_of",
    "register_law",
]

LawName = str
"""A law's name, as the command line, the logs and the registry (:data:`LAWS`) spell it."""


class ControllerKind(StrEnum):
    """The names of the paper's three laws, for code that means one of them (the
    laws themselves, and any other, are the entries of :data:`LAWS`)."""

    ANDI = "andi"
    INDI = "indi"
    LL_INDI = "ll-indi"


@dataclass(frozen=True)
class Law:
    """A control law, as every command, the MAVLink protocol and `vsqp-link fc` know it.

    Attributes
    ----------
    name : str
        The command line's, the sequence files' and the logs' name (``andi``).
    label : str
        The name a ground station shows for its mode (``ANDI``).
    kernel : str
        The right-hand side the control kernel computes: a member of its ``Law`` enum
        (``control/_kernel.pyx``): ``ANDI`` (5) with (7)-(8), or ``INDI`` (10).
    lead_lag : bool
        LL-INDI's lead-lag (28) on the commands, after the allocation.
    mode : int
        Its MAVLink custom mode (``HEARTBEAT``, ``MAV_CMD_DO_SET_MODE``), and its
        value of `vsqp-link fc`'s ``VSQP_LAW`` parameter.
    doc : str
        One line on what it is, for ``--help`` and the docs.
    """

    name: str
    label: str
    kernel: str
    lead_lag: bool
    mode: int
    doc: str

    @property
    def inverts_actuators(self) -> bool:
        """Whether it inverts the actuators' dynamics (ANDI's (5)), not only the
        outputs' effectiveness (INDI's (10))."""
        return self.kernel == "ANDI"


LAWS: dict[LawName, Law] = {}
"""Every law, by name, in the order the commands fly them when none is named."""


def register_law(law: Law) -> Law:
    """Add ``law`` to :data:`LAWS`: every command, the protocol and `vsqp-link fc` then
    know it. A name or a mode already taken, or a kernel law the kernel does not have,
    is a :class:`ConfigError`.

    Parameters
    ----------
    law : Law
        The law; its ``kernel`` one of the kernel's (``ANDI``, ``INDI``), its ``mode``
        from 1 and below ``2**31``.
    """
    taken = next((k for k in LAWS.values() if law.mode == k.mode), None)
    if law.name in LAWS or taken is not None:
        raise ConfigError(f"law {law.name} (mode {law.mode}): its name or mode is taken")
    if law.kernel not in _KERNEL_LAWS or not 0 < law.mode < 2**31:
        raise ConfigError(
            f"law {law.name}: kernel {law.kernel!r} and mode {law.mode}: expected one of "
            f"{', '.join(_KERNEL_LAWS)} and a mode from 1"
        )
    LAWS[law.name] = law
    return law


def law_of(name: LawName) -> Law:
    """The law named ``name``; a :class:`ConfigError` naming the laws there are.

    Parameters
    ----------
    name : str
        A key of :data:`LAWS`, in any case, with blanks around it ignored.
    """
    law = LAWS.get(str(name).strip().lower())
    if law is None:
        raise ConfigError(f"unknown control law {name!r}: expected one of {', '.join(LAWS)}")
    return law


_KERNEL_LAWS = ("ANDI", "INDI")  # (control/_kernel.pyx's Law; tests/test_kernels.py holds it)

_K = ControllerKind
register_law(Law(_K.ANDI, "ANDI", "ANDI", False, 1, "actuator NDI: decoupled (5)-(9)"))
register_law(Law(_K.INDI, "INDI", "INDI", False, 2, "incremental NDI, the paper's (10)"))
register_law(Law(_K.LL_INDI, "LL-INDI", "INDI", True, 3, "INDI with a lead-lag (28)"))


class Allocation(StrEnum):
    """How increments are allocated to actuators."""

    PINV = "pinv"
    WLS = "wls"


class ActuatorGain(StrEnum):
    """Which ``eps_u`` ANDI inverts.

    ``zoh``: the zero-order-hold equivalent ``f_s (1 - exp(-e/f_s))``, the rate at which
    the sampled actuator really moves toward a held command; with it, ANDI's outputs
    are decoupled exactly at the samples. ``continuous``: the corner frequency itself,
    as the paper's (5) is written; at 500 Hz it leaves a residual coupling of a few per
    cent because the two motor types are discretised differently.
    """

    ZOH = "zoh"
    CONTINUOUS = "continuous"


@dataclass(frozen=True)
class LawConfig:
    """Settings of one inner loop.

    Attributes
    ----------
    kind : str
        The law's name (an entry of :data:`LAWS`).
    pipeline : PipelineConfig
        Filtering of measurements and actuator state.
    allocation : Allocation
    wls : WlsWeights
        Weights when ``allocation`` is WLS.
    andi_gain : ActuatorGain
    eps_u_model : numpy.ndarray, shape (n,) or (B, n), or None
        Corner frequencies the controller believes (its actuator model and ANDI's
        inversion) [rad/s]; ``None``: the airframe's. A batch of different beliefs
        models uncertain actuators (Monte Carlo).
    inversion_eps_u : numpy.ndarray, shape (n,) or (B, n), or None
        Corner frequencies used *only* in ANDI's inversion (5) and in ``eps_y`` (8), as
        in the paper's sensitivity study; the actuator model keeps ``eps_u_model``.
    inversion_F_u, inversion_F_udot : numpy.ndarray, shape (m, n) or (B, m, n), or None
        Effectiveness used only in the law's inversion and its ``F_udot`` term.
    """

    kind: LawName = ControllerKind.ANDI
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    allocation: Allocation = Allocation.PINV
    wls: WlsWeights = field(default_factory=WlsWeights)
    andi_gain: ActuatorGain = ActuatorGain.ZOH
    eps_u_model: np.ndarray | None = None
    inversion_eps_u: np.ndarray | None = None
    inversion_F_u: np.ndarray | None = None
    inversion_F_udot: np.ndarray | None = None


def _belief(
    value: np.ndarray | None, default: np.ndarray, name: str, shape: tuple[int, ...] | None = None
) -> np.ndarray:
    if value is None:
        return default
    value = np.asarray(value, dtype=float)
    expected = shape or default.shape
    if value.shape[-len(expected) :] != expected:
        raise ConfigError(
            f"{name}: expected shape {expected} (or a batch of it), got {value.shape}"
        )
    return value


class InnerLoop:
    """One of the three laws: its constants, designed here, and run by the control
    kernel once per control tick (:meth:`kernel_arguments`).

    Parameters
    ----------
    airframe : Airframe
    config : LawConfig
    batch : int
        Number of vehicles ``B``.
    u0 : numpy.ndarray, shape (n,) or (B, n), optional
        Initial actuator state; the hover trim by default.
    """

    def __init__(
        self, airframe: Airframe, config: LawConfig, batch: int = 1, u0: np.ndarray | None = None
    ) -> None:
        self.airframe = airframe
        self.config = config
        self.law = law = law_of(config.kind)
        self.kind = law.name
        fs = airframe.control_rate_hz
        self.fs = fs
        n = airframe.n_actuators
        eps = airframe.eps_u if config.eps_u_model is None else np.asarray(config.eps_u_model)
        if eps.shape[-1] != n:
            raise ConfigError(f"eps_u_model: expected {n} corner frequencies, got {eps.shape}")
        u0 = np.broadcast_to(airframe.hover_trim if u0 is None else u0, (batch, n)).copy()
        self.model = FirstOrderActuatorModel(eps, fs, u0)
        self.pipeline = MeasurementPipeline(airframe.F_u, airframe.F_udot, fs, config.pipeline)
        # what the law inverts: the airframe, unless a belief is given for the inversion
        F_u = _belief(config.inversion_F_u, airframe.F_u, "inversion_F_u")
        F_udot = _belief(config.inversion_F_udot, airframe.F_udot, "inversion_F_udot")
        self.F_udot_fs = F_udot * fs
        B_indi = F_u + F_udot * fs  # (10)
        if law.inverts_actuators:
            eps_inv = _belief(config.inversion_eps_u, eps, "inversion_eps_u", (n,))
            phi_inv = 1.0 - np.exp(-eps_inv / fs)
            self.eps_a = phi_inv * fs if config.andi_gain is ActuatorGain.ZOH else eps_inv
            B = B_indi * self.eps_a[..., None, :]  # (F_u + F_udot f_s) eps_u, (5)
            # (8) with the corner frequencies the inversion believes
            self.eps_y = slowest_acting(airframe.F_u, eps_inv)
        else:
            B = B_indi
        if config.allocation is Allocation.WLS:
            self.allocator: PseudoInverse | WeightedLeastSquares = WeightedLeastSquares(
                B, config.wls
            )
        else:
            self.allocator = PseudoInverse(B)
        self.lead_lag = LeadLag(eps, fs, u0) if law.lead_lag else None
        self.u_min = airframe.u_min
        self.u_max = airframe.u_max
        self.batch = batch

    def kernel_arguments(self) -> LawArguments:
        """The law's constants for the control kernel: each per-vehicle one as (B, .)
        when some belief differs between the vehicles, else as one row (1, .).

        The tick itself, in ``control/_kernel.pyx`` (``ControlKernel._inner``): ANDI's
        ``v = eps_y (y_d - y)`` (7)-(8) and ``rhs = v + F_udot f_s eps_u du[k-1]`` (5)
        with ``F_x x_dot = 0``; INDI's ``v = nu - y``, ``rhs = v + F_udot f_s du[k-1]``
        (10); ``du`` allocated within ``u_min - u, u_max - u``; the command
        ``clip(u + du)``, through LL-INDI's lead-lag (28) after the allocation (which
        does not know it); the actuator model advanced with the command.
        """
        batch, n = self.batch, self.airframe.n_actuators
        m = self.airframe.F_u.shape[0]
        # one row of constants for the whole batch unless some belief differs per vehicle
        per_vehicle = self.model.eps_u.ndim > 1 or self.F_udot_fs.ndim > 2
        andi = self.law.inverts_actuators
        per_vehicle |= andi and self.eps_a.ndim > 1
        per_vehicle |= np.ndim(getattr(self.allocator, "P", getattr(self.allocator, "A", 0))) > 2
        count = batch if per_vehicle else 1

        def rows(x: np.ndarray | float, *shape: int, count: int = count) -> np.ndarray:
            return argument(x, count, *shape)

        alloc = self.allocator
        wls = alloc if isinstance(alloc, WeightedLeastSquares) else None
        pinv = alloc if isinstance(alloc, PseudoInverse) else None
        ll = self.lead_lag
        law, allocator = _compiled.Law, _compiled.Allocator  # (the kernel's own enums)
        return {
            "kind": law[self.law.kernel],
            "eps": rows(self.model.eps_u, n),
            "phi": rows(self.model.phi, n),
            "mean_fraction": rows(self.model.mean_fraction, n),
            "eps_a": rows(self.eps_a if andi else np.ones(n), n),
            "eps_y": rows(self.eps_y if andi else np.ones(m), m),
            "F_udot_fs": rows(self.F_udot_fs, m, n),
            "allocation": allocator.PINV if wls is None else allocator.WLS,
            "P": rows(0.0 if pinv is None else pinv.P, n, m),
            "A_wls": rows(0.0 if wls is None else wls.A, m + n, n),
            "wv": rows(0.0 if wls is None else wls.Wv, m),
            "max_iter": 0 if wls is None else wls.max_iter,
            "ll_gain": None if ll is None else rows(ll.gain, n),
            "ll_zero": None if ll is None else rows(ll.zero, n),
            "ll_pole": None if ll is None else rows(ll.pole, n),
            "u_min": argument(self.u_min),
            "u_max": argument(self.u_max),
            "u0": rows(self.model.u, n, count=batch),
        }
