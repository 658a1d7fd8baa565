"""How far the selected effects' parameters, and the gap reduction they give, move with the measurement noise,
and how far the diagnosis itself pulls them off: a linearised parametric bootstrap.

Why: the least-squares intervals (:func:`.calibrate.intervals`) take the residual's correlation from its
lag-1 autocorrelation. A cut replay driven by noisy logs leaves the input noise, filtered by the model, in its
residual, correlated over hundreds of steps. On the oscillators with 1 % noise those intervals were 1.7-6.4
times narrower than the scatter of the fits over noise seeds (``benchmarks/interval_spread.py``). And the
way a noisy record is replayed can bias a fit whatever the noise draw: an actuator chain fed the denoised
command log (:meth:`.replay.Replayer.chain_input`, low-passed at about 3.8 Hz on active truncation) fitted
its second-order frequency 2.3 % low on every noise seed (``benchmarks/driver_band.py``).

How: the closed loop with the selected effects as fitted, driven by the record's inputs as they drive the
model, makes a noise-free copy of every logged signal (:func:`simulate`; its inputs are those drivers). Each
of ``draws`` draws adds white noise to every one of them at the measured record's :func:`~.records.
noise_level` of that signal (:func:`simulated_record`) and replays the cut model with the selected effects on
that record, which goes through the whole pipeline as a measured one would (denoising, the choice of chain
inputs). Its residual ``r_b`` is what the fitted model's own record leaves at the fitted values. A
Gauss-Newton step, ``d_b = -J_b+ r_b``, moves all the selected fits' parameters at once (their nuisance ones
included), so that their correlation is kept; ``J_b`` is the draw's own Jacobian, by a forward difference of
:data:`~.calibrate.DIFFERENCE` of each parameter's range on the same record (one more cut replay per
parameter, :class:`Variants`): the Jacobian depends on the record, whose drivers carry noise. With the
measured record's Jacobian instead, a damping's spread came out 6 % narrower than that of full refits of the
same 20 draws, and its mean 1.8e-5 off; with each draw's own, within 2.4e-7 of the refits (session 21,
docs/diagnosis.md). A second step from there, with the Jacobian there (``NEWTON_STEPS``), gives the draw's
deviation: on a second-order actuator of the active truncation, whose draws move its frequency by 2 %, one
step overshot full refits of the draw records by 4-9 % of their move (in the frequency's mean over 10 draws,
0.019 rad/s, 0.6 of its spread), two missed them by at most 0.6 % (six draws on two records, session 23). A
draw costs ``NEWTON_STEPS`` (1 + parameters) cut replays. Where a selected fit is not smooth in its
parameters (``Candidate.smooth`` False: a quantiser's resolution), a draw takes one step: the finite
differences straddle the jumps of its cost, and a second step from them wanders further. On the oscillators'
quantiser (10 draws) full refits scatter 1.3e-4, one step spreads 2.0e-4 about zero and two 3.5e-4.

- Their mean over the draws is the diagnosis's own bias at the fitted values (:attr:`NoiseDraws.bias`). The
  engine subtracts it from each fit of a smooth effect (``Candidate.smooth``; a quantiser's resolution, a
  saturation's limit and a hold's period are not corrected, the mean is left in their spread), the standard
  bootstrap bias correction: it assumes the bias changes little between the fit and the truth.
- Their root mean square about that mean (about zero where nothing is corrected) is the parameters' spread
  over measurement noise (``Fit.noise_sd``); the reported interval is the wider of it and the least-squares
  one, around the corrected value. Drifts and signal losses keep their own intervals (:mod:`.drift`, :mod:`.loss`).

The gap reduction's interval (:func:`draw_predictions`): the closed-loop replay with the selected effects is
linearised in each parameter by a secant one spread long; each draw's prediction is that linearisation at
the draw's parameters, the corrected fit minus the draw's centred deviation (each parameter's deviations
scaled up to its least-squares standard deviation where that is the wider, :meth:`NoiseDraws.at_least`, so
that they spread as its reported interval does); the 2.5 and 97.5 % points of the reductions over the draws
are reported. It carries the parameters' uncertainty to the reduction on the records as measured, not the
records' own noise. It is refused for an effect whose closed loop jumps with its parameter (``Candidate.
smooth`` False).

Draw ``b`` uses ``numpy.random.default_rng([seed, STREAM, b])`` (``seed``: the study's), so the numbers do
not depend on the number of workers.
"""

from __future__ import annotations

import dataclasses
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from fmicpem.diagnosis.calibrate import Fit, Objective, difference_step
from fmicpem.diagnosis.effects import Effects
from fmicpem.diagnosis.records import Record, noise_level
from fmicpem.diagnosis.replay import PENALTY, Prediction, Replayer, residuals

DRAWS = 50  # the spread's relative standard error is about 1 / sqrt(2 DRAWS) = 10 %
NEWTON_STEPS = 2  # per draw: one step missed full refits by up to 9 % on a second-order actuator, two by 0.6 %
STREAM = 0xB007  # the bootstrap's random stream beside the study's seed


@dataclass
class Simulated:
    """A record as the fitted model makes it: ``signals``, each logged signal of the measured record without
    noise (NaN where the measured one is missing); ``levels``, the measured one's noise level (its unit)."""

    signals: dict[str, np.ndarray]
    levels: dict[str, float]


def simulate(replayer: Replayer, record: Record, effects: Effects) -> Simulated | None:
    """:class:`Simulated` for ``record`` by the closed loop with ``effects`` (the inputs as they drive the
    model: :meth:`~.replay.Replayer.driver`); None when that run does not run through."""
    loop = replayer.closed_loop(record, effects)
    signals = {}
    for s, measured in record.signals.items():
        clean = replayer.driver(record, s) if s in replayer.inputs else loop[s]
        if not np.isfinite(clean[np.isfinite(measured)]).all():
            return None
        signals[s] = np.where(np.isfinite(measured), clean, np.nan)
    return Simulated(signals, {s: noise_level(v, record.dt) for s, v in record.signals.items()})


def simulated_record(record: Record, simulated: Simulated, rng: np.random.Generator) -> Record:
    """A record like ``record`` whose signals are ``simulated`` plus white noise at their levels (drawn from
    ``rng`` in the record's channel order); the replays choose its chain inputs afresh."""
    signals = {s: v + simulated.levels[s] * rng.standard_normal(len(v)) for s, v in simulated.signals.items()}
    return dataclasses.replace(record, signals=signals, notes=[], token=uuid.uuid4().hex)


@dataclass
class Variants:
    """Where a draw's replays put the selected fits: ``base``, the selected effects as fitted (every one of
    ``fits``' effects among them); ``fits``, the fits whose parameter columns are moved (each fit's own, then
    its nuisance ones: the fits' Jacobian columns side by side; kept without their residuals and Jacobians,
    which a worker does not need)."""

    base: Effects
    fits: list[Fit]

    @classmethod
    def of(cls, fits: Sequence[Fit], base: Effects) -> Variants:
        """The variants of ``base`` (which holds every one of ``fits``' effects) for ``fits``' columns."""
        return cls(base, [dataclasses.replace(f, residual=np.empty(0), jac=None, realised={}) for f in fits])

    @property
    def size(self) -> int:
        """The number of parameter columns."""
        return sum(len(_columns(f)) for f in self.fits)

    def at(self, deviation: np.ndarray) -> tuple[np.ndarray, list[Effects], np.ndarray]:
        """The columns moved by ``deviation`` from their fitted values, within their bounds: that move (after
        the clipping), the effects there and with each column moved in turn by its finite-difference step
        (:func:`~.calibrate.difference_step`), and the steps taken."""
        fitted = np.concatenate([_columns(f) for f in self.fits])
        lower, upper = _bounds(self.fits)
        point = np.clip(fitted + deviation, lower, upper)
        edges = np.cumsum([0] + [len(_columns(f)) for f in self.fits])
        placed = [_placed(f, point[i:j]) for f, i, j in zip(self.fits, edges[:-1], edges[1:])]
        here = self.base
        for old, new in zip(self.fits, placed):
            here = _swap(here, old.effects, new.effects)
        effects, steps = [here], []
        for fit, i, j in zip(placed, edges[:-1], edges[1:]):
            for column in range(j - i):
                k = i + column
                moved_fit, step = _moved(fit, column, difference_step(point[k], lower[k], upper[k]))
                effects.append(_swap(here, fit.effects, moved_fit.effects))
                steps.append(step)
        return point - fitted, effects, np.array(steps)


def draw_deviation(objective: Objective, variants: Variants, simulated: Simulated, seed: int,
                   draw: int) -> np.ndarray | None:
    """Draw ``draw``'s deviation of the parameter columns of ``variants`` on its :func:`simulated_record` of
    ``objective``: ``NEWTON_STEPS`` Gauss-Newton steps ``-J+ r`` from the fitted values, each with the
    Jacobian where it starts, or one where a fit is not smooth in its parameters (module docstring); None
    when a replay does not run through (a residual at :data:`~.replay.PENALTY`)."""
    rep = objective.replayer
    record = simulated_record(objective.record, simulated, np.random.default_rng([seed, STREAM, draw]))
    deviation = np.zeros(variants.size)
    for _ in range(NEWTON_STEPS if all(f.candidate.smooth for f in variants.fits) else 1):
        start, effects, steps = variants.at(deviation)
        runs = [residuals(record, rep.cut(record, e), rep.compared, objective.scales, objective.mask)
                for e in effects]
        if not all(np.all(np.abs(r) < PENALTY) for r in runs):
            return None
        jac = np.column_stack([(r - runs[0]) / h for r, h in zip(runs[1:], steps)])
        deviation = start - np.linalg.pinv(jac) @ runs[0]
    return deviation


def bootstrapped(fit: Fit) -> bool:
    """Whether the bootstrap spreads ``fit``: a least-squares fit with a Jacobian (not a drift or a loss)."""
    return fit.realisation is None and fit.realise is None and fit.jac is not None


@dataclass
class NoiseDraws:
    """``deviations[i]``: ``(draws, columns of fits[i].jac)`` deviations of ``fits[i]``'s parameters (then its
    nuisance ones) over the draws, about ``bias[i]`` (their mean, for a smooth effect; zeros otherwise), or
    None for a random effect; ``used``: the draws whose replay ran through (a replay that failed is left
    out); ``seed`` as in the module docstring."""

    fits: list[Fit]
    deviations: list[np.ndarray | None]
    bias: list[np.ndarray | None]
    draws: int
    used: int
    seed: int

    def spread(self, i: int) -> np.ndarray | None:
        """Root mean square deviation of each column of ``fits[i]`` about its bias (None for a random effect)."""
        d = self.deviations[i]
        return None if d is None or not len(d) else np.sqrt(np.mean(d ** 2, axis=0))

    def correct(self, i: int) -> None:
        """Subtract ``bias[i]`` from ``fits[i]``'s parameters, then from its nuisance ones, within their
        bounds, in place; ``fits[i].bias`` keeps what was subtracted from its own. Nothing for a random effect."""
        fit, bias = self.fits[i], self.bias[i]
        if bias is None:
            return
        own = len(fit.x)
        x = np.clip(fit.x - bias[:own], fit.candidate.lower, fit.candidate.upper)
        fit.bias, fit.x = fit.x - x, x
        if fit.nuisance is not None and len(bias) > own:
            fit.nuisance_x = np.clip(fit.nuisance_x - bias[own:], fit.nuisance.lower, fit.nuisance.upper)

    def at_least(self, i: int, sd: np.ndarray) -> None:
        """Scale the deviations of ``fits[i]``, column by column, so that each one's spread is at least
        ``sd`` (the least-squares standard deviations, where they are the wider: the reported interval's);
        NaN in ``sd`` or a zero spread leaves a column as it is."""
        spread = self.spread(i)
        if spread is not None:
            ratio = np.divide(sd, spread, out=np.ones_like(spread), where=spread > 0)
            self.deviations[i] = self.deviations[i] * np.fmax(ratio, 1.0)


class NoiseBootstrap:
    """The draws of the module docstring for the selected ``fits`` (all effects in ``fixed``) on
    ``objective``; ``run_draws(variants, simulated, seed, draws)`` returns :func:`draw_deviation` of each
    draw, in draw order (the workers' :meth:`~.parallel.Workers.draw_deviations`; by default computed here)."""

    def __init__(self, objective: Objective, fits: Sequence[Fit], fixed: Effects, seed: int, draws: int = DRAWS,
                 run_draws: Callable[[Variants, Simulated, int, int], list[np.ndarray | None]] | None = None):
        if draws < 2:
            raise ValueError(f"bootstrap draws must be at least 2, not {draws}")
        self.objective, self.fits, self.fixed, self.seed, self.draws = objective, list(fits), fixed, seed, draws
        self.run_draws = run_draws or (lambda v, sim, s, n: [draw_deviation(objective, v, sim, s, b)
                                                             for b in range(n)])

    def run(self) -> NoiseDraws:
        """The draws (none when no fit is a least-squares one or the closed loop does not run through)."""
        n = len(self.objective.residuals(self.fixed))
        deviations: list[np.ndarray | None] = [None] * len(self.fits)
        bias: list[np.ndarray | None] = [None] * len(self.fits)
        usable = [i for i, f in enumerate(self.fits) if bootstrapped(f) and f.jac.shape[0] == n]
        simulated = simulate(self.objective.replayer, self.objective.record, self.fixed) if usable else None
        if simulated is None:
            return NoiseDraws(self.fits, deviations, bias, self.draws, 0, self.seed)
        variants = Variants.of([self.fits[i] for i in usable], self.fixed)
        kept = [d for d in self.run_draws(variants, simulated, self.seed, self.draws) if d is not None]
        if kept:
            joint = np.array(kept)
            edges = np.cumsum([0] + [self.fits[i].jac.shape[1] for i in usable])
            for i, start, stop in zip(usable, edges[:-1], edges[1:]):
                d = joint[:, start:stop]
                bias[i] = d.mean(axis=0) if self.fits[i].candidate.smooth else np.zeros(stop - start)
                deviations[i] = d - bias[i]
        return NoiseDraws(self.fits, deviations, bias, self.draws, len(kept), self.seed)


def _swap(effects: Effects, old: Effects, new: Effects) -> Effects:
    """``effects`` with the items of ``old`` replaced by those of ``new``, in place (ValueError if one is
    not there)."""
    items = list(effects.items)
    for o, n in zip(old.items, new.items):
        if o not in items:
            raise ValueError(f"{o.kind} at {o.location} is not among the effects replayed")
        items[items.index(o)] = n
    return Effects(items)


def _columns(fit: Fit) -> np.ndarray:
    """``fit``'s parameter columns: its own values, then its nuisance ones."""
    return np.r_[fit.x, fit.nuisance_x if fit.nuisance is not None else []]


def _bounds(fits: Sequence[Fit]) -> tuple[np.ndarray, np.ndarray]:
    """The lower and upper bounds of ``fits``' parameter columns, side by side."""
    lower = [np.r_[f.candidate.lower, f.nuisance.lower if f.nuisance is not None else []] for f in fits]
    upper = [np.r_[f.candidate.upper, f.nuisance.upper if f.nuisance is not None else []] for f in fits]
    return np.concatenate(lower), np.concatenate(upper)


def _placed(fit: Fit, columns: np.ndarray) -> Fit:
    """``fit`` with its parameter columns (:func:`_columns`) set to ``columns``."""
    own = len(fit.x)
    return dataclasses.replace(fit, x=columns[:own], nuisance_x=columns[own:] if fit.nuisance is not None else None)


def _moved(fit: Fit, column: int, step: float) -> tuple[Fit, float]:
    """``fit`` with its parameter ``column`` (its nuisance ones after its own) moved by ``step``, or by
    ``-step`` where that would pass its upper bound, and the step taken."""
    values = _columns(fit)
    if values[column] + step > _bounds([fit])[1][column]:
        step = -step
    values[column] += step
    return _placed(fit, values), step


def draw_predictions(replayer: Replayer, record: Record, effects: Effects, after: Prediction,
                     draws: NoiseDraws) -> Iterator[Prediction]:
    """The closed-loop prediction of ``record`` at each draw's parameters (the fit minus the draw's deviation),
    linearised around ``after`` (the replay with ``effects``, which hold the selected fits' effects as fitted,
    bias-corrected) by secants one spread long.
    Nothing when no selected effect has draws; ValueError when a secant's run does not run through or an
    effect with draws is not smooth in its parameters (a quantiser's resolution, a saturation's limit, a
    zero-order hold's period: a secant through its jumps would overstate the spread)."""
    rough = [f.candidate.label for i, f in enumerate(draws.fits)
             if draws.spread(i) is not None and not f.candidate.smooth]
    if rough:
        raise ValueError(f"the closed loop is not smooth in the parameters of {', '.join(rough)}, so it cannot be "
                         "linearised in them (an interval would take a closed-loop run per draw)")
    secants: list[tuple[int, int, Prediction]] = []
    for i, fit in enumerate(draws.fits):
        spread = draws.spread(i)
        for j, step in enumerate(spread if spread is not None else []):
            if step > 0:
                moved_fit, step = _moved(fit, j, step)
                moved = replayer.closed_loop(record, _swap(effects, fit.effects, moved_fit.effects))
                if not all(np.isfinite(moved[s]).all() for s in replayer.compared):
                    raise ValueError(f"the closed loop with {fit.candidate.label} moved by {step:.3g} in its "
                                     f"parameter {j} does not run through")
                secants.append((i, j, {s: (moved[s] - after[s]) / step for s in replayer.compared}))
    if not secants:
        return
    for b in range(draws.used):
        yield {s: after[s] - sum(draws.deviations[i][b, j] * g[s] for i, j, g in secants) for s in replayer.compared}
