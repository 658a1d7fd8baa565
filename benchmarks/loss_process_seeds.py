"""How well does the diagnosis estimate a signal-loss process? Its estimates over many realisations.

Run: ``python benchmarks/loss_process_seeds.py [--system active_truncation] [--duration 400] [--seeds 10]
[--first-seed 0] [--noise 0] [--workers 2] [--keep DIR]``.

For each of ``--seeds`` seeds from ``--first-seed`` on, the suite's ``actuator_signal_loss`` case of ``--system``
(:func:`fmicpem.diagnosis.synthetic.case`) gets a calibration record of ``--duration`` seconds with that seed
(its noise and its loss realisation), the hold events are searched on the actuator chain
(:func:`~fmicpem.diagnosis.loss.signal_loss_fits`), and the loss process behind them is estimated by the
diagnosis's indirect inference (:class:`~fmicpem.diagnosis.loss.LossProcess`, its simulations seeded with
the record's seed, so that the records' errors are independent). The script prints per record the events
drawn and found, the estimates with their 95 % intervals, their errors against the parameters that drew the
realisation and against what the realisation holds (:func:`~fmicpem.diagnosis.synthetic.realised_parameters`),
and then per parameter: the mean error, the mean error in ln against the truth, against the realisation and
of the realisation itself, each with its standard error (the ln errors are free of the +sd^2 / 2 that a
mean of ratios adds to an estimate scattered by sd), the scatter of the estimates, the scatter the intervals
imply (half their width in ln, over 1.96), and how many intervals hold the truth.

Records run on ``--workers`` processes, one per record; the numbers do not depend on the number of workers.
With ``--keep`` the records are kept there and reused by a later run.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from fmicpem.diagnosis import synthetic
from fmicpem.diagnosis.calibrate import Objective
from fmicpem.diagnosis.effects import Effects
from fmicpem.diagnosis.loss import LossProcess, signal_loss_fits
from fmicpem.diagnosis.records import read_record
from fmicpem.diagnosis.replay import Replayer, error_scales
from fmicpem.diagnosis.setup import read_setup
from fmicpem.diagnosis.synthetic.generator import generate_record

NAMES = ("probability", "rate")


def estimate(system: str, seed: int, duration: float, noise: float, folder: str) -> dict:
    """One record's row: events, estimates, intervals and errors (see the module docstring)."""
    started = time.perf_counter()
    case = dataclasses.replace(synthetic.case("actuator_signal_loss", system), seed=seed, duration=duration,
                               noise=noise)
    study = case.load_study()
    path, _ = case.record_paths(folder)
    path = path.with_name(f"{path.stem}_seed{seed}_{duration:g}s.csv")
    if not path.exists():  # written under another name first, so that a killed run leaves no partial record
        part = generate_record(study, case.effects, path.with_name(f"{path.stem}_part.csv"),
                               excitation=case.calibration.excitation(study), noise=noise, seed=seed,
                               duration=duration)
        part.replace(path)
    setup = read_setup(study)
    replayer = Replayer(study, setup)
    record = read_record(path, setup.channels, study.settings.dt, setup.time_column, replayer.inputs)
    objective = Objective(replayer, record, error_scales(replayer, record), None)
    (effect,) = case.effects.items
    (fit,) = signal_loss_fits(objective, Effects(), [effect.location])
    process = LossProcess(objective, Effects(), fit, seed=seed)
    found = process.run() or {name: dict.fromkeys(("value", "low", "high"), math.nan) for name in NAMES}
    realised = next(iter(synthetic.realised_parameters(case).values()))
    row = {"seed": seed, "found": fit.events, "simulated": process.runs, "mismatch": process.mismatch}
    for name in NAMES:
        true, value = float(effect.params[name]), found[name]["value"]
        row |= {f"{name}": value, f"{name}_low": found[name]["low"], f"{name}_high": found[name]["high"],
                f"{name}_error": value / true - 1, f"{name}_vs_realised": value / realised[name] - 1,
                f"{name}_held": found[name]["low"] <= true <= found[name]["high"]}
    return row | {"seconds": time.perf_counter() - started}


def summary(rows: pd.DataFrame, truth: dict[str, float]) -> pd.DataFrame:
    """Per parameter: mean error against the truth and the realisation; mean ln errors (estimate against the
    truth, estimate against the realisation, realisation against the truth) with their standard errors; the
    estimates' scatter and the one the intervals imply (both relative, in ln); how many intervals hold the
    truth."""
    out = []
    for name in NAMES:
        implied = np.log(rows[f"{name}_high"] / rows[f"{name}_low"]) / (2 * 1.96)
        ln_error, ln_vs_realised = np.log1p(rows[f"{name}_error"]), np.log1p(rows[f"{name}_vs_realised"])
        ln = {"ln_error": ln_error, "ln_vs_realised": ln_vs_realised, "ln_realised": ln_error - ln_vs_realised}
        out.append({"parameter": name, "true": truth[name], "mean": rows[name].mean(),
                    "mean_error": rows[f"{name}_error"].mean(), "mean_vs_realised": rows[f"{name}_vs_realised"].mean()}
                   | {key: f"{v.mean():+.4f} ({v.std(ddof=1) / np.sqrt(len(v)):.4f})" for key, v in ln.items()}
                   | {"scatter": float(np.std(np.log(rows[name]), ddof=1)), "implied": float(implied.mean()),
                      "held": f"{int(rows[f'{name}_held'].sum())}/{len(rows)}"})
    return pd.DataFrame(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--system", default="active_truncation", choices=("oscillator", "active_truncation"))
    parser.add_argument("--duration", type=float, default=400.0, help="record length [s]")
    parser.add_argument("--seeds", type=int, default=10, help="number of records (one seed each)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--noise", type=float, default=0.0, help="fraction of each channel's RMS")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--keep", help="keep the records in this folder (and reuse them)")
    args = parser.parse_args()
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.keep or scratch
        Path(folder).mkdir(parents=True, exist_ok=True)
        with ProcessPoolExecutor(args.workers) as pool:
            futures = [pool.submit(estimate, args.system, seed, args.duration, args.noise, folder)
                       for seed in range(args.first_seed, args.first_seed + args.seeds)]
            rows = []
            for future in futures:
                rows.append(future.result())
                r = rows[-1]
                print(f"seed {r['seed']}: {r['found']} events found, probability {r['probability']:.5f} "
                      f"({r['probability_error']:+.1%}), rate {r['rate']:.2f} ({r['rate_error']:+.1%}), "
                      f"{r['seconds']:.0f} s", flush=True)
    table = pd.DataFrame(rows)
    truth = synthetic.case("actuator_signal_loss", args.system).effects.items[0].params
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(table.round(5).to_string(index=False))
        print(summary(table, truth).round(4).to_string(index=False))
    print(f"{args.seeds} records of {args.duration:g} s at noise {args.noise:g}, {args.workers} workers: "
          f"{time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
