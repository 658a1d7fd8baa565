"""What decides an effect beyond its fit to the cut replay: the closed-loop gap of the model with it on the
calibration samples (:class:`ClosedLoopGap`) and its closed-loop error on held-out records or samples
(:class:`HeldOut`). Both run the whole system closed loop, as the test does (:meth:`.replay.Replayer.
closed_loop`); the engine's decision rules (:mod:`.engine`) say how they are used."""

from __future__ import annotations

import pickle
from collections.abc import Callable, Sequence

import numpy as np

from fmicpem.diagnosis.calibrate import Fit
from fmicpem.diagnosis.effects import Effects
from fmicpem.diagnosis.records import Record
from fmicpem.diagnosis.replay import Prediction, Replayer, residuals
from fmicpem.diagnosis.closecall import choose, close_to_best

class ClosedLoopGap:
    """The closed-loop gap of the model with effects on the calibration samples (``mask``; all when None) of
    ``record``: the mean gamma^2 of the compared signals (the figure the verdict reports), infinite when the
    run did not produce a measured sample (a failed or diverged co-simulation)."""

    def __init__(self, replayer: Replayer, record: Record, mask: np.ndarray | None):
        self.replayer, self.record, self.mask = replayer, record, mask

    def of(self, prediction: Prediction) -> float:
        keep = slice(None) if self.mask is None else self.mask
        signals = self.record.signals
        if any((np.isfinite(signals[s][keep]) & ~np.isfinite(prediction[s][keep])).any()
               for s in self.replayer.compared):
            return float("inf")
        return mean_gap(closed_loop_gaps(self.record, prediction, self.replayer.compared, self.mask))

    def confirm(self, significant: list[dict], fixed: Effects, gap_now: float, refused: list[dict],
                progress: Callable[[str], None]) -> tuple[dict | None, list[dict], float]:
        """The close-call choice (:func:`~.closecall.choose`) among ``significant`` that lowers the closed-loop
        gap of ``fixed`` (``gap_now``), its close calls and its gap; a choice that does not is appended to
        ``refused`` and the choice is made again among the rest. (None, [], gap_now) when none is left."""
        rows = list(significant)
        while rows:
            close = close_to_best(rows)
            chosen = choose(close)
            fit = chosen["fit"]
            try:
                gap, failure = self.of(self.replayer.closed_loop(self.record, fixed + fit.effects)), ""
            except Exception as error:  # noqa: BLE001 - any failure of the run refuses the candidate
                gap, failure = float("inf"), f"the closed-loop run fails ({type(error).__name__}: {error})"
            if gap < gap_now:
                return chosen, close, gap
            reason = failure or (f"it fits the cut replay (delta BIC {chosen['delta_bic']:.1f}) but raises the "
                                 f"closed-loop gap from {gap_now:.4g} to {gap:.4g}")
            refused.append({"effect": fit.candidate.kind, "location": fit.candidate.location,
                            "label": fit.candidate.label, "gap_before": gap_now,
                            "gap_after": gap if np.isfinite(gap) else None, "reason": reason})
            progress(f"refused {fit.candidate.label}: {reason}")
            rows.remove(chosen)
        return None, [], gap_now


def closed_loop_gaps(record: Record, prediction: Prediction, signals: list[str], mask: np.ndarray | None) -> dict:
    """Per-signal gaps (:func:`~.localise.channel_gaps`) of ``prediction`` against ``record`` on the samples
    of ``mask`` (all when None)."""
    from fmicpem.diagnosis.localise import channel_gaps

    keep = slice(None) if mask is None else mask
    return channel_gaps(record.time[keep], {s: record.signals[s][keep] for s in signals},
                        {s: prediction[s][keep] for s in signals})


def mean_gap(gaps: dict) -> float:
    """The mean gamma^2 of per-signal gaps (:func:`~.localise.channel_gaps`)."""
    return float(np.mean([v["gamma2"] for v in gaps.values()]))


class HeldOut:
    """The held-out error of the model with effects: the RSS of the closed-loop replay's residuals on a
    held-out record (or on the held-out samples of the calibration record), in the objective's units (the
    error scales of the cut replay). Closed loop, because effects that the cut replay cannot tell apart can
    act differently on the test: a quantiser at the end of a chain feeds the loop, one in the logger of the
    chain's received value does not. Random effects are realised on the cut replay (:attr:`base`). Errors are
    kept per set of effects (:meth:`knows`, :meth:`remember`), so one computed on a worker is not re-run."""

    def __init__(self, replayer: Replayer, record: Record, sc: dict[str, float], mask: np.ndarray | None,
                 base: Prediction | None = None):
        self.replayer, self.record, self.scales, self.mask = replayer, record, sc, mask
        self.base = base if base is not None else replayer.cut(record)
        self.fixed = Effects()  # the effects selected so far, realised on this record
        self._known: dict[bytes, float] = {}

    def __getstate__(self) -> dict:  # a worker needs the record, not what the driver has computed
        return dict(self.__dict__, _known={})

    def prediction(self, effects: Effects) -> Prediction:
        """The cut replay with ``effects`` (where random effects are realised)."""
        return self.replayer.cut(self.record, effects, self.base) if effects.items else self.base

    def with_fit(self, fit: Fit) -> Effects:
        """The selected effects plus ``fit``'s, a random one realised anew on this record (once per fit and
        set of selected effects: the realisation is kept in ``fit.realised``)."""
        if fit.realise is None:
            return self.fixed + fit.effects
        key = (self.record.token, self._key(self.fixed))
        if key not in fit.realised:
            fit.realised[key] = fit.realise(self.record, self.prediction(self.fixed), self.mask)
        return self.fixed + fit.realised[key]

    def closed_rss(self, effects: Effects) -> float:
        """The closed-loop RSS with ``effects`` (infinite when the run fails)."""
        try:
            prediction = self.replayer.closed_loop(self.record, effects)
        except Exception:  # noqa: BLE001 - a failed run explains nothing
            return float("inf")
        return self.rss_of(prediction)

    def rss_of(self, prediction: Prediction) -> float:
        """The RSS of a closed-loop ``prediction`` of this record on the held-out samples."""
        r = residuals(self.record, prediction, self.replayer.compared, self.scales, self.mask)
        return float(r @ r)

    @staticmethod
    def _key(effects: Effects) -> bytes:
        return pickle.dumps(effects.items)

    def knows(self, effects: Effects) -> bool:
        return self._key(effects) in self._known

    def remember(self, effects: Effects, rss: float) -> None:
        self._known[self._key(effects)] = rss

    def rss(self, effects: Effects) -> float:
        """:meth:`closed_rss`, computed once per set of effects."""
        key = self._key(effects)
        if key not in self._known:
            self._known[key] = self.closed_rss(effects)
        return self._known[key]


def realise_held(held: Sequence[HeldOut], fits: Sequence[Fit]) -> float:
    """Set the effects of every held-out record (:class:`HeldOut`) to ``fits``, random ones realised
    there; their total RSS."""
    for h in held:
        h.fixed = Effects()
        for f in fits:
            h.fixed = h.with_fit(f)
    return sum(h.rss(h.fixed) for h in held)


def sample_lengths(record: Record, signals: list[str], mask: np.ndarray | None) -> list[int]:
    """The number of finite samples of each of ``signals`` in ``record`` on the samples of ``mask`` (all when None)."""
    return [int((np.isfinite(record.signals[s]) & (True if mask is None else mask)).sum()) for s in signals]
