"""How far the selected effects' parameters, and the gap reduction they give, move with the measurement noise:
a linearised parametric bootstrap.

Why: the least-squares intervals (:func:`.calibrate.intervals`) take the residual's correlation from its
lag-1 autocorrelation. A cut replay driven by noisy logs leaves the input noise, filtered by the model, in its
residual, correlated over hundreds of steps. On the oscillators with 1 % noise those intervals were 1.7-6.4
times narrower than the scatter of the fits over noise seeds (``benchmarks/interval_spread.py``).

How: each of ``draws`` draws copies the calibration record and adds another realisation of white noise to
every logged signal, each at its :func:`~.records.noise_level` (:meth:`.replay.Replayer.with_noise`). It
replays the cut model with the selected effects on the copy. The change of the residual,
``r_b = r(copy) - r(record)``, is what a record made by the fitted model, with new noise, would leave at the
fitted values; the inputs' noise acts through the model as it did on the record. One Gauss-Newton step,
``d_b = -J+ r_b`` (``J``: the selected fits' Jacobians side by side, their nuisance columns included), is the
draw's deviation of all their parameters at once, so that their correlation is kept. Their root mean square
over the draws (the errors-in-variables bias, their mean, included) is the parameters' spread over
measurement noise (the engine keeps it in ``Fit.noise_sd``); the reported interval is the wider of it and
the least-squares one. Drifts and signal losses keep their own intervals (:mod:`.events`).

The gap reduction's interval (:func:`draw_predictions`): the closed-loop replay with the selected effects is
linearised in each parameter by a secant one spread long; each draw's prediction is that linearisation at
the draw's parameters (each parameter's deviations scaled up to its least-squares standard deviation where
that is the wider, :meth:`NoiseDraws.at_least`, so that they spread as its reported interval does); the 2.5
and 97.5 % points of the reductions over the draws are reported. It carries
the parameters' uncertainty to the reduction on the records as measured, not the records' own noise. It is
refused for an effect whose closed loop jumps with its parameter (``Candidate.smooth`` False: quantisation,
saturation, zero-order hold).

Draw ``b`` uses ``numpy.random.default_rng([seed, STREAM, b])`` (``seed``: the study's), so the numbers do
not depend on the number of workers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from fmicpem.diagnosis.calibrate import Fit, Objective
from fmicpem.diagnosis.effects import Effects
from fmicpem.diagnosis.records import Record
from fmicpem.diagnosis.replay import PENALTY, Prediction, Replayer, residuals

DRAWS = 50  # the spread's relative standard error is about 1 / sqrt(2 DRAWS) = 10 %
STREAM = 0xB007  # the bootstrap's random stream beside the study's seed


def noisy_residual(objective: Objective, effects: Effects, seed: int, draw: int) -> np.ndarray:
    """The residual of ``objective`` with ``effects`` (in its units, on its samples) on a copy of its record
    whose every logged signal carries another realisation of its measurement noise (draw ``draw``)."""
    rep, record = objective.replayer, objective.record
    noisy = rep.with_noise(record, list(record.signals), np.random.default_rng([seed, STREAM, draw]))
    return residuals(noisy, rep.cut(noisy, effects), rep.compared, objective.scales, objective.mask)


def bootstrapped(fit: Fit) -> bool:
    """Whether the bootstrap spreads ``fit``: a least-squares fit with a Jacobian (not a drift or a loss)."""
    return fit.realisation is None and fit.realise is None and fit.jac is not None


@dataclass
class NoiseDraws:
    """``deviations[i]``: ``(draws, columns of fits[i].jac)`` deviations of ``fits[i]``'s parameters (then its
    nuisance ones) over the draws, or None for a random effect; ``used``: the draws whose replay ran through
    (a replay that failed is left out); ``seed`` as in the module docstring."""

    fits: list[Fit]
    deviations: list[np.ndarray | None]
    draws: int
    used: int
    seed: int

    def spread(self, i: int) -> np.ndarray | None:
        """Root mean square deviation of each column of ``fits[i]`` (None for a random effect)."""
        d = self.deviations[i]
        return None if d is None or not len(d) else np.sqrt(np.mean(d ** 2, axis=0))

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
    ``objective``; ``run_draws(fixed, seed, draws)`` returns the noisy residuals in draw order (the workers'
    :meth:`~.parallel.Workers.noise_residuals`; by default computed here)."""

    def __init__(self, objective: Objective, fits: Sequence[Fit], fixed: Effects, seed: int, draws: int = DRAWS,
                 run_draws: Callable[[Effects, int, int], list[np.ndarray]] | None = None):
        if draws < 2:
            raise ValueError(f"bootstrap draws must be at least 2, not {draws}")
        self.objective, self.fits, self.fixed, self.seed, self.draws = objective, list(fits), fixed, seed, draws
        self.run_draws = run_draws or (lambda f, s, n: [noisy_residual(objective, f, s, b) for b in range(n)])

    def run(self) -> NoiseDraws:
        """The draws (none when no fit is a least-squares one)."""
        base = self.objective.residuals(self.fixed)
        deviations: list[np.ndarray | None] = [None] * len(self.fits)
        usable = [i for i, f in enumerate(self.fits) if bootstrapped(f) and f.jac.shape[0] == len(base)]
        if not usable:
            return NoiseDraws(self.fits, deviations, self.draws, 0, self.seed)
        changes = [r - base for r in self.run_draws(self.fixed, self.seed, self.draws)
                   if len(r) == len(base) and np.all(np.abs(r) < PENALTY)]
        if changes:
            pinv = np.linalg.pinv(np.hstack([self.fits[i].jac for i in usable]))
            joint = -np.array([pinv @ r for r in changes])
            edges = np.cumsum([0] + [self.fits[i].jac.shape[1] for i in usable])
            for i, start, stop in zip(usable, edges[:-1], edges[1:]):
                deviations[i] = joint[:, start:stop]
        return NoiseDraws(self.fits, deviations, self.draws, len(changes), self.seed)


def _swap(effects: Effects, old: Effects, new: Effects) -> Effects:
    """``effects`` with the items of ``old`` replaced by those of ``new``, in place (ValueError if one is
    not there)."""
    items = list(effects.items)
    for o, n in zip(old.items, new.items):
        if o not in items:
            raise ValueError(f"{o.kind} at {o.location} is not among the effects replayed")
        items[items.index(o)] = n
    return Effects(items)


def _moved(fit: Fit, column: int, step: float) -> tuple[Fit, float]:
    """``fit`` with its parameter ``column`` (its nuisance ones after its own) moved by ``step``, or by
    ``-step`` where that would pass its upper bound, and the step taken."""
    own = column < len(fit.x)
    index = column if own else column - len(fit.x)
    values = (fit.x if own else fit.nuisance_x).copy()
    if values[index] + step > (fit.candidate if own else fit.nuisance).upper[index]:
        step = -step
    values[index] += step
    return dataclasses.replace(fit, **{"x" if own else "nuisance_x": values}), step


def draw_predictions(replayer: Replayer, record: Record, effects: Effects, after: Prediction,
                     draws: NoiseDraws) -> Iterator[Prediction]:
    """The closed-loop prediction of ``record`` at each draw's parameters, linearised around ``after`` (the
    replay with ``effects``, which hold the selected fits' effects as fitted) by secants one spread long.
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
        yield {s: after[s] + sum(draws.deviations[i][b, j] * g[s] for i, j, g in secants) for s in replayer.compared}
