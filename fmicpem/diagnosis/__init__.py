"""Sim-to-real gap diagnosis: where measured test records and the co-simulated model differ, which unmodelled
effect explains it, and how far the gap shrinks once that effect is modelled.

Data flow: measured records (:mod:`.records`) -> replays of the model with candidate effects (:mod:`.effects`,
:mod:`.replay`) -> localisation (:mod:`.localise`) -> candidate calibration and selection -> report.
"""
