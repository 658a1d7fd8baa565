"""Normalised errors gamma^2 and the fidelity phi (thesis Eqs. 3.6, 3.17, 4.1-4.6).

gamma_q^2 = int_0^T (q(t) - q_ref(t))^2 dt / int_0^T q_ref(t)^2 dt   (trapezoidal rule on the recorded grid)
phi = -1/2 log10(sum_q gamma_q^2); larger is more faithful (phi = 1: 10 % RMS error).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

PHI_CAP = 15.0  # phi of identical signals (gamma^2 = 0) is reported as this value and flagged


def gamma_squared(signal: np.ndarray, reference: np.ndarray, time: np.ndarray) -> float:
    """Time-integrated squared error of ``signal`` against ``reference`` normalised by the reference's energy.

    Arrays of equal length on the grid ``time`` [s]; a 2-D array (time, components) sums the components
    in both integrals. ValueError if the reference is identically zero.
    """
    s, r, t = np.asarray(signal, float), np.asarray(reference, float), np.asarray(time, float)
    if s.shape != r.shape or s.shape[0] != t.shape[0]:
        raise ValueError(f"gamma_squared: shapes differ (signal {s.shape}, reference {r.shape}, time {t.shape})")
    err = (s - r) ** 2
    ref = r ** 2
    if err.ndim > 1:
        err, ref = err.sum(axis=1), ref.sum(axis=1)
    denominator = np.trapezoid(ref, t)
    if not denominator > 0:
        raise ValueError("gamma_squared: the reference signal is identically zero")
    return float(np.trapezoid(err, t) / denominator)


def fidelity(gammas_squared: Sequence[float] | float, cap: float = PHI_CAP) -> float:
    """phi = -1/2 log10(sum of gamma^2), at most ``cap`` (identical signals give ``cap``)."""
    total = float(np.sum(gammas_squared))
    if total <= 10.0 ** (-2 * cap):
        return cap
    return float(-0.5 * np.log10(total))
