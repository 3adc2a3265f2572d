"""An in-memory trace of a run, at full precision: for tests and short studies.

Memory grows with the run; long runs go to the MCAP recorder instead. A sweep's batch
that needs one output over a window writes it where the sweep keeps it
(:class:`OutputWindow`).
"""

from __future__ import annotations

import numpy as np

from vsqp_link.hil.bridge import WholeTickSink
from vsqp_link.plant import PlantState, Truth
from vsqp_link.signals import ActuatorCommand, Marker, SensorPacket

__all__ = ["OutputWindow", "Trace"]

_EDGE = 1e-12  # [s] a window's edges, moved so a tick's time rounded to float falls inside


class Trace(WholeTickSink):
    """A :class:`~vsqp_link.hil.bridge.Sink` keeping every tick in lists.

    After the run, :meth:`array` stacks a field over time: shape (T, B, ...).
    Fields: ``time_s``, ``outputs``, ``y_desired``, ``y_used``, ``command``,
    ``motors``, ``attitude``, ``position``, ``velocity``, ``rates``; ``fields`` keeps
    only those named (and ``time_s``), as a large batch needs.
    """

    FIELDS = (
        "outputs",
        "command",
        "motors",
        "attitude",
        "position",
        "velocity",
        "rates",
        "y_desired",
        "y_used",
    )

    def __init__(self, fields: tuple[str, ...] | None = None) -> None:
        unknown = set(fields or ()) - set(self.FIELDS)
        if unknown:
            raise ValueError(f"Trace: no field {', '.join(sorted(unknown))}")
        self.fields = frozenset(self.FIELDS if fields is None else fields)
        self.columns: dict[str, list[np.ndarray]] = {}
        self.markers: list[Marker] = []

    def marker(self, marker: Marker) -> None:
        self.markers.append(marker)

    def _add(self, name: str, value: np.ndarray) -> None:
        if name in self.fields or name == "time_s":  # a copy: the loop writes its arrays again
            self.columns.setdefault(name, []).append(np.array(value))

    def record(
        self,
        time_us: int,
        state: PlantState,
        truth: Truth,
        packet: SensorPacket,
        command: ActuatorCommand,
    ) -> None:
        self._add("time_s", np.array(time_us * 1e-6))
        self._add("outputs", truth.outputs)
        self._add("command", command.u_pprz)
        self._add("motors", state.motors_pprz)
        self._add("attitude", state.attitude)
        self._add("position", state.position_ned_m)
        self._add("velocity", state.velocity_ned_m_s)
        self._add("rates", state.rates_rad_s)
        if command.internals is not None:
            self._add("y_desired", command.internals.y_desired)
            self._add("y_used", command.internals.y_used)

    def array(self, name: str) -> np.ndarray:
        return np.stack(self.columns[name])

    def window(self, name: str, start_s: float, end_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Times and values of ``name`` with ``start_s <= t < end_s`` (only those ticks
        stacked: a large batch's whole run would be copied twice over)."""
        t = self.array("time_s")
        sel = np.flatnonzero((t >= start_s - _EDGE) & (t < end_s - _EDGE))
        if not sel.size:
            return t[sel], self.array(name)[sel]
        column = self.columns[name]
        return t[sel], np.stack([column[i] for i in sel])


class OutputWindow:
    """A :class:`~vsqp_link.hil.bridge.Sink` writing one output of every vehicle of a
    batch, over :meth:`Trace.window`'s window (``start_s <= t < end_s``), into columns
    of an array it is given: row ``k`` is the window's ``k``-th tick.

    A Monte Carlo batch writes its a_z so into the sweep's array (a
    :class:`~vsqp_link.workers.Shared` one, on several workers): one copy a tick, of
    the batch's values only, where a :class:`Trace` copies each field whole and stacks
    them again after.

    Parameters
    ----------
    out : numpy.ndarray
        (rows, ...): as many rows as the window has ticks, at least.
    columns : slice
        The batch's vehicles' columns of ``out``.
    output : int
        Which of :data:`~vsqp_link.airframe.OUTPUTS`.
    start_s, end_s : float
        The window [s].
    """

    def __init__(
        self, out: np.ndarray, columns: slice, output: int, start_s: float, end_s: float
    ) -> None:
        self.out, self.columns, self.output = out, columns, output
        self._start, self._end = start_s - _EDGE, end_s - _EDGE
        self.times_us: list[int] = []

    @property
    def t_s(self) -> np.ndarray:
        """The window's ticks' times [s] (as :meth:`Trace.window` gives them)."""
        t: np.ndarray = np.array(self.times_us, dtype=float) * 1e-6
        return t

    def marker(self, marker: Marker) -> None:
        pass

    def record_plant(
        self, time_us: int, state: PlantState, truth: Truth, packet: SensorPacket
    ) -> None:
        if self._start <= time_us * 1e-6 < self._end:
            k = len(self.times_us)
            if k == len(self.out):
                raise RuntimeError(f"OutputWindow: more ticks in the window than {k} rows")
            self.out[k, self.columns] = truth.outputs[:, self.output]
            self.times_us.append(time_us)

    def record_command(
        self, time_us: int, state: PlantState, packet: SensorPacket, command: ActuatorCommand
    ) -> None:
        pass
