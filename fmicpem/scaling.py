"""Froude scaling between model scale and full scale (thesis Sec. 4.1.3; Journée and Massie 2001, App. B).

A model at scale ``scale`` = lambda < 1 has lengths ``lambda`` times the full-scale ones, the same gravity and
(by default) the same water density, so that the Froude number is kept. A quantity of dimension
``L^l T^t M^m`` then scales as ``model = full * lambda^(l + t/2 + 3m) * density_ratio^m`` (time and length
scales lambda^(1/2) and lambda, mass lambda^3 when rho_model = rho_full):

=================  ==========  ==============================================================
quantity           exponent    e.g. lambda = 1/64
=================  ==========  ==============================================================
length             1           1200 m -> 18.75 m
time               1/2         runs 8 times faster: 10 ms -> 1.25 ms
frequency, rate    -1/2        0.2 Hz -> 1.6 Hz; a loss rate of 0.1 1/s -> 0.8 1/s
velocity           1/2         1 m/s -> 0.125 m/s (the thesis writes "8 times larger"; Froude
                               velocities are smaller at model scale, time runs faster)
acceleration       0           unchanged
mass               3
force              3           200 kN -> 0.763 N (the thesis's example)
force_squared      6           a noise variance [N^2]
power              7/2
stiffness          2           N/m
=================  ==========  ==============================================================

Dimensionless values (gains, probabilities per synchronisation step when the step is scaled with time) do
not change. ``density_ratio`` is rho_model / rho_full (fresh-water basin: 1000 / 1025); the thesis uses 1.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

# quantity: exponents (length, time, mass) of its dimension
DIMENSIONS: dict[str, tuple[int, int, int]] = {
    "length": (1, 0, 0),
    "time": (0, 1, 0),
    "frequency": (0, -1, 0),
    "rate": (0, -1, 0),
    "velocity": (1, -1, 0),
    "acceleration": (1, -2, 0),
    "mass": (0, 0, 1),
    "force": (1, -2, 1),
    "force_squared": (2, -4, 2),
    "power": (2, -3, 1),
    "stiffness": (0, -2, 1),
}


def exponent(quantity: str) -> Fraction:
    """e such that model = full * lambda^e (same density); ValueError for an unknown quantity."""
    if quantity not in DIMENSIONS:
        raise ValueError(f"unknown quantity '{quantity}' (known: {', '.join(DIMENSIONS)})")
    length, time, mass = DIMENSIONS[quantity]
    return length + Fraction(time, 2) + 3 * mass


def factor(quantity: str, scale: float, density_ratio: float = 1.0) -> float:
    """model / full of ``quantity`` for the length scale ``scale`` = lambda in (0, 1]."""
    if not 0 < scale <= 1:
        raise ValueError(f"scale lambda must be in (0, 1], got {scale}")
    return float(scale ** float(exponent(quantity)) * density_ratio ** DIMENSIONS[quantity][2])


def to_model(value: float | np.ndarray, quantity: str, scale: float, density_ratio: float = 1.0) -> float | np.ndarray:
    """A full-scale ``value`` of ``quantity`` at model scale (SI units both sides)."""
    return value * factor(quantity, scale, density_ratio)


def to_full(value: float | np.ndarray, quantity: str, scale: float, density_ratio: float = 1.0) -> float | np.ndarray:
    """A model-scale ``value`` of ``quantity`` at full scale (SI units both sides)."""
    return value / factor(quantity, scale, density_ratio)
