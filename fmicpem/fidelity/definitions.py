"""Indicators as a study declares them: a fidelity over QoIs (Eq. 3.6/4.1) or a power mismatch on a bond (Eq. 5.5).

Both evaluate one artefact run to an :class:`~fmicpem.fidelity.indicators.IndicatorValue`; ``needs_reference``
tells whether the emulated run is needed (it is for fidelity, not for the local power mismatch).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from fmicpem.fidelity.indicators import IndicatorValue, assess
from fmicpem.fidelity.power import power_mismatch
from fmicpem.fidelity.qoi import QoI
from fmicpem.system.model import PowerBond, System

if TYPE_CHECKING:
    from fmicpem.master import CoSimulationResult


@dataclass(frozen=True)
class FidelityIndicator:
    """phi = -1/2 log10 sum_q gamma_q^2 over ``qois``, against the emulated run."""

    name: str
    qois: tuple[QoI, ...]
    needs_reference = True

    def evaluate(self, run: CoSimulationResult, emulated: CoSimulationResult) -> IndicatorValue:
        return assess(run, [q.name for q in self.qois], lambda: [q.gamma_squared(run, emulated) for q in self.qois])


@dataclass(frozen=True)
class PowerMismatchIndicator:
    """phi_3 = -1/2 log10 gamma_dP^2 on ``bond`` of ``system``, normalised by component ``reference``."""

    name: str
    system: System
    bond: PowerBond
    reference: str | None = None
    needs_reference = False

    def evaluate(self, run: CoSimulationResult, emulated: CoSimulationResult | None = None) -> IndicatorValue:
        return assess(run, [self.bond.name], lambda: [power_mismatch(run, self.system, self.bond, self.reference)])


Indicator = FidelityIndicator | PowerMismatchIndicator
