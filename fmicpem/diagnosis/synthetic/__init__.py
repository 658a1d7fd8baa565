"""Synthetic "measured" records with a withheld effect, the validation suite of the diagnosis, and its scoring.

A synthetic record is what a lab would log during a hybrid test whose real set-up differs from the nominal
model by a known effect (or none). The diagnosis sees only the nominal model and the records; the injected
effect is kept back to score it. One module per step:

- :mod:`.generator`: :func:`generate_record` (where each effect acts, the measurement noise, the seeds);
- :mod:`.cases`: :data:`CASES`, the issue's list on the coupled oscillators and on active truncation, and why
  each magnitude;
- :mod:`.scoring`: :func:`score_case` against the withheld effects, :func:`true_gap`, :func:`suite_totals`
  against the issue's :data:`TARGETS`;
- :mod:`.realised`: what a random effect's realisation in a record holds (:func:`realised_parameters`);
- :mod:`.suite`: :func:`run_suite`, every case at the given noise levels, resumable.
"""

from fmicpem.diagnosis.synthetic.cases import (ACTIVE_TRUNCATION, ACTIVE_TRUNCATION_CASES, CASES, OSCILLATOR,
                                               OSCILLATOR_CASES, REPO, SyntheticCase, Variant, case)
from fmicpem.diagnosis.synthetic.generator import (REALISATION_SEED_OFFSET, SyntheticError, channel_noise,
                                                   describe, generate_record, record_realisation)
from fmicpem.diagnosis.synthetic.realised import RANDOM_KINDS, drift_estimate, loss_estimate, realised_parameters
from fmicpem.diagnosis.synthetic.scoring import (GAP_FRACTION, IDENTITY, TARGETS, parameter_tolerance, score_case,
                                                 suite_totals, true_gap, true_keys)
from fmicpem.diagnosis.synthetic.suite import run_suite

__all__ = [
    "ACTIVE_TRUNCATION", "ACTIVE_TRUNCATION_CASES", "CASES", "GAP_FRACTION", "IDENTITY", "OSCILLATOR",
    "OSCILLATOR_CASES", "RANDOM_KINDS", "REALISATION_SEED_OFFSET", "REPO", "SyntheticCase", "SyntheticError",
    "TARGETS", "Variant", "case", "channel_noise", "describe", "drift_estimate", "generate_record",
    "loss_estimate", "parameter_tolerance", "realised_parameters", "record_realisation", "run_suite",
    "score_case", "suite_totals", "true_gap", "true_keys",
]
