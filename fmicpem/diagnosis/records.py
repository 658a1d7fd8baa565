"""Measured records: a CSV or Parquet file with a time column [s] and one column per logged channel, read
onto the model's synchronisation grid ``t_k = k dt`` (k = 0..n).

What is handled, and said in :attr:`Record.notes`: a time column that does not start at 0 (shifted), a
sampling period other than dt (linear interpolation; a record sampled more coarsely than dt is accepted
with a note), NaN samples in a compared channel (kept as NaN: residuals ignore them), short NaN gaps in an
input channel (at most ``MAX_INPUT_GAP`` samples, interpolated), extra columns (ignored). Refused with a
one-line :class:`RecordError` naming the file and channel: a missing mapped column, a non-numeric or
non-increasing time column, an input channel with a longer gap, a record shorter than two grid steps.
"""

from __future__ import annotations

import importlib.util
import uuid
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

MAX_INPUT_GAP = 10  # samples of an input channel that may be interpolated over
FLOOR_BANDS = 8  # bands of the upper half of the spectrum whose median mean PSD is the noise floor (_spectrum)
WELCH_SEGMENT = 4096  # samples per Welch segment (_spectrum; half overlapping)
BAND_FALSE_ALARM = 1e-3  # chance that a driving log's noise alone lifts one bin of its spectrum into the band


class RecordError(ValueError):
    """A measured record that cannot be used (one-line message naming the file and channel)."""


@dataclass
class Record:
    """A record on the model grid: ``signals[signal]`` is the measured value of a model signal at ``time``."""

    path: Path | None
    time: np.ndarray
    signals: dict[str, np.ndarray]
    columns: dict[str, str] = field(default_factory=dict)  # model signal -> logged column
    notes: list[str] = field(default_factory=list)
    token: str = field(default_factory=lambda: uuid.uuid4().hex)  # identifies it in caches, across processes

    @property
    def dt(self) -> float:
        return float(self.time[1] - self.time[0])

    @property
    def duration(self) -> float:
        return float(self.time[-1])

    @property
    def name(self) -> str:
        """The file name (figure titles, messages)."""
        return self.path.name if self.path else "record"

    @property
    def key(self) -> str:
        """The path as given (keys of diagnosis.json; unique where file names are not)."""
        return str(self.path) if self.path else "record"


def read_table(path: Path) -> pd.DataFrame:
    """A CSV (``.csv``, ``.txt``) or Parquet (``.parquet``) file as a DataFrame."""
    if not path.is_file():
        raise RecordError(f"{path}: no such measured record")
    try:
        if path.suffix.lower() == ".parquet":
            if not any(importlib.util.find_spec(m) for m in ("pyarrow", "fastparquet")):
                raise RecordError(f"{path}: reading Parquet needs pyarrow or fastparquet (pip install pyarrow)")
            return pd.read_parquet(path)
        return pd.read_csv(path)
    except (OSError, ValueError) as error:
        raise RecordError(f"{path}: cannot read the record: {str(error).splitlines()[0]}") from None


def read_record(path: str | Path, channels: Mapping[str, str], dt: float, time_column: str = "time",
                inputs: Collection[str] = ()) -> Record:
    """Read ``path`` and map its columns (``channels``: column -> model signal) onto the grid of step ``dt``
    [s] covering the record; ``inputs`` are the signals that drive the model (no NaN allowed after gap filling)."""
    path = Path(path)
    frame = read_table(path)
    if time_column not in frame.columns:
        raise RecordError(f"{path}: no time column '{time_column}' (columns: {', '.join(map(str, frame.columns))})")
    missing = [c for c in channels if c not in frame.columns]
    if missing:
        raise RecordError(f"{path}: no column '{missing[0]}' (mapped to {channels[missing[0]]}); columns: "
                          f"{', '.join(map(str, frame.columns))}")
    t = pd.to_numeric(frame[time_column], errors="coerce").to_numpy(float)
    if not np.all(np.isfinite(t)) or len(t) < 2 or not np.all(np.diff(t) > 0):
        raise RecordError(f"{path}: time column '{time_column}' must be finite and strictly increasing")
    notes = []
    if t[0] != 0.0:
        notes.append(f"time starts at {t[0]:.6g} s: shifted to 0")
        t = t - t[0]
    period = float(np.median(np.diff(t)))
    if abs(period - dt) > 1e-6 * dt:
        notes.append(f"sampled every {period:.6g} s, model grid dt = {dt:.6g} s: linearly interpolated"
                     + (" (the record is coarser than the grid)" if period > dt * (1 + 1e-6) else ""))
    n = int(np.floor(t[-1] / dt + 1e-9))
    if n < 2:
        raise RecordError(f"{path}: the record lasts {t[-1]:.6g} s, less than two grid steps of {dt:.6g} s")
    grid = np.arange(n + 1) * dt
    extra = [str(c) for c in frame.columns if c not in channels and c != time_column]
    if extra:
        notes.append(f"columns not mapped, ignored: {', '.join(extra)}")
    signals, columns = {}, {}
    for column, signal in channels.items():
        values = pd.to_numeric(frame[column], errors="coerce").to_numpy(float)
        bad = ~np.isfinite(values)
        if bad.all():
            raise RecordError(f"{path}: channel '{column}' ({signal}) has no numeric value")
        if signal in inputs and bad.any():
            longest = _longest_run(bad)
            if longest > MAX_INPUT_GAP:
                raise RecordError(f"{path}: input channel '{column}' ({signal}) has a gap of {longest} samples "
                                  f"(at most {MAX_INPUT_GAP} can be interpolated)")
            notes.append(f"input channel '{column}': {int(bad.sum())} missing sample(s) interpolated")
        signals[signal] = _resample(t, values, grid, fill=signal in inputs)
        columns[signal] = column
    return Record(path, grid, signals, columns, notes)


def _longest_run(mask: np.ndarray) -> int:
    padded = np.concatenate(([0], mask.astype(np.int8), [0]))
    edges = np.flatnonzero(np.diff(padded))
    return int((edges[1::2] - edges[::2]).max()) if len(edges) else 0


def _resample(t: np.ndarray, values: np.ndarray, grid: np.ndarray, fill: bool) -> np.ndarray:
    """Linear interpolation onto ``grid``; NaN samples are bridged (``fill``) or make their neighbourhood NaN."""
    good = np.isfinite(values)
    out = np.interp(grid, t[good], values[good])
    if not fill and not good.all():
        near = np.interp(grid, t, (~good).astype(float))  # > 0 next to a missing sample
        out[near > 0] = np.nan
    return out


def denoise(values: np.ndarray, dt: float, margin: float = 3.0) -> tuple[np.ndarray, float | None]:
    """A logged signal that drives a replay, with its measurement noise removed above its band.

    Noise on a driving signal passes through the model (errors in variables) and would favour effects that
    happen to filter it. The white-noise floor is that of :func:`_spectrum` (the upper half of the spectrum),
    the signal's band is where the PSD exceeds ten times that floor, and a zero-phase 4th-order Butterworth
    low-pass (scipy ``sosfiltfilt``) cuts at ``margin`` times the band's top (attenuation below 2e-4 inside
    the band). Returns the signal and the cut-off [Hz], or the signal unchanged and None when there is no
    noise floor (a noise-free record) or the band reaches 80 % of the Nyquist frequency.

    Where the spectrum averages few Welch segments, ten times the floor is not enough: a noise-only bin of
    one segment scatters as chi-square with 2 degrees of freedom and passes it with probability e^-10, one
    bin in 22 000, so a 6 s record (1200 samples, 600 bins) put 6 of 200 band tops far above the band. The
    bar is therefore the larger of ten times the floor and the level that all the noise bins together pass
    with probability :data:`BAND_FALSE_ALARM` (chi-square with 2 K degrees of freedom for K segments). It
    is above ten times only for records of one segment (fewer than 1.5 :data:`WELCH_SEGMENT` samples).
    """
    from scipy import stats

    nyquist = 0.5 / dt
    if len(values) < 64 or not np.all(np.isfinite(values)):
        return values, None
    f, psd, floor = _spectrum(values, dt)
    if floor <= 1e-12 * float(psd.max()):
        return values, None
    segment = min(len(values), WELCH_SEGMENT)
    dof = 2 * (1 + (len(values) - segment) // (segment - segment // 2))
    bar = max(10.0, float(stats.chi2.isf(BAND_FALSE_ALARM / len(psd), dof)) / dof)
    above = np.flatnonzero(psd > bar * floor)
    cutoff = margin * f[above[-1]] if len(above) else 0.8 * nyquist
    if cutoff >= 0.8 * nyquist:
        return values, None
    return lowpass(values, dt, float(cutoff)), float(cutoff)


def lowpass(values: np.ndarray, dt: float, cutoff: float) -> np.ndarray:
    """``values`` (sampled every ``dt`` s) through :func:`denoise`'s filter: a zero-phase 4th-order Butterworth
    low-pass at ``cutoff`` Hz (scipy ``sosfiltfilt``, padded by ten periods of the cut-off)."""
    from scipy import signal

    sos = signal.butter(4, cutoff, fs=1 / dt, output="sos")
    pad = min(len(values) - 1, int(10 / (cutoff * dt)))  # ten periods of the cut-off: no edge transient
    return signal.sosfiltfilt(sos, values, padlen=pad)


def _spectrum(values: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Welch PSD of the finite samples and its white-noise floor: the median of the mean PSDs of
    ``FLOOR_BANDS`` equal bands that split the upper half of the spectrum.

    The mean over a band, not the median of its bins: with few segments averaged, Welch estimates scatter like
    chi-square with few degrees of freedom, whose median is well below their mean. The median over the bands:
    a broadband signal whose content reaches into the upper half does not raise it. (The mean over the whole
    upper half put the noise of the Silverbox input, a multisine to 200 of 305 Hz, at 59 % of its RMS.)"""
    from scipy import signal

    v = values[np.isfinite(values)]
    f, psd = signal.welch(v, fs=1 / dt, nperseg=min(len(v), WELCH_SEGMENT))
    bands = [b for b in np.array_split(psd[f > 0.25 / dt], FLOOR_BANDS) if len(b)]
    return f, psd, float(np.median([b.mean() for b in bands]))


def noise_level(values: np.ndarray, dt: float) -> float:
    """Standard deviation of the white measurement noise of a logged signal whose content lies below half the
    Nyquist frequency: the PSD floor times the Nyquist bandwidth [signal unit] (0 for fewer than 64 samples)."""
    if np.isfinite(values).sum() < 64:
        return 0.0
    return float(np.sqrt(_spectrum(values, dt)[2] * 0.5 / dt))
