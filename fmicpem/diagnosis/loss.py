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
closed loop with losses drawn at trial parameters (indirect inference). A candidate that is not selected
reports the parameters as found (events per step, 1 / mean found duration).

A drift, the other random effect, is in :mod:`.drift`.
"""

from __future__ import annotations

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
        """(events found per step, 1 / their mean duration [1/s]): the loss process as found, missed losses
        not counted (:class:`LossProcess` corrects for them)."""
        return len(self.starts) / self.n_steps, 1 / (float(np.mean(self.lengths) - 0.5) * self.dt)


def hold_noise(record: Record, signals: list[str], scales: dict[str, float]) -> float:
    """sigma^2 of an event's price in :func:`detect_holds`: the sum over ``signals`` of their noise levels
    (:func:`~.records.noise_level`) squared, each in units of its error scale."""
    return sum((noise_level(record.signals[s], record.dt) / scales[s]) ** 2 for s in signals)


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
                    "(events per step, 1 / mean duration), missed losses not counted")
        fits.append(fit)
    return fits


LOSS_SIMULATIONS = 3  # closed-loop simulated records per evaluation of the found events' statistics
LOSS_TOLERANCE = 0.02  # the statistics (in ln) must match the record's this closely
LOSS_STEPS = 6  # Broyden steps at most


def simulate_loss(objective: Objective, others: Effects, base: Prediction, location: str, probability: float,
                  rate: float, seed: np.random.SeedSequence, noise: float) -> np.ndarray:
    """The lengths [steps] of the events :func:`detect_holds` finds at ``location`` in one record simulated
    with a loss realisation drawn at (``probability``, ``rate``) from ``seed`` by the ``signal_loss`` block:
    ``record + closed(others + drawn) - base``, ``base`` the closed loop with the events found in the record
    (see :class:`LossProcess`), each event priced with ``noise`` (the record's)."""
    rep, record = objective.replayer, objective.record
    block = SignalLoss(min(probability, 0.5), rate)  # a trial step may overshoot; the block needs < 1
    block.positions(record.dt, len(record.time) - 1, seed)
    starts, steps = (np.array(v, int) for v in zip(*block.events)) if block.events else ([], [])
    closed = rep.closed_loop(record, others + [hold_effect(location, starts, steps, record.dt)])
    signals = {s: v + closed[s] - base[s] if s in closed else v for s, v in record.signals.items()}
    simulated = Record(None, record.time, signals, record.columns)
    return detect_holds(simulated, rep.cut(simulated, others), objective.last_stage(location), objective.scales,
                        location, objective.mask, noise=noise).lengths


@dataclass
class LossProcess:
    """The parameters of the loss process behind a selected signal loss ``fit``, on top of the other
    selected effects ``others``: those at which the search of :func:`detect_holds`, run on records the
    closed loop simulates with losses drawn from the ``signal_loss`` artefact, finds as many events with
    the same mean length as in the record (indirect inference; see the module docstring).

    A simulated record is the measured one plus what the closed loop changes when the found events are
    replaced by a drawn realisation (:func:`simulate_loss`), so it keeps the record's own noise and the
    losses too small to be found; its cut replay with ``others`` is the prediction the search compares it
    with, as in the record, and the search prices its events with the record's noise level
    (:func:`hold_noise`), so that every record is searched with one threshold. (A noise-free record's
    noise level is the high-frequency content of its own losses, which differs from one realisation to the
    next: six simulated records of one active-truncation record were priced at 0.65-1.23 times its own
    level. With each simulated record's own level, the probability of ten 400 s records came out 11 % low
    on average, against 7 % with the record's: ``python benchmarks/loss_process_seeds.py``.)

    Draws: :data:`LOSS_SIMULATIONS` records from ``SeedSequence(seed)``, the same for every trial (common
    random numbers: the statistics are a deterministic function of the parameters, whichever process
    computes them). ``simulate``: runs a list of :func:`simulate_loss` argument tuples (without the
    objective) and returns their results in order (default: here, one after the other; the engine passes
    its workers')."""

    objective: Objective
    others: Effects
    fit: Fit
    seed: int = 0
    simulate: Callable[[list[tuple]], list[np.ndarray]] | None = None
    simulations: int = LOSS_SIMULATIONS

    def __post_init__(self) -> None:
        hold = self.fit.realisation.items[0]
        self.location = hold.location
        self.lengths = np.rint(np.asarray(hold.params["durations"]) / self.objective.record.dt + 0.5).astype(int)
        self.base = self.objective.replayer.closed_loop(self.objective.record, self.others + [hold])
        self.noise = hold_noise(self.objective.record, self.objective.last_stage(self.location),
                                self.objective.scales)
        self.runs = 0
        self.mismatch = float("nan")  # set by run

    def statistics(self, log_theta: np.ndarray) -> np.ndarray:
        """ln(events found per record), ln(their mean length [steps]) over the simulated records at
        ln(probability, rate)."""
        probability, rate = np.exp(log_theta)
        tasks = [(self.others, self.base, self.location, probability, rate, child, self.noise)
                 for child in np.random.SeedSequence(self.seed).spawn(self.simulations)]
        found = (self.simulate or (lambda ts: [simulate_loss(self.objective, *t) for t in ts]))(tasks)
        self.runs += len(tasks)
        lengths = np.concatenate(found)
        return np.log([max(len(lengths) / len(found), 0.5 / len(found)), lengths.mean() if len(lengths) else 1.0])

    def run(self) -> dict[str, dict] | None:
        """``probability`` and ``rate`` [1/s] with 95 % intervals (``value``, ``low``, ``high``); None when
        the simulated statistics do not depend on them (a singular Jacobian, at the start or at the end).

        A Broyden solve in ln(probability, rate), from the parameters as found, with a forward-difference
        Jacobian J of :meth:`statistics` to start; each step (at most 1 in ln) updates J with the change it
        saw and is taken only if it brings the statistics closer to the record's. At most
        :data:`LOSS_STEPS` steps, until they match within :data:`LOSS_TOLERANCE`; ``mismatch`` is left at
        the largest difference in ln where it stopped. (The start's J comes from steps of 0.3 in ln that
        add or remove a few simulated events, and on a short noisy record it was near singular: a fixed J
        then swung between two points, and 3 of 20 100 s active-truncation records at 1 % ended 41-96 %
        off in a parameter.) Intervals by the delta method, through the last J, whose secants span the
        larger steps of the solve: the record's count Poisson (var ln n = 1 / n), its mean length a sample
        mean (var = var(L) / (n mean(L)^2)), both inflated by 1 + 1 / simulations for the simulations' own
        error."""
        n = self.fit.events
        target = np.log([n, self.lengths.mean()])
        theta = np.log(self.fit.x)
        now = self.statistics(theta)
        jac = np.empty((2, 2))
        for j in range(2):
            step = theta.copy()
            step[j] += 0.3
            jac[:, j] = (self.statistics(step) - now) / 0.3
        if abs(np.linalg.det(jac)) < 1e-3:
            return None  # the simulated statistics do not respond to the parameters: nothing to invert

        def off(statistics: np.ndarray) -> float:
            return float(np.max(np.abs(statistics - target)))

        for _ in range(LOSS_STEPS):
            if off(now) < LOSS_TOLERANCE:
                break
            try:
                step = np.clip(np.linalg.solve(jac, target - now), -1.0, 1.0)
            except np.linalg.LinAlgError:
                break
            new = self.statistics(theta + step)
            jac = jac + np.outer(new - now - jac @ step, step) / (step @ step)  # Broyden: J step = the change seen
            if off(new) < off(now):
                theta, now = theta + step, new
        self.mismatch = off(now)
        try:
            inverse = np.linalg.inv(jac)
        except np.linalg.LinAlgError:
            return None  # the last J is singular: no interval can be had from it
        covariance = np.diag([1 / n, np.var(self.lengths) / (n * self.lengths.mean() ** 2)])
        sd = np.sqrt(np.diag(inverse @ covariance @ inverse.T) * (1 + 1 / self.simulations))
        return {name: {"value": float(np.exp(t)), "low": float(np.exp(t - 1.96 * e)),
                       "high": float(np.exp(t + 1.96 * e))} for name, t, e in zip(("probability", "rate"), theta, sd)}
