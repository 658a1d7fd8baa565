"""Backward elimination after the forward greedy search (stepwise selection).

:class:`Backward` prunes the forward selection. Each selected effect is tried out in turn: the effects
selected after it are re-calibrated without it (in their order of selection, warm-started from their fitted
values; the ones selected before it do not depend on it), then it is re-fitted on top of all the others. Its
row then holds its own contribution: the delta BIC on the effective sample size and the held-out error ratio
of the set with it against the set without it. The close-call rule (:func:`.closecall.choose`) on these two
options decides; when it prefers the set without the effect, the effect is dropped (of several, the one that
contributes least), and the search repeats on the re-calibrated rest until nothing can be dropped. A single
effect left is not tried: the forward search already found it significant on its own.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from fmicpem.diagnosis.calibrate import Fit, Objective, calibrate, effective_size, intervals
from fmicpem.diagnosis.closecall import BIC_MARGIN, HELD_OUT_TIE, choose, close_to_best
from fmicpem.diagnosis.effects import Effects
from fmicpem.diagnosis.drift import drift_fits
from fmicpem.diagnosis.loss import signal_loss_fits
from fmicpem.diagnosis.heldout import realise_held

Row = Callable[..., dict]  # (fit, held, rss_now, held_now, n_eff) -> the engine's candidate row


def refit(fit: Fit, objective: Objective, fixed: Effects) -> Fit | None:
    """``fit``'s candidate calibrated again on top of ``fixed``, from its fitted values (a drift from its rate
    and std; signal-loss events are searched anew); None when a random effect is no longer found there."""
    c = fit.candidate
    if c.kind == "drift":
        return next(iter(drift_fits(objective, fixed, [c.location], start=(fit.x[0], fit.x[1]))), None)
    if c.kind == "signal_loss":
        return next(iter(signal_loss_fits(objective, fixed, [c.location])), None)
    if c.smooth:  # a non-smooth candidate keeps its grid of starts: its scalar search brackets between them
        c = dataclasses.replace(c, starts=(tuple(float(v) for v in fit.x),))
    nuisance = fit.nuisance
    if nuisance is not None:
        x = tuple(float(v) for v in fit.nuisance_x)
        nuisance = dataclasses.replace(nuisance, identity=x, starts=(x,))
    return calibrate(c, objective, fixed, nuisance)


def chain(fits: Sequence[Fit], objective: Objective, fixed: Effects = Effects()) -> tuple[list[Fit], Effects]:
    """``fits`` re-calibrated one after the other, each on top of ``fixed`` and the ones before it; the fits
    (without those no longer found) and all their effects."""
    out = []
    for f in fits:
        g = refit(f, objective, fixed)
        if g is not None:
            out.append(g)
            fixed = fixed + g.effects
    return out, fixed


@dataclass
class Trial:
    """Effect ``index`` tried out: ``others``, the rest re-calibrated without it, in selection order, and
    ``row``, its own contribution on top of them (``fit`` None: it is no longer found there)."""

    index: int
    others: list[Fit]
    row: dict


class Backward:
    """Backward elimination on ``objective`` (calibration samples) and ``held`` (the engine's held-out
    records, whose ``fixed`` effects it sets); ``row`` computes a candidate's statistics as the forward
    search does; ``lengths``: the samples per compared signal (for the effective sample size)."""

    def __init__(self, objective: Objective, held: list, row: Row, lengths: list[int]):
        self.objective, self.held, self.row, self.lengths = objective, held, row, lengths

    def trial(self, fits: list[Fit], i: int) -> Trial:
        """Effect ``i`` of ``fits`` tried out (see :class:`Trial`)."""
        head = fits[:i]
        head_effects = sum((f.effects for f in head), Effects())
        tail, fixed = chain(fits[i + 1:], self.objective, head_effects)
        others = head + tail
        mine = refit(fits[i], self.objective, fixed)
        held_now = realise_held(self.held, others)
        if mine is None:
            return Trial(i, others, {"fit": None, "delta_bic": 0.0, "held_out": 1.0, "gap_removed": 0.0,
                                     "n_eff": float(sum(self.lengths))})
        n_eff = effective_size(mine.residual, self.lengths)
        return Trial(i, others, self.row(mine, self.held, self.objective.rss(fixed), held_now, n_eff))

    @staticmethod
    def droppable(t: Trial) -> bool:
        """The close-call rule prefers the set without the effect (or it is no longer found)."""
        if t.row["fit"] is None:
            return True
        without = {"delta_bic": 0.0, "held_out": 1.0}
        return choose(close_to_best([t.row, without])) is without

    def run(self, fits: list[Fit]) -> tuple[list[Fit], list[dict], list[dict]]:
        """(the surviving fits in order of application, their contribution rows ranked best first, one
        ``{"effect", "location", "reason"}`` per pruned effect)."""
        pruned: list[dict] = []
        while True:
            trials = [self.trial(fits, i) for i in range(len(fits))]
            drops = [t for t in trials if len(fits) > 1 and self.droppable(t)]
            if not drops:
                break
            worst = max(drops, key=lambda t: (t.row["fit"] is None, t.row["delta_bic"]))
            pruned.append(_pruned(fits[worst.index], worst, fits))
            fits = worst.others
        realise_held(self.held, fits)
        for t in trials:
            f = fits[t.index]
            if f.interval is None and f.realisation is None:
                f.interval = intervals(f, len(f.residual), t.row["n_eff"])
        rows = sorted((dict(t.row, fit=fits[t.index]) for t in trials), key=lambda r: r["delta_bic"])
        return fits, rows, pruned


def _pruned(fit: Fit, t: Trial, fits: Sequence[Fit]) -> dict:
    """The record of a pruned effect: what it is and why it went (one line)."""
    rest = " + ".join(f.candidate.label for j, f in enumerate(fits) if j != t.index)
    if t.row["fit"] is None:
        reason = f"no longer found once {rest} is re-fitted without it"
    else:
        reason = (f"with {rest} re-fitted without it, it changes the BIC by {t.row['delta_bic']:+.1f} and the "
                  f"held-out error by {100 * (t.row['held_out'] - 1):+.1f} %: the set without it is preferred "
                  f"(BIC margin {BIC_MARGIN:g}, held-out tie {100 * HELD_OUT_TIE:g} %)")
    return {"effect": fit.candidate.kind, "location": fit.candidate.location, "label": fit.candidate.label,
            "reason": reason}
