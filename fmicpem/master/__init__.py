"""The co-simulation master (thesis Algorithm 1) and what it records.

Modules: :mod:`~fmicpem.master.algorithm` (settings, the iteration loop), :mod:`~fmicpem.master.wiring` (checks
and port layout before a run), :mod:`~fmicpem.master.slave` (fast FMI 2.0/3.0 calls on one instance),
:mod:`~fmicpem.master.observer` (recording) and :mod:`~fmicpem.master.result` (the returned run).
"""

from fmicpem.master.algorithm import CoSimulation, MasterSettings
from fmicpem.master.result import CoSimulationResult

__all__ = ["CoSimulation", "CoSimulationResult", "MasterSettings"]
