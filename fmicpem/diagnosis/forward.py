"""The forward greedy search of a diagnosis: effects added one at a time, each on top of those selected
before it, until no candidate is significant or ``MAX_EFFECTS`` are selected (the rules: :mod:`.engine`).

A round screens the candidates not yet taken (score test on the workers), calibrates the best ``SHORTLIST``
of them (and the signal losses), and rates each fit (:func:`statistics_row`). The significant ones go to the
closed-loop check (:meth:`.heldout.ClosedLoopGap.confirm`), which chooses among close calls; a drift is
tried only when it chooses none. A round that ends without a choice but with a promising candidate
(refused by the check, or beating the BIC margin but not the held-out rule before the first selection)
calibrates the next shortlist, up to ``FURTHER_SHORTLISTS`` rounds in a row.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fmicpem.diagnosis.calibrate import Fit, Objective, calibrate, delta_bic, effective_size, intervals
from fmicpem.diagnosis.closecall import BIC_MARGIN, HELD_OUT_TIE
from fmicpem.diagnosis.candidates import Library, places
from fmicpem.diagnosis.effects import Effects
from fmicpem.diagnosis.drift import drift_fits
from fmicpem.diagnosis.loss import signal_loss_fits
from fmicpem.diagnosis.heldout import ClosedLoopGap, HeldOut
from fmicpem.diagnosis.parallel import Workers

COLLINEAR = 0.98
HELD_OUT_GAIN = 0.05
MAX_EFFECTS = 3
SHORTLIST = (8, 4)  # candidates calibrated after screening, in the first and in later selection rounds
FURTHER_SHORTLISTS = 2  # shortlists calibrated after a round that ended without a choice


def statistics_row(f: Fit, held: list[HeldOut], rss_now: float, held_now: float, n_eff: float) -> dict:
    """A calibrated candidate's statistics against the model with the effects selected so far (its cut-replay
    RSS ``rss_now`` and held-out error ``held_now``): delta BIC on ``n_eff`` samples, held-out error ratio,
    share of the RSS removed. Sets the fit's least-squares interval (a random effect keeps its own)."""
    if f.realisation is None:
        f.interval = intervals(f, len(f.residual), n_eff)
    held_rss = sum(h.rss(h.with_fit(f)) for h in held)
    bic = f.delta_bic if f.delta_bic is not None else delta_bic(f.rss, rss_now, f.n_parameters, n_eff)
    return {"fit": f, "delta_bic": bic, "held_out": held_rss / held_now if held_now > 0 else 1.0,
            "gap_removed": 1 - f.rss / rss_now if rss_now > 0 else 0.0, "n_eff": n_eff}


def ambiguities(chosen: dict, close: list[dict], objective: Objective, fixed: Effects) -> list[dict]:
    """The candidates that explain the calibration data about as well as the chosen one, and why."""
    out = []
    base = objective.residuals(fixed)
    signature = objective.residuals(fixed + chosen["fit"].effects) - base
    for other in close:
        if other is chosen:
            continue
        s2 = objective.residuals(fixed + other["fit"].effects) - base
        corr = float(signature @ s2 / (np.linalg.norm(signature) * np.linalg.norm(s2) + 1e-300))
        same_held = abs(other["held_out"] - chosen["held_out"]) <= HELD_OUT_TIE * max(chosen["held_out"], 1e-12)
        labels = [chosen["fit"].candidate.label, other["fit"].candidate.label]
        held_out = f"{chosen['held_out']:.3g} vs {other['held_out']:.3g}"
        if same_held:
            reason = (f"the excitation cannot separate them: their held-out errors are {held_out} and their effects "
                      f"on the signals correlate at {corr:.6g}; a record with more bandwidth would")
        elif corr > COLLINEAR:
            reason = (f"the cut replay cannot separate them (their effects on the signals correlate at {corr:.6g}); "
                      f"the closed loop's held-out error does: {held_out}")
        else:
            reason = (f"delta BIC {chosen['delta_bic']:.1f} vs {other['delta_bic']:.1f} (within {BIC_MARGIN:g}); "
                      f"the held-out error decided: {chosen['held_out']:.3g} vs {other['held_out']:.3g}")
        out.append({"candidates": labels, "correlation": corr, "reason": reason})
    return out


@dataclass
class ForwardSearch:
    """The forward search on ``objective`` (the cut replay of the calibration record) with the held-out
    records ``held``, the closed-loop check ``closed`` and the candidates of ``lib``, on ``workers``;
    ``lengths``: the compared signals' sample counts (for the effective sample size); ``kinds``: the
    candidate kinds the study allows; ``rss_now``, ``held_now``, ``gap_now``: the cut replay's RSS, the
    held-out error and the closed-loop gap of the model as given. :meth:`run` updates them with each
    selection and fills in the rest:

    ``selected`` (in order) and ``fixed``, their effects; ``held_start``: the held-out error of the model as
    given; ``rounds``: each round's rows, by delta BIC; ``first_fits``: every fit before the
    first selection; ``ambiguous``: the close calls of each selection; ``forward_rows``: each selected
    effect's row on top of those before it; ``refused``: the candidates the closed-loop check refused;
    ``tried``: those calibrated since the last selection without being chosen, in ``stalled`` rounds in a
    row."""

    objective: Objective
    held: list[HeldOut]
    closed: ClosedLoopGap
    lib: Library
    workers: Workers
    lengths: list[int]
    kinds: tuple[str, ...]
    rss_now: float
    held_now: float
    gap_now: float
    progress: Callable[[str], None]
    fixed: Effects = field(default_factory=Effects)
    held_start: float = field(init=False)
    selected: list[Fit] = field(default_factory=list)
    rounds: list[list[dict]] = field(default_factory=list)
    first_fits: list[Fit] = field(default_factory=list)
    ambiguous: list[dict] = field(default_factory=list)
    forward_rows: list[dict] = field(default_factory=list)
    refused: list[dict] = field(default_factory=list)
    tried: set[tuple[str, str]] = field(default_factory=set)
    stalled: int = 0

    def __post_init__(self) -> None:
        self.held_start = self.held_now

    def run(self) -> ForwardSearch:
        """Rounds until nothing more is selected (see the module docstring); returns self."""
        while len(self.selected) < MAX_EFFECTS:
            taken = {(f.candidate.kind, f.candidate.location) for f in self.selected} | {
                (r["effect"], r["location"]) for r in self.refused} | self.tried
            rows, n_eff = self._calibrate_round(taken)
            refused_before = len(self.refused)
            chosen, close, gap = self._choose(rows, n_eff, taken)
            promising = len(self.refused) > refused_before or (
                not self.selected and any(r["delta_bic"] < -BIC_MARGIN for r in rows))
            if chosen is None and promising and self.stalled < FURTHER_SHORTLISTS:
                self.stalled += 1  # the next shortlist, without the candidates tried or refused
                self.tried |= {(r["fit"].candidate.kind, r["fit"].candidate.location) for r in rows}
                continue
            if chosen is None:
                break
            self._select(chosen, close, gap)
        return self

    def _calibrate_round(self, taken: set[tuple[str, str]]) -> tuple[list[dict], float]:
        """The candidates not in ``taken``, screened; the shortlist (re-tuning the nuisance parameters with
        each) and the signal losses calibrated; their rows by delta BIC (also appended to ``rounds``) and the
        effective sample size of the best fit."""
        pool = [c for c in self.lib.candidates if (c.kind, c.location) not in taken]
        costs = self.workers.screen(pool, self.fixed, self.rss_now)
        screened = sorted(((cost, i, c) for i, (cost, c) in enumerate(zip(costs, pool))), key=lambda x: x[:2])
        shortlist = [c for _, _, c in screened[:SHORTLIST[bool(self.selected)]]]
        self.progress(f"round {len(self.rounds) + 1}: calibrating {', '.join(c.label for c in shortlist)}")
        nuisance = self.lib.nuisance
        if nuisance is not None:  # the reference: the nuisance parameters re-tuned alone
            alone = calibrate(nuisance, self.objective, self.fixed)
            if alone.rss < self.rss_now:
                nuisance = dataclasses.replace(nuisance, identity=tuple(alone.x), starts=(tuple(alone.x),))
                self.rss_now, self.held_now = alone.rss, sum(h.rss(h.fixed + alone.effects) for h in self.held)
        fits = self.workers.calibrate(shortlist, self.fixed, nuisance)
        if "signal_loss" in self.kinds:
            fits += signal_loss_fits(self.objective, self.fixed, [p for p, _ in places(self.objective.replayer)
                                                                  if ("signal_loss", p) not in taken])
        n_eff = effective_size(min(fits, key=lambda f: f.rss).residual, self.lengths)
        rows = sorted(self._rows(fits, n_eff), key=lambda r: r["delta_bic"])
        self.rounds.append(rows)
        if not self.selected:
            self.first_fits += fits
        return rows, n_eff

    def _rows(self, fits: list[Fit], n_eff: float) -> list[dict]:
        """:func:`statistics_row` of each of ``fits`` (their held-out errors computed on the workers)."""
        self.workers.errors([(i, h.with_fit(f)) for f in fits for i, h in enumerate(self.held)])
        return [statistics_row(f, self.held, self.rss_now, self.held_now, n_eff) for f in fits]

    def _significant(self, row: dict) -> bool:
        return (row["delta_bic"] < -BIC_MARGIN
                and row["held_out"] < 1 - HELD_OUT_GAIN * self.held_start / self.held_now)

    def _choose(self, rows: list[dict], n_eff: float, taken: set[tuple[str, str]]
                ) -> tuple[dict | None, list[dict], float]:
        """The significant row of ``rows`` that the closed-loop check confirms, its close calls and the
        closed-loop gap with it; if none, the same among drifts (a drift only for what nothing else
        explains; their rows join ``rows``, in place)."""
        chosen, close, gap = self.closed.confirm([r for r in rows if self._significant(r)], self.fixed,
                                                 self.gap_now, self.refused, self.progress)
        if chosen is None and "drift" in self.kinds:
            found = drift_fits(self.objective, self.fixed,
                               [p for p, _ in places(self.objective.replayer) if ("drift", p) not in taken])
            drifts = self._rows(found, n_eff)
            rows += drifts
            rows.sort(key=lambda r: r["delta_bic"])
            chosen, close, gap = self.closed.confirm([r for r in drifts if self._significant(r)], self.fixed,
                                                     self.gap_now, self.refused, self.progress)
        return chosen, close, gap

    def _select(self, chosen: dict, close: list[dict], gap: float) -> None:
        """Add ``chosen``'s effect on top of those selected, with its close calls and closed-loop ``gap``."""
        fit = chosen["fit"]
        self.stalled, self.gap_now, self.tried = 0, gap, set()
        self.ambiguous += ambiguities(chosen, close, self.objective, self.fixed)
        self.selected.append(fit)
        self.forward_rows.append(chosen)
        self.fixed = self.fixed + fit.effects
        for h in self.held:
            h.fixed = h.with_fit(fit)
        if fit.nuisance_x is not None:
            x = tuple(float(v) for v in fit.nuisance_x)
            self.lib.nuisance = dataclasses.replace(self.lib.nuisance, identity=x, starts=(x,))
        self.rss_now, self.held_now = fit.rss, sum(h.rss(h.fixed) for h in self.held)
        self.progress(f"selected {fit.candidate.label} (delta BIC {chosen['delta_bic']:.1f})")
