"""What the master records at every committed synchronisation step (libcosim's "observer").

Columns, one per port ``"component.variable"``: for each connection the value sent by its start port ``y``
(an FMU output, before the artefacts) and the value received by its end port ``u`` (after them); then the
excited inputs; then the other recorded outputs (quantities of interest). Per step also the number of
passes (``iterations``), the final ``residual`` and whether the step ``converged``.
"""

from __future__ import annotations

from array import array
from collections.abc import Sequence

import numpy as np

from fmicpem.master.result import CoSimulationResult
from fmicpem.master.wiring import Wiring
from fmicpem.system.model import System


class Recorder:
    """Column layout and append-only buffers of one run on the grid ``t_n = n dt``, ``n = 0..n_steps``."""

    def __init__(self, system: System, wiring: Wiring, excitation: dict[str, np.ndarray]):
        self.columns: list[str] = []
        self._live: list[tuple] = []  # (column, "out" component/position or "conn" index) read at every step
        self._excited: list[tuple[int, np.ndarray]] = []  # (column, values on the grid)
        for i, c in enumerate(system.connections):
            for port, where in ((c.start, ("out",) + wiring.sources[i]), (c.end, ("conn", i))):
                self._add(f"{port[0]}.{port[1]}", where)
        for key, values in excitation.items():
            self._excited.append((len(self.columns), values))
            self.columns.append(key)
        for comp, var in wiring.recorded:
            self._add(f"{comp}.{var}", ("out", comp, wiring.outputs[comp].index(var)))
        self._values = array("d")
        self.iterations, self.residual = array("i"), array("d")
        self.non_converged: list[int] = []
        self._sources: list[tuple[Sequence[float], int]] = []

    def _add(self, name: str, where: tuple) -> None:
        if name not in self.columns:
            self._live.append((len(self.columns), where))
            self.columns.append(name)

    @property
    def live_columns(self) -> list[str]:
        """The columns read from the run at every step (all but the excited inputs), in the order of ``record``'s
        ``bounds``."""
        return [self.columns[j] for j, _ in self._live]

    def bind(self, outputs: dict[str, Sequence[float]], received: Sequence[float]) -> None:
        """Where the live columns are read: each component's output buffer and the received values ``u``."""
        self._sources = [(outputs[w[1]], w[2]) if w[0] == "out" else (received, w[1]) for _, w in self._live]

    def record(self, iterations: int, residual: float, converged: bool,
               bounds: Sequence[float]) -> tuple[str, float] | None:
        """Append the current values as the next step and return None; or, if a value is not finite or exceeds
        its bound in magnitude (``bounds``: one per :attr:`live_columns`, in their units), append nothing and
        return ``(column, value)`` of the first such value."""
        row = [source[i] for source, i in self._sources]
        for (j, _), v, bound in zip(self._live, row, bounds):
            if not abs(v) <= bound:
                return self.columns[j], v
        if not converged:
            self.non_converged.append(len(self.iterations))
        self._values.extend(row)
        self.iterations.append(iterations)
        self.residual.append(residual)
        return None

    @property
    def steps(self) -> int:
        """Number of steps recorded (the grid index of the next one)."""
        return len(self.iterations)

    def result(self, dt: float, status: str, message: str, notes: list[str], wall_time: float) -> CoSimulationResult:
        """The recorded run as a :class:`CoSimulationResult`."""
        n = self.steps
        data = np.empty((n, len(self.columns)))
        live = np.frombuffer(self._values, dtype=float).reshape(n, len(self._live)) if self._live else None
        for k, (j, _) in enumerate(self._live):
            data[:, j] = live[:, k]
        for j, values in self._excited:
            data[:, j] = values[:n]
        converged = np.ones(n, dtype=bool)
        converged[self.non_converged] = False
        return CoSimulationResult.from_arrays(dt, self.columns, data, np.array(self.iterations, dtype=np.int32),
                                              np.array(self.residual), converged, status, message, notes, wall_time)
