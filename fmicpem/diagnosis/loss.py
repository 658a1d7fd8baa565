"""Signal loss as a candidate effect: the hold events of one realisation, found in a record.

A loss freezes a chain's output at its last value (thesis Example 13), so where an artefact chain's logged
output is predicted by the cut replay (:mod:`.replay`), a loss from step s to e shows as the measurement
staying near the predicted value at s - 1 while the prediction moves on. :func:`detect_holds` finds the
events greedily: the (start, length) pair whose hold lowers the residual sum of squares most, accepted
while that gain exceeds the information criterion's price of two parameters per event, ``(2 ln n +
margin) sigma^2`` with sigma the channels' noise level (:func:`hold_noise`). The realisation is
replayed as a deterministic ``hold`` artefact; on a validation record the events are found again (they are
random), with the same rule.

The search misses short losses and those while the signal hardly moves, and the closed loop makes a loss
easier to see (the command runs away from the held value). So the events found are not a fair sample of
the loss process: its parameters (``probability`` per step, ``rate`` = 1 / mean duration) are estimated
for a selected loss by :class:`LossProcess`, which runs the same search on records simulated by the
closed loop with losses drawn at trial parameters and divides the record's events by the share of the
drawn ones found there (indirect inference). A candidate that is not selected reports the parameters of
the events as found (:func:`loss_parameters`).

A drift, the other random effect, is in :mod:`.drift`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fmicpem.artefacts.blocks import SignalLoss
from fmicpem.diagnosis.calibrate import Fit, Objective
from fmicpem.diagnosis.candidates import Candidate
from fmicpem.diagnosis.effects import Effect, Effects
from fmicpem.diagnosis.records import Record, noise_level
from fmicpem.diagnosis.replay import Prediction

MAX_HOLD = 2.0  # longest loss looked for [s]
MAX_STEPS = 400  # ... and in steps (bounds the memory of the search: n x MAX_STEPS floats)


def hold_effect(location: str, starts: np.ndarray, lengths: np.ndarray, dt: float) -> Effect:
    """Loss events (start steps, steps covered) as a ``hold`` artefact at ``location`` (times in s)."""
    return Effect("hold", location, {"starts": (np.asarray(starts) * dt).tolist(),
                                     "durations": ((np.asarray(lengths) - 0.5) * dt).tolist()})


@dataclass
class Holds:
    """Events found at ``location``: start steps and lengths (steps), and the RSS gain of each."""

    location: str
    starts: np.ndarray
    lengths: np.ndarray
    gains: np.ndarray
    dt: float
    n_steps: int

    def effect(self) -> Effect:
        """The realisation as a ``hold`` artefact."""
        return hold_effect(self.location, self.starts, self.lengths, self.dt)

    def found_parameters(self) -> tuple[float, float]:
        """(probability per step, rate [1/s]) of the events as found (:func:`loss_parameters`): the loss
        process as found, missed losses not counted (:class:`LossProcess` corrects for them)."""
        return loss_parameters(len(self.starts), float(np.mean(self.lengths)), self.n_steps, self.dt)


def loss_parameters(events: float, mean_length: float, n_steps: int, dt: float) -> tuple[float, float]:
    """The maximum-likelihood (probability per step, rate [1/s]) of a ``signal_loss`` process that drew
    ``events`` losses covering ``mean_length`` steps on average in a run of ``n_steps``: losses / steps at
    which one could start, and ``-ln(1 - 1 / mean_length) / dt`` (a duration in whole steps, ``ceil(d /
    dt)`` with d exponential, is geometric). A mean length below 1 + 1e-9 steps is taken as that, and
    the probability is at most 1."""
    mean_length = max(mean_length, 1 + 1e-9)
    return events / max(n_steps - events * (mean_length - 1), events), -math.log1p(-1 / mean_length) / dt


def hold_noise(record: Record, signals: list[str], scales: dict[str, float],
               predicted: dict[str, np.ndarray] | None = None) -> float:
    """sigma^2 of an event's price in :func:`detect_holds`: the sum over ``signals`` of their noise levels
    (:func:`~.records.noise_level`) squared, each in units of its error scale; with ``predicted``, of their
    residuals against it."""
    return sum((noise_level(record.signals[s] - (0.0 if predicted is None else predicted[s]), record.dt) /
                scales[s]) ** 2 for s in signals)


def detect_holds(record: Record, predicted: dict[str, np.ndarray], signals: list[str], scales: dict[str, float],
                 location: str, mask: np.ndarray | None = None, margin: float = 10.0,
                 noise: float | None = None) -> Holds:
    """Hold events on the chain whose logged outputs are ``signals`` (shared by its components), given the
    prediction without loss; see the module docstring. ``mask``: the samples that may be used; ``noise``:
    sigma^2 of the price (default: the record's own, :func:`hold_noise`)."""
    n = len(record.time)
    dt = record.dt
    longest = int(np.clip(MAX_HOLD / dt, 1, MAX_STEPS))
    keep = np.ones(n, bool) if mask is None else mask.copy()
    m = np.column_stack([record.signals[s] / scales[s] for s in signals])
    y = np.column_stack([predicted[s] / scales[s] for s in signals])
    keep &= np.isfinite(m).all(axis=1)
    m = np.where(keep[:, None], m, 0.0)
    sigma2 = hold_noise(record, signals, scales) if noise is None else noise
    threshold = (2 * np.log(max(keep.sum(), 2)) + margin) * max(sigma2, 1e-300)
    base = np.sum((m - y) ** 2, axis=1) * keep
    # gain[s, l]: RSS saved by holding y[s - 1] over steps s .. s + l (l = 0 .. longest - 1)
    starts = np.arange(1, n)
    gain = np.full((len(starts), longest), -np.inf)
    for i in range(0, len(starts), 512):
        s = starts[i:i + 512]
        idx = s[:, None] + np.arange(longest)[None, :]
        inside = idx < n
        idx = np.minimum(idx, n - 1)
        held = np.sum((m[idx] - y[s - 1][:, None, :]) ** 2, axis=2) * keep[idx]
        step_gain = np.where(inside, base[idx] - held, -np.inf)
        gain[i:i + 512] = np.cumsum(step_gain, axis=1)
    found_s, found_l, found_g = [], [], []
    row_best = gain.max(axis=1)  # the largest gain of each start, kept up to date below
    while True:
        i = int(np.argmax(row_best))  # the first largest gain in row-major order, as np.argmax(gain)
        l = int(np.argmax(gain[i]))
        if not gain[i, l] > threshold:
            break
        s, length = int(starts[i]), l + 1
        found_s.append(s), found_l.append(length), found_g.append(float(gain[i, l]))
        rows = slice(max(i - longest, 0), i + length)
        gain[rows] = np.where(  # no later event may overlap this one
            (starts[rows, None] + np.arange(longest)[None, :] >= s), -np.inf, gain[rows])
        row_best[rows] = gain[rows].max(axis=1)
    order = np.argsort(found_s)
    return Holds(location, np.array(found_s, int)[order], np.array(found_l, int)[order], np.array(found_g)[order],
                 dt, n - 1)


def signal_loss_fits(objective: Objective, fixed: Effects, locations: list[str]) -> list[Fit]:
    """A :class:`~.calibrate.Fit` per location (a replayed chain or logged output, see
    :meth:`~.calibrate.Objective.last_stage`) where holds are found on top of ``fixed``."""
    objective.fix(fixed)
    fits = []
    for location in locations:
        signals = objective.last_stage(location)
        if not signals:
            continue

        def realise(record: Record, prediction: dict, mask: np.ndarray | None, signals=signals,
                    location=location) -> Effects:
            holds = detect_holds(record, prediction, signals, objective.scales, location, mask)
            return Effects([holds.effect()] if len(holds.starts) else [])

        holds = detect_holds(objective.record, objective.prediction(fixed), signals, objective.scales, location,
                             objective.mask)
        if not len(holds.starts):
            continue
        candidate = Candidate("signal_loss", location, ("probability", "rate"), (0.0, 0.0), (1.0, np.inf), None, ())
        residual = objective.residuals(fixed + [holds.effect()])
        fit = Fit(candidate, np.array(holds.found_parameters()), float(residual @ residual), residual, None,
                  realisation=Effects([holds.effect()]), realise=realise)
        fit.events = len(holds.starts)
        fit.note = (f"{fit.events} loss events found in the calibration record; probability and rate as found "
                    "(as from a realisation of those events alone), missed losses not counted")
        fits.append(fit)
    return fits


LOSS_SIMULATIONS = 3  # closed-loop simulated records per evaluation of the search's detection ratios
LOSS_TOLERANCE = 0.02  # the estimates (in ln) must move less than this at the last step
LOSS_STEPS = 6  # fixed-point steps at most
SLOPE_STEP = 0.3  # in ln(probability, rate): the half-step of the central differences of the ratios' slopes
QUIET = 0.1  # a residual this much quieter (in sigma^2) than the record: its noise level was set by its losses
QUIET_FLOOR = 1e-6  # ... and each search's level is at least this fraction of the one it replaces
QUIET_STEPS = 4  # searches again at most


def simulate_loss(objective: Objective, others: Effects, base: Prediction, location: str, probability: float,
                  rate: float, seed: np.random.SeedSequence, noise: float) -> tuple[np.ndarray, np.ndarray]:
    """The lengths [steps] of the events :func:`detect_holds` finds at ``location`` on a drawn loss, in one
    record simulated with a loss realisation drawn at (``probability``, ``rate``) from ``seed`` by the
    ``signal_loss`` block, and the lengths of the events drawn. The record is ``record + closed(others +
    drawn) - base``, ``base`` the closed loop with the events found in the record (see
    :class:`LossProcess`); each event is priced with ``noise`` (the record's). An event found where no loss
    was drawn is one of the record's own losses that its search missed (the record keeps them) and is left
    out: the measured record's search cannot find those twice."""
    rep, record = objective.replayer, objective.record
    block = SignalLoss(min(probability, 0.5), rate)  # a trial step may overshoot; the block needs < 1
    block.positions(record.dt, len(record.time) - 1, seed)
    starts, steps = (np.array(v, int) for v in zip(*block.events)) if block.events else (np.zeros(0, int),) * 2
    closed = rep.closed_loop(record, others + [hold_effect(location, starts, steps, record.dt)])
    signals = {s: v + closed[s] - base[s] if s in closed else v for s, v in record.signals.items()}
    simulated = Record(None, record.time, signals, record.columns)
    found = detect_holds(simulated, rep.cut(simulated, others), objective.last_stage(location), objective.scales,
                         location, objective.mask, noise=noise)
    return found.lengths[on_drawn(found.starts, found.lengths, starts, steps)], steps


def on_drawn(starts: np.ndarray, lengths: np.ndarray, drawn_starts: np.ndarray,
             drawn_lengths: np.ndarray) -> np.ndarray:
    """Which events (start steps, steps covered) share a step with one of the drawn losses (sorted and
    disjoint, as :attr:`~fmicpem.artefacts.blocks.SignalLoss.events` lists them)."""
    if not len(drawn_starts):
        return np.zeros(len(starts), bool)
    ends = starts + lengths
    last = np.maximum(np.searchsorted(drawn_starts, ends) - 1, 0)  # the last drawn loss to start before the end
    return (drawn_starts[last] < ends) & (drawn_starts[last] + drawn_lengths[last] > starts)


@dataclass
class LossProcess:
    """The parameters of the loss process behind a selected signal loss ``fit``, on top of the other
    selected effects ``others``: the events found in the record, corrected by the share of drawn losses
    that the search of :func:`detect_holds` finds, in number and in mean length, in records the closed
    loop simulates with losses drawn from the ``signal_loss`` artefact (indirect inference; see the module
    docstring).

    A simulated record is the measured one plus what the closed loop changes when the found events are
    replaced by a drawn realisation (:func:`simulate_loss`), so it keeps the record's own noise and the
    losses too small to be found; its cut replay with ``others`` is the prediction the search compares it
    with, as in the record, and the search prices its events with the record's noise level
    (:func:`hold_noise`), so that every record is searched with one threshold. (A noise-free record's
    noise level is the high-frequency content of its own losses, which differs from one realisation to the
    next: six simulated records of one active-truncation record were priced at 0.65-1.23 times its own
    level. With each simulated record's own level, the probability of ten 400 s records came out 11 % low
    on average, against 7 % with the record's: ``python benchmarks/loss_process_seeds.py``.)

    Where the residual left by the found holds is :data:`QUIET` times quieter than that level (a
    noise-free record), the level is the residual's, and the record is searched again with it, until it
    stops falling (``quiet``; at most :data:`QUIET_STEPS` times, each level at least :data:`QUIET_FLOOR`
    of the one before it). On such a record the search then finds nearly every loss (54 events on a 60 s
    oscillator record whose realisation holds 54, against 38), so the ratios are near 1 and the estimate
    near the realisation's. The events used are those (``events``, ``lengths``); the fit's realisation,
    which the diagnosis replays, stays the one found at the record's level.

    The correction divides the record's statistics by ratios (found / drawn) measured on simulated records,
    rather than matching them to the simulated records' own statistics: the drawn realisations' sampling
    error then cancels where the search finds most losses (on a noise-free record it finds nearly all),
    and the estimate is about as close to the record's realisation as the search is (docs/diagnosis.md,
    Limits).

    Draws: :data:`LOSS_SIMULATIONS` records from ``SeedSequence(seed)``, the same for every trial (common
    random numbers: the ratios are a deterministic function of the parameters, whichever process computes
    them). ``simulate``: runs a list of :func:`simulate_loss` argument tuples (without the objective) and
    returns their results in order (default: here, one after the other; the engine passes its workers')."""

    objective: Objective
    others: Effects
    fit: Fit
    seed: int = 0
    simulate: Callable[[list[tuple]], list[tuple[np.ndarray, np.ndarray]]] | None = None
    simulations: int = LOSS_SIMULATIONS

    def __post_init__(self) -> None:
        hold = self.fit.realisation.items[0]
        self.location = hold.location
        record, scales = self.objective.record, self.objective.scales
        signals = self.objective.last_stage(self.location)
        self.noise = hold_noise(record, signals, scales)
        self.events = self.fit.events
        self.lengths = np.rint(np.asarray(hold.params["durations"]) / record.dt + 0.5).astype(int)
        self.quiet = False  # whether the events were searched again at the residual's noise level
        for _ in range(QUIET_STEPS):
            residual = hold_noise(record, signals, scales, self.objective.prediction(self.others + [hold]))
            level = max(residual, QUIET_FLOOR * self.noise)
            if not level < QUIET * self.noise:
                break
            self.noise, self.quiet = level, True
            holds = detect_holds(record, self.objective.prediction(self.others), signals, scales, self.location,
                                 self.objective.mask, noise=level)
            hold, self.events, self.lengths = holds.effect(), len(holds.starts), holds.lengths
        self.base = self.objective.replayer.closed_loop(record, self.others + [hold])
        self.runs = 0
        self.mismatch = float("nan")  # set by run

    def statistics(self, log_theta: np.ndarray) -> np.ndarray:
        """ln(events found / events drawn), ln(their mean length found / drawn) over the simulated records at
        ln(probability, rate), pooled (-inf where none is found)."""
        probability, rate = np.exp(log_theta)
        tasks = [(self.others, self.base, self.location, probability, rate, child, self.noise)
                 for child in np.random.SeedSequence(self.seed).spawn(self.simulations)]
        results = (self.simulate or (lambda ts: [simulate_loss(self.objective, *t) for t in ts]))(tasks)
        self.runs += len(tasks)
        found, drawn = (np.concatenate(r) for r in zip(*results))
        if not len(found) or not len(drawn):
            return np.full(2, -np.inf)
        return np.log([len(found) / len(drawn), found.mean() / drawn.mean()])

    def _parameters(self, log_ratios: np.ndarray) -> np.ndarray:
        """ln(probability, rate) of the record's events divided by the detection ratios exp(``log_ratios``)."""
        n_steps, dt = len(self.objective.record.time) - 1, self.objective.record.dt
        events, mean = self.events / np.exp(log_ratios[0]), self.lengths.mean() / np.exp(log_ratios[1])
        return np.log(loss_parameters(events, mean, n_steps, dt))

    def run(self) -> dict[str, dict] | None:
        """``probability`` and ``rate`` [1/s] with 95 % intervals (``value``, ``low``, ``high``); None when
        the search finds no drawn loss in the simulated records, or the intervals' sensitivity is singular.

        A fixed-point iteration in ln(probability, rate) from the parameters as found: the detection ratios
        of :meth:`statistics` at the current estimate correct the record's events (:meth:`_parameters`),
        until the estimate moves less than :data:`LOSS_TOLERANCE`, for :data:`LOSS_STEPS` steps at most;
        the ratios change little with the parameters, so the steps shrink fast. ``mismatch`` is left at the
        last step's largest move in ln.

        Intervals by the delta method, theta = P(x - rho(theta)) with x = ln(events found, their mean
        length), rho the ln ratios and P the map of :func:`loss_parameters`: d theta = (I + P' R)^-1 P' dx,
        R = d rho / d theta by central differences of :data:`SLOPE_STEP` in ln (the ratios fall where the
        search misses more, e.g. at a higher rate, which widens the intervals). On twenty 100 s
        active-truncation records at 1 % noise, whose estimates scatter by 20 % and 19 %, the intervals imply
        22 % and 19 % (forward differences: 28 % and 23 %; docs/diagnosis.md, Limits). The count Poisson
        (var ln n = 1 / n: the realisation's count, thinned by the search), plus the ratio's own error over
        the simulated records' events, binomial; the mean length a sample mean (var = var(L) / (n
        mean(L)^2)), inflated by 1 + 1 / simulations for the ratio's error."""
        theta = self._parameters(np.zeros(2))
        for _ in range(LOSS_STEPS):
            at, ratios = theta, self.statistics(theta)
            if not np.all(np.isfinite(ratios)):
                return None
            new = self._parameters(ratios)
            self.mismatch, theta = float(np.max(np.abs(new - theta))), new
            if self.mismatch < LOSS_TOLERANCE:
                break
        up, down = ([self.statistics(at + sign * step) for step in np.eye(2) * SLOPE_STEP] for sign in (1, -1))
        if not np.all(np.isfinite([ratios, *up, *down])):
            return None
        slope = np.column_stack([(u - d) / (2 * SLOPE_STEP) for u, d in zip(up, down)])  # R
        jac = np.column_stack([(self._parameters(ratios - h) - self._parameters(ratios + h)) / 2e-6
                               for h in np.eye(2) * 1e-6])  # P': d ln(probability, rate) / d ln(count, length)
        try:
            sensitivity = np.linalg.solve(np.eye(2) + jac @ slope, jac)
        except np.linalg.LinAlgError:
            return None
        n = self.events
        variance = np.diag([1 / n + abs(1 - np.exp(ratios[0])) / (n * self.simulations),
                            np.var(self.lengths) / (n * self.lengths.mean() ** 2) * (1 + 1 / self.simulations)])
        sd = np.sqrt(np.diag(sensitivity @ variance @ sensitivity.T))
        return {name: {"value": float(np.exp(t)), "low": float(np.exp(t - 1.96 * e)),
                       "high": float(np.exp(t + 1.96 * e))} for name, t, e in zip(("probability", "rate"), theta, sd)}
