"""Calibration of candidate effects on a record, and the statistics that compare them.

:class:`Objective` is the misfit of the model plus some effects: the stacked residuals
``(prediction - measured) / e`` of every compared signal in the cut replay, ``e`` its expected replay
error (:func:`~.replay.error_scales`: noise and the replay's own wander; see
:mod:`.replay`), over the calibration samples. :func:`calibrate` fits one candidate on top of already
selected effects: the cost at its multi-start points, then a bounded least-squares refinement
(scipy ``least_squares``, trust-region reflective) from the best two points, or a bounded scalar search
for non-smooth one-parameter effects (quantisation, saturation, zero-order hold).

Residuals of time series are autocorrelated, so the information criterion uses an effective sample size
``n_eff = n (1 - rho) / (1 + rho)`` (rho: lag-1 autocorrelation of the residual of the best fit, per
signal): ``BIC = n_eff ln(RSS / n) + k ln(n_eff)``; parameter intervals are the Gauss-Newton covariance
``s^2 (J^T J)^-1`` inflated by ``n / n_eff`` (95 %, normal); those of the selected effects are widened to
their spread over measurement noise where that is larger (:mod:`.bootstrap`).
"""

from __future__ import annotations

import pickle
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from fmicpem.diagnosis.candidates import Candidate
from fmicpem.diagnosis.effects import Effects
from fmicpem.diagnosis.records import Record
from fmicpem.diagnosis.replay import Prediction, Replayer, residuals

DIFFERENCE = 1e-3  # a finite difference's step, as a fraction of the parameter's range (Jacobians, score test)


class Objective:
    """Residuals of the cut replay of ``record`` with effects, on the samples of ``mask``."""

    def __init__(self, replayer: Replayer, record: Record, scales: dict[str, float], mask: np.ndarray | None = None):
        self.replayer, self.record, self.scales, self.mask = replayer, record, scales, mask
        self.base = replayer.cut(record)
        self.evaluations = 0
        self._fixed: tuple[list, bytes, Prediction] | None = None  # see fix()

    def __getstate__(self) -> dict:  # a worker computes its own replay of the fixed effects
        return dict(self.__dict__, _fixed=None)

    def fix(self, fixed: Effects) -> None:
        """Keep the cut replay with ``fixed`` (the effects selected so far), so that evaluations of effects
        that start with them re-run only what the others touch (the same numbers, fewer FMU runs: a
        parameter change among ``fixed`` would otherwise re-run its FMU for every candidate)."""
        if not fixed.items:
            self._fixed = None
            return
        key = pickle.dumps(fixed.items)
        same = self._fixed is not None and self._fixed[1] == key
        replay = self._fixed[2] if same else self.replayer.cut_before_outputs(self.record, fixed, self.base)
        self._fixed = (fixed.items, key, replay)  # the caller's objects: prediction() tests identity

    def prediction(self, effects: Effects) -> Prediction:
        self.evaluations += 1
        if not effects.items:
            return self.base
        if self._fixed is not None and _starts_with(effects.items, self._fixed[0]):
            return self.replayer.cut(self.record, effects, self._fixed[2], Effects(self._fixed[0]))
        return self.replayer.cut(self.record, effects, self.base)

    def residuals(self, effects: Effects, mask: np.ndarray | None | str = "default") -> np.ndarray:
        m = self.mask if isinstance(mask, str) else mask
        return residuals(self.record, self.prediction(effects), self.replayer.compared, self.scales, m)

    def rss(self, effects: Effects) -> float:
        r = self.residuals(effects)
        return float(r @ r)

    def last_stage(self, location: str) -> list[str]:
        """The logged signals that an artefact appended at ``location`` acts on last (nothing downstream in
        the cut replay): a replayed chain's received values or a logged output; [] elsewhere."""
        place, _, target = location.partition(":")
        if place == "output":
            return [target]
        chain = self.replayer.chain_of(target) if place in ("chain", "connection") else None
        return list(chain.received) if chain is not None else []


def _starts_with(items: list, head: list) -> bool:
    """Whether ``items`` begins with the very objects of ``head``."""
    return len(items) >= len(head) and all(a is b for a, b in zip(items, head))


@dataclass
class Fit:
    """A calibrated candidate: values ``x``, residual sum of squares ``rss`` (in units of the signals' RMS),
    Jacobian ``jac`` of the residuals at ``x`` (None if not computed), number of evaluations."""

    candidate: Candidate
    x: np.ndarray
    rss: float
    residual: np.ndarray
    jac: np.ndarray | None = None
    evaluations: int = 0
    interval: np.ndarray | None = field(default=None)
    nuisance: Candidate | None = None
    nuisance_x: np.ndarray | None = None
    realisation: Effects | None = None  # a random effect: its realisation found in the record
    realise: Callable[[Record, Prediction, np.ndarray | None], Effects] | None = None  # ... in another record
    events: int = 0  # number of random events in the realisation (each costs 2 parameters in the BIC)
    delta_bic: float | None = None  # set by random effects whose criterion comes from their own likelihood
    note: str = ""  # how a random effect's parameters were obtained (the report's note)
    realised: dict = field(default_factory=dict, repr=False)  # a random effect's realisations on held-out records
    noise_sd: np.ndarray | None = None  # the parameters' spread over measurement noise (:mod:`.bootstrap`)
    bias: np.ndarray | None = None  # the diagnosis's own bias, subtracted from ``x`` (:mod:`.bootstrap`)

    @property
    def n_parameters(self) -> int:
        """Parameters counted by the information criterion."""
        return 2 * self.events if self.realisation is not None else len(self.x)

    @property
    def effects(self) -> Effects:
        """The fitted effect, after the re-tuned nuisance parameters if any."""
        if self.realisation is not None:
            return self.realisation
        head = [self.nuisance.effect(self.nuisance_x)] if self.nuisance is not None else []
        return Effects(head + [self.candidate.effect(self.x)])


def screen(candidate: Candidate, objective: Objective, fixed: Effects, rss0: float) -> float:
    """Cheap screening cost of a candidate on top of ``fixed`` (whose RSS is ``rss0``): the lowest of the RSS
    at its multi-start points and, where it has a no-effect point, the RSS that one Gauss-Newton step from
    there predicts (a score test: ``rss0 - (J^T r)^2 / (J^T J)`` per parameter, J by one forward difference
    of 1e-3 of the parameter's range into the bounds). The score test finds small deviations (a stiffness
    off by a few per cent) that coarse starts miss; the starts find effects with no useful slope at the
    identity (saturation); a quantiser acting last on logged signals is scanned exhaustively
    (:func:`_resolution_scan`)."""
    objective.fix(fixed)
    best = min(objective.rss(fixed + [candidate.effect(start)]) for start in candidate.starts)
    signals = objective.last_stage(candidate.location) if candidate.kind == "quantisation" else None
    if signals:
        q = _resolution_scan(objective, objective.prediction(fixed), signals, candidate.lower[0], candidate.upper[0])
        best = min(best, objective.rss(fixed + [candidate.effect((q,))]))
    if candidate.identity is None:
        return best
    x0 = np.array(candidate.identity, dtype=float)
    r0 = objective.residuals(fixed + [candidate.effect(x0)])
    for i in range(len(x0)):
        step = difference_step(x0[i], candidate.lower[i], candidate.upper[i])
        x = x0.copy()
        x[i] += step
        j = (objective.residuals(fixed + [candidate.effect(x)]) - r0) / step
        if j @ j > 0:
            best = min(best, rss0 - float(j @ r0) ** 2 / float(j @ j))
    return best


def calibrate(candidate: Candidate, objective: Objective, fixed: Effects = Effects(),
              nuisance: Candidate | None = None) -> Fit:
    """Fit ``candidate`` on top of ``fixed`` (multi-start, then local refinement; see the module docstring).

    ``nuisance``: model parameters re-tuned together with the candidate (from their current values, its
    ``identity``), e.g. the linear stiffness and damping of a model fitted without the candidate; the
    final refinement is then joint (for a non-smooth candidate: over the nuisance parameters at the
    candidate's best value)."""
    objective.fix(fixed)
    lower, upper = np.array(candidate.lower), np.array(candidate.upper)
    start_evals = objective.evaluations
    base = fixed + ([nuisance.effect(nuisance.identity)] if nuisance is not None else [])
    costs = sorted(((objective.rss(base + [candidate.effect(s)]), tuple(s)) for s in candidate.starts))

    def fun(x: np.ndarray) -> np.ndarray:
        return objective.residuals(base + [candidate.effect(np.clip(x, lower, upper))])

    best_x, best_rss, jac = np.array(costs[0][1]), costs[0][0], None
    signals = objective.last_stage(candidate.location) if candidate.kind == "quantisation" else None
    if signals:
        q = _resolution_scan(objective, objective.prediction(base), signals, candidate.lower[0], candidate.upper[0])
        rss = float(np.sum(fun(np.array([q])) ** 2))
        if rss < best_rss:
            best_x, best_rss = np.array([q]), rss
    elif candidate.smooth:
        for _, start in costs[:2]:
            result = _least_squares(fun, np.array(start), lower, upper)
            if 2 * result.cost < best_rss:
                best_x, best_rss, jac = result.x, float(2 * result.cost), result.jac
    else:
        grid = np.array([s[0] for s in candidate.starts])
        i = int(np.argmin([abs(g - best_x[0]) for g in grid]))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        result = optimize.minimize_scalar(lambda v: float(np.sum(fun(np.array([v])) ** 2)), bounds=(lo, hi),
                                          method="bounded", options={"xatol": 1e-4 * (hi - lo)})
        if result.fun < best_rss:
            best_x, best_rss = np.array([result.x]), float(result.fun)
    if nuisance is None:
        residual = fun(best_x)
        if jac is None:
            jac = _jacobian(fun, best_x, residual, lower, upper)
        return Fit(candidate, best_x, float(residual @ residual), residual, jac, objective.evaluations - start_evals)
    return _joint(candidate, nuisance, objective, fixed, best_x, start_evals)


def _resolution_scan(objective: Objective, prediction: dict[str, np.ndarray], signals: list[str], lower: float,
                     upper: float, points: int = 4000) -> float:
    """The quantisation step q in [lower, upper] that best maps the predicted signals onto the logged ones,
    ``q rint(prediction / q)`` against the measurement, by an exhaustive scan (the cost jumps with q: a
    step off by a fraction of the noise over the number of levels already misses, so no local search finds
    it): a log-spaced grid, then a linear one around its best point. Only for a quantiser that acts last on
    logged signals, whose effect is then a function of the prediction alone."""
    pairs = []
    for s in signals:
        m = objective.record.signals[s]
        keep = np.isfinite(m) if objective.mask is None else np.isfinite(m) & objective.mask
        pairs.append((prediction[s][keep], m[keep], objective.scales[s]))

    def costs(grid: np.ndarray) -> np.ndarray:
        total = np.zeros(len(grid))
        for x, m, scale in pairs:
            for i in range(0, len(grid), 256):
                q = grid[i:i + 256, None]
                total[i:i + 256] += np.sum(((q * np.rint(x / q) - m) / scale) ** 2, axis=1)
        return total

    grid = np.geomspace(lower, upper, points)
    best = int(np.argmin(costs(grid)))
    fine = np.linspace(grid[max(best - 1, 0)], grid[min(best + 1, points - 1)], 401)
    return float(fine[int(np.argmin(costs(fine)))])


def _least_squares(fun, x0: np.ndarray, lower: np.ndarray, upper: np.ndarray):  # noqa: ANN001, ANN202
    """Bounded trust-region least squares from ``x0`` (nudged inside the bounds), scaled by the bounds."""
    x0 = np.clip(x0, lower + 1e-9 * (upper - lower), upper - 1e-9 * (upper - lower))
    return optimize.least_squares(fun, x0, bounds=(lower, upper), x_scale=upper - lower, diff_step=1e-4,
                                  max_nfev=40 * len(x0), method="trf")


def _joint(candidate: Candidate, nuisance: Candidate, objective: Objective, fixed: Effects, x_c: np.ndarray,
           start_evals: int) -> Fit:
    """The joint refinement of a candidate (at ``x_c``) and the nuisance parameters; see :func:`calibrate`."""
    k = len(x_c) if candidate.smooth else 0
    lower = np.concatenate([np.array(candidate.lower)[:k], nuisance.lower])
    upper = np.concatenate([np.array(candidate.upper)[:k], nuisance.upper])

    def split(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.clip(x, lower, upper)
        return (x[:k] if k else x_c), x[k:]

    def fun(x: np.ndarray) -> np.ndarray:
        xc, xn = split(x)
        return objective.residuals(fixed + [nuisance.effect(xn), candidate.effect(xc)])

    result = _least_squares(fun, np.concatenate([x_c[:k], nuisance.identity]), lower, upper)
    xc, xn = split(result.x)
    residual = fun(result.x)
    fit = Fit(candidate, xc, float(residual @ residual), residual, result.jac if k else None,
              objective.evaluations - start_evals, nuisance=nuisance, nuisance_x=xn)
    if not k:
        def alone(x: np.ndarray) -> np.ndarray:
            return objective.residuals(fixed + [nuisance.effect(xn), candidate.effect(x)])

        fit.jac = _jacobian(alone, xc, residual, np.array(candidate.lower), np.array(candidate.upper))
    return fit


def difference_step(value: float, lower: float, upper: float) -> float:
    """A finite difference's step for a parameter at ``value`` in [``lower``, ``upper``]: :data:`DIFFERENCE` of
    the range, forward, or backward where forward would pass the upper bound."""
    h = DIFFERENCE * (upper - lower)
    return h if value + h <= upper else -h


def _jacobian(fun, x: np.ndarray, r0: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Forward (or, at the upper bound, backward) differences with :data:`DIFFERENCE` of each parameter's range."""
    columns = []
    for i in range(len(x)):
        step = difference_step(x[i], lower[i], upper[i])
        xi = x.copy()
        xi[i] += step
        columns.append((fun(xi) - r0) / step)
    return np.column_stack(columns)


def effective_size(residual: np.ndarray, lengths: list[int]) -> float:
    """Effective number of independent samples of a residual made of segments of ``lengths`` (one per
    signal): each segment's n (1 - rho) / (1 + rho), rho its lag-1 autocorrelation (clipped to [0, 1))."""
    total, start = 0.0, 0
    for n in lengths:
        seg = residual[start:start + n]
        start += n
        if n < 3 or not np.any(seg):
            total += max(n, 1)
            continue
        seg = seg - seg.mean()
        rho = float(np.clip((seg[1:] @ seg[:-1]) / (seg @ seg), 0.0, 0.999))
        total += max(n * (1 - rho) / (1 + rho), 1.0)
    return total


def delta_bic(rss: float, rss_reference: float, k: int, n_eff: float) -> float:
    """BIC of a fit with ``k`` more parameters than the reference, minus the reference's (negative: better)."""
    return float(n_eff * np.log(max(rss, 1e-300) / max(rss_reference, 1e-300)) + k * np.log(n_eff))


def standard_deviations(fit: Fit, n: int, n_eff: float) -> np.ndarray:
    """Gauss-Newton standard deviations of all the columns of ``fit.jac`` (the candidate's parameters, then any
    jointly fitted nuisance ones), inflated by n / n_eff; NaN where the Jacobian does not determine them."""
    columns = 0 if fit.jac is None else fit.jac.shape[1]
    if fit.jac is None or n <= columns:
        return np.full(max(columns, len(fit.x)), np.nan)
    s2 = fit.rss / (n - columns) * n / max(n_eff, 1.0)
    try:
        cov = s2 * np.linalg.inv(fit.jac.T @ fit.jac)
    except np.linalg.LinAlgError:
        return np.full(columns, np.nan)
    return np.sqrt(np.clip(np.diag(cov), 0, None))


def intervals(fit: Fit, n: int, n_eff: float, level: float = 0.95, at_least: np.ndarray | None = None) -> np.ndarray:
    """``(k, 2)`` lower/upper bounds of the parameters (:func:`standard_deviations`; clipped to the bounds);
    NaN where the Jacobian does not determine a parameter. ``at_least``: standard deviations of the
    parameters from elsewhere (:mod:`.bootstrap`); the interval is then the wider of the two."""
    from scipy.stats import norm

    sd = standard_deviations(fit, n, n_eff)[:len(fit.x)]
    if at_least is not None:
        sd = np.maximum(sd, at_least)
    z = norm.ppf(0.5 + level / 2)
    lo = np.maximum(fit.x - z * sd, fit.candidate.lower)
    hi = np.minimum(fit.x + z * sd, fit.candidate.upper)
    return np.column_stack([lo, hi])
