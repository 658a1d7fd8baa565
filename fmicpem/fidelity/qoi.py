"""Quantities of interest (thesis Sec. 3.1.2): a recorded signal, or a scalar derived from it.

A QoI reads the column ``signal`` ("component.variable") of a run's data, in the unit of that FMU variable.
``measure`` selects what is compared with the emulated system: "series" (the whole time series, gamma^2 of
Eq. 4.2) or a scalar of the recorded samples on [0, T] compared with (q - q_ref)^2 / q_ref^2: "max", "min",
"max_abs" (largest magnitude, an extreme), "mean", "std" (population standard deviation, ddof = 0) or "rms".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fmicpem.fidelity.indicators import gamma_squared, scalar_gamma_squared

if TYPE_CHECKING:
    from fmicpem.master import CoSimulationResult

MEASURES = {
    "max": np.max,
    "min": np.min,
    "max_abs": lambda x: np.max(np.abs(x)),
    "mean": np.mean,
    "std": np.std,
    "rms": lambda x: np.sqrt(np.mean(np.square(x))),
}


@dataclass(frozen=True)
class QoI:
    """A named quantity of interest: ``measure`` ("series" or a key of :data:`MEASURES`) of ``signal``."""

    name: str
    signal: str
    measure: str = "series"

    def __post_init__(self) -> None:
        if self.measure != "series" and self.measure not in MEASURES:
            raise ValueError(f"QoI '{self.name}': unknown measure '{self.measure}' "
                             f"(known: series, {', '.join(MEASURES)})")

    def gamma_squared(self, run: CoSimulationResult, reference: CoSimulationResult) -> float:
        """gamma^2 of this QoI in ``run`` against ``reference`` (both recorded on the same time grid)."""
        q, q_ref = run[self.signal], reference[self.signal]
        try:
            if self.measure == "series":
                return gamma_squared(q, q_ref, reference.time)
            measure = MEASURES[self.measure]
            return scalar_gamma_squared(float(measure(q)), float(measure(q_ref)))
        except ValueError as error:
            raise ValueError(f"QoI '{self.name}' ({self.measure} of {self.signal}): {error}") from None
