"""``summary.json`` of a fidelity analysis: numbers a person or a script reads back."""

from __future__ import annotations

from collections import Counter

import numpy as np

from fmicpem.analysis.values import indicator_values
from fmicpem.execution.store import UNRECORDED
from fmicpem.study import Study
from fmicpem.uq.akmcs import clopper_pearson
from fmicpem.uq.limit_state import LimitState


def _round(x: float, digits: int = 6) -> float | None:
    return (None if x is None or not np.isfinite(x)
            else float(np.format_float_positional(x, digits, fractional=False, trim="-")))


def _pce(result, names: list[str]) -> dict:  # noqa: ANN001
    second = result.second_order
    return {
        "N": result.n, "degree": result.degree, "terms": result.n_terms, "loo_error": _round(result.loo_error),
        "mean": _round(result.mean), "std": _round(result.std),
        "first_order": {n: _round(v) for n, v in zip(names, result.first_order)},
        "total_order": {n: _round(v) for n, v in zip(names, result.total_order)},
        "second_order": {f"{names[i]}*{names[j]}": _round(second[i, j])
                         for i in range(len(names)) for j in range(i + 1, len(names))},
        "moments_check": {"consistent": bool(result.moments.consistent), "message": result.moments.message,
                          "sample_mean": _round(result.moments.sample_mean),
                          "sample_std": _round(float(np.sqrt(result.moments.sample_variance)))},
    }


def _code_versions(rows: list[dict]) -> dict[str, int]:
    """Runs per code fingerprint (``UNRECORDED`` for runs stored before fingerprints were kept)."""
    counts = Counter(row["code"] or UNRECORDED for row in rows)
    return dict(sorted(counts.items()))


def _fraction(k: int, n: int) -> dict:
    """``k`` of ``n``: count, fraction and Clopper-Pearson 95 % interval of the fraction."""
    low, high = clopper_pearson(k, n)
    return {"count": k, "of": n, "fraction": _round(k / max(n, 1)), "ci": [_round(low), _round(high)]}


def _unstable(statuses: list[str]) -> dict:
    """Unstable runs of the design (the PCE moments leave them out), as :func:`_fraction`."""
    return _fraction(statuses.count("unstable"), len(statuses))


def _design_failures(rows: list[dict], indicator: str, limit: LimitState) -> dict:
    """Design runs in the failure domain of ``limit`` (unstable ones included, failed ones left out), as
    :func:`_fraction`: an estimate of P_f without surrogate. Each run is one draw of theta and of its random
    realisations (noise, signal loss), so it estimates P_f over both, where phi scatters at a fixed theta."""
    y = indicator_values(rows, indicator)
    y = y[np.isfinite(y)]
    return _fraction(int(np.count_nonzero(limit.margin(y) <= 0)), len(y))


def summarise(study: Study, result, sizes, series: dict, budget: int) -> dict:  # noqa: ANN001
    """Moments, LOO, Sobol' indices and their convergence with N, P_f with interval and history, evaluation
    counts, wall time, verdicts (see :class:`fmicpem.analysis.AnalysisResult`)."""
    names = study.names
    statuses = [row["status"] for row in result.rows]
    out = {
        "study": str(study.path), "theta": names, "design_sizes": list(sizes), "seed": study.settings.seed,
        "evaluations": {"total": len(result.rows), "design": int(sizes[-1]),
                        "enrichment": len(result.rows) - int(sizes[-1]),
                        "ok": statuses.count("ok"), "unstable": statuses.count("unstable"),
                        "failed": statuses.count("failed"),
                        "wall_time_s": round(float(sum(row["wall_time"] or 0.0 for row in result.rows)), 2)},
        "design_unstable": _unstable(statuses[:int(sizes[-1])]),
        "code_versions": _code_versions(result.rows),
        "indicators": {}, "series": {k: str(v) for k, v in series.items()},
    }
    for name, pce in result.pce.items():
        entry = _pce(pce, names)
        entry["convergence"] = [_pce(r, names) | {"N": n} for n, r in zip(result.convergence[name].sizes,
                                                                           result.convergence[name].results)]
        out["indicators"][name] = entry
    if result.akmcs is not None:
        ak = result.akmcs
        verdict = ak.verdict(study.eps_adm)
        out["reliability"] = {
            "indicator": study.reliability_indicator, "phi_adm": study.phi_adm, "eps_adm": study.eps_adm,
            "pf": _round(ak.pf), "ci": [_round(c) for c in ak.ci],
            "pf_bounds": [_round(ak.pf_lower), _round(ak.pf_upper)],
            "converged": bool(ak.converged), "reason": ak.reason, "failure_found": ak.failure_found,
            "budget": budget,
            "stop_steps": study.analysis.stop_steps, "stall_steps": study.analysis.stall_steps,
            "history": [{k: (_round(v) if isinstance(v, float) else v) for k, v in row.items()}
                        for row in ak.table().to_dict("records")],
            "verdict": {"robust": verdict.robust, "message": verdict.message},
            "design_fraction": _design_failures(result.rows[:int(sizes[-1])], study.reliability_indicator,
                                                ak.limit_state),
        }
        out["bounds"] = [{"theta": names[iv.index], "nominal": _round(float(study.nominal[iv.index])),
                          "admissible": [[_round(a), _round(b)] for a, b in iv.intervals]}
                         for iv in result.bounds.intervals()]
    if result.design is not None:
        d = result.design
        out["design"] = {"theta": dict(zip(names, (_round(float(v)) for v in d.theta))),
                         "objective": _round(d.objective),
                         "cost": _round(d.cost), "phi_pce": _round(d.phi_pce), "phi_pck_mean": _round(d.phi_pck_mean),
                         "phi_pck_std": _round(d.phi_pck_std), "feasible": d.feasible, "message": d.message}
    return out
