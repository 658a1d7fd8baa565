"""Signal loss as a candidate effect: the hold events of one realisation, found in a record.

A loss freezes a chain's output at its last value (thesis Example 13), so where an artefact chain's logged
output is predicted by the cut replay (:mod:`.replay`), a loss from step s to e shows as the measurement
staying near the predicted value at s - 1 while the prediction moves on. :func:`detect_holds` finds the
events greedily: the (start, length) pair whose hold lowers the residual sum of squares most, accepted
while that gain exceeds the information criterion's price of two parameters per event, ``(2 ln n +
margin) sigma^2`` with sigma the channels' noise level (:func:`~.records.noise_level`). The realisation is
replayed as a deterministic ``hold`` artefact; on a validation record the events are found again (they are
random), with the same rule.

The search misses short losses and those while the signal hardly moves, and the closed loop makes a loss
easier to see (the command runs away from the held value). So the events found are not a fair sample of
the loss process: its parameters (``probability`` per step, ``rate`` = 1 / mean duration) are estimated
for a selected loss by :class:`LossProcess`, which runs the same search on records simulated by the
closed loop with losses drawn at trial parameters (indirect inference). A candidate that is not selected
reports the parameters as found (events per step, 1 / mean found duration).

A drift (a slowly wandering bias) is the other random effect: :func:`drift_fits` compares a Kalman-filter
likelihood of a first-order Markov drift plus white noise (:class:`DriftLikelihood`) with white noise alone,
and replays the smoothed drift as a ``profile`` artefact.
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
MAX_DRIFT_RATE_STEPS = 0.1  # the fastest drift looked for decorrelates in ten steps (rate 0.1 / dt)
WANDER_FACTOR = 3.0  # a drift must be this many times larger than the replay's own wander
NOISE_RANGE = (np.log(1e-4), np.log(2.0))  # ln of the drift model's white-noise std / the channel's noise level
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
LOSS_STEPS = 4  # chord-Newton steps at most


def simulate_loss(objective: Objective, others: Effects, base: Prediction, location: str, probability: float,
                  rate: float, seed: np.random.SeedSequence, noise: float) -> np.ndarray:
    """The lengths [steps] of the events :func:`detect_holds` finds at ``location`` in one record simulated
    with a loss realisation drawn at (``probability``, ``rate``) from ``seed`` by the ``signal_loss`` block:
    ``record + closed(others + drawn) - base``, ``base`` the closed loop with the events found in the record
    (see :class:`LossProcess`), each event priced with ``noise`` (the record's)."""
    rep, record = objective.replayer, objective.record
    block = SignalLoss(min(probability, 0.5), rate)  # a chord-Newton trial may overshoot; the block needs < 1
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
        the simulated statistics do not depend on them (a singular Jacobian).

        A chord-Newton solve in ln(probability, rate), from the parameters as found, with a forward-difference
        Jacobian J of :meth:`statistics`; at most :data:`LOSS_STEPS` steps, until the statistics match the
        record's within :data:`LOSS_TOLERANCE`. Intervals by the delta method: the record's count Poisson
        (var ln n = 1 / n), its mean length a sample mean (var = var(L) / (n mean(L)^2)), both inflated by
        1 + 1 / simulations for the simulations' own error, mapped through J^-1."""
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
        for _ in range(LOSS_STEPS):
            if np.max(np.abs(now - target)) < LOSS_TOLERANCE:
                break
            theta = theta + np.clip(np.linalg.solve(jac, target - now), -1.0, 1.0)
            now = self.statistics(theta)
        covariance = np.diag([1 / n, np.var(self.lengths) / (n * self.lengths.mean() ** 2)])
        inverse = np.linalg.inv(jac)
        sd = np.sqrt(np.diag(inverse @ covariance @ inverse.T) * (1 + 1 / self.simulations))
        return {name: {"value": float(np.exp(t)), "low": float(np.exp(t - 1.96 * e)),
                       "high": float(np.exp(t + 1.96 * e))} for name, t, e in zip(("probability", "rate"), theta, sd)}


# ----- drift (dynamic bias) -----
def _kalman(e: np.ndarray, keep: np.ndarray, a: float, q: float, r: float, smooth: bool = False):  # noqa: ANN202
    """Log-likelihood of ``e = d + w`` (d: AR(1) d_k+1 = a d_k + N(0, q), stationary; w: N(0, r)) over the kept
    samples, and with ``smooth`` the RTS-smoothed mean of d. (In Python floats: a fit calls it hundreds of
    times on records of 10^4 samples, and numpy's per-element calls took most of its time.)"""
    n = len(e)
    values, kept = e.tolist(), keep.tolist()
    a, q, r = float(a), float(q), float(r)
    m, p = 0.0, q / max(1 - a * a, 1e-12)
    log_det = quad = 0.0
    count = 0
    means, variances = [0.0] * n, [0.0] * n
    log = math.log
    for k in range(n):
        if kept[k]:
            s = p + r
            v = values[k] - m
            log_det += log(s)
            quad += v * v / s
            count += 1
            g = p / s
            m, p = m + g * v, (1 - g) * p
        means[k], variances[k] = m, p
        m, p = a * m, a * a * p + q
    loglik = -0.5 * (count * log(2 * math.pi) + log_det + quad)
    if not smooth:
        return loglik, None
    out = means[:]
    for k in range(n - 2, -1, -1):
        pred = a * a * variances[k] + q
        out[k] = means[k] + variances[k] * a / pred * (out[k + 1] - a * means[k])
    return loglik, np.array(out)


def drift_rate_bias(samples: int, dt: float) -> float:
    """The first-order small-sample bias [1/s] of a drift rate estimated from ``samples`` samples in all (every
    component's together, all with one rate) on the grid ``dt``: ``2 / (samples dt)``. The lag-1 coefficient
    phi = exp(-rate dt) of a first-order Markov path with a known (zero) mean, estimated from n samples, runs low
    by about 2 phi / n (the AR(1) coefficient's bias); so the rate -ln(phi) / dt runs high by 2 / (n dt), by
    17 % on the oscillators' 60 s record of a 0.2 1/s drift. Less it, the least-squares rate of a path
    averages within 3 % of the drawing rate over 1000 realisations (tests/test_diagnosis_synthetic.py); the
    maximum-likelihood fit's own bias is about four fifths of it (``python
    benchmarks/random_effect_spread.py``, docs/diagnosis.md "Limits")."""
    return 2.0 / (samples * dt)


class DriftLikelihood:
    """The likelihood of residual components ``e = d + w`` by a Kalman filter per component: d a drift
    (first-order Markov, stationary; one rate for all components, one std in the unit of the first
    component), w white noise of each component's noise variance times one factor for all.

    ``components``: per component (residual, kept samples, noise variance), the residual 0 where not kept;
    ``ratio``: the std's unit in each component's units; ``dt``: the sampling step [s]. Parameters are fitted
    as z = (ln rate [1/s], ln std [unit], ln(noise std / noise level)), the rate within (a tenth of the
    record's inverse length, :data:`MAX_DRIFT_RATE_STEPS` / dt) and the noise factor within
    :data:`NOISE_RANGE`."""

    def __init__(self, components: list[tuple[np.ndarray, np.ndarray, float]], ratio: np.ndarray, dt: float):
        self.components, self.ratio, self.dt = components, ratio, dt
        self.samples = int(sum(keep.sum() for _, keep, _ in components))  # kept, all components together
        self.duration = len(components[0][0]) * dt
        self.slowest, self.fastest = np.log(0.1 / self.duration), np.log(MAX_DRIFT_RATE_STEPS / dt)

    def white(self) -> tuple[float, float]:
        """The white-noise-only model: its fitted noise factor (variance / noise variance) and log-likelihood
        (factor 0 and -inf when the residual is zero)."""
        factor = sum(float(np.sum(keep * e ** 2 / r)) for e, keep, r in self.components) / self.samples
        if not factor > 0:
            return 0.0, -math.inf
        return factor, float(sum(-0.5 * np.sum(keep * (np.log(2 * np.pi * factor * r) + e ** 2 / (factor * r)))
                                 for e, keep, r in self.components))

    def clip(self, z: np.ndarray) -> np.ndarray:
        """z with the rate and the noise factor within their bounds."""
        return np.array([np.clip(z[0], self.slowest, self.fastest), z[1], np.clip(z[2], *NOISE_RANGE)])

    def cost(self, z: np.ndarray) -> float:
        """The negative log-likelihood at z (clipped to the bounds)."""
        z = self.clip(z)
        a, std2, v = np.exp(-np.exp(z[0]) * self.dt), np.exp(2 * z[1]), np.exp(2 * z[2])
        return -sum(_kalman(e, keep, a, std2 * g * g * (1 - a * a), v * r)[0]
                    for (e, keep, r), g in zip(self.components, self.ratio))

    def fit(self, start: tuple[float, float] | None = None) -> tuple[np.ndarray, float]:
        """(z at the maximum, clipped to the bounds; the negative log-likelihood there). Nelder-Mead at the
        noise level first, then with the noise factor, from ``start`` (rate [1/s], std [unit]; default: a
        correlation time of a fifth of the record and the residual's std)."""
        from scipy import optimize

        if start is None:
            spread = np.concatenate([e[keep] / g for (e, keep, _), g in zip(self.components, self.ratio)])
            z0 = np.array([np.log(1 / self.duration * 5), np.log(max(np.std(spread), np.sqrt(self.components[0][2])))])
        else:
            z0 = np.log(np.asarray(start, dtype=float))
        options = {"xatol": 1e-3, "fatol": 1e-2}
        at_level = optimize.minimize(lambda z: self.cost(np.append(z, 0.0)), z0, method="Nelder-Mead",
                                     options=options)
        z1 = np.append(at_level.x, 0.0)  # then the noise factor too, from the fit at the noise level
        simplex = z1 + np.vstack([np.zeros(3), np.diag([0.1, 0.05, -0.5])])
        best = optimize.minimize(self.cost, z1, method="Nelder-Mead", options={**options, "initial_simplex": simplex})
        return self.clip(best.x), float(best.fun)

    def reported(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rate [1/s], std [unit]) and their 95 % intervals (rows) at the fitted z: the rate less
        :func:`drift_rate_bias`, floored at the slowest rate looked for, the std as fitted."""
        values = np.exp(z[:2])
        interval = _log_interval(self.cost, z, values)
        bias, slowest = drift_rate_bias(self.samples, self.dt), float(np.exp(self.slowest))
        interval[0] = np.maximum(interval[0] - bias, slowest)
        return np.array([max(values[0] - bias, slowest), values[1]]), interval


def drift_fits(objective: Objective, fixed: Effects, locations: list[str], margin: float = 10.0,
               start: tuple[float, float] | None = None) -> list[Fit]:
    """A :class:`~.calibrate.Fit` per replayed chain whose residual a drift (first-order Markov bias, rate
    and std, independent per component with the same std in the signal unit, as the ``drift`` artefact)
    plus white noise explains better than white noise alone by the BIC, and whose std exceeds
    ``WANDER_FACTOR`` times the RMS of the replay's own wander there (:meth:`~.replay.Replayer.wander`: the
    slow error an open-loop replay from noisy logs makes by itself, which would otherwise pass for a drift).

    Likelihoods by :class:`DriftLikelihood`. The white noise of each component has the variance of its
    channel's noise level (:func:`~.records.noise_level`) times a factor that both models fit: the noise
    level is the PSD floor of the logged signal, which overstates the noise of a record that has little.
    With the variance fixed at the noise level, the filter took part of a noise-free drift's increments for
    noise, and the oscillators' rate came out 30 % below the realisation's (0.149 against 0.213 1/s).

    The rate reported, and its interval, are the maximum-likelihood ones less :func:`drift_rate_bias`
    (:meth:`DriftLikelihood.reported`). Its realisation is the smoothed drift of each component with the
    maximum-likelihood parameters, replayed as a ``profile`` artefact, and found again on validation
    records with them. ``start``: (rate [1/s], std [signal unit]) to start the fit from."""
    fits = []
    prediction = objective.prediction(fixed)
    dt = objective.record.dt
    wander = None
    for location in locations:
        signals = objective.last_stage(location)
        if not signals or location.startswith("output:"):
            continue  # a logged FMU output replayed open loop wanders by itself (integrated input noise)
        if wander is None:
            wander = objective.replayer.wander(objective.record, fixed)
        scales = np.array([objective.scales[s] for s in signals])
        unit = scales[0]  # the std is fitted in units of the first signal's error scale
        ratio = unit / scales  # that unit in each signal's units

        def parts(record: Record, pred: dict, mask: np.ndarray | None, signals=signals, scales=scales):  # noqa: ANN202
            """Per component: scaled residual (0 where not kept), kept samples, scaled noise variance."""
            out = []
            for s, scale in zip(signals, scales):
                m = record.signals[s]
                keep = np.isfinite(m) & (True if mask is None else mask)
                out.append((np.where(keep, (m - pred[s]) / scale, 0.0), keep, (noise_level(m, dt) / scale) ** 2))
            return out

        components = parts(objective.record, prediction, objective.mask)
        if not all(r > 0 for _, _, r in components):
            continue
        likelihood = DriftLikelihood(components, ratio, dt)
        white, null = likelihood.white()
        if not white > 0:
            continue  # the replay matches the log exactly: nothing to explain
        z, cost = likelihood.fit(None if start is None else (start[0], start[1] / unit))
        d_bic = float(2 * (cost + null) + 2 * np.log(likelihood.samples))
        if not d_bic < -margin:
            continue
        rate, std, v = float(np.exp(z[0])), float(np.exp(z[1])), float(np.exp(2 * z[2]))
        floor = float(np.sqrt(np.mean(np.concatenate([(wander[s][keep] / unit) ** 2
                                                      for s, (_, keep, _) in zip(signals, components)]))))
        if not std > WANDER_FACTOR * floor:
            continue  # no larger than the replay's own wander: not evidence of a drift

        def realise(record: Record, pred: dict, mask: np.ndarray | None, rate=rate, std=std, v=v, parts=parts,
                    location=location, scales=scales, ratio=ratio) -> Effects:
            a = np.exp(-rate * dt)
            profile = np.column_stack([
                _kalman(e, keep, a, (std * g) ** 2 * (1 - a * a), v * r, smooth=True)[1] * scale
                for (e, keep, r), g, scale in zip(parts(record, pred, mask), ratio, scales)])
            times = np.arange(len(profile)) * record.dt
            values = profile[:, 0] if profile.shape[1] == 1 else profile
            return Effects([Effect("profile", location, {"times": times.tolist(), "values": values.tolist()})])

        realisation = realise(objective.record, prediction, objective.mask)
        candidate = Candidate("drift", location, ("rate", "std"), (0.0, 0.0), (np.inf, np.inf), None, ())
        residual = objective.residuals(fixed + realisation)
        values, interval = likelihood.reported(z)
        in_units = np.array([1.0, unit])
        fit = Fit(candidate, values * in_units, float(residual @ residual), residual, None,
                  realisation=realisation, realise=realise)
        fit.delta_bic = d_bic
        fit.note = "realisation: the smoothed drift"
        fit.interval = interval * in_units[:, None]
        fits.append(fit)
    return fits


def _log_interval(cost, z: np.ndarray, values: np.ndarray) -> np.ndarray:  # noqa: ANN001
    """95 % intervals of the parameters ``values`` fitted on a log scale as the first entries of ``z``, from the
    numerical Hessian of ``cost`` over all of ``z`` (the others are nuisance parameters)."""
    h, k = 1e-2, len(z)
    hess = np.empty((k, k))
    f0 = cost(z)
    for i in range(k):
        for j in range(k):
            ei, ej = np.eye(k)[i] * h, np.eye(k)[j] * h
            hess[i, j] = (cost(z + ei + ej) - cost(z + ei) - cost(z + ej) + f0) / h ** 2
    try:
        sd = np.sqrt(np.clip(np.diag(np.linalg.inv(hess)), 0, None))[:len(values)]
    except np.linalg.LinAlgError:
        return np.full((len(values), 2), np.nan)
    return np.column_stack([values * np.exp(-1.96 * sd), values * np.exp(1.96 * sd)])
