"""The selection rule for close calls, which the forward search (:mod:`.forward`), the closed-loop check
(:meth:`.heldout.ClosedLoopGap.confirm`) and backward elimination (:mod:`.stepwise`) all apply.

Close calls are the candidates within ``BIC_MARGIN`` of the best BIC, and those whose held-out error is
within ``HELD_OUT_TIE`` of the best held-out error: the BIC of a long record rests on an effective sample
size in the tens of thousands, so a 1 % better calibration fit (for example a second-order actuator
absorbing the noise that a logged driving signal carries, where the truth is a delay) moves it by hundreds
while the held-out error does not move. Among close calls the held-out error decides; where it agrees
within ``HELD_OUT_TIE`` the candidate with fewer parameters is kept, then the lower BIC.

A row is the engine's candidate row: ``delta_bic``, ``held_out`` (the held-out error ratio) and ``fit``.
"""

from __future__ import annotations

from collections.abc import Sequence

BIC_MARGIN = 10.0
HELD_OUT_TIE = 0.02  # held-out errors within 2 % do not decide: fewer parameters, then the lower BIC, do


def close_to_best(rows: Sequence[dict]) -> list[dict]:
    """The rows whose ``delta_bic`` is within ``BIC_MARGIN`` of the lowest, or whose held-out error ratio
    (``held_out``) is within ``HELD_OUT_TIE`` of the lowest."""
    best = min(r["delta_bic"] for r in rows)
    best_held = min(r["held_out"] for r in rows)
    return [r for r in rows if r["delta_bic"] < best + BIC_MARGIN or _tied(r, best_held)]


def choose(close: Sequence[dict]) -> dict:
    """Of close calls (:func:`close_to_best`), the one with the lowest held-out error ratio; of those whose
    held-out error is within ``HELD_OUT_TIE`` of it, the one with the fewest parameters, then the lowest
    ``delta_bic``."""
    best_held = min(r["held_out"] for r in close)
    return min((r for r in close if _tied(r, best_held)), key=lambda r: (parameters(r), r["delta_bic"]))


def parameters(row: dict) -> int:
    """The parameters a candidate row adds to the model (0 for a row without a fit: the model as it is)."""
    fit = row.get("fit")
    return 0 if fit is None else fit.n_parameters


def _tied(row: dict, best_held: float) -> bool:
    return row["held_out"] <= best_held * (1 + HELD_OUT_TIE)
