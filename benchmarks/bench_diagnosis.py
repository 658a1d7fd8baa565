"""Benchmark of the sim-to-real gap diagnosis on synthetic records whose effect is withheld (issue 6).

Run: ``python benchmarks/bench_diagnosis.py [--system oscillator|active_truncation|all] [--case NAME ...]
[--noise 0 0.01] [--duration T] [--workers N] [--out benchmarks/results/diagnosis_suite.csv] [--keep DIR]``.

Every case of :data:`fmicpem.diagnosis.synthetic.CASES` (an actuator, sensor or physical effect, one two-effect
case and a null case, on the coupled oscillators and on active truncation at alpha = 0.8) at every noise level
(default 0 and 1 % of each channel's RMS): a calibration and a validation record (another multisine seed and
1.5 times the amplitude) are generated from the nominal model with the effect injected, diagnosed with
``fmicpem.diagnosis.engine.diagnose`` (which sees only the nominal model and the records) and scored against
the injected effect (:func:`fmicpem.diagnosis.synthetic.score_case`). Printed: the per-case table and the
totals against the issue's targets (top-1 effect >= 90 %, location >= 95 %, parameter error <= 10 % without
noise and <= 20 % with it, validation gap reduction >= 80 % of the true effect's, null case not flagged);
written: the same rows (per case, then ``case == "TOTAL"``) to ``--out``.

Cost (2-core machine): one oscillator diagnosis takes a few minutes, one active-truncation diagnosis up to
20 minutes (issue 6's budget), so the whole suite at two noise levels takes hours; ``--system`` and
``--case`` run a part. With ``--keep DIR`` every case's diagnosis and score are written as soon as they
exist, and the same command run again resumes: finished cases are read back, not recomputed.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import time
import warnings
from pathlib import Path

import pandas as pd

from fmicpem.diagnosis.synthetic import CASES, TARGETS, run_suite
from fmicpem.fmu import build_all

RESULTS = Path(__file__).resolve().parent / "results" / "diagnosis_suite.csv"
COLUMNS = ["system", "case", "noise", "injected", "found", "effect_ok", "location_ok", "ambiguous_ok",
           "parameter_error", "realised_error", "parameter_ok", "interval_ok", "gap_reduction", "true_gap_reduction",
           "gap_ratio", "gap_ok", "null_ok", "extra_effects", "wall_time", "error"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", choices=("oscillator", "active_truncation", "all"), default="all")
    parser.add_argument("--case", nargs="*", default=None, help="case names (default: all of the system)")
    parser.add_argument("--noise", nargs="*", type=float, default=[0.0, 0.01],
                        help="noise levels, fractions of each channel's RMS (default 0 0.01)")
    parser.add_argument("--duration", type=float, default=None, help="record length [s] (default: the study's)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, default=RESULTS, help=f"CSV of the table (default {RESULTS})")
    parser.add_argument("--keep", type=Path, default=None, help="keep records and diagnosis.json files here")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    build_all()
    cases = [c for c in CASES if args.system in ("all", c.system) and (not args.case or c.name in args.case)]
    if not cases:
        sys.exit(f"no case matches --system {args.system} --case {' '.join(args.case or [])}")
    if args.duration is not None:
        cases = [dataclasses.replace(c, duration=args.duration) for c in cases]
    print(f"# Diagnosis suite: {len(cases)} cases x noise {', '.join(f'{n:g}' for n in args.noise)} "
          f"({platform.processor() or platform.machine()}, Python {platform.python_version()})", flush=True)
    started = time.perf_counter()
    table = run_suite(cases, args.noise, folder=args.keep, workers=args.workers,
                      progress=lambda message: print(f"[{time.perf_counter() - started:7.0f} s] {message}",
                                                     flush=True))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out, index=False)
    rows = table[table["case"] != "TOTAL"]
    with pd.option_context("display.width", 250, "display.max_columns", 40, "display.max_colwidth", 48,
                           "display.float_format", "{:.3g}".format):
        print("\n## Per case\n")
        print(rows[[c for c in COLUMNS if c in rows.columns]].to_string(index=False))
        print("\n## Totals (fraction of cases passing each check; targets: "
              + ", ".join(f"{k} >= {v:g}" for k, v in TARGETS.items()) + ")\n")
        totals = table[table["case"] == "TOTAL"]
        print(totals[["noise", *TARGETS, "parameter_error", "gap_ratio", "interval_ok", "targets_met"]]
              .to_string(index=False))
    print(f"\nwritten {args.out} ({time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()
