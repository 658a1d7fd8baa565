"""What a co-simulation run records: signals on the synchronisation grid, iteration counts, status."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd


@dataclass
class CoSimulationResult:
    """Recorded run of the master.

    data: DataFrame indexed by time [s] with one column per port "component.variable": for the start of
    a connection the sent value y, for its end the received value u (after the artefacts), plus excitation
    inputs and the recorded outputs; columns "iterations" (integrations of the step) and "residual" (largest
    change of a received signal in the last iteration, in its unit).
    status: "ok", "unstable" (signals blew up; data stops there) or "failed" (an FMU refused a call,
    ``message`` says which and why). non_converged: step indices that hit max_iterations.
    """

    data: pd.DataFrame
    status: str = "ok"
    message: str = ""
    non_converged: list[int] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    wall_time: float = 0.0

    @classmethod
    def from_arrays(cls, dt: float, columns: list[str], values: np.ndarray, iterations: np.ndarray,
                    residual: np.ndarray, status: str, message: str, non_converged: list[int],
                    notes: list[str], wall_time: float) -> "CoSimulationResult":
        frame = pd.DataFrame(values, columns=columns, index=pd.Index(np.arange(len(values)) * dt, name="time"))
        frame["iterations"] = iterations
        frame["residual"] = residual
        return cls(frame, status, message, list(non_converged), list(notes), wall_time)

    def __getitem__(self, column: str) -> np.ndarray:
        return self.data[column].to_numpy()

    @property
    def time(self) -> np.ndarray:
        """Time instants of the synchronisation grid [s]."""
        return self.data.index.to_numpy()

    def save(self, path: str | Path) -> Path:
        """Write the signals to ``.csv`` or ``.parquet`` (by suffix)."""
        path = Path(path)
        if path.suffix == ".parquet":
            self.data.to_parquet(path)
        elif path.suffix == ".csv":
            self.data.to_csv(path)
        else:
            raise ValueError(f"{path}: unsupported result format (use .csv or .parquet)")
        return path
