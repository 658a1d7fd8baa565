"""Are a calibrated candidate's intervals as wide as its scatter over noise realisations?

Run: ``python benchmarks/interval_spread.py [--case sensor_gain damping_mismatch stiffness_mismatch]
[--seeds 10] [--first-seed 100]`` (about 7 minutes for the three cases on one core; 815 s with ``--seeds 20``).

For each oscillator case of the suite (:data:`fmicpem.diagnosis.synthetic.CASES`), this script generates
calibration records with ``--seeds`` measurement-noise seeds from ``--first-seed`` on (1 % noise). On each it
calibrates the true effect's candidate alone on the diagnosis's objective (error scales,
:func:`fmicpem.diagnosis.calibrate.calibrate`).
It prints:
- the fitted values' mean and scatter over the seeds;
- the least-squares standard deviation (:func:`~fmicpem.diagnosis.calibrate.intervals`: Gauss-Newton,
  inflated by the effective sample size) and how often its 95 % interval holds the true value;
- the bootstrap (:mod:`fmicpem.diagnosis.bootstrap`, 50 draws): its mean bias, the mean of the fits
  corrected for it, its spread over measurement noise, and how often the interval the diagnosis reports for
  a selected effect (the corrected value +- 1.96 times the wider of the two sds) holds it. Each record's draws
  are seeded by its own noise seed, not by the study's seed as in the engine. With one seed for all records,
  every record would replay the same 50 noise realisations, and the mean spread would keep their sampling
  error (about 10 %) instead of averaging it out. Until session 22 it did: the damping's "0.82 of the
  scatter" was that error;
- for comparison, Newey-West (Bartlett) sandwich standard deviations at several bandwidths. They are computed
  from the score series summed over the compared signals at each step; the diagnosis does not use them.
"""

from __future__ import annotations

import argparse
import tempfile
import warnings
from pathlib import Path

import numpy as np

from fmicpem.diagnosis import synthetic
from fmicpem.diagnosis.bootstrap import NoiseBootstrap
from fmicpem.diagnosis.calibrate import Fit, Objective, calibrate, effective_size, intervals
from fmicpem.diagnosis.candidates import library
from fmicpem.diagnosis.records import read_record
from fmicpem.diagnosis.replay import Replayer, error_scales
from fmicpem.diagnosis.setup import read_setup
from fmicpem.study import load_study

BANDWIDTHS = (0, 20, 100, 400, 1600)  # steps


def sandwich_sd(fit: Fit, lengths: list[int], bandwidth: int) -> float:
    """Newey-West standard deviation of a one-parameter least-squares ``fit`` (its first Jacobian column).
    The residual is made of equal segments of ``lengths``, one per compared signal; the score is summed over
    the signals at each step and weighted by the Bartlett kernel up to ``bandwidth`` lags."""
    j = fit.jac[:, 0]
    score = (j * fit.residual).reshape(len(lengths), lengths[0]).sum(axis=0)
    s = float(score @ score)
    for lag in range(1, bandwidth + 1):
        s += 2 * (1 - lag / (bandwidth + 1)) * float(score[lag:] @ score[:-lag])
    return float(np.sqrt(max(s, 0.0)) / (j @ j))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", nargs="*", default=["sensor_gain", "damping_mismatch", "stiffness_mismatch"],
                        choices=[c.name for c in synthetic.CASES if c.system == "oscillator"])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=100, help="noise seed of the first record (default 100)")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    print("| case | parameter | true | mean | scatter (sd) | least-squares sd | held | bootstrap bias | "
          "corrected mean | corrected scatter | bootstrap sd | held | "
          + " | ".join(f"Newey-West sd, {b} steps" for b in BANDWIDTHS) + " |")
    print("|---" * (12 + len(BANDWIDTHS)) + "|")
    folder = Path(tempfile.mkdtemp())
    for name in args.case:
        case = synthetic.case(name, "oscillator")
        if len(case.effects.items) != 1 or case.effects.items[0].kind in synthetic.RANDOM_KINDS:
            parser.error(f"--case {name}: only cases of one deterministic effect have a single candidate")
        (effect,) = case.effects.items
        study = load_study(case.study)
        setup = read_setup(study)
        replayer = Replayer(study, setup)
        rows = []
        for seed in range(args.seeds):
            path = synthetic.generate_record(study, case.effects, folder / f"{name}_{seed}.csv", noise=0.01,
                                             excitation=case.calibration.excitation(study), seed=args.first_seed + seed,
                                             duration=case.duration)
            record = read_record(path, setup.channels, study.settings.dt, inputs=replayer.inputs)
            objective = Objective(replayer, record, error_scales(replayer, record))
            candidate = next(c for c in library(replayer, record).candidates
                             if c.kind == effect.kind and c.location == effect.location
                             and (c.kind != "parameter" or set(c.names) == set(effect.params)))
            fit = calibrate(candidate, objective)
            lengths = [len(record.signals[s]) for s in replayer.compared]
            n_eff = effective_size(fit.residual, lengths)
            low, high = intervals(fit, len(fit.residual), n_eff)[0]
            raw = fit.x[0]
            draws = NoiseBootstrap(objective, [fit], fit.effects, args.first_seed + seed).run()  # see the docstring
            spread = draws.spread(0)
            sandwich = [sandwich_sd(fit, lengths, b) for b in BANDWIDTHS]
            draws.correct(0)  # as the engine does for a selected effect
            wide_low, wide_high = intervals(fit, len(fit.residual), n_eff, at_least=spread[:1])[0]
            rows.append([raw, (high - low) / 2 / 1.96, low, high, spread[0], wide_low, wide_high,
                         fit.bias[0], fit.x[0], *sandwich])
        r = np.array(rows)
        parameter = candidate.names[0]
        true = float(next(iter(effect.params.values())))
        held = np.mean((r[:, 2] <= true) & (true <= r[:, 3]))
        held_wide = np.mean((r[:, 5] <= true) & (true <= r[:, 6]))
        print(f"| {name} | {parameter} | {true:g} | {r[:, 0].mean():.6g} | {r[:, 0].std(ddof=1):.3g} | "
              f"{r[:, 1].mean():.3g} | {held:.2f} | {r[:, 7].mean():.3g} | {r[:, 8].mean():.6g} | "
              f"{r[:, 8].std(ddof=1):.3g} | {r[:, 4].mean():.3g} | {held_wide:.2f} | "
              + " | ".join(f"{v:.3g}" for v in r[:, 9:].mean(axis=0)) + " |", flush=True)


if __name__ == "__main__":
    main()
