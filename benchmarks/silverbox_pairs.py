"""How much does the Silverbox k3 move between repeats of the experiment, against its reported intervals?

Run: ``python benchmarks/silverbox_pairs.py [--data SNLS80mV.csv] [--out DIR]`` (about 2 minutes on one core).

The Silverbox record (``fmicpem.examples.silverbox``) holds 10 realisations of its multisine after the
arrow. The example diagnoses the first two. This script builds the example's linear model (its steps 1-2,
in ``--out``), then fits m, c, k and k3 together on each of the five pairs of realisations alone, on the
diagnosis's objective (error scales, :func:`fmicpem.diagnosis.calibrate.calibrate`). It prints per pair the
fitted k3, its least-squares standard deviation (:func:`~fmicpem.diagnosis.calibrate.intervals`) and its
spread over measurement noise (:mod:`fmicpem.diagnosis.bootstrap`, the study's seed), then the scatter of
k3 over the pairs: the standard deviation that repeats of the test would show.
"""

from __future__ import annotations

import argparse
import os
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from fmicpem.diagnosis.bootstrap import NoiseBootstrap
from fmicpem.diagnosis.calibrate import Objective, calibrate, effective_size, intervals
from fmicpem.diagnosis.candidates import Candidate
from fmicpem.diagnosis.records import read_record
from fmicpem.diagnosis.replay import Replayer, error_scales
from fmicpem.diagnosis.setup import read_setup
from fmicpem.examples.silverbox import (ARROW, DEFAULT_DATA, FS, REALISATION, fit_linear, initial_guess,
                                        write_records, write_study)
from fmicpem.fmu import build_all
from fmicpem.study import load_study

PAIRS = 5
K3_START = 3.8  # the example's fit, in the model's units (F = V1, x = V2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(os.environ.get("FMICPEM_SILVERBOX", DEFAULT_DATA)))
    parser.add_argument("--out", type=Path, default=Path("silverbox_pairs_out"))
    args = parser.parse_args()
    if not args.data.is_file():
        parser.error(f"{args.data}: no Silverbox data file (give --data or set FMICPEM_SILVERBOX)")
    warnings.simplefilter("ignore")
    build_all()
    args.out.mkdir(parents=True, exist_ok=True)
    estimation, _ = write_records(args.data, args.out)
    guess = initial_guess(pd.read_csv(estimation))
    write_study(args.out, guess)
    linear = fit_linear(args.out / "diagnose.toml", estimation, guess)
    study = load_study(write_study(args.out, linear))
    setup = read_setup(study)
    replayer = Replayer(study, setup)
    names = ("m", "c", "k", "k3")
    start = (linear["m"], linear["c"], linear["k"], K3_START)
    candidate = Candidate("parameter", "component:osc", names, tuple(0.3 * v for v in start[:3]) + (-100 * start[2],),
                          tuple(3.0 * v for v in start[:3]) + (100 * start[2],), start[:3] + (0.0,), (start,))
    frame = pd.read_csv(args.data).iloc[:, :2]
    frame = frame - frame.mean()
    print("| pair (realisations) | k3 | least-squares sd | bootstrap sd |")
    print("|---|---|---|---|")
    k3 = []
    for pair in range(PAIRS):
        part = frame.iloc[ARROW + 2 * pair * REALISATION:ARROW + 2 * (pair + 1) * REALISATION].reset_index(drop=True)
        part.insert(0, "time", np.arange(len(part)) / FS)
        path = args.out / f"pair_{pair}.csv"
        part.to_csv(path, index=False)
        record = read_record(path, setup.channels, study.settings.dt, setup.time_column, replayer.inputs)
        objective = Objective(replayer, record, error_scales(replayer, record))
        fit = calibrate(candidate, objective)
        low, high = intervals(fit, len(fit.residual), effective_size(fit.residual, [len(fit.residual)]))[3]
        spread = NoiseBootstrap(objective, [fit], fit.effects, study.settings.seed).run().spread(0)
        k3.append(fit.x[3])
        print(f"| {pair} ({2 * pair + 1}-{2 * pair + 2}) | {fit.x[3]:.4f} | {(high - low) / 2 / 1.96:.4f} | "
              f"{spread[3]:.4f} |", flush=True)
    print(f"\nk3 over the {PAIRS} pairs: mean {np.mean(k3):.4f}, scatter (sd) {np.std(k3, ddof=1):.4f}")


if __name__ == "__main__":
    main()
