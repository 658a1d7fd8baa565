"""The project's own substructure FMUs: building them from ``fmus/`` and reaching their extra C entry points."""

from fmicpem.fmu.build import BuildError, build_all, fmu_path

__all__ = ["BuildError", "build_all", "fmu_path"]
