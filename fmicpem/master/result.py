"""What a co-simulation run returns: signals on the synchronisation grid, iteration counts, status."""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd


@dataclass
class CoSimulationResult:
    """Recorded run of the master.

    data: DataFrame indexed by time [s] with one column per port "component.variable": for the start of
    a connection the sent value y, for its end the received value u (after the artefacts), plus excitation
    inputs and the recorded outputs; then "iterations" (passes of Algorithm 1's loop at that step; at t = 0
    the initial algebraic loop), "residual" (largest change of a received signal in the last pass, in its
    unit) and "converged" (False where the step hit max_iterations).
    status: "ok"; "unstable" (a signal exceeded the settings' blowup or its blowup_bounds entry: the coupling
    diverged; data stops at the last good step); or "failed" (an FMU refused a call or returned a non-finite
    value; ``message`` says when, which component and which variable). non_converged: grid indices of the steps
    that hit max_iterations. notes: how the master adapted to the FMUs (non-iterative coupling, held inputs).
    """

    data: pd.DataFrame
    status: str = "ok"
    message: str = ""
    non_converged: list[int] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    wall_time: float = 0.0

    @classmethod
    def from_arrays(cls, dt: float, columns: list[str], values: np.ndarray, iterations: np.ndarray,
                    residual: np.ndarray, converged: np.ndarray, status: str, message: str, notes: list[str],
                    wall_time: float) -> CoSimulationResult:
        """Assemble a result from ``values`` (steps x columns) on the grid ``n dt``."""
        frame = pd.DataFrame(values, columns=columns, index=pd.Index(np.arange(len(values)) * dt, name="time"))
        frame["iterations"] = iterations
        frame["residual"] = residual
        frame["converged"] = converged
        return cls(frame, status, message, np.flatnonzero(~converged).tolist(), list(notes), wall_time)

    def __getitem__(self, column: str) -> np.ndarray:
        return self.data[column].to_numpy()

    @property
    def time(self) -> np.ndarray:
        """Time instants of the synchronisation grid [s]."""
        return self.data.index.to_numpy()

    def save(self, path: str | Path) -> Path:
        """Write ``data`` to ``.csv`` or ``.parquet`` (by suffix; Parquet needs pyarrow or fastparquet)."""
        path = Path(path)
        if path.suffix == ".parquet":
            if not any(importlib.util.find_spec(m) for m in ("pyarrow", "fastparquet")):
                raise ValueError(f"{path}: writing Parquet needs pyarrow or fastparquet (pip install pyarrow); "
                                 "use .csv")
            self.data.to_parquet(path)
        elif path.suffix == ".csv":
            self.data.to_csv(path)
        else:
            raise ValueError(f"{path}: unsupported result format (use .csv or .parquet)")
        return path
