"""Analyses of the project's substructure FMUs that use the FMUs' own compiled physics (no second model)."""

from fmicpem.substructures.cable import CableAnalysis, analyse_cable

__all__ = ["CableAnalysis", "analyse_cable"]
