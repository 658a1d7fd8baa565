"""Fidelity of a cyber-physical test: comparison of quantities of interest with and without artefacts.

:mod:`~fmicpem.fidelity.indicators` holds the numerics (gamma^2, phi, caps and flags), :mod:`~fmicpem.fidelity.qoi`
the quantities of interest, :mod:`~fmicpem.fidelity.power` the local power mismatch of thesis Sec. 5.2.1 and
:mod:`~fmicpem.fidelity.definitions` the indicators a study declares.
"""

from fmicpem.fidelity.definitions import FidelityIndicator, Indicator, PowerMismatchIndicator
from fmicpem.fidelity.indicators import (GAMMA2_CAP, PHI_CAP, PHI_MIN, IndicatorValue, assess, fidelity,
                                         gamma_squared, scalar_gamma_squared)
from fmicpem.fidelity.power import bond_powers, bond_sides, power_mismatch
from fmicpem.fidelity.qoi import MEASURES, QoI

__all__ = ["GAMMA2_CAP", "MEASURES", "PHI_CAP", "PHI_MIN", "FidelityIndicator", "Indicator", "IndicatorValue",
           "PowerMismatchIndicator", "QoI", "assess", "bond_powers", "bond_sides", "fidelity", "gamma_squared",
           "power_mismatch", "scalar_gamma_squared"]
