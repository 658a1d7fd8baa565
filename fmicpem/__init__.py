"""fmicpem: fidelity analysis of cyber-physical empirical methods (hybrid tests) whose substructures are FMUs.

Data flows one way: system description (:mod:`fmicpem.system`) -> master algorithm (:mod:`fmicpem.master`)
-> recorded signals -> fidelity (:mod:`fmicpem.fidelity`) -> UQ / diagnosis -> report.
The project's own substructure FMUs are built from C sources in ``fmus/`` by :mod:`fmicpem.fmu`.
"""

__version__ = "0.1.0"
