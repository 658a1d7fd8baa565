"""Local power-mismatch indicator on a power bond (thesis Sec. 5.2.1, Eqs. 5.5-5.6).

gamma_dP^2 = int_0^T (f_n . v_n - f_p . v_p)^2 dt / int_0^T (f_p . v_p)^2 dt,   phi_3 = -1/2 log10 gamma_dP^2

Each side of the interface sees its own values. A :class:`~fmicpem.system.PowerBond` lists effort connections
from one substructure, the *effort sender* (Sigma_p in Sec. 5.2.1: the physical side, whose force is measured
and whose velocity is actuated), to the other, the *effort receiver* (Sigma_n, the numerical side), and flow
connections the opposite way. So, with the recorded port columns (start = sent value, end = received value):

* effort receiver:  P_n = sum_k effort_k[end] * flow_k[start]   (received force . computed velocity, f_n . v_n)
* effort sender:    P_p = sum_k effort_k[start] * flow_k[end]   (measured force . actuated velocity, f_p . v_p)

The reference side (denominator, default the effort sender as in Eq. 5.6) can be either substructure.
Sign convention: both products use the variables' own signs, which the connections already require to agree
(the emulated system copies u = y), so P_n = P_p exactly without artefacts. For the Oscillator FMU f_left and
v_left are both positive to the right: f_left * v_left is the power Sigma_2 gives to the interface, F * v the
power Sigma_1 receives from it. Unlike a fidelity indicator this one compares the two sides of one run, not
the run with the emulated system, so it is not a fidelity in the sense of Definition 19.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from fmicpem.fidelity.indicators import gamma_squared
from fmicpem.system.model import PowerBond, System

if TYPE_CHECKING:
    from fmicpem.master import CoSimulationResult


def _column(port: tuple[str, str]) -> str:
    return f"{port[0]}.{port[1]}"


def bond_sides(system: System, bond: PowerBond) -> tuple[str, str]:
    """``(effort sender, effort receiver)`` component names of ``bond`` in ``system``."""
    first = system.connection(bond.effort[0])
    return first.start[0], first.end[0]


def bond_powers(run: CoSimulationResult, system: System, bond: PowerBond) -> tuple[np.ndarray, np.ndarray]:
    """``(P_sender, P_receiver)`` [effort unit x flow unit, W for N and m/s] of ``bond`` over the run's grid."""
    effort = [system.connection(name) for name in bond.effort]
    flow = [system.connection(name) for name in bond.flow]
    sender = sum(run[_column(e.start)] * run[_column(f.end)] for e, f in zip(effort, flow))
    receiver = sum(run[_column(e.end)] * run[_column(f.start)] for e, f in zip(effort, flow))
    return np.asarray(sender, float), np.asarray(receiver, float)


def power_mismatch(run: CoSimulationResult, system: System, bond: PowerBond, reference: str | None = None) -> float:
    """gamma_dP^2 of Eq. 5.6 normalised by the power of component ``reference`` (default: the effort sender)."""
    sender_name, receiver_name = bond_sides(system, bond)
    sender, receiver = bond_powers(run, system, bond)
    if reference in (None, sender_name):
        other, ref = receiver, sender
    elif reference == receiver_name:
        other, ref = sender, receiver
    else:
        raise ValueError(f"bond '{bond.name}': reference '{reference}' is neither {sender_name} nor {receiver_name}")
    try:
        return gamma_squared(other, ref, run.time)
    except ValueError as error:
        raise ValueError(f"bond '{bond.name}': {error}") from None
