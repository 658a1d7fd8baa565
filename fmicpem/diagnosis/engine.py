"""The diagnosis itself: records -> gap before -> localisation -> screened, calibrated candidates ->
selected effects (greedy, with a stopping rule) -> their intervals -> gap after, on the calibration and
validation records.

Decision rules (all stated in the report; the forward search is :mod:`.forward`, backward elimination
:mod:`.stepwise`, the close-call rule :mod:`.closecall`, where their constants are):

- a candidate is *significant* when its BIC (on the effective sample size, :mod:`.calibrate`) is lower than
  the model's without it by more than ``BIC_MARGIN`` (10: "very strong" on Kass and Raftery's scale) and it
  lowers the held-out error (the closed-loop replay's error on the validation records, else on the
  held-out tail of the record) by at least ``HELD_OUT_GAIN`` (5 %) of the held-out error of the model as
  given (so that effects added later must still explain a share of the original gap, not of what is left
  of it). The second rule guards against flexible effects that fit the noise that logged driving signals
  carry into an open-loop replay (a quantiser's irregular cost can always find a step that lowers a
  noise-driven residual on the calibration record; it does not carry over). The held-out error is that of
  the closed loop because the cut replay cannot tell an effect at the end of a chain from the same effect
  in the logger of the chain's received value (it predicts the logged value either way), while only the
  first acts on the test;
- close calls are the significant candidates within ``BIC_MARGIN`` of the best BIC or within
  ``HELD_OUT_TIE`` of the best held-out error; among them the held-out error decides (where it agrees
  within ``HELD_OUT_TIE``, the one with fewer parameters is kept, then the lower BIC); they are
  reported as ambiguous, and as not separable by this excitation when their effects on the signals are
  nearly collinear (correlation above ``COLLINEAR``) or their held-out errors agree within 2 %;
- the candidates are calibrated on the cut replay (:mod:`.replay`), which can be far from the test where an
  FMU replayed open loop wanders from its logs; so the chosen candidate must also lower the closed-loop gap
  (mean gamma^2 of the compared signals, on the calibration samples) of the model with the effects selected
  so far. One that raises it, or whose closed-loop run fails, is refused (``refused`` in the summary, with
  both gaps) and the choice is made again among the other significant candidates. When every significant
  candidate is refused, the next shortlist of the screening (without the candidates calibrated since the
  last selection) is calibrated, up to ``FURTHER_SHORTLISTS`` times in a row. The same happens before the
  first selection when some candidate beat the BIC margin but not the held-out rule (the shortlist ranks
  by the calibration fit, which an effect that fits the logged noise can win);
- effects are added one at a time (each on top of those already selected) until no candidate is
  significant or ``MAX_EFFECTS`` are selected; nothing significant gives the verdict "no significant gap";
- then backward elimination (:mod:`.stepwise`): each selected effect is re-fitted on top of the others
  re-calibrated without it, and dropped when the close-call rule above prefers the set without it (e.g. a
  constant bias found before a drift, whose realisation follows any offset); the survivors are reported
  ranked by their own contribution, the pruned effects with the reason. If the survivors' closed-loop gap
  is not below the model's, the forward selection is kept unpruned (each of its steps lowered that gap);
- last, a parametric bootstrap (:mod:`.bootstrap`) on records the fitted model makes, with new measurement
  noise: the selected smooth least-squares effects are corrected for the bias the diagnosis itself leaves
  (a chain fed a denoised log, for one), their intervals widened to their spread over the noise, and the gap
  reductions, on every record with the corrected effects, get intervals from it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fmicpem.diagnosis.bootstrap import DRAWS, STREAM, NoiseBootstrap, NoiseDraws, bootstrapped, draw_predictions
from fmicpem.diagnosis.calibrate import Fit, Objective, intervals, standard_deviations
from fmicpem.diagnosis.candidates import Library, library
from fmicpem.diagnosis.closecall import BIC_MARGIN
from fmicpem.diagnosis.effects import Effects
from fmicpem.diagnosis.loss import LOSS_STEPS, LOSS_TOLERANCE, LossProcess
from fmicpem.diagnosis.forward import HELD_OUT_GAIN, ForwardSearch, statistics_row
from fmicpem.diagnosis.heldout import (ClosedLoopGap, HeldOut, closed_loop_gaps, mean_gap, realise_held,
                                      sample_lengths)
from fmicpem.diagnosis.output import localisation
from fmicpem.diagnosis.parallel import Workers
from fmicpem.diagnosis.records import Record, read_record
from fmicpem.diagnosis.replay import Prediction, Replayer, error_scales
from fmicpem.diagnosis.setup import DiagnosisSetup, read_setup
from fmicpem.diagnosis.stepwise import Backward
from fmicpem.study import Study, load_study

Progress = Callable[[str], None]


@dataclass
class DiagnosisResult:
    """``summary``: the JSON-able diagnosis (see ``docs/diagnosis.md``); ``selected``: the fitted effects;
    ``fits``: every candidate calibrated before the first selection; ``predictions``: closed-loop replays
    ``{(record key, "before" | "after"): prediction}``; ``records``: calibration first."""

    summary: dict
    selected: list[Fit]
    fits: list[Fit]
    predictions: dict[tuple[str, str], Prediction]
    records: list[Record]
    setup: DiagnosisSetup
    replayer: Replayer
    held_out: np.ndarray | None = field(default=None)


class Diagnosis:
    """Diagnose the gap between ``study``'s model and the ``measured`` record; ``validate``: records with
    another excitation for the held-out checks; ``channels``: a channel file overriding the study's
    ``[diagnosis]`` table; ``workers``: processes that screen and calibrate candidates, on ``executor``
    ("local", "dask-local" or a Dask scheduler address, as for studies; the results depend on neither)."""

    def __init__(self, study: Study | str | Path, measured: str | Path, validate: Sequence[str | Path] = (),
                 channels: str | Path | None = None, progress: Progress | None = None, workers: int = 1,
                 executor: str = "local"):
        self.workers, self.executor = workers, executor
        self.study = study if isinstance(study, Study) else load_study(study)
        self.setup = read_setup(self.study, channels)
        self.replayer = Replayer(self.study, self.setup)
        dt = self.study.settings.dt
        columns, inputs = self.setup.channels, self.replayer.inputs
        self.record = read_record(measured, columns, dt, self.setup.time_column, inputs)
        self.validation = [read_record(p, columns, dt, self.setup.time_column, inputs) for p in validate]
        self.progress = progress or (lambda message: None)

    # ----- pieces -----
    def _masks(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(calibration mask, held-out mask) on the calibration record: all / none with validation records,
        else the record's first and last parts."""
        if self.validation:
            return None, None
        t = self.record.time
        held = t >= (1 - self.setup.validation_fraction) * t[-1]
        return ~held, held

    def run(self) -> DiagnosisResult:
        """Everything, in the order of the module docstring."""
        started = time.perf_counter()
        rep, record = self.replayer, self.record
        cal_mask, held_mask = self._masks()
        sc = error_scales(rep, record)
        self.progress("replaying the model on the records")
        before = {r.key: rep.closed_loop(r) for r in [record, *self.validation]}
        objective = Objective(rep, record, sc, cal_mask)
        self._cut_base = objective.base
        held = [HeldOut(rep, v, sc, None) for v in self.validation] or [HeldOut(rep, record, sc, held_mask,
                                                                                    objective.base)]
        for h in held:  # the model as given: its closed-loop replays are already there
            h.remember(Effects(), h.rss_of(before[h.record.key]))
        closed = ClosedLoopGap(rep, record, cal_mask)
        gap_now = gap_nominal = closed.of(before[record.key])
        lib = library(rep, record)
        self.progress(f"screening {len(lib.candidates)} candidate effects")
        rss_now = objective.rss(Effects())
        held_now = sum(h.rss(Effects()) for h in held)
        lengths = sample_lengths(record, rep.compared, cal_mask)
        with Workers(objective, self.workers, self.executor, held) as workers:
            search = ForwardSearch(objective, held, closed, lib, workers, lengths, self.setup.kinds, rss_now, held_now,
                                   gap_now, self.progress).run()
            selected, fixed, chosen_rows, pruned = self._backward(search, gap_nominal)
            for f in selected:
                if f.candidate.kind == "signal_loss":
                    self._estimate_loss(workers, f, sum((g.effects for g in selected if g is not f), Effects()))
            bootstrap_started = time.perf_counter()
            noise = (self._noise_bootstrap(workers, objective, selected, chosen_rows, fixed)
                     if any(bootstrapped(f) for f in selected) else None)
            if noise is not None and noise.used:  # the bias-corrected effects, on every record
                fixed = sum((f.effects for f in selected), Effects())
                realise_held(held, selected)
            bootstrap_s = time.perf_counter() - bootstrap_started
        self.progress("replaying the model with the selected effects")
        realised = {record.key: fixed} | ({h.record.key: h.fixed for h in held} if self.validation else {})
        after = {r.key: rep.closed_loop(r, realised[r.key]) for r in [record, *self.validation]} if selected else {}
        predictions = {(k, "before"): v for k, v in before.items()} | {(k, "after"): v for k, v in after.items()}
        summary = self._summary(lib, search.rounds, chosen_rows, search.ambiguous, search.refused, predictions,
                                held_mask)
        if noise is not None and noise.used:
            self.progress("carrying the parameters' spread to the gap reductions")
            started_reduction = time.perf_counter()
            summary["gap_reduction"]["interval"] = self._reduction_intervals(noise, realised, predictions, held_mask)
            summary["notes"] = self._notes()  # with any it added
            bootstrap_s += time.perf_counter() - started_reduction
        summary["bootstrap"] = None if noise is None else {"draws": noise.draws, "used": noise.used,
                                                           "seed": noise.seed, "stream": STREAM}
        summary["forward"], summary["pruned"] = [f.candidate.label for f in search.selected], pruned
        summary["timings"] = {"total_s": time.perf_counter() - started, "evaluations": objective.evaluations,
                              "bootstrap_s": bootstrap_s}
        return DiagnosisResult(summary, selected, search.first_fits, predictions, [record, *self.validation],
                               self.setup, rep, held_mask)

    def _notes(self) -> list[str]:
        """How the records were read and handled (each note after its record's name), then how the master ran
        the model's FMUs (after "model")."""
        records = [self.record, *self.validation]
        return [f"{r.name}: {n}" for r in records for n in r.notes] + [f"model: {n}" for n in self.replayer.notes]

    def _backward(self, search: ForwardSearch, gap_nominal: float) -> tuple[list[Fit], Effects, list[dict], list[dict]]:
        """Backward elimination of the forward selection (:class:`~.stepwise.Backward`): the effects kept,
        their sum, their contribution rows (best first) and the pruned ones. The forward selection stays
        unpruned when the pruned set does not lower the closed-loop gap of the model as given
        (``gap_nominal``)."""
        if not search.selected:
            return [], search.fixed, [], []
        self.progress(f"backward elimination of {' + '.join(f.candidate.label for f in search.selected)}")
        forward_fits = list(search.selected)
        selected, rows, pruned = Backward(search.objective, search.held, statistics_row, search.lengths).run(
            search.selected)
        fixed = sum((f.effects for f in selected), Effects())
        if pruned and search.closed.of(self.replayer.closed_loop(self.record, fixed)) >= gap_nominal:
            self.progress("the pruned set does not lower the closed-loop gap: the forward selection is kept")
            realise_held(search.held, forward_fits)
            return forward_fits, search.fixed, search.forward_rows, []
        return selected, fixed, rows, pruned

    def _estimate_loss(self, workers: Workers, fit: Fit, others: Effects) -> None:
        """The loss process behind a selected signal loss (:class:`~.loss.LossProcess`, its simulations on
        ``workers``) as its parameters."""
        seed = self.study.settings.seed
        self.progress(f"estimating the loss process of {fit.candidate.label} on simulated records")
        process = LossProcess(workers.objective, others, fit, seed, workers.simulate_losses)
        p = process.run()
        if p is None:
            fit.note += (f"; the {process.runs} simulated records could not correct them (the search found no "
                         "drawn loss in them, or their ratios gave no interval)")
            return
        fit.x = np.array([p[n]["value"] for n in fit.candidate.names])
        fit.interval = np.array([[p[n]["low"], p[n]["high"]] for n in fit.candidate.names])
        quiet = (f" ({process.events} when searched again at the noise level of the residual they leave, "
                 "which is far below the record's)") if process.quiet else ""
        fit.note = (f"{fit.events} loss events found in the calibration record{quiet}; probability and rate of "
                    f"them corrected by the share found of the losses drawn in {process.runs} closed-loop "
                    f"simulated records (indirect inference, seed {seed})")
        if process.mismatch >= LOSS_TOLERANCE:
            fit.note += (f"; the estimate still moved by {process.mismatch:.1%} (ln) at the last of {LOSS_STEPS} "
                         "steps")

    def _noise_bootstrap(self, workers: Workers, objective: Objective, selected: list[Fit], rows: list[dict],
                         fixed: Effects) -> NoiseDraws:
        """The selected least-squares effects' bias and spread over measurement noise (:mod:`.bootstrap`, its
        draws on ``workers``): each smooth one's bias is subtracted from its parameters and from its re-tuned
        nuisance ones (:meth:`~.bootstrap.NoiseDraws.correct`); the intervals, and the draws' deviations, are
        widened to the spread where it is larger. ``rows``: their candidate rows."""
        self.progress(f"bootstrap: {DRAWS} draws of the fitted model's record with new measurement noise, "
                      "each replayed cut with the fitted parameters and with each moved")
        noise = NoiseBootstrap(objective, selected, fixed, self.study.settings.seed, DRAWS,
                               workers.draw_deviations).run()
        if not noise.used:
            self.record.notes.append("no bootstrap: the closed loop with the selected effects, or its replays, did "
                                     "not run through; their intervals are the least-squares ones (too narrow on "
                                     "noisy records) and they are not corrected for bias")
            self.progress(self.record.notes[-1])
        n_eff = {id(r["fit"]): r["n_eff"] for r in rows}
        for i, f in enumerate(selected):
            spread = noise.spread(i)
            if spread is not None:
                noise.correct(i)
                f.noise_sd = spread[:len(f.x)]
                f.interval = intervals(f, len(f.residual), n_eff[id(f)], at_least=f.noise_sd)
                noise.at_least(i, standard_deviations(f, len(f.residual), n_eff[id(f)]))
        return noise

    def _reduction_intervals(self, noise: NoiseDraws, realised: dict[str, Effects], predictions: dict,
                             held_mask: np.ndarray | None) -> dict:
        """95 % intervals (2.5 and 97.5 % points over the draws, :func:`~.bootstrap.draw_predictions`) of the
        gap reductions of the summary: ``calibration``, ``validation`` per record, ``held_out_window``."""
        rep = self.replayer
        out: dict = {"validation": {}}
        for r in [self.record, *self.validation]:
            masks = {"calibration" if r is self.record else r.key: None}
            if r is self.record and held_mask is not None:
                masks["held_out_window"] = held_mask
            before = {k: mean_gap(closed_loop_gaps(r, predictions[(r.key, "before")], rep.compared, m))
                      for k, m in masks.items()}
            values: dict[str, list[float]] = {k: [] for k in masks}
            try:
                for p in draw_predictions(rep, r, realised[r.key], predictions[(r.key, "after")], noise):
                    for k, m in masks.items():
                        values[k].append(1 - mean_gap(closed_loop_gaps(r, p, rep.compared, m)) / before[k])
            except ValueError as error:  # the reduction itself stands; only its interval is missing
                values = {k: [] for k in masks}
                r.notes.append(f"no interval on the gap reduction: {error}")
                self.progress(f"{r.name}: {r.notes[-1]}")
            for k, v in values.items():
                bounds = [float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5))] if v else None
                (out if r is self.record else out["validation"])[k] = bounds
        return out

    # ----- summary -----
    def _summary(self, lib: Library, rounds: list[list[dict]], chosen_rows: list[dict], ambiguous: list[dict],
                 refused: list[dict], predictions: dict, held_mask: np.ndarray | None) -> dict:
        """The JSON-able summary; ``chosen_rows``: the selected effects' contribution rows, best first;
        ``refused``: the candidates the closed-loop check refused (:meth:`ClosedLoopGap.confirm`)."""
        rep, record = self.replayer, self.record

        def gaps(r: Record, which: str, mask: np.ndarray | None = None) -> dict:
            return closed_loop_gaps(r, predictions[(r.key, which)], rep.compared, mask)

        gap_before = gaps(record, "before")
        candidates = [_candidate_row(row, rank) for rank, row in enumerate(rounds[0], start=1)] if rounds else []
        chosen = [_candidate_row(row, i + 1) for i, row in enumerate(chosen_rows)]
        selected = [row["fit"] for row in chosen_rows]
        out = {
            "study": str(self.study.path), "measured": str(record.path),
            "validate": [v.key for v in self.validation],
            "inputs": rep.inputs, "compared": rep.compared, "notes": self._notes(),
            "gap_before": gap_before, "gap_before_total": mean_gap(gap_before),
            "gap_before_validation": {v.key: gaps(v, "before") for v in self.validation},
            "localisation": localisation(rep, record, predictions[(record.key, "before")], self._cut_base),
            "candidates": candidates, "selected": chosen, "ambiguous": ambiguous,
            "rounds": [[_candidate_row(r, i + 1) for i, r in enumerate(rows)] for rows in rounds],
            "skipped": lib.skipped, "significant": bool(selected), "refused": refused,
        }
        if selected:
            after = {"calibration": gaps(record, "after"),
                     "validation": {v.key: gaps(v, "after") for v in self.validation}}
            reduction = {"calibration": 1 - mean_gap(after["calibration"]) / mean_gap(gap_before),
                         "validation": {v.key: 1 - mean_gap(after["validation"][v.key]) / mean_gap(gaps(v, "before"))
                                        for v in self.validation}}
            if held_mask is not None:
                reduction["held_out_window"] = 1 - mean_gap(gaps(record, "after", held_mask)) / mean_gap(
                    gaps(record, "before", held_mask))
            out["gap_after"], out["gap_reduction"] = after, reduction
            names = " + ".join(f.candidate.label for f in selected)
            out["verdict"] = (f"the gap is explained by {names}: it removes {100 * reduction['calibration']:.0f} % "
                              "of the calibration gap" + "".join(f", {100 * v:.0f} % on {k}"
                                                                for k, v in reduction["validation"].items()))
        elif refused:
            out["verdict"] = (f"the gap is not explained: {len(refused)} candidate effects beat the measurement "
                              "noise on the cut replay, but each raises the closed-loop gap (see refused); a cause "
                              "outside the candidates, or a logged driving signal the cut replay cannot use")
        else:
            best = rounds[0][0] if rounds and rounds[0] else None
            out["verdict"] = "no significant gap: no candidate effect beats the measurement noise" + (
                f" (none lowers the BIC by more than {BIC_MARGIN:g} and the held-out error by "
                f"{100 * HELD_OUT_GAIN:g} %; best by BIC: {best['fit'].candidate.label}, delta BIC "
                f"{best['delta_bic']:.1f}, held-out error ratio {best['held_out']:.3f})" if best else "")
        return out


def _candidate_row(row: dict, rank: int) -> dict:
    f: Fit = row["fit"]
    iv = f.interval if f.interval is not None else np.full((len(f.x), 2), np.nan)
    return {"effect": f.candidate.kind, "location": f.candidate.location,
            "parameters": {n: {"value": float(v), "low": _num(lo), "high": _num(hi)}
                           | ({} if f.noise_sd is None else {"noise_sd": float(sd)})
                           | ({} if f.bias is None else {"bias": float(b)})
                           for n, v, (lo, hi), sd, b in zip(f.candidate.names, f.x, iv, _or_nan(f.noise_sd, len(f.x)),
                                                            _or_nan(f.bias, len(f.x)))},
            "delta_bic": row["delta_bic"], "gap_removed": row["gap_removed"],
            "held_out_ratio": row["held_out"], "n_eff": row["n_eff"], "rank": rank, "rss": f.rss,
            "evaluations": f.evaluations, "score": row["gap_removed"],
            "note": f.note,
            "refit": ({} if f.nuisance is None else
                      {n: float(v) for n, v in zip(f.nuisance.names, f.nuisance_x)})}


def _or_nan(values: np.ndarray | None, n: int) -> np.ndarray:
    return np.full(n, np.nan) if values is None else values


def _num(v: float) -> float | None:
    return None if not np.isfinite(v) else float(v)


def diagnose(study: Study | str | Path, measured: str | Path, validate: Sequence[str | Path] = (),
             out: str | Path | None = None, channels: str | Path | None = None, workers: int = 1,
             progress: Progress | None = None, executor: str = "local") -> dict:
    """Run a :class:`Diagnosis` and return its summary; with ``out`` also write diagnosis.json, the figures
    and report.html there (see :func:`fmicpem.diagnosis.output.write_outputs`)."""
    result = Diagnosis(study, measured, validate, channels, progress, workers, executor).run()
    if out is not None:
        from fmicpem.diagnosis.output import write_outputs

        write_outputs(result, Path(out))
    return result.summary


def gap_with(study: Study | str | Path, record: str | Path, effects: Effects,
             channels: str | Path | None = None) -> dict[str, float]:
    """Closed-loop gap (gamma^2 per compared signal and their mean, "total") of the model with ``effects``
    on a record: what a known effect achieves (used to score diagnoses)."""
    study = study if isinstance(study, Study) else load_study(study)
    setup = read_setup(study, channels)
    rep = Replayer(study, setup)
    rec = read_record(record, setup.channels, study.settings.dt, setup.time_column, rep.inputs)
    p = rep.closed_loop(rec, effects)
    g = closed_loop_gaps(rec, p, rep.compared, None)
    out = {s: v["gamma2"] for s, v in g.items()}
    out["total"] = mean_gap(g)
    return out
