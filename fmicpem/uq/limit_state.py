"""The admissibility criterion on the fidelity: phi_adm and the side on which failure lies.

Thesis Eq. (3.7): failure is phi(theta) <= phi_adm (``failure="below"``, the default); ``failure="above"``
serves an output that must stay small (phi >= phi_adm fails). The margin g = phi - phi_adm (or
phi_adm - phi) is > 0 where theta is admissible and <= 0 in the failure domain D_f.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import norm

SIDES = ("below", "above")


@dataclass(frozen=True)
class LimitState:
    """``phi_adm`` (unit of phi) and the ``failure`` side ("below": phi <= phi_adm fails)."""

    phi_adm: float
    failure: str = "below"

    def __post_init__(self) -> None:
        if self.failure not in SIDES:
            raise ValueError(f"failure must be one of {', '.join(SIDES)}, got '{self.failure}'")

    def margin(self, phi: np.ndarray | float) -> np.ndarray:
        """g(phi): > 0 admissible, <= 0 failure."""
        phi = np.asarray(phi, dtype=float)
        return phi - self.phi_adm if self.failure == "below" else self.phi_adm - phi

    def probability_admissible(self, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
        """P[g > 0] for phi ~ N(mean, std^2): Phi(g(mean) / std) (a step where std = 0)."""
        g, std = self.margin(mean), np.asarray(std, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(std > 0, g / std, np.where(g > 0, np.inf, -np.inf))
        return norm.cdf(z)
