"""Figures (PNG) of a sim-to-real gap diagnosis: measured vs model, residuals in time and frequency, the gap in
time windows, the candidate ranking and the per-block replay gaps.

Each function writes one PNG (matplotlib, Agg backend, through the helpers of :mod:`fmicpem.analysis.report`)
and returns its path. Inputs are the arrays and dicts of :mod:`fmicpem.diagnosis.localise` and the entries of
``diagnosis.json``; ``None`` (an undefined value) is drawn as a gap. ``units`` maps a signal to its unit
(e.g. {"Sigma2.v": "m/s"}) for the axis labels; without one a label reads "[signal unit]".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from fmicpem.analysis.report import _plt, _save

_VERDICT_COLOURS = {"matches": "tab:green", "differs": "tab:red"}


def _unit(name: str, units: Mapping[str, str] | None) -> str:
    return (units or {}).get(name) or "signal unit"


def _values(values: Sequence) -> np.ndarray:
    """A float array with ``None`` as NaN."""
    return np.array([np.nan if v is None else v for v in values], float)


def _target(path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _empty(path: Path, title: str, text: str) -> Path:
    """A small figure that says there is nothing to draw."""
    fig, ax = _plt().subplots(figsize=(6, 1.6))
    ax.axis("off")
    ax.set_title(title)
    ax.text(0.5, 0.4, text, ha="center", va="center")
    return _save(fig, path)


# ---------------------------------------------------------------------------------------------------- time series

def _traces(ax, time: np.ndarray, name: str, measured, before, after, units) -> None:  # noqa: ANN001
    ax.plot(time, measured[name], "k", lw=1.2, label="measured")
    ax.plot(time, before[name], color="tab:orange", lw=0.9, ls="--", label="model before")
    if after is not None and name in after:
        ax.plot(time, after[name], color="tab:blue", lw=0.9, label="model after")
    ax.set_ylabel(f"{name} [{_unit(name, units)}]")


def plot_before_after(time: np.ndarray, measured: Mapping[str, np.ndarray], before: Mapping[str, np.ndarray],
                      after: Mapping[str, np.ndarray] | None, path: str | Path,
                      zoom: tuple[float, float] | None = None, units: Mapping[str, str] | None = None) -> Path:
    """One row per signal in ``measured`` and ``before``: the measured record, the model before and (unless
    ``after`` is None) after adding the selected effects; with ``zoom`` = (t0, t1) [s] a second column
    shows that interval."""
    path = _target(path)
    names = [n for n in measured if n in before]
    if not names:
        raise ValueError("plot_before_after: no signal is both measured and simulated")
    plt = _plt()
    cols = 2 if zoom else 1
    fig, axes = plt.subplots(len(names), cols, figsize=(10 if zoom else 9, 2.6 * len(names) + 0.6), squeeze=False)
    t = np.asarray(time, float)
    for row, name in zip(axes, names):
        for col, ax in enumerate(row):
            _traces(ax, t, name, measured, before, after, units)
            if col:
                ax.set_xlim(*zoom)
                ax.set_title(f"{name}, {zoom[0]:g}-{zoom[1]:g} s")
            else:
                ax.set_title(name)
    axes[0, -1].legend(fontsize=8, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle("measured record and model, before and after the selected effects")
    return _save(fig, path)


# ---------------------------------------------------------------------------------------------------- residuals

def _spectrum_panel(ax, name: str, spectrum: Mapping | None, units) -> None:  # noqa: ANN001
    if not spectrum or "frequency" not in spectrum or "psd" not in spectrum:
        ax.axis("off")
        ax.text(0.5, 0.5, "no spectrum", ha="center", va="center")
        return
    f, p = np.asarray(spectrum["frequency"], float), np.asarray(spectrum["psd"], float)
    ax.semilogy(f[p > 0], p[p > 0], lw=0.9)
    if spectrum.get("band"):
        ax.axvspan(*spectrum["band"], color="tab:orange", alpha=0.2,
                   label=f"{100 * spectrum.get('fraction', 0.8):.0f} % of the power")
    if spectrum.get("peak_frequency") is not None:
        ax.axvline(spectrum["peak_frequency"], color="tab:red", lw=0.8,
                   label=f"peak {spectrum['peak_frequency']:.3g} Hz")
    coherence = spectrum.get("coherence")
    ax.set_title(f"PSD of the residual of {name}" + ("" if coherence is None else f", coherence {coherence:.2f}"))
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(f"PSD [({_unit(name, units)})²/Hz]")
    ax.legend(fontsize=8, loc="upper right")


def plot_residual(time: np.ndarray, residuals: Mapping[str, np.ndarray], spectra: Mapping[str, Mapping],
                  path: str | Path, units: Mapping[str, str] | None = None) -> Path:
    """One row per residual (simulated - measured): the residual in time and its Welch PSD
    (:func:`~fmicpem.diagnosis.localise.residual_spectrum`, with its peak and 80 % band) when ``spectra`` has it."""
    path = _target(path)
    if not residuals:
        return _empty(path, "residuals", "no residual")
    fig, axes = _plt().subplots(len(residuals), 2, figsize=(11, 2.8 * len(residuals)), squeeze=False)
    for (a, b), (name, r) in zip(axes, residuals.items()):
        a.plot(time, r, lw=0.8)
        a.axhline(0, color="k", lw=0.5)
        a.set_title(f"residual of {name} (model - measured)")
        a.set_xlabel("time [s]")
        a.set_ylabel(f"{name} [{_unit(name, units)}]")
        _spectrum_panel(b, name, spectra.get(name), units)
    return _save(fig, path)


# ---------------------------------------------------------------------------------------------------- windows

def plot_windows(windows: Mapping, path: str | Path) -> Path:
    """gamma^2 per signal in each sliding window (:func:`~fmicpem.diagnosis.localise.window_gaps`), drawn at the
    window's centre, and the worst window shaded."""
    path = _target(path)
    starts = np.asarray(windows.get("start", []), float)
    if not starts.size or not windows.get("gamma2"):
        return _empty(path, "gap in time windows", "no window")
    width = float(windows["width"])
    fig, ax = _plt().subplots(figsize=(9, 3.4))
    for name, values in windows["gamma2"].items():
        ax.plot(starts + width / 2, _values(values), "o-", ms=3, lw=0.9, label=name)
    worst = windows.get("worst")
    if worst:
        ax.axvspan(worst["start"], worst["start"] + width, color="tab:red", alpha=0.12, label="largest gap")
    finite = np.concatenate([_values(v) for v in windows["gamma2"].values()])
    finite = finite[np.isfinite(finite)]
    if finite.size and finite.min() > 0 and finite.max() > 10 * finite.min():
        ax.set_yscale("log")
    ax.set_xlabel("window centre [s]")
    ax.set_ylabel("γ² in the window [-]")
    ax.set_title(f"gap in sliding windows of {width:g} s (normalised by the {windows.get('normalise', 'window')})")
    ax.legend(fontsize=8)
    return _save(fig, path)


# ---------------------------------------------------------------------------------------------------- candidates

def _name(candidate: Mapping) -> str:
    return f"{candidate.get('effect', '?')} @ {candidate.get('location', '?')}"


def _ranked(candidates: Sequence[Mapping], top: int) -> list[Mapping]:
    """The ``top`` first candidates by rank (those without one last, in their order)."""
    order = sorted(range(len(candidates)), key=lambda i: (candidates[i].get("rank") is None,
                                                          candidates[i].get("rank") or 0, i))
    return [candidates[i] for i in order[:top]]


def plot_ranking(candidates: Sequence[Mapping], path: str | Path, top: int = 15,
                 selected: Sequence[Mapping] | None = None) -> Path:
    """Horizontal bars of the ``top`` candidates by rank (rank 1 on top): delta BIC and the fraction of the
    calibration gap each removes (and of the validation gap when known); ``selected`` ones in red."""
    path = _target(path)
    shown = _ranked(candidates, top)
    if not shown:
        return _empty(path, "candidate ranking", "no candidate")
    chosen = {_name(c) for c in selected or ()}
    labels = [_name(c) for c in shown]
    colours = ["tab:red" if n in chosen else "tab:blue" for n in labels]
    y = np.arange(len(shown))
    fig, (a, b) = _plt().subplots(1, 2, figsize=(12, 0.38 * len(shown) + 1.6), sharey=True)
    a.barh(y, _values([c.get("delta_bic") for c in shown]), color=colours)
    a.axvline(0, color="k", lw=0.6)
    a.set_yticks(y, labels, fontsize=8)
    a.invert_yaxis()
    a.set_xlabel("ΔBIC [-]")
    a.set_title("information criterion")
    b.barh(y - 0.2, 100 * _values([c.get("gap_removed") for c in shown]), 0.4, color=colours, label="calibration")
    b.barh(y + 0.2, 100 * _values([c.get("validation_gap_removed") for c in shown]), 0.4, color="tab:gray",
           label="validation")
    b.axvline(0, color="k", lw=0.6)
    b.set_xlabel("gap removed [%]")
    b.set_title("share of the gap removed")
    b.legend(fontsize=8, loc="lower right")
    note = " (selected in red)" if chosen else ""
    fig.suptitle(f"candidate effects, best {len(shown)} of {len(candidates)}{note}")
    return _save(fig, path)


# ---------------------------------------------------------------------------------------------------- blocks

def plot_blocks(blocks: Sequence[Mapping], path: str | Path) -> Path:
    """gamma^2 (log scale) of each open-loop block replay against the measured output, one bar per block and
    signal, green where the block matches its measurement and red where it differs."""
    path = _target(path)
    if not blocks:
        return _empty(path, "block replays", "no block replay")
    labels = [f"{b.get('block', '?')}: {b.get('signal', '?')}" for b in blocks]
    gammas = _values([b.get("gamma2") for b in blocks])
    colours = [_VERDICT_COLOURS.get(b.get("verdict"), "tab:gray") for b in blocks]
    y = np.arange(len(blocks))
    fig, ax = _plt().subplots(figsize=(9, 0.42 * len(blocks) + 1.4))
    ax.barh(y, np.where(gammas > 0, gammas, np.nan), color=colours)
    ax.set_yticks(y, labels, fontsize=8)
    ax.invert_yaxis()
    if np.any(gammas > 0):
        ax.set_xscale("log")
    for k, (b, g) in enumerate(zip(blocks, gammas)):
        if b.get("phi") is not None and g > 0:
            ax.annotate(f"φ = {b['phi']:.2f}", (g, k), xytext=(4, 0), textcoords="offset points", va="center",
                        fontsize=7)
    ax.margins(x=0.15)
    ax.set_xlabel("γ² of the replayed output against its measurement [-]")
    ax.set_title("which block: open-loop replays with measured inputs (green matches, red differs)")
    return _save(fig, path)
