"""One self-contained HTML page (figures embedded as data URIs) presenting a ``diagnosis.json``.

Sections, each left out when its part of the diagnosis is missing: the verdict; the gap before and after on the
calibration record and on each validation record, and its reduction; the selected effects and the ambiguities;
the ranked candidates; the localisation (channels, interfaces, power bonds, time windows, spectra, block
replays); the figures; the timings; the whole ``diagnosis.json``. Same page style as the fidelity report of
:mod:`fmicpem.analysis.report`. Undefined numbers (None, NaN) are shown as a dash.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

_DASH = "–"
_MIME = {".png": "image/png", ".svg": "image/svg+xml", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}


# ---------------------------------------------------------------------------------------------------- formatting

def _number(x: object, digits: int = 4) -> str:
    """A number with ``digits`` significant digits, a dash when undefined; other values as text."""
    if x is None:
        return _DASH
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        return f"{x:.{digits}g}" if np.isfinite(x) else _DASH
    return str(x)


def _percent(x: float | None) -> str:
    """A fraction as a percentage, a dash when undefined."""
    return _DASH if x is None or not np.isfinite(x) else f"{100 * x:.1f} %"


def _interval(pair: Sequence | None, digits: int = 3) -> str:
    return _DASH if not pair else f"[{_number(pair[0], digits)}, {_number(pair[1], digits)}]"


def _table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """An HTML table; every cell is escaped text."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table border=1 cellpadding=4 style='border-collapse:collapse'><tr>{head}</tr>{body}</table>"


def _section(title: str, content: str, level: int = 2) -> str:
    return f"<h{level}>{html.escape(title)}</h{level}>{content}" if content else ""


def _candidate_name(candidate: Mapping) -> str:
    return f"{candidate.get('effect', '?')} @ {candidate.get('location', '?')}"


def parameters_text(parameters: Mapping | None) -> str:
    """``name = value [low, high]`` for each fitted parameter of a ``diagnosis.json`` candidate (4 significant
    digits), and the bias removed from it if any (the report's and the CLI's line)."""
    def one(name: str, p: object) -> str:
        if not isinstance(p, Mapping):
            return f"{name} = {_number(p)}"
        bounds = [p.get("low"), p.get("high")]
        removed = f" (bias {_number(p['bias'])} removed)" if p.get("bias") else ""
        return (f"{name} = {_number(p.get('value'))}"
                + ("" if bounds == [None, None] else f" {_interval(bounds, 4)}") + removed)

    return "; ".join(one(name, p) for name, p in (parameters or {}).items())


# ---------------------------------------------------------------------------------------------------- sections

def _header(d: Mapping) -> str:
    items = [("study", d.get("study")), ("measured record", d.get("measured")),
             ("validation records", ", ".join(map(str, d.get("validate") or [])) or None)]
    facts = "".join(f"<li>{html.escape(k)}: <code>{html.escape(str(v))}</code></li>" for k, v in items if v)
    verdict = html.escape(str(d.get("verdict", "no verdict")))
    significant = d.get("significant")
    flag = "" if significant is None else f" <i>(significant gap: {'yes' if significant else 'no'})</i>"
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in d.get("notes") or [])
    notes = f"<p>Notes:</p><ul>{notes}</ul>" if notes else ""
    return f"<ul>{facts}</ul><p style='font-size:1.2em'><b>Verdict:</b> {verdict}{flag}</p>{notes}"


def _gap_rows(before: Mapping, after: Mapping) -> list[list[str]]:
    rows = []
    for name in list(before) + [n for n in after if n not in before]:
        b, a = before.get(name, {}), after.get(name, {})
        rows.append([name, _number(b.get("gamma2")), _number(b.get("phi"), 3), _percent(b.get("nrmse")),
                     _number(b.get("rms")), _number(a.get("gamma2")), _number(a.get("phi"), 3),
                     _percent(a.get("nrmse"))])
    return rows


_GAP_HEADERS = ["signal", "γ² before", "φ before", "NRMSE before", "RMS before", "γ² after", "φ after",
                "NRMSE after"]


def _gaps(d: Mapping) -> str:
    after = d.get("gap_after") or {}
    before = d.get("gap_before") or {}
    parts = []
    calibration = after.get("calibration") or {}
    if before or calibration:
        parts.append(_section("Calibration record", _table(_GAP_HEADERS, _gap_rows(before, calibration)), 3))
    for file, gaps in (after.get("validation") or {}).items():
        parts.append(_section(f"Validation record {file} (after)", _table(
            ["signal", "γ²", "φ", "NRMSE", "RMS"],
            [[n, _number(g.get("gamma2")), _number(g.get("phi"), 3), _percent(g.get("nrmse")), _number(g.get("rms"))]
             for n, g in gaps.items()]), 3))
    return _section("Gap before and after", "".join(parts) + _reduction(d.get("gap_reduction")))


def _reduction(reduction: Mapping | None) -> str:
    if not reduction:
        return ""
    intervals = reduction.get("interval") or {}

    def row(label: str, value: float | None, pair: Sequence | None) -> list[str]:
        return [label, _percent(value), _DASH if not pair else f"[{_percent(pair[0])}, {_percent(pair[1])}]"]

    rows = [row("calibration", reduction.get("calibration"), intervals.get("calibration"))]
    if "held_out_window" in reduction:
        rows.append(row("held-out window of the calibration record", reduction["held_out_window"],
                        intervals.get("held_out_window")))
    rows += [row(f"validation {f}", v, (intervals.get("validation") or {}).get(f))
             for f, v in (reduction.get("validation") or {}).items()]
    note = ("<p>95 % intervals: the uncertainty of the fitted parameters (as wide as their intervals: the "
            "wider of the least-squares one and their spread over measurement noise) carried to the reduction "
            "on the records as measured (bootstrap, docs/diagnosis.md).</p>" if intervals else "")
    return _section("Gap reduction", _table(["record", "share of the gap removed", "95 % interval"], rows) + note, 3)


_CANDIDATE_HEADERS = ["rank", "effect", "location", "fitted parameters [interval]", "score", "ΔBIC",
                      "gap removed", "validation gap removed", "note"]


_INTERVALS_CAVEAT = ("<p>Intervals are 95 %. The selected effects fitted by least squares (all but a drift and a "
                     "signal loss) are refitted, to first order, on records their own model makes with new "
                     "measurement noise on every logged channel, the inputs too (a parametric bootstrap; "
                     "docs/diagnosis.md). A smooth effect's value is corrected for the mean of those refits (the "
                     "bias the diagnosis itself leaves, given as 'bias'), and its interval is the wider of the "
                     "least-squares one and their spread. The other candidates' least-squares intervals leave "
                     "out the inputs' noise and are too narrow on noisy records (1.7 to 6.4 times, measured).</p>")


def _candidate_rows(candidates: Sequence[Mapping]) -> list[list[str]]:
    return [[_number(c.get("rank")), c.get("effect", "?"), c.get("location", "?"), parameters_text(c.get("parameters")),
             _number(c.get("score")), _number(c.get("delta_bic")), _percent(c.get("gap_removed")),
             _percent(c.get("validation_gap_removed")), c.get("note", "")] for c in candidates]


def _candidates(d: Mapping) -> str:
    selected = d.get("selected") or []
    chosen = (_table(_CANDIDATE_HEADERS, _candidate_rows(selected)) + _INTERVALS_CAVEAT if selected
              else "<p>No effect selected.</p>")
    ambiguous = "".join(f"<li>{html.escape(' vs '.join(map(str, a.get('candidates', []))))}: "
                        f"{html.escape(str(a.get('reason', '')))}</li>" for a in d.get("ambiguous") or [])
    ranked = sorted(d.get("candidates") or [], key=lambda c: (c.get("rank") is None, c.get("rank") or 0))
    refused = "".join(f"<li>{html.escape(str(r.get('label', '?')))}: {html.escape(str(r.get('reason', '')))}</li>"
                      for r in d.get("refused") or [])
    refused = (f"<p>Refused because the closed-loop replay does not confirm them:</p><ul>{refused}</ul>"
               if refused else "")
    return (_section("Selected effects", chosen + _pruned(d) + refused)
            + _section("Ambiguities", f"<ul>{ambiguous}</ul>" if ambiguous else "")
            + _section("Candidates", _table(_CANDIDATE_HEADERS, _candidate_rows(ranked)) if ranked else ""))


def _pruned(d: Mapping) -> str:
    """The forward selection and the effects backward elimination removed from it, one line each."""
    pruned = d.get("pruned") or []
    if not pruned:
        return ""
    items = "".join(f"<li>{html.escape(str(p.get('label', '?')))}: {html.escape(str(p.get('reason', '')))}</li>"
                    for p in pruned)
    forward = html.escape(" + ".join(map(str, d.get("forward") or [])))
    return (f"<p>Forward selection: {forward}. Backward elimination removed the effects below; the ones "
            f"above are ranked by their own contribution (ΔBIC of the set with the effect against the set "
            f"without it):</p><ul>{items}</ul>")


def _localisation(loc: Mapping | None) -> str:
    if not loc:
        return ""
    parts = [
        _section("Channels", _table(["signal", "γ²", "φ", "RMS", "NRMSE"], [
            [n, _number(g.get("gamma2")), _number(g.get("phi"), 3), _number(g.get("rms")), _percent(g.get("nrmse"))]
            for n, g in (loc.get("channels") or {}).items()]) if loc.get("channels") else "", 3),
        _section("Interfaces (received - sent)", _table(
            ["connection", "sent", "received", "RMS", "relative", "bias", "gain", "correlation", "lag [s]"],
            [[i.get("connection"), i.get("sent"), i.get("received"), _number(i.get("rms")), _percent(i.get("relative")),
              _number(i.get("bias")), _number(i.get("gain")), _number(i.get("correlation")), _number(i.get("lag"))]
             for i in loc.get("interfaces") or []]) if loc.get("interfaces") else "", 3),
        _section("Power bonds", _bonds(loc.get("bonds") or []), 3),
        _section("Time windows", _windows(loc.get("windows")), 3),
        _section("Residual spectra", _table(["signal", "peak [Hz]", "band [Hz]", "coherence with the excitation"], [
            [n, _number(s.get("peak_frequency")), _interval(s.get("band")), _number(s.get("coherence"), 3)]
            for n, s in (loc.get("spectrum") or {}).items()]) if loc.get("spectrum") else "", 3),
        _section("Block replays", _table(["block", "kind", "signal", "γ²", "φ", "verdict"], [
            [b.get("block"), b.get("kind"), b.get("signal"), _number(b.get("gamma2")), _number(b.get("phi"), 3),
             b.get("verdict", "")] for b in loc.get("blocks") or []]) if loc.get("blocks") else "", 3),
    ]
    return _section("Where the gap lies", "".join(parts))


def _bonds(bonds: Sequence[Mapping]) -> str:
    if not bonds:
        return ""
    rows = [[b.get("name"), "missing: " + ", ".join(b["missing"]), "", "", "", ""] if b.get("missing") else
            [b.get("name"), _number(b.get("energy_error")), _percent(b.get("relative")),
             _number(b.get("rms_power_mismatch")), _number(b.get("gamma2")), _number(b.get("phi"), 3)] for b in bonds]
    return _table(["bond", "energy error [J]", "relative", "RMS power mismatch [W]", "γ²", "φ"], rows)


def _windows(windows: Mapping | None) -> str:
    if not windows or not windows.get("start"):
        return ""
    worst = windows.get("worst")
    where = ""
    if worst:
        end = worst["start"] + windows["width"]
        where = (f" The largest gap is on {worst['signal']} in [{worst['start']:g}, {end:g}] s "
                 f"(γ² = {_number(worst['gamma2'])}).")
    normalise = windows.get("normalise", "window")
    return (f"<p>{len(windows['start'])} windows of {_number(windows.get('width'))} s, every "
            f"{_number(windows.get('step'))} s, normalised by the {html.escape(str(normalise))}."
            f"{html.escape(where)}</p>")


def _figures(figures: Mapping[str, Path]) -> str:
    out = []
    for caption, file in figures.items():
        file = Path(file)
        if not file.is_file():
            out.append(f"<p><i>figure {html.escape(caption)} missing ({html.escape(file.name)})</i></p>")
            continue
        data = base64.b64encode(file.read_bytes()).decode("ascii")
        mime = _MIME.get(file.suffix.lower(), "image/png")
        out.append(f"<figure><img src='data:{mime};base64,{data}' alt='{html.escape(caption)}' style='max-width:100%'>"
                   f"<figcaption>{html.escape(caption)}</figcaption></figure>")
    return _section("Figures", "".join(out))


def _timings(timings: Mapping | None) -> str:
    rows = [[k, _number(v, 3)] for k, v in (timings or {}).items()]
    return _section("Timings", _table(["step", "wall time [s]"], rows) if rows else "")


def _json(d: Mapping) -> str:
    text = json.dumps(d, indent=2, default=lambda x: x.tolist() if isinstance(x, np.ndarray) else str(x))
    return f"<details><summary>diagnosis.json</summary><pre>{html.escape(text)}</pre></details>"


# ---------------------------------------------------------------------------------------------------- page

def write_report(diagnosis: Mapping, figures: Mapping[str, Path], path: str | Path) -> Path:
    """Write ``diagnosis`` (the content of ``diagnosis.json``) and the ``figures`` (caption -> PNG file, embedded)
    as one HTML page at ``path``; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    title = html.escape(str(diagnosis.get("study", "")))
    body = (_header(diagnosis) + _gaps(diagnosis) + _candidates(diagnosis)
            + _localisation(diagnosis.get("localisation")) + _figures(figures) + _timings(diagnosis.get("timings"))
            + _json(diagnosis))
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>fmicpem diagnosis: {title}</title></head>"
            f"<body style='font-family:sans-serif;max-width:1100px;margin:auto'><h1>Sim-to-real gap diagnosis</h1>"
            f"{body}</body></html>")
    path.write_text(page, encoding="utf-8")
    return path
