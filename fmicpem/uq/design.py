"""Step 1 designs: nested Latin hypercubes in the probability space (thesis Secs. 2.1.3, 5.1.1).

A design of N points is built in the unit hypercube of probabilities u in (0, 1)^d and mapped to the
physical parameters theta through the marginals' quantile functions, theta_i = F_i^{-1}(u_i) (independent
components, thesis Sec. 3.3.1, Table 5.1). Sizes N0, m N0, m^2 N0, ... (m = 2 by default, the thesis's
N0 x 2^k) are nested: each extension fills, in every dimension, the m - 1 empty sub-strata of each old
stratum, so every prefix of size N0 m^k is itself a Latin hypercube (one point per stratum 1/N per dimension).
Of several random matchings of the new strata, the most space-filling one (criterion on u) is kept.
OpenTURNS has no nested LHS (``LHSExperiment`` redraws at each size).

Every draw comes from ``seed``: level k uses the stream (seed, k), so ``nested_lhs(..., levels=3)`` equals
``nested_lhs(..., levels=0)`` extended three times.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import openturns as ot
from scipy.spatial.distance import pdist

from fmicpem.uq._rng import rng as _rng

CRITERIA = ("phip", "maximin")
_U_MIN = np.finfo(float).tiny
_U_MAX = 1.0 - np.finfo(float).epsneg


def check_independent(distribution: ot.Distribution) -> None:
    """Raise ValueError unless ``distribution`` has independent components (all of fmicpem.uq assumes it)."""
    if not distribution.hasIndependentCopula():
        raise ValueError("fmicpem.uq needs independent input components (an independent copula)")


def to_physical(u: np.ndarray, distribution: ot.Distribution) -> np.ndarray:
    """Probabilities ``u`` (n, d) in (0, 1) -> physical points (n, d), theta_i = F_i^{-1}(u_i)."""
    check_independent(distribution)
    u = np.clip(np.atleast_2d(np.asarray(u, dtype=float)), _U_MIN, _U_MAX)
    columns = [np.asarray(distribution.getMarginal(i).computeQuantile(u[:, i])).ravel()
               for i in range(distribution.getDimension())]
    return np.column_stack(columns)


def quantile_ranges(distribution: ot.Distribution, p: float = 1e-4) -> np.ndarray:
    """Per-dimension ranges (d, 2) [F_i^{-1}(p), F_i^{-1}(1 - p)] (the bounds of a bounded marginal at p = 0)."""
    return to_physical(np.array([[p] * distribution.getDimension(), [1 - p] * distribution.getDimension()]),
                       distribution).T


def space_filling(u: np.ndarray, criterion: str = "phip", p: float = 50.0) -> float:
    """Score of unit-cube points ``u`` (n, d), lower is better: PhiP = (sum_{i<j} d_ij^-p)^(1/p), or
    minus the smallest distance (maximin)."""
    dist = pdist(u)
    if criterion == "maximin":
        return -float(dist.min())
    if criterion != "phip":
        raise ValueError(f"unknown criterion '{criterion}' (known: {', '.join(CRITERIA)})")
    dmin = dist.min()
    return float(dmin ** -1 * np.sum((dist / dmin) ** -p) ** (1 / p))


@dataclass(frozen=True, eq=False)
class NestedLHS:
    """A nested Latin hypercube: ``u`` (N, d) probabilities, ``x`` (N, d) physical points (units of theta),
    ``strata`` (N, d) integer stratum of each point at the current size N, ``sizes`` the nested sizes
    (every prefix ``x[:n]`` for n in ``sizes`` is a Latin hypercube), and how it was drawn."""

    u: np.ndarray
    x: np.ndarray
    strata: np.ndarray
    sizes: tuple[int, ...]
    distribution: ot.Distribution
    seed: int
    candidates: int
    criterion: str

    def prefix(self, n: int) -> np.ndarray:
        """The first ``n`` physical points (a Latin hypercube when ``n`` is in ``sizes``)."""
        if n not in self.sizes:
            raise ValueError(f"{n} is not a nested size ({', '.join(map(str, self.sizes))})")
        return self.x[:n]


def _best(candidates: list[np.ndarray], old: np.ndarray, criterion: str) -> int:
    scores = [space_filling(np.vstack([old, c]), criterion) for c in candidates]
    return int(np.argmin(scores))


def nested_lhs(distribution: ot.Distribution, n0: int, levels: int = 0, seed: int = 0, factor: int = 2,
               candidates: int = 20, criterion: str = "phip") -> NestedLHS:
    """A Latin hypercube of ``n0`` points extended ``levels`` times by ``factor`` (sizes n0 factor^k).

    ``candidates`` random designs (or matchings, at each extension) are scored by ``criterion`` (see
    :func:`space_filling`) and the best is kept.
    """
    check_independent(distribution)
    if n0 < 2 or candidates < 1:
        raise ValueError("need n0 >= 2 and candidates >= 1")
    d = distribution.getDimension()
    gen = _rng(seed, 0)
    draws = [_lhs(n0, d, gen) for _ in range(candidates)]
    strata, u = draws[_best([c[1] for c in draws], np.empty((0, d)), criterion)]
    design = NestedLHS(u, to_physical(u, distribution), strata, (n0,), distribution, seed, candidates, criterion)
    for _ in range(levels):
        design = extend(design, factor)
    return design


def extend(design: NestedLHS, factor: int = 2) -> NestedLHS:
    """``design`` extended from N to ``factor`` N points; the first N points are kept unchanged."""
    if factor < 2:
        raise ValueError("factor must be >= 2")
    n, d = design.u.shape
    m = factor * n
    gen = _rng(design.seed, len(design.sizes))
    # sub-stratum of each old point at the new size, kept inside its old stratum (guards rounding)
    old = np.clip(np.floor(design.u * m).astype(int), design.strata * factor, design.strata * factor + factor - 1)
    empty = [np.setdiff1d(np.arange(m), old[:, j]) for j in range(d)]
    draws = []
    for _ in range(design.candidates):
        strata = np.column_stack([gen.permutation(e) for e in empty])
        draws.append((strata, (strata + gen.random(strata.shape)) / m))
    strata, u_new = draws[_best([c[1] for c in draws], design.u, design.criterion)]
    return replace(design, u=np.vstack([design.u, u_new]),
                   x=np.vstack([design.x, to_physical(u_new, design.distribution)]),
                   strata=np.vstack([old, strata]), sizes=design.sizes + (m,))


def _lhs(n: int, d: int, gen: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    strata = np.argsort(gen.random((n, d)), axis=0)
    return strata, (strata + gen.random((n, d))) / n


def lhs_unit(n: int, d: int, gen: np.random.Generator) -> np.ndarray:
    """A plain random Latin hypercube of ``n`` points in (0, 1)^d (e.g. for multi-start points)."""
    return _lhs(n, d, gen)[1]
