"""Thesis Table 4.2: eigenperiods of the polyester line (Table 4.1) for six model configurations.

:func:`compare` recomputes every numerical column with the CableSegment FMU's own matrices and puts the
thesis's values beside them. The analytic column is the transverse string (4.7) with
c_t = sqrt(T0 / (m + rho C_m A)) and the unstretched length L. In the columns with nominal axial stiffness,
mode 11 is the first axial mode (2.41 s in the thesis); it is identified here by its kinetic energy along the
line, and modes 12-15 are compared with analytic modes 11-14 as in the thesis.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from fmicpem.substructures.cable import analyse_cable

NO_CURRENT = {"current_surface": 0.0, "current_seabed": 0.0}
STIFF = {"youngs_modulus": 10 * 8.513e9}
# (label, FMU parameters) for the six numerical columns of Table 4.2
COLUMNS = [
    ("x10 stiff, weightless, vertical, 500 el.", {**STIFF, "submerged_weight": 0.0, "top_angle": 0.0,
                                                  **NO_CURRENT, "n_elements": 500}),
    ("x10 stiff, weightless, vertical", {**STIFF, "submerged_weight": 0.0, "top_angle": 0.0, **NO_CURRENT}),
    ("weightless, vertical", {"submerged_weight": 0.0, "top_angle": 0.0, **NO_CURRENT}),
    ("weight, vertical", {"top_angle": 0.0, **NO_CURRENT}),
    ("weight, inclined", dict(NO_CURRENT)),
    ("weight, inclined, current", {}),
]
THESIS_ANALYTIC = [49.15, 16.38, 9.83, 7.02, 5.46, 4.47, 3.78, 3.28, 2.89, 2.59, 2.34, 2.14, 1.97, 1.82, 1.69]
THESIS = [  # one list of 15 periods [s] per numerical column, thesis Table 4.2
    [49.15, 16.38, 9.83, 7.02, 5.46, 4.47, 3.78, 3.28, 2.89, 2.59, 2.34, 2.14, 1.97, 1.82, 1.69],
    [49.15, 16.38, 9.83, 7.02, 5.45, 4.46, 3.77, 3.26, 2.88, 2.57, 2.32, 2.12, 1.95, 1.80, 1.67],
    [49.39, 16.46, 9.87, 7.05, 5.48, 4.48, 3.79, 3.28, 2.89, 2.58, 2.41, 2.34, 2.13, 1.96, 1.81],
    [50.68, 16.78, 10.06, 7.18, 5.58, 4.56, 3.86, 3.34, 2.95, 2.63, 2.41, 2.38, 2.17, 1.99, 1.84],
    [50.17, 16.66, 9.99, 7.13, 5.54, 4.53, 3.83, 3.32, 2.92, 2.61, 2.41, 2.36, 2.15, 1.98, 1.83],
    [50.17, 16.66, 9.99, 7.13, 5.54, 4.53, 3.83, 3.32, 2.92, 2.61, 2.41, 2.36, 2.15, 1.98, 1.83],
]
THESIS_AXIAL_PERIOD = 2.41


def analytic_periods(n_modes: int = 15, length: float = 1934.0, tension: float = 2.5e6, mass: float = 44.7,
                     diameter: float = 0.264, rho: float = 1025.0, cm: float = 1.0) -> np.ndarray:
    """Transverse string periods 4 L / ((2 i - 1) c_t), thesis Eq. (4.7)."""
    c_t = math.sqrt(tension / (mass + rho * cm * math.pi * diameter ** 2 / 4))
    return 4 * length / ((2 * np.arange(1, n_modes + 1) - 1) * c_t)


def compare(n_modes: int = 15) -> pd.DataFrame:
    """Periods [s] of every column, ours and the thesis's, one row per mode; column "axial" flags axial modes."""
    rows = {"mode": np.arange(1, n_modes + 1), "analytic": analytic_periods(n_modes),
            "thesis analytic": THESIS_ANALYTIC[:n_modes]}
    for (label, params), thesis in zip(COLUMNS, THESIS):
        analysis = analyse_cable(params, n_modes)
        rows[label] = analysis.periods
        rows[f"{label} (thesis)"] = thesis[:n_modes]
        rows[f"{label} axial"] = analysis.axial_fraction() > 0.5
    return pd.DataFrame(rows).set_index("mode")


def markdown(table: pd.DataFrame) -> str:
    """The comparison as a Markdown table: period ours / thesis and deviation from the thesis in %."""
    labels = [label for label, _ in COLUMNS]
    head = "| mode | analytic (4.7) | " + " | ".join(labels) + " |"
    lines = [head, "|" + "---|" * (len(labels) + 2)]
    for mode, row in table.iterrows():
        cells = [f"{row['analytic']:.2f}"]
        for label in labels:
            ours, theirs = row[label], row[f"{label} (thesis)"]
            flag = " (axial)" if row[f"{label} axial"] else ""
            cells.append(f"{ours:.3f} / {theirs:.2f} ({100 * (ours / theirs - 1):+.2f} %){flag}")
        lines.append(f"| {mode} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
