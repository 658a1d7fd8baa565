"""The project's own substructure FMUs: building them from ``fmus/`` and reaching their extra C entry points."""

from fmicpem.fmu.build import BuildError, fmu_path

__all__ = ["BuildError", "fmu_path"]
