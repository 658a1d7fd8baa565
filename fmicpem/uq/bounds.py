"""RQ3: fidelity bounds on theta from a surrogate with mean and standard deviation (thesis Secs. 3.2.1
Step 3, 3.3.3): the admissible set is D minus D_f (3.7), read on the PCK mean; the probability that a theta
is admissible is P[g > 0] = Phi(g(mu) / sigma), g the limit-state margin (phi - phi_adm for failure below).

* :meth:`FidelityBounds.intervals`: for each theta_i, the admissible intervals with the other components
  at their nominal values (a 1-D scan of ``n_grid`` points, sign changes refined by Brent's method);
* :meth:`FidelityBounds.map`: 2-D maps over a pair (i, j), others nominal, as grid arrays to plot;
* :meth:`FidelityBounds.check`: (admissible, probability, mu, sigma) of one theta.

Interval ends at the scanned range mean "admissible up to the range", not a root.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from scipy.optimize import brentq

from fmicpem.uq.limit_state import LimitState


class Predictor(Protocol):
    """A surrogate of phi: ``predict(X (n, d)) -> (mean (n,), std (n,))`` (e.g. :class:`PCKResult`)."""

    def predict(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class Check(NamedTuple):
    """One theta: admissible on the mean, P[admissible], predicted mean and std of phi."""

    admissible: bool
    probability: float
    mean: float
    std: float


@dataclass(frozen=True)
class AdmissibleInterval:
    """theta_``index`` scanned on ``grid`` (others nominal): ``mean``, ``std``, ``probability`` admissible,
    and the admissible ``intervals`` [(a, b), ...] on the mean."""

    index: int
    grid: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    probability: np.ndarray
    intervals: list[tuple[float, float]]


@dataclass(frozen=True)
class AdmissibleMap:
    """Pair (i, j), others nominal: axes ``xi`` (n,), ``xj`` (m,) and (m, n) arrays indexed [j, i] (as
    ``plt.contourf(xi, xj, ...)`` takes them) of ``mean``, ``std``, ``probability`` and ``admissible``."""

    i: int
    j: int
    xi: np.ndarray
    xj: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    probability: np.ndarray
    admissible: np.ndarray


class FidelityBounds:
    """Bounds from ``predictor`` for ``limit_state`` around ``nominal`` (d,) within ``ranges`` (d, 2)
    (e.g. :func:`fmicpem.uq.design.quantile_ranges`); units of theta."""

    def __init__(self, predictor: Predictor, limit_state: LimitState, nominal: np.ndarray, ranges: np.ndarray):
        self.predictor, self.limit_state = predictor, limit_state
        self.nominal = np.asarray(nominal, dtype=float).ravel()
        self.ranges = np.asarray(ranges, dtype=float).reshape(len(self.nominal), 2)

    def _points(self, columns: dict[int, np.ndarray]) -> np.ndarray:
        n = len(next(iter(columns.values())))
        X = np.tile(self.nominal, (n, 1))
        for i, values in columns.items():
            X[:, i] = values
        return X

    def _margin(self, i: int, value: float) -> float:
        return float(self.limit_state.margin(self.predictor.predict(self._points({i: np.array([value])}))[0])[0])

    def intervals(self, n_grid: int = 201, xtol: float = 1e-12) -> list[AdmissibleInterval]:
        """Admissible intervals of each theta_i, the others at nominal."""
        out = []
        for i, (lo, hi) in enumerate(self.ranges):
            grid = np.linspace(lo, hi, n_grid)
            mean, std = self.predictor.predict(self._points({i: grid}))
            g = self.limit_state.margin(mean)
            ok = g > 0
            edges = [brentq(lambda v: self._margin(i, v), grid[k], grid[k + 1], xtol=xtol * max(1.0, abs(hi - lo)))
                     for k in np.flatnonzero(ok[:-1] != ok[1:])]
            bounds = ([lo] if ok[0] else []) + edges + ([hi] if ok[-1] else [])
            out.append(AdmissibleInterval(i, grid, mean, std, self.limit_state.probability_admissible(mean, std),
                                          list(zip(bounds[::2], bounds[1::2]))))
        return out

    def map(self, i: int, j: int, n: int = 101) -> AdmissibleMap:
        """2-D admissible map over (theta_i, theta_j) on an n x n grid, the others at nominal."""
        xi, xj = np.linspace(*self.ranges[i], n), np.linspace(*self.ranges[j], n)
        Gi, Gj = np.meshgrid(xi, xj)
        mean, std = self.predictor.predict(self._points({i: Gi.ravel(), j: Gj.ravel()}))
        mean, std = mean.reshape(Gi.shape), std.reshape(Gi.shape)
        return AdmissibleMap(i, j, xi, xj, mean, std, self.limit_state.probability_admissible(mean, std),
                             self.limit_state.margin(mean) > 0)

    def check(self, theta: np.ndarray) -> Check:
        """Is ``theta`` (d,) admissible? (on the mean), with P[phi admissible] = Phi(g(mu) / sigma)."""
        mean, std = self.predictor.predict(np.asarray(theta, dtype=float).reshape(1, -1))
        return Check(bool(self.limit_state.margin(mean[0]) > 0),
                     float(self.limit_state.probability_admissible(mean, std)[0]), float(mean[0]), float(std[0]))
