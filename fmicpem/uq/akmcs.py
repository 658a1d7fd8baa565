"""Step 3: adaptive PC-Kriging Monte Carlo simulation (AK-MCS) for P_f = P[theta in D_f] (thesis Sec. 2.3.4,
Eqs. 2.49-2.55, 3.9; Secs. 3.2.3, 3.3.3, 5.1.4).

Each step refits the PC-Kriging on all evaluations (its trend basis, a sparse PCE selected by LARS, is selected
again once the evaluations have grown by ``trend_growth`` since its last selection), predicts phi on a Monte Carlo
population S of theta and counts, with g the limit-state margin (:class:`LimitState`) and k = Phi^-1(1 -
delta / 2): P_f from mu_g <= 0 (2.49), P_f^+ from D_f^+ = {mu_g - k sigma <= 0} (2.53) and P_f^- from
D_f^- = {mu_g + k sigma <= 0} (2.54). It stops when P_f^+ - P_f^- <= ``tolerance`` P_f (thesis: 5 % in Sec.
2.3.4, 1 % in Sec. 3.2.3) with the population's coefficient of variation sqrt((1 - P_f) / (n P_f)) at most
``cov_target`` (or the population at ``n_mc_max``) on ``stop_steps`` consecutive steps, or when ``budget`` new
evaluations are spent, or when the bounds have stalled: P_f^+ - P_f^- narrowed by less than STALL_SHRINK
(10 %) over the last ``stall_steps`` steps (both with P_f^+ > 0). A surrogate that cannot resolve the limit
state with the points it is given (a 12-D failure domain holding a sizeable share of the population, phi
scattering from run to run near it) keeps its margin however many batches it adds; the thesis's stop rule
would then spend the whole budget for nothing. P_f^+ = 0 (no population point in D_f^+) never meets the bounds
criterion: a design that has not seen a failure keeps enriching until the budget is spent, and then reports only
an upper bound of P_f (the Clopper-Pearson upper end on the population, ``AKMCSResult.failure_found`` False).
One step is the thesis's rule; it can stop confidently wrong when the initial design misses a failure branch (the
surrogate's margin is then narrow where it has never seen the branch), so by default a second step must
agree after one more batch. Until it stops, K = ``batch_size`` new points are picked in the limit-state
margin L = D_f^+ minus D_f^- (2.55): k-means clustering (k-means++ start, seeded) of the margin points, in
each cluster the point of largest misclassification probability P_m = Phi(-|mu_g| / sigma) (2.52), and
``evaluate`` is called once with the K points (the caller may run them in parallel). With K or fewer points
in the margin (thesis Sec. 5.2.2, where phi_adm was raised by hand), all of them are taken and the rest
filled by the largest P_m outside the margin; the step's ``selection`` records it.

The population grows in stages (chunks of ``chunk_size``, regenerated from the seed at each step, so memory
stays bounded: about 10 chunk-sized arrays whatever n_mc): within a step, when the bounds criterion holds but
the CoV is above target, it grows to (1 - P_f) / (cov_target^2 P_f) points, and while P_f^+ = 0 it grows
10-fold (looking for a failure), both up to ``n_mc_max``. The next step starts from the size the step's P_f
calls for (at most the size it used, at least ``n_mc_initial``), so a population grown while P_f was small
shrinks once P_f is larger. The confidence interval of P_f combines both errors: [Clopper-Pearson lower bound
of P_f^-, upper bound of P_f^+] at level ``confidence``.

Resume: :meth:`AKMCS.run` with an :class:`AKMCSJournal` records every step that added points (its entry,
the selected points and the PCK's length scales, with what it was computed from); a rerun with the same
inputs replays those steps without fit or scan, passing their points straight to ``evaluate``, and fits only
from the first step not recorded. The result is bitwise that of an uninterrupted run.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import time
import warnings
from collections import deque
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, fields, is_dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np
import openturns as ot
import pandas as pd
from scipy.spatial.distance import cdist
from scipy.stats import beta, norm

from fmicpem.atomic import write_text_atomic
from fmicpem.uq._rng import child_seed, rng as _rng
from fmicpem.uq.design import check_independent
from fmicpem.uq.limit_state import LimitState
from fmicpem.uq.pce import SparsePCE, _as_xy
from fmicpem.uq.pck import PCK, PCKResult, joined

Evaluate = Callable[[np.ndarray], np.ndarray]
#: Population chunks whose prediction blocks are on an executor at once (a chunk's points wait in memory).
SCAN_WINDOW = 4
#: Least relative narrowing of P_f^+ - P_f^- over ``AKMCS.stall_steps`` steps that does not count as a stall.
STALL_SHRINK = 0.1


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
    sampling ``cov`` of P_f, combined ``ci``, points in the margin, the corrected LOO error of the trend's PCE
    (``pce_loo``, on the evaluations it was selected on), ``streak`` consecutive steps up to this one meeting
    the stop rule, points then added and how."""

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

    @property
    def width(self) -> float:
        """P_f^+ - P_f^-."""
        return self.pf_upper - self.pf_lower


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

    @property
    def failure_found(self) -> bool:
        """False when no population point lay in D_f^+ (P_f^+ = 0): P_f is then only bounded by ``ci[1]``."""
        return bool(self.pf_upper > 0)

    def table(self) -> pd.DataFrame:
        """The history, one row per step."""
        return pd.DataFrame([asdict(s) for s in self.history])

    def verdict(self, eps_adm: float) -> RobustnessVerdict:
        """Probabilistic robust fidelity P_f < eps_adm (RQ2), judged on the confidence interval (with no
        failure found, on its upper bound alone)."""
        lo, hi = self.ci
        robust = True if hi < eps_adm else False if lo >= eps_adm else None
        text = {True: "robust", False: "not robust", None: "undecided (the CI contains eps_adm)"}[robust]
        estimate = (f"P_f = {self.pf:.3g}, {self.confidence:.0%} CI [{lo:.3g}, {hi:.3g}]" if self.failure_found
                    else no_failure_text(hi, self.history[-1].n_mc, self.confidence))
        return RobustnessVerdict(robust, self.pf, self.ci, eps_adm, f"{estimate} vs eps_adm = {eps_adm:.3g}: {text}")


def step_line(entry: AKMCSStep, note: str) -> str:
    """One line of progress for an AK-MCS step: evaluations, P_f with its bounds, the margin, and ``note``."""
    return (f"AK-MCS step {entry.step} ({entry.n_evaluations} evaluations): P_f = {entry.pf:.3g}, bounds "
            f"[{entry.pf_lower:.3g}, {entry.pf_upper:.3g}] on {entry.n_mc} points, {entry.n_margin} in the margin; "
            f"{note}")


def no_failure_text(upper: float, n: int, confidence: float) -> str:
    """The status of a run whose population of ``n`` points has none in D_f^+ (``upper``: the CI's upper end)."""
    return (f"no failure found: P_f < {upper:.3g} ({confidence:.0%} upper bound, Clopper-Pearson on {n} "
            "points)")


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


def _predict_block(predictor: bytes, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One scan task: the pickled :class:`~fmicpem.uq.pck.KrigingPredictor`'s mean and std at X (n, d)."""
    return pickle.loads(predictor).block(X)


def describe(value: object) -> object:
    """A JSON-able description of ``value`` with exact floats: dataclasses by their constructor's fields,
    OpenTURNS distributions by their marginals' class names and parameters, other OpenTURNS objects by their
    own text (their repr is SWIG's, with a memory address, in OpenTURNS 1.28), lists item by item, anything
    else by its repr. The same settings give the same description in any process."""
    if isinstance(value, (ot.Distribution, ot.DistributionImplementation)):
        marginals = (value.getMarginal(i).getImplementation() for i in range(value.getDimension()))
        return [[m.getClassName(), list(m.getParameter())] for m in marginals]
    if is_dataclass(value):
        return {f.name: describe(getattr(value, f.name)) for f in fields(value) if f.init}
    if isinstance(value, (list, tuple)):
        return [describe(v) for v in value]
    if type(value).__module__.startswith("openturns"):
        return str(value)
    return repr(value)


class AKMCSJournal:
    """The steps of an AK-MCS run that added points, one JSON line each in ``path``, for a rerun to skip.

    A line holds the step's :class:`AKMCSStep`, the points it selected, the PCK's length scales (the next
    fit's extra start) and its ``basis``: what it was computed from (settings, seed, batch size, number of
    evaluations, hash of X and Y). Floats are written by repr, so they read back bitwise. ``fresh``: start
    an empty journal (the file is emptied at once); ``log`` receives the one-line warning when a step's basis
    does not match (default: :func:`warnings.warn`). The file is rewritten whole and renamed at every step,
    so a kill leaves the previous version.
    """

    def __init__(self, path: str | os.PathLike, fresh: bool = False, log: Callable[[str], None] | None = None):
        self.path = Path(path)
        self.log = log or (lambda text: warnings.warn(text, stacklevel=3))
        self.entries: list[dict] = []
        if fresh or not self.path.exists():
            self._write()
        else:
            self.entries = [json.loads(line) for line in self.path.read_text().splitlines() if line]

    def replay(self, step: int, basis: dict) -> tuple[AKMCSStep, np.ndarray, np.ndarray] | None:
        """Step ``step`` as recorded (entry, selected points, length scales) if it was computed from ``basis``;
        None if not recorded. A mismatch drops that step and every later one, with a warning naming what
        differs."""
        if step >= len(self.entries):
            return None
        entry = self.entries[step]
        differ = [key for key, value in basis.items() if entry["basis"].get(key) != value]
        if differ:
            self.log(f"warning: AK-MCS journal {self.path}: step {step} was computed from other "
                     f"{', '.join(differ)}: steps {step}-{len(self.entries) - 1} are recomputed")
            del self.entries[step:]
            self._write()
            return None
        return AKMCSStep(**entry["step"]), np.array(entry["x_new"], dtype=float), np.array(entry["scale"], dtype=float)

    def record(self, step: int, basis: dict, entry: AKMCSStep, X_new: np.ndarray, scale: np.ndarray) -> None:
        """Keep step ``step`` (replacing it and any later one)."""
        self.entries[step:] = [{"basis": basis, "step": asdict(entry), "x_new": X_new.tolist(),
                                "scale": scale.tolist()}]
        self._write()

    def _write(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(self.path, "".join(json.dumps(e) + "\n" for e in self.entries))


@dataclass
class AKMCS:
    """AK-MCS with PC-Kriging for inputs ``distribution`` and criterion ``limit_state`` (see module doc).

    ``batch_size`` K points per step; ``budget``: most new evaluations (besides the initial design);
    ``tolerance``: of the bounds criterion; ``n_mc_initial`` / ``n_mc_max``: population sizes (points), each
    rounded up to whole chunks of ``chunk_size`` points (n_mc_initial = 150_000 with chunks of 100_000 scans
    200_000); ``pck``: the PC-Kriging fitter (its seed is replaced by one derived from ``seed`` at every step);
    ``delta``: the margin's k = Phi^-1(1 - delta / 2); ``keep``: how many candidates of largest P_m the scan
    keeps for the selection; ``stop_steps``: consecutive steps that must meet the stop rule (1: stop at the
    first); ``censor``: a value of phi in the failure domain at which the responses are clipped before each
    fit (None: not clipped). P_f depends only on the sign of the margin, which clipping inside the failure
    domain does not change; what it removes is the cliff between finite values and runs that diverged and
    were capped far below (a Kriging cannot follow one, and its margin then never narrows). ``stall_steps``:
    stop when P_f^+ - P_f^- has narrowed by less than STALL_SHRINK over this many steps (0: never; see the
    module doc). At alpha = 0.8 of the active-truncation study the width stayed at 0.13-0.19 for 60 steps. The
    default window is long so that a branch found late (the bounds widen, then narrow) is not taken for a stall.
    ``trend_growth``:
    the trend's sparse PCE is selected (degree scan, LARS) at the first step and again at the first step with
    at least (1 + trend_growth) times the evaluations of its last selection, on the evaluations up to then;
    between, the steps keep its basis and each Gaussian-process fit re-estimates the trend's coefficients on
    all evaluations (0: select at every step). The selection is the costly part of a step at a few hundred
    evaluations in 12 dimensions (about a minute at 600), and what it picks changes little from step to step.
    ``refit_starts``: fresh BOBYQA starts of the PC-Kriging fit (at most the fitter's ``n_starts``) at a step
    that keeps the trend, besides the previous step's length scales; the first step and every step that
    selects the trend again use all ``n_starts``. At 976 evaluations of the alpha = 0.8 active-truncation
    study, 2 + 1 starts reached the optimum of 10 + 1 in a quarter of the time (24 s against 98 s).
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
    censor: float | None = None
    trend_growth: float = 0.25
    refit_starts: int = 2
    stall_steps: int = 20

    def __post_init__(self) -> None:
        if self.stall_steps < 0:
            raise ValueError(f"AKMCS: stall_steps must be >= 0, got {self.stall_steps}")
        if not self.trend_growth >= 0:
            raise ValueError(f"AKMCS: trend_growth must be >= 0, got {self.trend_growth}")
        if self.refit_starts < 0:
            raise ValueError(f"AKMCS: refit_starts must be >= 0, got {self.refit_starts}")
        if self.censor is not None and not self.limit_state.margin(self.censor) < 0:
            raise ValueError(f"AKMCS: censor must lie in the failure domain of {self.limit_state}, got {self.censor}")
        if self.stop_steps < 1:
            raise ValueError(f"AKMCS: stop_steps must be >= 1, got {self.stop_steps}")
        if self.chunk_size < 1 or self.n_mc_initial < 1:
            raise ValueError(f"AKMCS: chunk_size and n_mc_initial must be >= 1, got {self.chunk_size} and "
                             f"{self.n_mc_initial}")
        if self.n_mc_max < self.n_mc_initial:
            raise ValueError(f"AKMCS: n_mc_max must be >= n_mc_initial ({self.n_mc_initial}), got {self.n_mc_max}")

    @property
    def _initial_chunks(self) -> int:
        return -(-self.n_mc_initial // self.chunk_size)

    @property
    def _max_chunks(self) -> int:
        return -(-self.n_mc_max // self.chunk_size)

    def _chunks_for(self, pf: float) -> int:
        """Chunks giving P_f > 0 the coefficient of variation ``cov_target``: (1 - P_f) / (cov_target^2 P_f)
        points, rounded up."""
        return -(-int((1 - pf) / (self.cov_target ** 2 * pf)) // self.chunk_size)

    def _start_chunks(self, previous: AKMCSStep) -> int:
        """Chunks the step after ``previous`` starts from: what its P_f calls for, at most what it used (all
        of it when P_f = 0), at least n_mc_initial's."""
        used = previous.n_mc // self.chunk_size
        wanted = self._chunks_for(previous.pf) if previous.pf > 0 else used
        return max(self._initial_chunks, min(used, wanted))

    def _population(self, chunk: int) -> np.ndarray:
        """Population chunk ``chunk``: OpenTURNS' sampler (4x faster than quantile mapping) seeded with
        child_seed(seed, 1, chunk); the global OpenTURNS generator state is restored afterwards."""
        state = ot.RandomGenerator.GetState()
        ot.RandomGenerator.SetSeed(child_seed(self.seed, 1, chunk))
        try:
            return np.asarray(self.distribution.getSample(self.chunk_size))
        finally:
            ot.RandomGenerator.SetState(state)

    def _scan(self, model: PCKResult, chunks: range, scan: _Scan, executor: Executor | None) -> _Scan:
        """``scan`` with the population chunks ``chunks`` added in order. With an ``executor``, each chunk's
        prediction blocks (those of :meth:`PCKResult.predict`, so bitwise the same numbers) are tasks on it,
        at most SCAN_WINDOW chunks in flight (memory stays bounded)."""
        k = norm.ppf(1 - self.delta / 2)
        if executor is None:
            for c in chunks:
                Xc = self._population(c)
                scan.add(Xc, *model.predict(Xc), k, self.limit_state)
            return scan
        predictor, size = pickle.dumps(model.predictor), model.predictor.block_size
        pending: deque = deque()

        def add_oldest() -> None:
            Xc, blocks = pending.popleft()
            scan.add(Xc, *joined([block.result() for block in blocks]), k, self.limit_state)

        for c in chunks:
            Xc = self._population(c)
            pending.append((Xc, [executor.submit(_predict_block, predictor, Xc[i:i + size])
                                 for i in range(0, len(Xc), size)]))
            if len(pending) == SCAN_WINDOW:
                add_oldest()
        while pending:
            add_oldest()
        return scan

    def _estimate(self, model: PCKResult, chunks: int, executor: Executor | None) -> tuple[_Scan, int, bool]:
        """Scan ``chunks`` population chunks; grow the population while the bounds criterion holds with the
        CoV above target, or while P_f^+ = 0. Returns the scan, the chunks used and whether the bounds
        criterion holds (never with P_f^+ = 0)."""
        scan = self._scan(model, range(chunks), _Scan(self.keep, self.distribution.getDimension()), executor)
        while True:
            pf, lower, upper = scan.pf
            bounds_ok = upper > 0 and upper - lower <= self.tolerance * pf
            if not (bounds_ok or upper == 0) or scan.cov <= self.cov_target or chunks >= self._max_chunks:
                return scan, chunks, bounds_ok
            wanted = self._chunks_for(pf) if pf > 0 else 10 * chunks
            grown = min(self._max_chunks, max(chunks + 1, wanted))
            scan, chunks = self._scan(model, range(chunks, grown), scan, executor), grown

    def _assess(self, model: PCKResult, step: int, n_evaluations: int, chunks: int,
                streak: int, executor: Executor | None = None) -> tuple[AKMCSStep, _Scan]:
        """Step ``step``'s estimate from ``model`` on a population starting at ``chunks`` chunks, after
        ``streak`` consecutive steps meeting the stop rule (scanned on ``executor`` if given)."""
        scan, chunks, bounds_ok = self._estimate(model, chunks, executor)
        streak = streak + 1 if bounds_ok and (scan.cov <= self.cov_target or chunks >= self._max_chunks) else 0
        pf, lower, upper = scan.pf
        ci = (clopper_pearson(scan.lower, scan.n, self.confidence)[0],
              clopper_pearson(scan.upper, scan.n, self.confidence)[1])
        return AKMCSStep(step, n_evaluations, scan.n, pf, lower, upper, ci[0], ci[1], scan.cov,
                         scan.upper - scan.lower, model.pce.loo_error, bounds_ok, streak), scan

    def _select(self, scan: _Scan, X: np.ndarray, step: int, k: int, scale: np.ndarray) -> tuple[np.ndarray, str]:
        """``k`` new points among the scan's candidates not yet in X, and how they were chosen."""
        seen = {row.tobytes() for row in X}
        fresh = np.array([row.tobytes() not in seen for row in scan.points], dtype=bool)
        idx, note = select_batch(scan.points[fresh], scan.pm[fresh], scan.in_margin[fresh], k,
                                 _rng(self.seed, 2, step), scale)
        return scan.points[fresh][idx], note

    def _censored(self, Y: np.ndarray) -> np.ndarray:
        """Y clipped at ``censor`` on the failure side (Y itself without a censor)."""
        if self.censor is None:
            return Y
        return np.maximum(Y, self.censor) if self.limit_state.failure == "below" else np.minimum(Y, self.censor)

    def _basis(self, X: np.ndarray, Y: np.ndarray, k: int) -> dict:
        """What a step computes from, for :class:`AKMCSJournal`: the settings but budget, stall_steps and
        seed (hashed; the first two decide only when to stop), seed, batch size ``k``, number of evaluations
        and hash of X and Y."""
        settings = {key: v for key, v in describe(self).items() if key not in ("budget", "seed", "stall_steps")}
        return {"settings": hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16],
                "seed": int(self.seed), "batch": k, "n_evaluations": len(Y),
                "X and Y": hashlib.sha256(X.tobytes() + Y.tobytes()).hexdigest()[:16]}

    def run(self, X: np.ndarray, Y: np.ndarray, evaluate: Evaluate, journal: AKMCSJournal | None = None,
            executor: Executor | None = None, log: Callable[[str], None] | None = None) -> AKMCSResult:
        """The AK-MCS result from the evaluated design (X (n, d), Y (n,), thesis Step 1), enriched through
        ``evaluate`` (called with (K, d) arrays, returning (K,) values of phi) until convergence or the budget.
        ``journal``: steps recorded there from the same inputs are replayed without fit or scan; new steps
        are recorded. ``executor``: where each step's PC-Kriging fit runs its starts (see :meth:`PCK.fit`) and
        its scan its prediction blocks (the same numbers as without, so it is no part of the journal's basis).
        ``log``: receives a line per step (:func:`step_line`) and one when the run stops."""
        say = log or (lambda text: None)
        check_independent(self.distribution)
        X, Y = _as_xy(X, Y)
        fitter = self.pck or PCK(self.distribution)
        spread = np.asarray(self.distribution.getStandardDeviation())
        history: list[AKMCSStep] = []
        added, step, streak, chunks, scale = 0, 0, 0, self._initial_chunks, None
        trend, trend_n = None, len(Y)  # the trend's PCE, and the evaluations it is (to be) selected on
        while True:
            k = min(self.batch_size, self.budget - added)
            basis = self._basis(X, Y, k)
            done = journal.replay(step, basis) if journal is not None and k > 0 else None
            if done is not None and self._stalled(history, done[0]):
                done = None  # a journal of a run without the stall rule: this step's fit is the last
            new_trend = step == 0 or len(Y) >= (1 + self.trend_growth) * trend_n
            if new_trend:
                trend_n = len(Y)
            if done is None:
                started = time.perf_counter()
                if trend is None or trend.n != trend_n:  # (re)selected on the first trend_n evaluations
                    selector = fitter.pce or SparsePCE(self.distribution)
                    trend = selector.fit(X[:trend_n], self._censored(Y[:trend_n]))
                starts = fitter.n_starts if new_trend or scale is None else min(fitter.n_starts, self.refit_starts)
                model = replace(fitter, seed=child_seed(self.seed, 3, step), n_starts=starts).fit(
                    X, self._censored(Y), pce_result=trend, start_scale=scale, executor=executor)
                entry, scan = self._assess(model, step, len(Y), chunks, streak, executor)
                stalled = self._stalled(history, entry)
                say(step_line(entry, f"fit and scan {time.perf_counter() - started:.1f} s"))
                if entry.streak >= self.stop_steps or k <= 0 or stalled:
                    history.append(entry)
                    break
                X_new, note = self._select(scan, X, step, k, spread)
                entry, scale = replace(entry, n_added=len(X_new), selection=note), model.scale
                if journal is not None:
                    journal.record(step, basis, entry, X_new, scale)
            else:
                entry, X_new, scale = done
                say(step_line(entry, "replayed from the journal"))
            Y_new = np.asarray(evaluate(X_new), dtype=float).ravel()
            if Y_new.shape != (len(X_new),) or not np.isfinite(Y_new).all():
                raise ValueError(f"evaluate returned {Y_new.shape} values (finite: {np.isfinite(Y_new).all()}) "
                                 f"for {len(X_new)} points")
            history.append(entry)
            X, Y, added, step = np.vstack([X, X_new]), np.concatenate([Y, Y_new]), added + len(X_new), step + 1
            streak, chunks = entry.streak, self._start_chunks(entry)
        result = self._result(entry, tuple(history), X, Y, model, stalled)
        say(f"AK-MCS stopped after step {entry.step}: {result.reason}")
        return result

    def _stalled(self, history: list[AKMCSStep], entry: AKMCSStep) -> bool:
        """Whether ``entry``'s P_f^+ - P_f^- is above (1 - STALL_SHRINK) times that of ``stall_steps`` steps
        before (in ``history``, the steps before ``entry``), both with P_f^+ > 0."""
        if self.stall_steps == 0 or len(history) < self.stall_steps or entry.streak >= self.stop_steps:
            return False
        before = history[-self.stall_steps]
        return entry.pf_upper > 0 and before.pf_upper > 0 and entry.width > (1 - STALL_SHRINK) * before.width

    def _result(self, last: AKMCSStep, history: tuple[AKMCSStep, ...], X: np.ndarray, Y: np.ndarray,
                model: PCKResult, stalled: bool) -> AKMCSResult:
        """The result of a run whose ``last`` step (the end of ``history``) stopped it, ``stalled`` if by the
        stall rule (:meth:`_stalled`)."""
        converged = last.streak >= self.stop_steps
        reason = ("converged" if converged
                  else f"stalled: P_f^+ - P_f^- = {last.width:.3g}, against "
                       f"{history[-1 - self.stall_steps].width:.3g} {self.stall_steps} steps before" if stalled
                  else "budget spent" if last.pf_upper > 0
                  else no_failure_text(last.ci_high, last.n_mc, self.confidence))
        return AKMCSResult(last.pf, (last.ci_low, last.ci_high), last.pf_lower, last.pf_upper, converged, reason,
                           history, X, Y, model, self.limit_state, self.seed, self.confidence)
