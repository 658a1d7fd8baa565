"""Blowup bounds of a study's artefact runs relative to its emulated run (``[settings] blowup_factor``).

A diverging artefact run can end "failed" instead of "unstable": an FMU's internal iteration gives up on
absurd inputs (e.g. the CableSegment's drag iteration at velocities of tens to hundreds of m/s) before a signal
reaches the master's absolute ``blowup`` (1e15). With ``blowup_factor`` c > 0 every coupled signal s (both
ports of every connection) and every recorded output of an artefact run is bounded by

    b_s = c max_t |s_e(t)| + M_u(s),    M_u = max over the signals r of unit u of max_t |r_e(t)|,

in the unit of s, where s_e is s in the emulated run and u(s) the unit the FMU declares for the variable
(signals without a unit form one group). The floor M_u keeps the bound of a signal that is (nearly) zero in
the emulated run, e.g. an out-of-plane force of an in-plane load, from being (nearly) zero: such a signal may
reach the largest magnitude its quantity has anywhere in the emulated run before the run counts as unstable;
for the largest signal of its unit the floor raises the bound by a fraction 1/c. A unit whose signals are all
identically zero in the emulated run gives no bound (only ``blowup`` applies). The master stops the run as at
``blowup`` (:class:`fmicpem.master.MasterSettings`, ``blowup_bounds``).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from fmicpem.fmu.instance import read_description
from fmicpem.master import CoSimulationResult
from fmicpem.system import System, parse_port


def ports(system: System) -> list[str]:
    """"component.variable" of both ports of every connection, in connection order."""
    return [f"{p[0]}.{p[1]}" for c in system.connections for p in (c.start, c.end)]


def relative_bounds(emulated: CoSimulationResult, system: System, signals: Iterable[str],
                    factor: float) -> dict[str, float]:
    """{signal: b_s} (module docstring) of ``signals``, recorded in ``emulated``, for ``factor`` c > 0."""
    peaks = {s: float(np.max(np.abs(emulated[s]))) for s in signals}
    units = _units(system, peaks)
    largest: dict[str | None, float] = {}
    for signal, peak in peaks.items():
        largest[units[signal]] = max(largest.get(units[signal], 0.0), peak)
    return {s: factor * peak + largest[units[s]] for s, peak in peaks.items() if largest[units[s]] > 0}


def _units(system: System, signals: Iterable[str]) -> dict[str, str | None]:
    """The unit each FMU declares for ``signals`` ("component.variable"; None where it declares none)."""
    by_file: dict[str, dict[str, str | None]] = {}
    out = {}
    for signal in signals:
        component, variable = parse_port(signal)
        path = str(system.fmu_path(component))
        if path not in by_file:
            by_file[path] = {v.name: v.unit or getattr(v.declaredType, "unit", None)
                             for v in read_description(path).modelVariables}
        out[signal] = by_file[path][variable]
    return out
