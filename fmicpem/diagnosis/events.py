"""Signal loss as a candidate effect: the hold events of one realisation, found in a record.

A loss freezes a chain's output at its last value (thesis Example 13), so where an artefact chain's logged
output is predicted by the cut replay (:mod:`.replay`), a loss from step s to e shows as the measurement
staying near the predicted value at s - 1 while the prediction moves on. :func:`detect_holds` finds the
events greedily: the (start, length) pair whose hold lowers the residual sum of squares most, accepted
while that gain exceeds the information criterion's price of two parameters per event, ``(2 ln n +
margin) sigma^2`` with sigma the channels' noise level (:func:`~.records.noise_level`). The realisation is
replayed as a deterministic ``hold`` artefact; the rate of occurrence and the mean duration it implies are
the signal-loss parameters (``probability`` per step, ``rate`` = 1 / mean duration) with binomial and
exponential 95 % intervals. On a validation record the events are found again (they are random), with
the same rule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fmicpem.diagnosis.effects import Effect, Effects
from fmicpem.diagnosis.records import Record, noise_level

MAX_HOLD = 2.0  # longest loss looked for [s]
MAX_DRIFT_RATE_STEPS = 0.1  # the fastest drift looked for decorrelates in ten steps (rate 0.1 / dt)
WANDER_FACTOR = 3.0  # a drift must be this many times larger than the replay's own wander
MAX_STEPS = 400  # ... and in steps (bounds the memory of the search: n x MAX_STEPS floats)


@dataclass
class Holds:
    """Events found at ``location``: start steps and lengths (steps), the RSS gain of each, and the
    realised signal-loss parameters."""

    location: str
    starts: np.ndarray
    lengths: np.ndarray
    gains: np.ndarray
    dt: float
    n_steps: int
    detectable: np.ndarray  # [l]: number of steps at which a loss of l + 1 steps would have been found

    def effect(self) -> Effect:
        """The realisation as a ``hold`` artefact (times in s)."""
        return Effect("hold", self.location, {"starts": (self.starts * self.dt).tolist(),
                                              "durations": ((self.lengths - 0.5) * self.dt).tolist()})

    def parameters(self) -> dict[str, dict]:
        """``probability`` (of a loss starting at a step) and ``rate`` [1/s], with 95 % intervals.

        Maximum likelihood for a thinned process: a loss of L steps starting at step s is found only if its
        noise-free gain exceeds the threshold (``detectable[L - 1]`` counts those s), so short losses and
        losses while the signal hardly moves are missed, and the found ones are not a fair sample. With
        f(L) = exp(-rate (L - 1) dt) - exp(-rate L dt) the probability that a loss covers L steps, the
        log-likelihood is n ln p + sum_i ln f(L_i) - p sum_L f(L) detectable(L); p is profiled out (p = n /
        sum_L f(L) detectable(L)) and the rate maximised over a log scale. Intervals: the profile
        likelihood's curvature for the rate, Poisson sqrt(n) for p."""
        from scipy import optimize

        n = len(self.starts)
        if n == 0:
            return {"probability": {"value": 0.0, "low": 0.0, "high": 0.0},
                    "rate": {"value": float("nan"), "low": float("nan"), "high": float("nan")}}
        steps = np.arange(1, len(self.detectable) + 1)

        def f(rate: float) -> np.ndarray:
            return np.exp(-rate * (steps - 1) * self.dt) - np.exp(-rate * steps * self.dt)

        def profile(log_rate: float) -> float:
            pf = f(np.exp(log_rate))
            exposure = float(pf @ self.detectable)
            return -(n * np.log(n / exposure) + float(np.sum(np.log(pf[self.lengths - 1] + 1e-300))) - n)

        hi = np.log(10 / self.dt)
        best = optimize.minimize_scalar(profile, bounds=(np.log(0.01 / (len(steps) * self.dt)), hi), method="bounded")
        rate = float(np.exp(best.x))
        p = n / float(f(rate) @ self.detectable)
        h = 1e-3
        curvature = (profile(best.x + h) - 2 * best.fun + profile(best.x - h)) / h ** 2
        sd = 1 / np.sqrt(curvature) if curvature > 0 else np.inf
        half = 1.96 * p / np.sqrt(n)
        return {"probability": {"value": p, "low": max(p - half, 0.0), "high": p + half},
                "rate": {"value": rate, "low": rate * np.exp(-1.96 * sd), "high": rate * np.exp(1.96 * sd)}}


def detect_holds(record: Record, predicted: dict[str, np.ndarray], signals: list[str], scales: dict[str, float],
                 location: str, mask: np.ndarray | None = None, margin: float = 10.0) -> Holds:
    """Hold events on the chain whose logged outputs are ``signals`` (shared by its components), given the
    prediction without loss; see the module docstring. ``mask``: the samples that may be used."""
    n = len(record.time)
    dt = record.dt
    longest = int(np.clip(MAX_HOLD / dt, 1, MAX_STEPS))
    keep = np.ones(n, bool) if mask is None else mask.copy()
    m = np.column_stack([record.signals[s] / scales[s] for s in signals])
    y = np.column_stack([predicted[s] / scales[s] for s in signals])
    keep &= np.isfinite(m).all(axis=1)
    m = np.where(keep[:, None], m, 0.0)
    sigma2 = sum((noise_level(record.signals[s], dt) / scales[s]) ** 2 for s in signals)
    threshold = (2 * np.log(max(keep.sum(), 2)) + margin) * max(sigma2, 1e-300)
    base = np.sum((m - y) ** 2, axis=1) * keep
    # gain[s, l]: RSS saved by holding y[s - 1] over steps s .. s + l (l = 0 .. longest - 1)
    starts = np.arange(1, n)
    gain = np.full((len(starts), longest), -np.inf)
    detectable = np.zeros(longest)
    for i in range(0, len(starts), 512):
        s = starts[i:i + 512]
        idx = s[:, None] + np.arange(longest)[None, :]
        inside = idx < n
        idx = np.minimum(idx, n - 1)
        held = np.sum((m[idx] - y[s - 1][:, None, :]) ** 2, axis=2) * keep[idx]
        step_gain = np.where(inside, base[idx] - held, -np.inf)
        gain[i:i + 512] = np.cumsum(step_gain, axis=1)
        clean = np.cumsum(np.where(inside, np.sum((y[idx] - y[s - 1][:, None, :]) ** 2, axis=2) * keep[idx], 0.0),
                          axis=1)
        detectable += np.sum(clean > threshold, axis=0)
    found_s, found_l, found_g = [], [], []
    while True:
        flat = int(np.argmax(gain))
        i, l = divmod(flat, longest)
        if not gain[i, l] > threshold:
            break
        s, length = int(starts[i]), l + 1
        found_s.append(s), found_l.append(length), found_g.append(float(gain[i, l]))
        gain[max(i - longest, 0):i + length] = np.where(  # no later event may overlap this one
            (starts[max(i - longest, 0):i + length, None] + np.arange(longest)[None, :] >= s),
            -np.inf, gain[max(i - longest, 0):i + length])
    order = np.argsort(found_s)
    return Holds(location, np.array(found_s, int)[order], np.array(found_l, int)[order], np.array(found_g)[order],
                 dt, n - 1, detectable)


def signal_loss_fits(objective, fixed, locations: list[str]) -> list:  # noqa: ANN001
    """A :class:`~.calibrate.Fit` per location (a replayed chain or logged output, see
    :meth:`~.calibrate.Objective.last_stage`) where holds are found on top of ``fixed``."""
    from fmicpem.diagnosis.calibrate import Fit
    from fmicpem.diagnosis.candidates import Candidate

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
        p = holds.parameters()
        candidate = Candidate("signal_loss", location, ("probability", "rate"), (0.0, 0.0), (1.0, np.inf), None, ())
        residual = objective.residuals(fixed + [holds.effect()])
        fit = Fit(candidate, np.array([p["probability"]["value"], p["rate"]["value"]]), float(residual @ residual),
                  residual, None, realisation=Effects([holds.effect()]), realise=realise)
        fit.interval = np.array([[p[n]["low"], p[n]["high"]] for n in ("probability", "rate")])
        fit.events = len(holds.starts)
        fits.append(fit)
    return fits


# ----- drift (dynamic bias) -----
def _kalman(e: np.ndarray, keep: np.ndarray, a: float, q: float, r: float, smooth: bool = False):  # noqa: ANN202
    """Log-likelihood of ``e = d + w`` (d: AR(1) d_k+1 = a d_k + N(0, q), stationary; w: N(0, r)) over the kept
    samples, and with ``smooth`` the RTS-smoothed mean of d."""
    n = len(e)
    m, p = 0.0, q / max(1 - a * a, 1e-12)
    loglik = 0.0
    means, variances = np.empty(n), np.empty(n)
    for k in range(n):
        if keep[k]:
            s = p + r
            v = e[k] - m
            loglik -= 0.5 * (np.log(2 * np.pi * s) + v * v / s)
            g = p / s
            m, p = m + g * v, (1 - g) * p
        means[k], variances[k] = m, p
        m, p = a * m, a * a * p + q
    if not smooth:
        return loglik, None
    out = means.copy()
    for k in range(n - 2, -1, -1):
        pred = a * a * variances[k] + q
        out[k] = means[k] + variances[k] * a / pred * (out[k + 1] - a * means[k])
    return loglik, out


def drift_fits(objective, fixed, locations: list[str], margin: float = 10.0,  # noqa: ANN001
               start: tuple[float, float] | None = None) -> list:
    """A :class:`~.calibrate.Fit` per replayed chain whose residual a drift (first-order Markov bias, rate
    and std, independent per component with the same std in the signal unit, as the ``drift`` artefact)
    explains better than white noise by the BIC (likelihoods by a Kalman filter per component, the noise
    variance fixed at each channel's noise level) and whose std exceeds ``WANDER_FACTOR`` times the RMS of
    the replay's own wander there (:meth:`~.replay.Replayer.wander`: the slow error an open-loop replay from
    noisy logs makes by itself, which would otherwise pass for a drift); its realisation is the smoothed
    drift of each component, replayed as a ``profile`` artefact, and found again on validation records with
    the fitted rate and std. ``start``: (rate [1/s], std [signal unit]) to start the fit from (default: a
    correlation time of a fifth of the record and the residual's std)."""
    from scipy import optimize

    from fmicpem.diagnosis.calibrate import Fit
    from fmicpem.diagnosis.candidates import Candidate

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
        null = float(sum(-0.5 * np.sum(keep * (np.log(2 * np.pi * r) + e ** 2 / r)) for e, keep, r in components))
        n_samples = len(components[0][0])
        slowest, fastest = np.log(0.1 / (n_samples * dt)), np.log(MAX_DRIFT_RATE_STEPS / dt)

        def cost(z: np.ndarray, components=components, ratio=ratio) -> float:
            z = np.array([np.clip(z[0], slowest, fastest), z[1]])  # a drift is slow: rate <= 0.1 / dt
            a, std2 = np.exp(-np.exp(z[0]) * dt), np.exp(2 * z[1])
            return -sum(_kalman(e, keep, a, std2 * g * g * (1 - a * a), r)[0]
                        for (e, keep, r), g in zip(components, ratio))

        duration = n_samples * dt
        spread = np.concatenate([e[keep] / g for (e, keep, _), g in zip(components, ratio)])
        z0 = np.array([np.log(1 / duration * 5), np.log(max(np.std(spread), np.sqrt(components[0][2])))]
                      if start is None else [np.log(start[0]), np.log(start[1] / unit)])
        best = optimize.minimize(cost, z0, method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-2})
        n = int(sum(keep.sum() for _, keep, _ in components))
        d_bic = float(2 * (best.fun + null) + 2 * np.log(n))
        if not d_bic < -margin:
            continue
        best.x[0] = np.clip(best.x[0], slowest, fastest)
        rate, std = float(np.exp(best.x[0])), float(np.exp(best.x[1]))
        floor = float(np.sqrt(np.mean(np.concatenate([(wander[s][keep] / unit) ** 2
                                                      for s, (_, keep, _) in zip(signals, components)]))))
        if not std > WANDER_FACTOR * floor:
            continue  # no larger than the replay's own wander: not evidence of a drift

        def realise(record: Record, pred: dict, mask: np.ndarray | None, rate=rate, std=std, parts=parts,
                    location=location, scales=scales, ratio=ratio) -> Effects:
            a = np.exp(-rate * dt)
            profile = np.column_stack([
                _kalman(e, keep, a, (std * g) ** 2 * (1 - a * a), r, smooth=True)[1] * scale
                for (e, keep, r), g, scale in zip(parts(record, pred, mask), ratio, scales)])
            times = np.arange(len(profile)) * record.dt
            values = profile[:, 0] if profile.shape[1] == 1 else profile
            return Effects([Effect("profile", location, {"times": times.tolist(), "values": values.tolist()})])

        realisation = realise(objective.record, prediction, objective.mask)
        candidate = Candidate("drift", location, ("rate", "std"), (0.0, 0.0), (np.inf, np.inf), None, ())
        residual = objective.residuals(fixed + realisation)
        fit = Fit(candidate, np.array([rate, std * unit]), float(residual @ residual), residual, None,
                  realisation=realisation, realise=realise)
        fit.delta_bic = d_bic
        fit.interval = _log_interval(cost, best.x, np.array([rate, std * unit]))
        fits.append(fit)
    return fits


def _log_interval(cost, z: np.ndarray, values: np.ndarray) -> np.ndarray:  # noqa: ANN001
    """95 % intervals of parameters fitted on a log scale, from the numerical Hessian of ``cost`` there."""
    h, k = 1e-2, len(z)
    hess = np.empty((k, k))
    f0 = cost(z)
    for i in range(k):
        for j in range(k):
            ei, ej = np.eye(k)[i] * h, np.eye(k)[j] * h
            hess[i, j] = (cost(z + ei + ej) - cost(z + ei) - cost(z + ej) + f0) / h ** 2
    try:
        sd = np.sqrt(np.clip(np.diag(np.linalg.inv(hess)), 0, None))
    except np.linalg.LinAlgError:
        return np.full((k, 2), np.nan)
    return np.column_stack([values * np.exp(-1.96 * sd), values * np.exp(1.96 * sd)])
