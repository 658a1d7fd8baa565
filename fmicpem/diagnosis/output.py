"""What a diagnosis reports: the localisation numbers ("where"), ``diagnosis.json``, the figures and
``report.html`` in the output folder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fmicpem.diagnosis import figures, localise
from fmicpem.diagnosis.records import Record, noise_level
from fmicpem.diagnosis.replay import Prediction, Replayer

EXCESS = 0.25  # a block "differs" when its residual's mean square exceeds the channel's noise variance by 25 %


def blocks(replayer: Replayer, record: Record, cut: Prediction) -> list[dict]:
    """Each compared signal of the cut replay, named by the block that produced it (the FMU for its outputs,
    the chain for a logged received value) with its gap and a verdict against the channel's noise level
    (:func:`~.records.noise_level`): "differs" when the residual's mean square exceeds the noise variance by
    more than ``EXCESS``, far beyond the sampling scatter of a noise variance over thousands of samples."""
    received = {r: ch.name for ch in replayer.cut_chains for r in ch.received}
    out = []
    for s in replayer.compared:
        gap = localise.channel_gap(record.time, record.signals[s], cut[s], s)
        noise = noise_level(record.signals[s], record.dt)
        ratio = gap["rms"] / noise if noise > 0 else float("inf")
        block = f"chain {received[s]}" if s in received else f"component {s.split('.')[0]}"
        out.append({"block": block, "kind": "chain" if s in received else "fmu", "signal": s,
                    "gamma2": gap["gamma2"], "phi": gap["phi"], "rms": gap["rms"], "noise": noise,
                    "rms_over_noise": ratio, "verdict": "differs" if ratio ** 2 > 1 + EXCESS else "matches"})
    return out


def _merged(replayer: Replayer, record: Record, cut: Prediction) -> dict[str, np.ndarray]:
    """Measured signals where logged, else the cut replay's (e.g. a physical force no sensor logs)."""
    return {**cut, **{s: v for s, v in record.signals.items()}}


def localisation(replayer: Replayer, record: Record, before: Prediction, cut: Prediction) -> dict:
    """The "where" part of diagnosis.json for one record (see docs/diagnosis.md)."""
    system = replayer.nominal
    signals = _merged(replayer, record, cut)
    port = lambda p: f"{p[0]}.{p[1]}"  # noqa: E731
    connections = [(c.name, port(c.start), port(c.end)) for c in system.connections]
    bonds = []
    for b in system.bonds:
        e, f = system.connection(b.effort[0]), system.connection(b.flow[0])
        bonds.append({"name": b.name, "effort": (port(e.start), port(e.end)), "flow": (port(f.start), port(f.end))})
    measured = {s: record.signals[s] for s in replayer.compared}
    model = {s: before[s] for s in replayer.compared}
    reference = record.signals[replayer.inputs[0]] if replayer.inputs else None
    spectra = {s: localise.spectrum_summary(localise.residual_spectrum(record.time, model[s] - measured[s],
                                                                       reference))
               for s in replayer.compared if np.isfinite(model[s]).all()}
    return {"channels": localise.channel_gaps(record.time, measured, model),
            "interfaces": localise.interface_residuals(record.time, signals, connections),
            "bonds": localise.bond_energy_errors(record.time, signals, bonds),
            "windows": localise.window_gaps(record.time, measured, model, width=record.duration / 10),
            "spectrum": spectra, "blocks": blocks(replayer, record, cut)}


def write_outputs(result, out: Path) -> dict[str, Path]:
    """diagnosis.json, the figures (PNG) and report.html in ``out``; returns the figure paths by name."""
    out.mkdir(parents=True, exist_ok=True)
    summary, rep = result.summary, result.replayer
    record = result.records[0]
    before = result.predictions[(record.key, "before")]
    after = result.predictions.get((record.key, "after"))
    measured = {s: record.signals[s] for s in rep.compared}
    paths = {"before_after": figures.plot_before_after(record.time, measured, before, after,
                                                      out / "before_after.png")}
    for v in result.records[1:]:
        paths[f"validation {v.name}"] = figures.plot_before_after(
            v.time, {s: v.signals[s] for s in rep.compared}, result.predictions[(v.key, "before")],
            result.predictions.get((v.key, "after")), out / f"validation_{Path(v.name).stem}.png")
    residual = {s: before[s] - measured[s] for s in rep.compared}
    spectra = {s: localise.residual_spectrum(record.time, r) for s, r in residual.items() if np.isfinite(r).all()}
    paths["residual"] = figures.plot_residual(record.time, residual, spectra, out / "residual.png")
    loc = summary.get("localisation", {})
    if loc.get("windows"):
        paths["windows"] = figures.plot_windows(loc["windows"], out / "windows.png")
    if loc.get("blocks"):
        paths["blocks"] = figures.plot_blocks(loc["blocks"], out / "blocks.png")
    if summary.get("candidates"):
        paths["ranking"] = figures.plot_ranking(summary["candidates"], out / "ranking.png",
                                                selected=summary.get("selected"))
    (out / "diagnosis.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    from fmicpem.diagnosis.report import write_report

    write_report(summary, paths, out / "report.html")
    return paths


def _json_default(value: object) -> object:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, (np.ndarray, tuple)):
        return list(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
