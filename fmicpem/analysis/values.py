"""Indicator values of stored runs as arrays."""

from __future__ import annotations

import numpy as np


def indicator_values(rows: list[dict], name: str, stable_only: bool = False) -> np.ndarray:
    """Indicator ``name`` of each stored run: NaN for failed runs; an unstable run carries its capped value
    (:data:`~fmicpem.fidelity.indicators.PHI_MIN`, a failure for the reliability step), or NaN with
    ``stable_only`` (the PCE step: a polynomial cannot follow a divergence, so the moments and Sobol'
    indices describe the runs that stayed stable, and the unstable fraction is reported beside them)."""
    out = []
    for row in rows:
        value = (row.get("indicators") or {}).get(name)
        value = value.get("value") if isinstance(value, dict) else value
        dropped = row["status"] == "failed" or (stable_only and row["status"] == "unstable")
        out.append(np.nan if value is None or dropped else float(value))
    return np.array(out)
