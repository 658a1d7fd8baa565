"""Step 3: adaptive PC-Kriging Monte Carlo simulation (AK-MCS) for P_f = P[theta in D_f] (thesis Sec. 2.3.4,
Eqs. 2.49-2.55, 3.9; Secs. 3.2.3, 3.3.3, 5.1.4).

Each step refits the sparse PCE and the PC-Kriging on all evaluations, predicts phi on a Monte Carlo
population S of theta and counts, with g the limit-state margin (:class:`LimitState`) and k = Phi^-1(1 -
delta / 2): P_f from mu_g <= 0 (2.49), P_f^+ from D_f^+ = {mu_g - k sigma <= 0} (2.53) and P_f^- from
D_f^- = {mu_g + k sigma <= 0} (2.54). It stops when P_f^+ - P_f^- <= ``tolerance`` P_f (thesis: 5 % in Sec.
2.3.4, 1 % in Sec. 3.2.3) with the population's coefficient of variation sqrt((1 - P_f) / (n P_f)) at most
``cov_target`` (or the population at ``n_mc_max``) on ``stop_steps`` consecutive steps, or when ``budget`` new
evaluations are spent. One step is the thesis's rule; it can stop confidently wrong when the initial design
misses a failure branch (the surrogate's margin is then narrow where it has never seen the branch), so by
default a second step must agree after one more batch. Until it stops, K = ``batch_size`` new points are
picked in the limit-state margin L = D_f^+ minus D_f^- (2.55): k-means clustering (k-means++ start, seeded)
of the margin points, in each cluster the point of largest misclassification probability P_m = Phi(-|mu_g| /
sigma) (2.52), and ``evaluate`` is called once with the K points (the caller may run them in parallel). With
K or fewer points in the margin (thesis Sec. 5.2.2, where phi_adm was raised by hand), all of them are taken
and the rest filled by the largest P_m outside the margin; the step's ``selection`` records it.

The population grows in stages (chunks of ``chunk_size``, regenerated from the seed at each step, so memory
stays bounded: about 10 chunk-sized arrays whatever n_mc): when the bounds criterion holds but the CoV is
above target, it grows to (1 - P_f) / (cov_target^2 P_f) points (10-fold when P_f = 0). The confidence
interval of P_f combines both errors: [Clopper-Pearson lower bound of P_f^-, upper bound of P_f^+] at level
``confidence``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Callable

import numpy as np
import openturns as ot
import pandas as pd
from scipy.spatial.distance import cdist
from scipy.stats import beta, norm

from fmicpem.uq._rng import child_seed, rng as _rng
from fmicpem.uq.design import check_independent
from fmicpem.uq.limit_state import LimitState
from fmicpem.uq.pce import _as_xy
from fmicpem.uq.pck import PCK, PCKResult

Evaluate = Callable[[np.ndarray], np.ndarray]


def clopper_pearson(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact binomial confidence interval of a proportion."""
    a = 1.0 - confidence
    lo = float(beta.ppf(a / 2, successes, n - successes + 1)) if successes > 0 else 0.0
    hi = float(beta.ppf(1 - a / 2, successes + 1, n - successes)) if successes < n else 1.0
    return lo, hi


def kmeans(data: np.ndarray, k: int, gen: np.random.Generator, iterations: int = 100) -> np.ndarray:
    """Cluster labels (n,) of ``data`` (n, d) into ``k`` clusters: k-means++ start, Lloyd iterations."""
    centers = [data[gen.integers(len(data))]]
    d2 = np.sum((data - centers[0]) ** 2, axis=1)
    for _ in range(1, k):
        i = gen.choice(len(data), p=d2 / d2.sum()) if d2.sum() > 0 else gen.integers(len(data))
        centers.append(data[i])
        d2 = np.minimum(d2, np.sum((data - data[i]) ** 2, axis=1))
    C = np.array(centers)
    labels = cdist(data, C, "sqeuclidean").argmin(axis=1)
    for _ in range(iterations):
        C = np.array([data[labels == j].mean(axis=0) if np.any(labels == j) else C[j] for j in range(k)])
        new = cdist(data, C, "sqeuclidean").argmin(axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
    return labels


def select_batch(points: np.ndarray, pm: np.ndarray, in_margin: np.ndarray, k: int, gen: np.random.Generator,
                 scale: np.ndarray) -> tuple[np.ndarray, str]:
    """Indices of ``k`` candidates to evaluate and a note of how they were chosen (see module doc).

    ``points`` (m, d) candidates, ``pm`` their P_m, ``in_margin`` whether they lie in L, ``scale`` (d,) to
    standardise the coordinates before clustering.
    """
    margin = np.flatnonzero(in_margin)
    if len(margin) > k:
        labels = kmeans(points[margin] / scale, k, gen)
        chosen = [margin[labels == j][np.argmax(pm[margin[labels == j]])] for j in np.unique(labels)]
        note = f"k-means of {len(margin)} margin points"
        pool = margin
    else:
        chosen, pool = list(margin), np.flatnonzero(~in_margin)
        note = f"only {len(margin)} margin points: all taken, {k - len(margin)} by largest P_m outside"
    rest = np.setdiff1d(pool, chosen)
    chosen += list(rest[np.argsort(-pm[rest], kind="stable")][:k - len(chosen)])
    return np.array(chosen, dtype=int), note


@dataclass(frozen=True)
class AKMCSStep:
    """One AK-MCS step: the PCK on ``n_evaluations`` points, P_f and its bounds on ``n_mc`` points,
    sampling ``cov`` of P_f, combined ``ci``, points in the margin, ``streak`` consecutive steps up to this one
    meeting the stop rule, points then added and how."""

    step: int
    n_evaluations: int
    n_mc: int
    pf: float
    pf_lower: float
    pf_upper: float
    ci_low: float
    ci_high: float
    cov: float
    n_margin: int
    pce_loo: float
    bounds_converged: bool
    streak: int
    n_added: int = 0
    selection: str = ""


@dataclass(frozen=True)
class RobustnessVerdict:
    """RQ2 (thesis Sec. 3.3.3, Eq. 5.4): ``robust`` True if the CI of P_f lies below ``eps_adm``, False if
    above, None if it contains eps_adm (more evaluations or Monte Carlo points needed)."""

    robust: bool | None
    pf: float
    ci: tuple[float, float]
    eps_adm: float
    message: str


@dataclass(frozen=True, eq=False)
class AKMCSResult:
    """P_f with its CI, the bounds, why it stopped, the history, all samples (X, Y) and the final PCK."""

    pf: float
    ci: tuple[float, float]
    pf_lower: float
    pf_upper: float
    converged: bool
    reason: str
    history: tuple[AKMCSStep, ...]
    X: np.ndarray
    Y: np.ndarray
    pck: PCKResult
    limit_state: LimitState
    seed: int
    confidence: float

    def table(self) -> pd.DataFrame:
        """The history, one row per step."""
        return pd.DataFrame([asdict(s) for s in self.history])

    def verdict(self, eps_adm: float) -> RobustnessVerdict:
        """Probabilistic robust fidelity P_f < eps_adm (RQ2), judged on the confidence interval."""
        lo, hi = self.ci
        robust = True if hi < eps_adm else False if lo >= eps_adm else None
        text = {True: "robust", False: "not robust", None: "undecided (the CI contains eps_adm)"}[robust]
        return RobustnessVerdict(robust, self.pf, self.ci, eps_adm,
                                 f"P_f = {self.pf:.3g}, {self.confidence:.0%} CI [{lo:.3g}, {hi:.3g}] vs "
                                 f"eps_adm = {eps_adm:.3g}: {text}")


class _Scan:
    """Counts over the population and the ``keep`` candidates of largest P_m seen so far."""

    def __init__(self, keep: int, d: int):
        self.keep, self.n, self.fail, self.upper, self.lower = keep, 0, 0, 0, 0
        self.points, self.pm, self.in_margin = np.empty((0, d)), np.empty(0), np.empty(0, dtype=bool)

    def add(self, X: np.ndarray, mean: np.ndarray, sd: np.ndarray, k: float, limit: LimitState) -> None:
        g = limit.margin(mean)
        plus, minus = g - k * sd <= 0, g + k * sd <= 0
        self.n += len(g)
        self.fail += int(np.count_nonzero(g <= 0))
        self.upper += int(np.count_nonzero(plus))
        self.lower += int(np.count_nonzero(minus))
        p = limit.probability_admissible(mean, sd)
        p = np.minimum(p, 1.0 - p)
        self.points = np.vstack([self.points, X])
        self.pm = np.concatenate([self.pm, p])
        self.in_margin = np.concatenate([self.in_margin, plus & ~minus])
        if len(self.pm) > self.keep:
            top = np.argpartition(-self.pm, self.keep)[:self.keep]
            self.points, self.pm, self.in_margin = self.points[top], self.pm[top], self.in_margin[top]

    @property
    def pf(self) -> tuple[float, float, float]:
        """P_f from the mean, D_f^- and D_f^+."""
        return self.fail / self.n, self.lower / self.n, self.upper / self.n

    @property
    def cov(self) -> float:
        return float(np.sqrt((self.n - self.fail) / (self.n * self.fail))) if self.fail else np.inf


@dataclass
class AKMCS:
    """AK-MCS with PC-Kriging for inputs ``distribution`` and criterion ``limit_state`` (see module doc).

    ``batch_size`` K points per step; ``budget``: most new evaluations (besides the initial design);
    ``tolerance``: of the bounds criterion; ``n_mc_initial`` / ``n_mc_max``: population sizes (multiples of
    ``chunk_size``); ``pck``: the PC-Kriging fitter (its seed is replaced by one derived from ``seed`` at
    every step); ``delta``: the margin's k = Phi^-1(1 - delta / 2); ``keep``: how many candidates of largest
    P_m the scan keeps for the selection; ``stop_steps``: consecutive steps that must meet the stop rule (1:
    stop at the first).
    """

    distribution: ot.Distribution
    limit_state: LimitState
    batch_size: int = 16
    tolerance: float = 0.05
    budget: int = 500
    cov_target: float = 0.05
    n_mc_initial: int = 100_000
    n_mc_max: int = 10_000_000
    chunk_size: int = 100_000
    delta: float = 0.05
    confidence: float = 0.95
    keep: int = 20_000
    pck: PCK | None = None
    seed: int = 0
    stop_steps: int = 2

    def __post_init__(self) -> None:
        if self.stop_steps < 1:
            raise ValueError(f"AKMCS: stop_steps must be >= 1, got {self.stop_steps}")

    def _population(self, chunk: int) -> np.ndarray:
        """Population chunk ``chunk``: OpenTURNS' sampler (4x faster than quantile mapping) seeded with
        child_seed(seed, 1, chunk); the global OpenTURNS generator state is restored afterwards."""
        state = ot.RandomGenerator.GetState()
        ot.RandomGenerator.SetSeed(child_seed(self.seed, 1, chunk))
        try:
            return np.asarray(self.distribution.getSample(self.chunk_size))
        finally:
            ot.RandomGenerator.SetState(state)

    def _scan(self, model: PCKResult, chunks: range, scan: _Scan) -> _Scan:
        k = norm.ppf(1 - self.delta / 2)
        for c in chunks:
            Xc = self._population(c)
            mean, sd = model.predict(Xc)
            scan.add(Xc, mean, sd, k, self.limit_state)
        return scan

    def _estimate(self, model: PCKResult, chunks: int) -> tuple[_Scan, int, bool]:
        """Scan ``chunks`` population chunks; while the bounds criterion holds and the CoV is above target,
        grow the population. Returns the scan, the chunks used and whether the bounds criterion holds."""
        max_chunks = max(chunks, self.n_mc_max // self.chunk_size)
        scan = self._scan(model, range(chunks), _Scan(self.keep, self.distribution.getDimension()))
        while True:
            pf, lower, upper = scan.pf
            bounds_ok = upper - lower <= self.tolerance * pf
            if not bounds_ok or scan.cov <= self.cov_target or chunks >= max_chunks:
                return scan, chunks, bounds_ok
            wanted = (1 - pf) / (self.cov_target ** 2 * pf) if pf > 0 else 10 * scan.n
            grown = min(max_chunks, max(chunks + 1, -(-int(wanted) // self.chunk_size)))
            scan, chunks = self._scan(model, range(chunks, grown), scan), grown

    def run(self, X: np.ndarray, Y: np.ndarray, evaluate: Evaluate) -> AKMCSResult:
        """Enrich the evaluated design (X (n, d), Y (n,), thesis Step 1) through ``evaluate`` (called with
        (K, d) arrays, returning (K,) values of phi) until convergence or the budget."""
        check_independent(self.distribution)
        X, Y = _as_xy(X, Y)
        fitter = self.pck or PCK(self.distribution)
        scale = np.asarray(self.distribution.getStandardDeviation())
        chunks = max(1, -(-self.n_mc_initial // self.chunk_size))
        history: list[AKMCSStep] = []
        model, added, step, streak = None, 0, 0, 0
        while True:
            model = replace(fitter, seed=child_seed(self.seed, 3, step)).fit(
                X, Y, start_scale=None if model is None else model.scale)
            scan, chunks, bounds_ok = self._estimate(model, chunks)
            streak = streak + 1 if bounds_ok and (scan.cov <= self.cov_target or scan.n >= self.n_mc_max) else 0
            converged = streak >= self.stop_steps
            pf, lower, upper = scan.pf
            ci = (clopper_pearson(scan.lower, scan.n, self.confidence)[0],
                  clopper_pearson(scan.upper, scan.n, self.confidence)[1])
            entry = AKMCSStep(step, len(Y), scan.n, pf, lower, upper, ci[0], ci[1], scan.cov,
                              scan.upper - scan.lower, model.pce.loo_error, bounds_ok, streak)
            if converged or added >= self.budget:
                history.append(entry)
                break
            seen = {row.tobytes() for row in X}
            fresh = np.array([row.tobytes() not in seen for row in scan.points], dtype=bool)
            idx, note = select_batch(scan.points[fresh], scan.pm[fresh], scan.in_margin[fresh],
                                     min(self.batch_size, self.budget - added), _rng(self.seed, 2, step), scale)
            X_new = scan.points[fresh][idx]
            Y_new = np.asarray(evaluate(X_new), dtype=float).ravel()
            if Y_new.shape != (len(X_new),) or not np.isfinite(Y_new).all():
                raise ValueError(f"evaluate returned {Y_new.shape} values (finite: {np.isfinite(Y_new).all()}) "
                                 f"for {len(X_new)} points")
            history.append(replace(entry, n_added=len(X_new), selection=note))
            X, Y, added, step = np.vstack([X, X_new]), np.concatenate([Y, Y_new]), added + len(X_new), step + 1
        return AKMCSResult(entry.pf, (entry.ci_low, entry.ci_high), entry.pf_lower, entry.pf_upper, converged,
                           "converged" if converged else "budget spent", tuple(history), X, Y, model,
                           self.limit_state, self.seed, self.confidence)
