"""Fidelity of a cyber-physical test: comparison of quantities of interest with and without artefacts."""

from fmicpem.fidelity.indicators import fidelity, gamma_squared

__all__ = ["fidelity", "gamma_squared"]
