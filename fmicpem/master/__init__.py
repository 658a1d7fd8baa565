"""The co-simulation master (thesis Algorithm 1) and what it records."""

from fmicpem.master.algorithm import CoSimulation, MasterSettings
from fmicpem.master.result import CoSimulationResult

__all__ = ["CoSimulation", "CoSimulationResult", "MasterSettings"]
