"""Sim-to-real gap diagnosis: where measured test records and the co-simulated model differ, which unmodelled
effect explains it, and how far the gap shrinks once that effect is modelled.

Data flow, one module per step (:mod:`.engine` runs them in this order):

- in: the study's ``[diagnosis]`` table (:mod:`.setup`) and the measured records (:mod:`.records`);
- the model on a record, with or without effects (:mod:`.effects`, :mod:`.replay`);
- where: the gap per channel, window, frequency, interface and power bond (:mod:`.localise`);
- which effect: the candidates (:mod:`.candidates`), calibrated (:mod:`.calibrate`; the random ones, signal
  losses in :mod:`.loss` and drifts in :mod:`.drift`; on workers, :mod:`.parallel`), judged on the closed
  loop and on held-out data (:mod:`.heldout`), added one at a time (:mod:`.forward`) and pruned
  (:mod:`.stepwise`), close calls settled by one rule (:mod:`.closecall`);
- how far, and how sure: bias and intervals from a parametric bootstrap (:mod:`.bootstrap`);
- out: ``diagnosis.json``, figures and the HTML report (:mod:`.output`, :mod:`.figures`, :mod:`.report`).

:mod:`.synthetic` makes records with a withheld effect and scores diagnoses of them (the validation suite).
"""
