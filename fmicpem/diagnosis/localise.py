"""Where the sim-to-real gap lies: per channel, per time window, per frequency, per interface and per power bond.

Plain functions over numpy arrays on one uniform grid ``time`` [s] (step dt); signal dicts map a model port
"component.variable" to a 1-D float array on that grid, in the unit of that variable. Measured arrays may hold
NaN where a sample is missing: such a sample is left out of every sum, and the trapezoidal integrals of
thesis Eq. 4.2 bridge the gap (the integrand is interpolated linearly across it). The Welch spectra need
evenly spaced samples, so there the missing samples of a residual are filled by linear interpolation.

Sign conventions: a residual is ``simulated - measured`` (model minus lab) and an interface residual is
``received - sent``; a lag >= 0 means the received signal follows the sent one. Values that are undefined
(a reference identically zero, a window without samples) are ``None``, so that the dicts are JSON-ready, as
:meth:`fmicpem.fidelity.IndicatorValue.as_dict` writes NaN.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy import signal as sps

from fmicpem.fidelity.indicators import fidelity, gamma_squared

BAND_FRACTION = 0.8  # share of the residual's power that the reported frequency band holds


# ---------------------------------------------------------------------------------------------------- helpers

def _grid(time: np.ndarray) -> tuple[np.ndarray, float]:
    """``(time, dt)``; ValueError unless ``time`` is 1-D, increasing, with at least 2 instants."""
    t = np.asarray(time, float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.diff(t) > 0):
        raise ValueError(f"time: expected an increasing 1-D grid of at least 2 instants, got shape {t.shape}")
    return t, float(np.median(np.diff(t)))


def _series(values: np.ndarray, time: np.ndarray, name: str) -> np.ndarray:
    """``values`` as a 1-D float array on the grid; ValueError naming the signal otherwise."""
    x = np.asarray(values, float)
    if x.shape != time.shape:
        raise ValueError(f"signal '{name}': shape {x.shape} does not match the time grid {time.shape}")
    return x


def _clean(x: float | None) -> float | None:
    """``x`` as a float, ``None`` if undefined (None, NaN or infinite)."""
    return None if x is None or not np.isfinite(x) else float(x)


def _rms(x: np.ndarray) -> float:
    """Root mean square of the samples of ``x`` [unit of x]."""
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _ratio(a: float, b: float) -> float | None:
    """``a / b``, ``None`` when ``b`` is 0 or either is undefined."""
    return _clean(a / b) if b and np.isfinite(b) else None


def _gamma2(signal: np.ndarray, reference: np.ndarray, time: np.ndarray) -> float | None:
    """gamma^2 of Eq. 4.2, ``None`` when the reference is identically zero."""
    try:
        return _clean(gamma_squared(signal, reference, time))
    except ValueError:
        return None


def _filled(x: np.ndarray, name: str) -> np.ndarray:
    """``x`` with its NaN samples replaced by linear interpolation of the others (ends: nearest valid value)."""
    ok = np.isfinite(x)
    if ok.sum() < 2:
        raise ValueError(f"signal '{name}': fewer than 2 valid samples")
    if ok.all():
        return x
    k = np.arange(x.size)
    return np.interp(k, k[ok], x[ok])


def _common(measured: Mapping[str, np.ndarray], simulated: Mapping[str, np.ndarray]) -> list[str]:
    """Signals present in both dicts, in the order of ``measured``."""
    return [name for name in measured if name in simulated]


# ---------------------------------------------------------------------------------------------------- channels

def channel_gap(time: np.ndarray, measured: np.ndarray, simulated: np.ndarray, name: str = "signal") -> dict:
    """The gap of one signal: ``{"gamma2", "phi", "rms", "nrmse", "samples"}``, see :func:`channel_gaps`."""
    t, _ = _grid(time)
    m, s = _series(measured, t, name), _series(simulated, t, name)
    ok = np.isfinite(m) & np.isfinite(s)
    if ok.sum() < 2:
        raise ValueError(f"signal '{name}': fewer than 2 samples both measured and simulated")
    gamma2 = _gamma2(s[ok], m[ok], t[ok])
    rms = _rms(s[ok] - m[ok])
    return {"gamma2": gamma2, "phi": None if gamma2 is None else fidelity(gamma2), "rms": rms,
            "nrmse": _ratio(rms, _rms(m[ok])), "samples": int(ok.sum())}


def channel_gaps(time: np.ndarray, measured: Mapping[str, np.ndarray],
                 simulated: Mapping[str, np.ndarray]) -> dict[str, dict]:
    """Per signal present in both dicts: ``{"gamma2", "phi", "rms", "nrmse", "samples"}``.

    gamma2: thesis Eq. 4.2 with the measured signal as reference (trapezoidal rule); phi = -1/2 log10 gamma2
    (:func:`fmicpem.fidelity.fidelity`, capped); rms: RMS of ``simulated - measured`` over the samples
    [signal unit]; nrmse = rms / RMS(measured) [-] (about sqrt(gamma2)); samples: the count used. Samples
    that are NaN in either array are left out. gamma2, phi and nrmse are ``None`` for a measured signal
    identically zero; ValueError naming the signal when fewer than 2 samples are left or a shape is wrong.
    """
    return {name: channel_gap(time, measured[name], simulated[name], name) for name in _common(measured, simulated)}


# ---------------------------------------------------------------------------------------------------- windows

def _window_starts(t: np.ndarray, dt: float, width: float, step: float) -> np.ndarray:
    """Start instants [s] of the windows [start, start + width] that fit in the record."""
    count = int(np.floor((t[-1] - t[0] - width + dt / 2) / step)) + 1
    return t[0] + step * np.arange(max(count, 0))


def _window_gamma2(t: np.ndarray, m: np.ndarray, s: np.ndarray, inside: np.ndarray,
                   mean_square: float | None) -> float | None:
    """gamma^2 over the samples ``inside`` a window; normalised by the record's mean square if given."""
    ok = inside & np.isfinite(m) & np.isfinite(s)
    if ok.sum() < 2:
        return None
    if mean_square is None:
        return _gamma2(s[ok], m[ok], t[ok])
    span = t[ok][-1] - t[ok][0]
    return _ratio(float(np.trapezoid((s[ok] - m[ok]) ** 2, t[ok])), mean_square * span)


def _record_mean_square(t: np.ndarray, m: np.ndarray) -> float | None:
    """Time-averaged square of the measured signal over its valid samples [unit^2]."""
    ok = np.isfinite(m)
    span = t[ok][-1] - t[ok][0] if ok.sum() > 1 else 0.0
    return _ratio(float(np.trapezoid(m[ok] ** 2, t[ok])), span) if span > 0 else None


def window_gaps(time: np.ndarray, measured: Mapping[str, np.ndarray], simulated: Mapping[str, np.ndarray],
                width: float, step: float | None = None, normalise: str = "record") -> dict:
    """gamma^2 per signal in sliding windows [start, start + width] [s], ``step`` [s] apart (default width / 2).

    ``normalise="record"`` (default): int_window (s - m)^2 dt / (width x the record's time-averaged m^2), so
    that windows compare on one scale and a quiet stretch (the lab at rest) does not blow up; the mean over
    non-overlapping windows is the record's gamma2. ``"window"``: Eq. 4.2 within each window. Returns
    ``{"width", "step", "normalise", "start": [s...], "gamma2": {signal: [...]}, "worst": {"signal", "start",
    "gamma2"} | None}``; a window value is ``None`` with fewer than 2 valid samples or a zero reference.
    """
    t, dt = _grid(time)
    step = width / 2 if step is None else step
    if not 0 < width <= t[-1] - t[0] + dt / 2 or not step > 0:
        raise ValueError(f"window_gaps: width {width} s and step {step} s must be positive, width within the record "
                         f"({t[-1] - t[0]:g} s)")
    if normalise not in ("record", "window"):
        raise ValueError(f"window_gaps: normalise must be 'record' or 'window', got '{normalise}'")
    starts = _window_starts(t, dt, width, step)
    gammas = {}
    for name in _common(measured, simulated):
        m, s = _series(measured[name], t, name), _series(simulated[name], t, name)
        ms = _record_mean_square(t, m) if normalise == "record" else None
        gammas[name] = [_window_gamma2(t, m, s, (t >= a - dt / 2) & (t <= a + width + dt / 2), ms) for a in starts]
    return {"width": float(width), "step": float(step), "normalise": normalise,
            "start": [float(a) for a in starts], "gamma2": gammas, "worst": _worst_window(starts, gammas)}


def _worst_window(starts: np.ndarray, gammas: Mapping[str, list]) -> dict | None:
    """The (signal, window) with the largest gamma^2, ``None`` if there is none."""
    best = None
    for name, values in gammas.items():
        for start, value in zip(starts, values):
            if value is not None and (best is None or value > best["gamma2"]):
                best = {"signal": name, "start": float(start), "gamma2": value}
    return best


# ---------------------------------------------------------------------------------------------------- spectra

def _nperseg(n: int, dt: float, nperseg: int | None, resolution: float | None) -> int:
    """Welch segment length: ``nperseg``; else the power of 2 giving a bin width of at most ``resolution``
    [Hz]; else the power of 2 at most n / 8 (at least 15 half-overlapping segments, so that the coherence of
    independent signals is estimated near 0); at least 16 and at most n samples."""
    if nperseg is None and resolution is not None:
        nperseg = 2 ** int(np.ceil(np.log2(max(1 / (dt * resolution), 1))))
    if nperseg is None:
        nperseg = 2 ** int(np.floor(np.log2(max(n / 8, 1))))
    return min(n, max(16, int(nperseg)))


def _band(frequency: np.ndarray, psd: np.ndarray, fraction: float) -> list[float] | None:
    """[f_lo, f_hi] [Hz] between the (1 - fraction) / 2 and (1 + fraction) / 2 quantiles of the power."""
    total = float(np.sum(psd))
    if not total > 0:
        return None
    cumulative = np.cumsum(psd) / total
    lo = int(np.searchsorted(cumulative, (1 - fraction) / 2))
    hi = int(np.searchsorted(cumulative, (1 + fraction) / 2))
    return [float(frequency[lo]), float(frequency[min(hi, frequency.size - 1)])]


def _band_coherence(r: np.ndarray, reference: np.ndarray, fs: float, nperseg: int, detrend: str | bool,
                    band: list[float] | None) -> float | None:
    """Mean magnitude-squared coherence of ``r`` and ``reference`` over ``band`` [-], ``None`` if undefined."""
    if band is None:
        return None
    f, c = sps.coherence(r, reference, fs=fs, nperseg=nperseg, detrend=detrend)
    inside = (f >= band[0]) & (f <= band[1])
    return _clean(float(np.mean(c[inside]))) if inside.any() else None


def residual_spectrum(time: np.ndarray, residual: np.ndarray, reference: np.ndarray | None = None,
                      nperseg: int | None = None, resolution: float | None = None, detrend: str | bool = False,
                      fraction: float = BAND_FRACTION) -> dict:
    """Welch power spectral density of a residual (simulated - measured) and where its power lies.

    Returns ``{"frequency": ndarray [Hz], "psd": ndarray [unit^2/Hz], "power": mean square [unit^2],
    "peak_frequency": [Hz], "band": [f_lo, f_hi] [Hz] between the 10 % and 90 % quantiles of the cumulative
    power (so holding ``fraction`` = 80 % of it), "coherence": the mean magnitude-squared coherence [0-1] of
    the residual with ``reference`` (e.g. the excitation input) over that band, or None, "nperseg"}``.
    ``detrend=False`` (default) keeps a constant offset, so that a bias shows as power at 0 Hz. NaN samples
    are filled by linear interpolation. Segment length: ``nperseg`` samples, or a bin width of at most
    ``resolution`` [Hz], or by default about n / 8 samples (bin width about 8 / record length; a 60 s record
    gives 0.13-0.27 Hz: ask for a finer ``resolution`` to resolve slow dynamics, at the price of a coherence
    biased upwards by about 1 / number of segments). :func:`spectrum_summary` drops the arrays for JSON.
    """
    t, dt = _grid(time)
    r = _filled(_series(residual, t, "residual"), "residual")
    nperseg = _nperseg(r.size, dt, nperseg, resolution)
    f, p = sps.welch(r, fs=1 / dt, nperseg=nperseg, detrend=detrend)
    band = _band(f, p, fraction)
    coherence = None
    if reference is not None:
        ref = _filled(_series(reference, t, "reference"), "reference")
        coherence = _band_coherence(r, ref, 1 / dt, nperseg, detrend, band)
    peak = float(f[int(np.argmax(p))]) if band is not None else None
    return {"frequency": f, "psd": p, "power": float(np.sum(p) * (f[1] - f[0])), "peak_frequency": peak,
            "band": band, "fraction": float(fraction), "coherence": coherence, "nperseg": int(nperseg)}


def spectrum_summary(spectrum: Mapping) -> dict:
    """``spectrum`` without its arrays (frequency, psd): the part that goes into ``diagnosis.json``."""
    return {k: v for k, v in spectrum.items() if not isinstance(v, np.ndarray)}


# ---------------------------------------------------------------------------------------------------- interfaces

def _parabolic(c: np.ndarray, i: int) -> float:
    """Sub-sample offset in [-0.5, 0.5] of the peak of ``c`` near index ``i`` (parabola through 3 points)."""
    if not 0 < i < c.size - 1 or not np.isfinite(c[i - 1:i + 2]).all():
        return 0.0
    curvature = c[i - 1] - 2 * c[i] + c[i + 1]
    return float(np.clip(0.5 * (c[i - 1] - c[i + 1]) / curvature, -0.5, 0.5)) if curvature < 0 else 0.0


def delay(sent: np.ndarray, received: np.ndarray, dt: float, max_lag: float | None = None) -> float:
    """The lag [s] maximising the cross-correlation of ``received`` with ``sent`` (>= 0: received follows).

    Means removed, NaN samples contribute nothing; searched within +-``max_lag`` [s] (default: half the
    record), refined to a fraction of a sample by a parabola through the peak.
    """
    s, r = (np.where(np.isfinite(x), x - np.nanmean(x), 0.0) for x in (np.asarray(sent, float),
                                                                     np.asarray(received, float)))
    c = sps.correlate(r, s, mode="full", method="fft")
    lags = sps.correlation_lags(r.size, s.size, mode="full")
    limit = (s.size - 1) // 2 if max_lag is None else int(round(max_lag / dt))
    c = np.where(np.abs(lags) <= limit, c, -np.inf)
    i = int(np.argmax(c))
    return float((lags[i] + _parabolic(c, i)) * dt)


def _interface(t: np.ndarray, dt: float, name: str, sent: str, received: str, signals: Mapping,
               max_lag: float | None) -> dict:
    s, r = _series(signals[sent], t, sent), _series(signals[received], t, received)
    ok = np.isfinite(s) & np.isfinite(r)
    if ok.sum() < 2:
        raise ValueError(f"connection '{name}': fewer than 2 samples of both {sent} and {received}")
    so, ro = s[ok], r[ok]
    rms = _rms(ro - so)
    spread = float(np.std(so) * np.std(ro))
    correlation = _clean(float(np.mean((so - so.mean()) * (ro - ro.mean())) / spread)) if spread > 0 else None
    return {"connection": name, "sent": sent, "received": received, "rms": rms, "relative": _ratio(rms, _rms(so)),
            "bias": float(np.mean(ro - so)), "gain": _ratio(float(np.dot(ro, so)), float(np.dot(so, so))),
            "correlation": correlation, "lag": delay(s, r, dt, max_lag), "samples": int(ok.sum())}


def interface_residuals(time: np.ndarray, signals: Mapping[str, np.ndarray],
                        connections: Sequence[tuple[str, str, str]], max_lag: float | None = None) -> list[dict]:
    """Compatibility / equilibrium residuals of each (connection name, sent signal, received signal) whose two
    signals are both in ``signals`` (others are skipped).

    Each item: ``{"connection", "sent", "received", "rms": RMS(received - sent) [signal unit], "relative":
    rms / RMS(sent) [-], "bias": mean(received - sent) [signal unit], "gain": least-squares g in received ~
    g sent [-], "correlation": Pearson's of received with sent at zero lag [-], "lag": [s] (>= 0: received
    follows sent) maximising their cross-correlation, see :func:`delay`, "samples"}``. NaN samples left out.
    """
    t, dt = _grid(time)
    return [_interface(t, dt, name, sent, received, signals, max_lag)
            for name, sent, received in connections if sent in signals and received in signals]


# ---------------------------------------------------------------------------------------------------- bonds

def _bond_ports(bond: Mapping) -> tuple[str, str, str, str]:
    """``(effort sent, effort received, flow sent, flow received)`` of a bond dict."""
    try:
        (es, er), (fs, fr) = bond["effort"], bond["flow"]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"bond '{bond.get('name', '?')}': expected 'effort' and 'flow' as (sent, received) "
                         "signal pairs") from None
    return es, er, fs, fr


def _bond_energy(t: np.ndarray, bond: Mapping, ports: tuple[str, str, str, str], signals: Mapping) -> dict:
    es, er, fs, fr = (_series(signals[p], t, p) for p in ports)
    ok = np.isfinite(es) & np.isfinite(er) & np.isfinite(fs) & np.isfinite(fr)
    if ok.sum() < 2:
        raise ValueError(f"bond '{bond['name']}': fewer than 2 samples of all four signals")
    tt, pa, pb = t[ok], es[ok] * fr[ok], er[ok] * fs[ok]
    error = float(np.trapezoid(pa - pb, tt))
    gamma2 = _gamma2(pb, pa, tt)
    return {"name": bond["name"], "effort": list(ports[:2]), "flow": list(ports[2:]),
            "energy_a": float(np.trapezoid(pa, tt)), "energy_b": float(np.trapezoid(pb, tt)), "energy_error": error,
            "relative": _ratio(error, float(np.trapezoid(np.abs(pa), tt))), "rms_power_mismatch": _rms(pa - pb),
            "gamma2": gamma2, "phi": None if gamma2 is None else fidelity(gamma2), "samples": int(ok.sum())}


def bond_energy_errors(time: np.ndarray, signals: Mapping[str, np.ndarray], bonds: Sequence[Mapping]) -> list[dict]:
    """Energy created or lost at each power bond ``{"name", "effort": (sent, received), "flow": (sent, received)}``.

    As in :mod:`fmicpem.fidelity.power`, the effort sender's side sees P_a = effort_sent x flow_received and the
    effort receiver's side P_b = effort_received x flow_sent [W for N and m/s], both the power passing the
    interface in the same direction (equal without artefacts). Each item: ``{"name", "effort", "flow",
    "energy_a", "energy_b": int P dt [J], "energy_error": int (P_a - P_b) dt [J] (> 0: the interface
    absorbs energy in the direction of P, < 0: it creates some), "relative": energy_error / int |P_a| dt [-],
    "rms_power_mismatch": RMS(P_a - P_b) [W], "gamma2": Eq. 5.6 (P_b against P_a), "phi", "samples"}``;
    ``{"name", "missing": [signals]}`` when a signal is absent. Samples with a NaN in any signal left out.
    """
    t, _ = _grid(time)
    out = []
    for bond in bonds:
        ports = _bond_ports(bond)
        missing = [p for p in ports if p not in signals]
        out.append({"name": bond["name"], "missing": missing} if missing else _bond_energy(t, bond, ports, signals))
    return out
