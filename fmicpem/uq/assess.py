"""Step 4: fidelity assessment of a test from measured or estimated theta (thesis Sec. 3.2.1).

The PCE mean documents the achieved fidelity where theta is likely; the PCK mean and std (refined near the
limit state) tell whether phi_adm is reached, with P[admissible] = Phi(g(mu) / sigma) when a limit state
is given.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fmicpem.uq.limit_state import LimitState
from fmicpem.uq.pce import PCEResult
from fmicpem.uq.pck import PCKResult


@dataclass(frozen=True)
class Assessment:
    """Predictions at ``theta`` (n, d): ``pce`` (n,) or None, ``pck_mean``, ``pck_std`` (n,) or None, and
    ``probability`` (n,) of being admissible (PCK and limit state given) or None."""

    theta: np.ndarray
    pce: np.ndarray | None
    pck_mean: np.ndarray | None
    pck_std: np.ndarray | None
    probability: np.ndarray | None


def assess(theta: np.ndarray, pce: PCEResult | None = None, pck: PCKResult | None = None,
           limit_state: LimitState | None = None) -> Assessment:
    """Predict phi at ``theta`` ((d,) or (n, d), units of theta) with the surrogates given."""
    if pce is None and pck is None:
        raise ValueError("give a PCE, a PCK or both")
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    mean, std = pck.predict(theta) if pck is not None else (None, None)
    probability = limit_state.probability_admissible(mean, std) if limit_state and pck is not None else None
    return Assessment(theta, pce.predict(theta) if pce is not None else None, mean, std, probability)
