"""Drift as a candidate effect: a slowly wandering bias on a chain, found as one realisation in a record.

:func:`drift_fits` compares a Kalman-filter likelihood of a first-order Markov drift plus white noise
(:class:`DriftLikelihood`) with white noise alone, and replays the smoothed drift as a ``profile``
artefact. A signal loss, the other random effect, is in :mod:`.loss`.
"""

from __future__ import annotations

import math

import numpy as np

from fmicpem.diagnosis.calibrate import Fit, Objective
from fmicpem.diagnosis.candidates import Candidate
from fmicpem.diagnosis.effects import Effect, Effects
from fmicpem.diagnosis.records import Record, noise_level

MAX_DRIFT_RATE_STEPS = 0.1  # the fastest drift looked for decorrelates in ten steps (rate 0.1 / dt)
WANDER_FACTOR = 3.0  # a drift must be this many times larger than the replay's own wander
NOISE_RANGE = (np.log(1e-4), np.log(2.0))  # ln of the drift model's white-noise std / the channel's noise level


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
