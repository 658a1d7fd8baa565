"""Indicator values of stored runs as arrays."""

from __future__ import annotations

import numpy as np


def indicator_values(rows: list[dict], name: str) -> np.ndarray:
    """Indicator ``name`` of each stored run (NaN for failed runs)."""
    out = []
    for row in rows:
        value = (row.get("indicators") or {}).get(name)
        value = value.get("value") if isinstance(value, dict) else value
        out.append(np.nan if value is None or row["status"] == "failed" else float(value))
    return np.array(out)
