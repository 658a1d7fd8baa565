"""Normalised errors gamma^2, the fidelity phi (thesis Eqs. 3.6, 3.17, 4.1-4.6) and flagged indicator values.

gamma_q^2 = int_0^T (q(t) - q_ref(t))^2 dt / int_0^T q_ref(t)^2 dt   (time series; trapezoidal rule on the grid)
gamma_q^2 = (q - q_ref)^2 / q_ref^2                                   (scalar QoI: extreme, standard deviation...)
phi = -1/2 log10(sum_q gamma_q^2); larger is more faithful (phi = 1: 10 % RMS error).

phi is kept in [PHI_MIN, PHI_CAP]: identical signals (sum gamma^2 = 0) give PHI_CAP and the flag "identical";
a sum above GAMMA2_CAP is lowered to it (flag "capped"), and an unstable run (signals blew up, data cut short)
gets gamma^2 = GAMMA2_CAP for every QoI, hence phi = PHI_MIN (flag "unstable"), so that it can stay in a sample
set. A failed run (an FMU refused a call) has no value: NaN, flag "failed". Steps that hit max_iterations add
the flag "not_converged" to an otherwise valid value.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from fmicpem.master import CoSimulationResult

PHI_CAP = 15.0  # phi of identical signals (gamma^2 = 0)
GAMMA2_CAP = 1e4  # largest sum of gamma^2 kept: an RMS error 100 times the reference
PHI_MIN = -0.5 * float(np.log10(GAMMA2_CAP))  # -2, the phi of an unstable run
_IDENTICAL = 10.0 ** (-2 * PHI_CAP)  # a sum of gamma^2 at most this counts as identical signals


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


def scalar_gamma_squared(value: float, reference: float) -> float:
    """``(value - reference)^2 / reference^2`` for a scalar QoI; ValueError if the reference is 0."""
    if reference == 0 or not np.isfinite(reference):
        raise ValueError(f"scalar_gamma_squared: the reference value must be finite and non-zero, got {reference}")
    return float((value - reference) ** 2 / reference ** 2)


def fidelity(gammas_squared: Sequence[float] | float) -> float:
    """phi = -1/2 log10(sum of gamma^2), in [PHI_MIN, PHI_CAP] (identical signals give PHI_CAP)."""
    total = min(float(np.sum(gammas_squared)), GAMMA2_CAP)
    if total <= _IDENTICAL:
        return PHI_CAP
    return float(-0.5 * np.log10(total))


@dataclass(frozen=True)
class IndicatorValue:
    """One indicator for one run: ``value`` phi [-], the gamma^2 it sums (by QoI or bond name), the flags."""

    value: float
    gammas_squared: dict[str, float] = field(default_factory=dict)
    flags: tuple[str, ...] = ()

    def as_dict(self) -> dict:
        """JSON-ready form (NaN becomes None)."""
        def clean(x: float) -> float | None:
            return None if np.isnan(x) else x

        return {"value": clean(self.value), "gamma_squared": {k: clean(v) for k, v in self.gammas_squared.items()},
                "flags": list(self.flags)}


def assess(run: CoSimulationResult, names: Sequence[str], gammas: Callable[[], list[float]]) -> IndicatorValue:
    """The indicator of ``run``: ``gammas()`` computes the gamma^2 of ``names`` unless the run failed or blew up."""
    if run.status == "failed":
        return IndicatorValue(float("nan"), dict.fromkeys(names, float("nan")), ("failed",))
    if run.status == "unstable":
        return IndicatorValue(PHI_MIN, dict.fromkeys(names, GAMMA2_CAP), ("unstable",))
    values = [float(g) for g in gammas()]
    total = sum(values)
    flags = ["identical"] if total <= _IDENTICAL else ["capped"] if total > GAMMA2_CAP else []
    if run.non_converged:
        flags.append("not_converged")
    return IndicatorValue(fidelity(values), dict(zip(names, values)), tuple(flags))
