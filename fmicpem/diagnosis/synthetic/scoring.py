"""Scoring a diagnosis of a synthetic case against the effects withheld from it, and the suite's totals
against the issue's targets (:data:`TARGETS`)."""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from fmicpem.diagnosis.effects import Effect, Effects
from fmicpem.diagnosis.synthetic.cases import SyntheticCase
from fmicpem.diagnosis.synthetic.generator import describe
from fmicpem.study import load_study

TARGETS: dict[str, float] = {
    "effect_ok": 0.90,       # top-1 effect right, fraction of the cases with an effect
    "location_ok": 0.95,     # location right, fraction of the cases with an effect
    "parameter_ok": 1.0,     # every found effect's parameter error within PARAMETER_TOLERANCE (all cases)
    "gap_ok": 1.0,           # validation gap reduced by >= GAP_FRACTION of the true effect's (all cases)
    "null_ok": 1.0,          # the null case not flagged
}
"""The issue's targets for the suite's totals (fractions of the cases that pass each check)."""

GAP_FRACTION = 0.8  # the diagnosis must reach this fraction of the true effect's validation gap reduction


def parameter_tolerance(noise: float) -> float:
    """Largest relative parameter error a case may have: 10 % without noise, 20 % with it."""
    return 0.10 if noise == 0 else 0.20

# No-effect values of artefact parameters: a parameter error is measured against the deviation from them
# (a +5 % gain fitted as +4.5 % has a 10 % error, not 0.5 %); parameters without a finite identity value
# (natural frequency, damping ratio, rates) are measured against their true value.
IDENTITY: dict[tuple[str, str], float] = {
    ("gain", "factor"): 1.0, ("bias", "value"): 0.0, ("delay", "duration"): 0.0, ("noise", "variance"): 0.0,
    ("first_order", "time_constant"): 0.0, ("quantisation", "resolution"): 0.0, ("zoh", "period"): 0.0,
    ("signal_loss", "probability"): 0.0, ("drift", "std"): 0.0,
}


def _parameter_name(name: str, location: str) -> str:
    """"Sigma2.k" or "k" at "component:Sigma2" -> "k"."""
    prefix = location.partition(":")[2] + "."
    return name[len(prefix):] if name.startswith(prefix) else name


def _key(kind: str, location: str, names: Sequence[str] = ()) -> tuple[str, str]:
    """(effect, location) of a true or diagnosed effect; a parameter change is named by its parameters
    ("parameter:k"), so that a stiffness change is not the right effect for a damping mismatch."""
    if kind == "parameter":
        kind = "parameter:" + ",".join(sorted(_parameter_name(n, location) for n in names))
    return kind, location


def true_keys(case: SyntheticCase) -> list[tuple[str, str]]:
    """The (effect, location) key of each effect withheld in ``case`` (see :func:`_key`)."""
    return [_key(e.kind, e.location, list(e.params)) for e in case.effects.items]


def _found_keys(items: Sequence[Mapping]) -> list[tuple[str, str]]:
    return [_key(str(i.get("effect")), str(i.get("location")), list(i.get("parameters") or {})) for i in items]


def _label(kind: str, location: str) -> str:
    return f"{kind} at {location}"


@functools.lru_cache(maxsize=64)
def _fmu_default(study_path: str, component: str, variable: str) -> float | None:
    from fmicpem.fmu.instance import read_description

    study = load_study(study_path)
    value = study.system.component(component).parameters.get(variable)
    if isinstance(value, (int, float)):
        return float(value)
    for v in read_description(study.system.fmu_path(component)).modelVariables:
        if v.name == variable and v.start is not None:
            return float(v.start)
    return None


def _reference(case: SyntheticCase, effect: Effect, name: str, true: float) -> float:
    """The scale of the parameter error of ``name``: |true - no-effect value| (or |true| without one)."""
    if effect.kind == "parameter":
        identity = _fmu_default(str(case.study), effect.target, name)
    else:
        identity = IDENTITY.get((effect.kind, name))
    scale = abs(true - identity) if identity is not None else abs(true)
    return scale if scale > 0 else max(abs(true), 1e-300)


def _reduction(values: object) -> float:
    """The mean of a {record: reduction} mapping, or a number; NaN if absent."""
    if isinstance(values, Mapping):
        numbers = [float(v) for v in values.values() if v is not None]
        return float(np.mean(numbers)) if numbers else math.nan
    return math.nan if values is None else float(values)


def _diagnosed(case: SyntheticCase, selected: Sequence[Mapping], truth: Mapping[tuple[str, str], Mapping[str, float]]
               ) -> Iterator[tuple[Effect, str, float, Mapping | float | None]]:
    """Per parameter of each true effect of ``case`` (its parameters, or those in ``truth`` for the effects it
    names): (the effect, the parameter's name, its true value, the diagnosed entry of the ``selected`` effect
    that matches it, {"value", "low", "high"} or a number; None when the effect or the parameter was not
    found)."""
    found = _found_keys(selected)
    for effect, key in zip(case.effects.items, true_keys(case)):
        match = next((item for item, k in zip(selected, found) if k == key), None)
        fitted = {} if match is None else {_parameter_name(n, effect.location): v
                                           for n, v in (match.get("parameters") or {}).items()}
        for name, true in truth.get(key, effect.params).items():
            yield effect, name, float(true), fitted.get(name)


def _largest_error(case: SyntheticCase, selected: Sequence[Mapping],
                   truth: Mapping[tuple[str, str], Mapping[str, float]]) -> float:
    """The largest relative parameter error of the diagnosed ``selected`` effects against the true effects of
    ``case`` (their parameters, or those in ``truth`` for the effects it names); NaN if one was not found."""
    errors = []
    for effect, name, true, entry in _diagnosed(case, selected, truth):
        value = entry.get("value") if isinstance(entry, Mapping) else entry
        errors.append(math.nan if value is None else abs(float(value) - true) / _reference(case, effect, name, true))
    return math.nan if any(math.isnan(e) for e in errors) else max(errors)


def _within_intervals(case: SyntheticCase, selected: Sequence[Mapping]) -> bool | None:
    """Whether every true parameter of ``case`` lies within the 95 % interval the diagnosis reports for it;
    None when an effect, a parameter or an interval is missing (a candidate reported without intervals)."""
    held = []
    for _, _, true, entry in _diagnosed(case, selected, {}):
        low, high = (entry.get("low"), entry.get("high")) if isinstance(entry, Mapping) else (None, None)
        if low is None or high is None or not (math.isfinite(low) and math.isfinite(high)):
            return None
        held.append(low <= true <= high)
    return all(held) if held else None


def score_case(case: SyntheticCase, diagnosis: Mapping, true_gap: Mapping,
               realised: Mapping[tuple[str, str], Mapping[str, float]] | None = None) -> dict:
    """Score one diagnosis of ``case`` against the withheld effects.

    diagnosis: the summary of :func:`fmicpem.diagnosis.engine.diagnose` (uses "significant", "verdict",
    "selected" [{"effect", "location", "parameters": {name: {"value", ...}}}], "ambiguous"
    [{"candidates": ["KIND at LOCATION", ...]}] and "gap_reduction": {"validation": {record: fraction}});
    true_gap: what the true effects achieve, {"validation": fraction of the validation gap removed,
    "calibration": ...} (:func:`true_gap`).

    Returns a row: ``effect_ok`` (the first len(effects) selected effects are the injected kinds, a parameter
    change naming the right parameter), ``location_ok`` (their locations are right), ``ambiguous_ok``
    (effects right, or each true effect not found was reported as indistinguishable from one chosen instead),
    ``parameter_error`` (largest relative error of the true effects' parameters, against the deviation from
    the no-effect value, see :data:`IDENTITY`; NaN when the effect was not found), ``parameter_ok``,
    ``realised_error`` (the same with a random effect's parameters replaced by what its realisation holds,
    ``realised``: :func:`realised_parameters`; the diagnosis's own share of the error, reported beside
    ``parameter_error``, which alone decides ``parameter_ok``), ``interval_ok`` (every true parameter within
    the 95 % interval the diagnosis reports for it; None without intervals; reported, not a target),
    ``gap_reduction`` / ``true_gap_reduction`` (validation), ``gap_ratio`` and ``gap_ok`` (at least
    :data:`GAP_FRACTION` of the true reduction; if the true effect does not reduce the gap, no worse than
    it), ``null_ok`` (null case: not flagged). Checks that do not apply are None.
    """
    selected = list(diagnosis.get("selected") or [])
    significant = bool(diagnosis.get("significant"))
    injected = true_keys(case)
    found = _found_keys(selected)
    row: dict = {
        "system": case.system, "case": case.name, "noise": case.noise,
        "injected": describe(case.effects),
        "found": " + ".join(_label(*k) for k in found) or "-",
        "significant": significant, "verdict": str(diagnosis.get("verdict", "")),
        "effect_ok": None, "location_ok": None, "ambiguous_ok": None, "parameter_error": math.nan,
        "realised_error": math.nan, "parameter_ok": None, "interval_ok": None, "gap_reduction": math.nan,
        "true_gap_reduction": math.nan,
        "gap_ratio": math.nan, "gap_ok": None, "null_ok": None, "extra_effects": max(0, len(found) - len(injected)),
    }
    if case.null:
        row["null_ok"] = not significant
        return row
    head = found[:len(injected)]
    row["effect_ok"] = sorted(k for k, _ in head) == sorted(k for k, _ in injected)
    row["location_ok"] = sorted(loc for _, loc in head) == sorted(loc for _, loc in injected)
    ambiguous = [set(a.get("candidates", [])) for a in diagnosis.get("ambiguous") or []]

    def said(true: tuple[str, str], other: tuple[str, str]) -> bool:  # reported as indistinguishable
        labels = {_label(true[0].partition(":")[0], true[1]), _label(other[0].partition(":")[0], other[1])}
        return any(labels <= a for a in ambiguous)

    missing, extra = [k for k in injected if k not in head], [k for k in head if k not in injected]
    row["ambiguous_ok"] = row["effect_ok"] or (bool(missing) and len(missing) == len(extra) and all(
        any(said(t, f) for f in extra) for t in missing))

    row["parameter_error"] = _largest_error(case, selected, {})
    row["realised_error"] = _largest_error(case, selected, realised or {})
    row["parameter_ok"] = (not math.isnan(row["parameter_error"])
                           and row["parameter_error"] <= parameter_tolerance(case.noise))
    row["interval_ok"] = _within_intervals(case, selected)

    reduction = _reduction((diagnosis.get("gap_reduction") or {}).get("validation")) if significant else 0.0
    true_reduction = _reduction(true_gap.get("validation"))
    row["gap_reduction"], row["true_gap_reduction"] = reduction, true_reduction
    if not math.isnan(true_reduction):
        if true_reduction > 0:
            row["gap_ratio"] = reduction / true_reduction
            row["gap_ok"] = bool(reduction >= GAP_FRACTION * true_reduction)
        else:
            row["gap_ok"] = bool(reduction >= true_reduction)
    return row


def true_gap(case: SyntheticCase, calibration: Path, validation: Path) -> dict:
    """What the injected effects achieve: {"calibration" | "validation": fraction of the gap (mean gamma^2 of
    the compared signals, :func:`fmicpem.diagnosis.engine.gap_with`) removed by the model with the true
    effects, "before" / "after": the totals on the validation record}. Random effects are simulated with the
    study's seed, not the record's realisation, so they may remove little (or a negative amount)."""
    from fmicpem.diagnosis.engine import gap_with

    study = case.load_study()
    out: dict = {}
    for label, path in (("calibration", calibration), ("validation", validation)):
        before = gap_with(study, path, Effects())["total"]
        after = gap_with(study, path, case.effects)["total"] if not case.null else before
        out[label] = 1 - after / before if before > 0 else 0.0
        if label == "validation":
            out["before"], out["after"] = before, after
    return out



def suite_totals(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per noise level (and "all"): the fraction of cases passing each check of :data:`TARGETS`, the
    largest parameter error, the smallest gap ratio, and whether every target is met ("targets_met")."""
    out = []
    levels = sorted(rows["noise"].unique())
    for level in [*levels, "all"]:
        part = rows if level == "all" else rows[rows["noise"] == level]
        total = {"system": "all", "case": "TOTAL", "noise": level}
        met = True
        for check, target in TARGETS.items():
            values = part[check].dropna()
            if check == "parameter_ok":  # only where the effect was found
                values = part.loc[part["effect_ok"] == True, check].dropna()  # noqa: E712
            rate = float(values.astype(bool).mean()) if len(values) else math.nan
            total[check] = rate
            met &= bool(len(values) == 0 or rate >= target - 1e-12)
        total["parameter_error"] = float(part["parameter_error"].max()) if part["parameter_error"].notna().any() \
            else math.nan
        total["gap_ratio"] = float(part["gap_ratio"].min()) if part["gap_ratio"].notna().any() else math.nan
        held = part["interval_ok"].dropna() if "interval_ok" in part else pd.Series(dtype=bool)
        total["interval_ok"] = float(held.astype(bool).mean()) if len(held) else math.nan  # not a target
        total["targets_met"] = met
        out.append(total)
    return pd.DataFrame(out)
