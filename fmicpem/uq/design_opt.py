"""Step 4: optimal control-system design (thesis Eq. 3.12).

    minimise  w1 c(theta) - w2 phi_PCE(theta)   subject to   g(mu_PCK(theta)) - k sigma_PCK(theta) >= 0

over the components of theta the designer controls (``bounds``: index -> (low, high), e.g. the tolerated
delay or gain error of a sensor), the others held at ``nominal``; c is the designer's cost (e.g. per unit
of tightened tolerance), g the limit-state margin (phi - phi_adm for failure below) and k = ``k_sigma``
an optional safety margin in PCK standard deviations (0: the thesis's hard constraint on the PCK mean).
SLSQP from ``n_starts`` Latin-hypercube starting points (seeded) in the controlled box, on variables scaled
to [0, 1]; the best feasible optimum is reported.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np
from scipy.optimize import minimize

from fmicpem.uq._rng import rng as _rng
from fmicpem.uq.bounds import Predictor
from fmicpem.uq.design import lhs_unit
from fmicpem.uq.limit_state import LimitState


class MeanPredictor(Protocol):
    """A surrogate of phi: ``predict(X (n, d)) -> mean (n,)`` (e.g. :class:`PCEResult`)."""

    def predict(self, X: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class OptimalDesign:
    """The optimum ``theta`` (d,), its objective, cost, PCE and PCK predictions and ``constraint`` value
    g(mu) - k sigma (>= 0 feasible); how many of the ``n_starts`` starts ended feasible."""

    theta: np.ndarray
    objective: float
    cost: float
    phi_pce: float
    phi_pck_mean: float
    phi_pck_std: float
    constraint: float
    feasible: bool
    n_starts: int
    n_feasible: int
    seed: int
    message: str


def optimal_design(pce: MeanPredictor, pck: Predictor, limit_state: LimitState, nominal: np.ndarray,
                   bounds: dict[int, tuple[float, float]], cost: Callable[[np.ndarray], float], w1: float = 1.0,
                   w2: float = 1.0, k_sigma: float = 0.0, n_starts: int = 10, seed: int = 0,
                   ftol: float = 1e-10) -> OptimalDesign:
    """Solve (3.12) over the components in ``bounds``; ``cost(theta (d,)) -> float``."""
    nominal = np.asarray(nominal, dtype=float).ravel()
    index = np.array(sorted(bounds), dtype=int)
    lo, hi = np.array([bounds[i] for i in index], dtype=float).T

    def theta(z: np.ndarray) -> np.ndarray:
        t = nominal.copy()
        t[index] = lo + np.clip(z, 0.0, 1.0) * (hi - lo)
        return t

    def objective(z: np.ndarray) -> float:
        t = theta(z)
        return float(w1 * cost(t) - w2 * pce.predict(t[None])[0])

    def constraint(z: np.ndarray) -> float:
        mean, std = pck.predict(theta(z)[None])
        return float(limit_state.margin(mean[0]) - k_sigma * std[0])

    runs = [minimize(objective, z0, method="SLSQP", bounds=[(0.0, 1.0)] * len(index),
                     constraints=[{"type": "ineq", "fun": constraint}], options={"ftol": ftol, "maxiter": 500})
            for z0 in lhs_unit(n_starts, len(index), _rng(seed))]
    feasible = [r for r in runs if constraint(r.x) >= -1e-8]
    best = min(feasible, key=lambda r: objective(r.x)) if feasible else max(runs, key=lambda r: constraint(r.x))
    t = theta(best.x)
    mean, std = pck.predict(t[None])
    return OptimalDesign(t, objective(best.x), float(cost(t)), float(pce.predict(t[None])[0]), float(mean[0]),
                         float(std[0]), constraint(best.x), bool(feasible), n_starts, len(feasible), seed,
                         str(best.message))
