"""System description: FMU components, connections, artefact chains and power bonds, stored as SSP 1.0."""

from fmicpem.system.model import (ChainSpec, Component, Connection, PowerBond, System, SystemDescriptionError,
                                  parse_port)
from fmicpem.system.ssp import read_ssd, write_ssd, write_ssp

__all__ = ["ChainSpec", "Component", "Connection", "PowerBond", "System", "SystemDescriptionError", "parse_port",
           "read_ssd", "write_ssd", "write_ssp"]
