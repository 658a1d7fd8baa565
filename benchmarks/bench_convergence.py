"""Convergence study of the active-truncation co-simulation at alpha = 0.8 (thesis Sec. 4.2.3, Fig. 4.8).

Run: ``python benchmarks/bench_convergence.py [--alpha 0.8] [--stop-time 200] [--figure PNG]`` (one process,
so one core; about 5 min at T = 200 s). Sweeps :data:`fmicpem.convergence.SWEEPS` around the nominal 80
elements, dt = 10 ms, eps_v = 1e-6 m/s, eps_f = 0.1 N with the study file's settings and excitation, prints
the Markdown table of eps_1, eps_2 (Eqs. 4.9-4.10), wall time per simulated second and passes per step, the
nominal wall time (mean +- standard deviation of the four nominal runs) and criterion (3.13) against the
fidelity values below (docs/convergence.md); then the dt sweep again with the FMUs' own 10 ms sub-steps.
"""

from __future__ import annotations

import argparse
import platform
import time
import warnings
from pathlib import Path

import numpy as np

from fmicpem.convergence import SWEEPS, ConvergenceStudy
from fmicpem.examples.active_truncation import load_truncation_study

# phi values of the alpha = 0.8 study to check (3.13) against: (label, {indicator: phi})
FIDELITY = [
    ("signal loss, Sec. 4.3.2 (docs/active_truncation.md)", {"phi_1": 1.27, "phi_2": 2.14}),
    ("thesis Table 5.2, E[phi]", {"phi_1": 1.32, "phi_2": 1.77}),
    ("thesis Table 5.2, E[phi] + 3 std", {"phi_1": 1.32 + 3 * 0.13, "phi_2": 1.77 + 3 * 0.17}),
    ("pure 5 ms delay (docs/active_truncation.md)", {"phi_1": 2.92}),
]

# which sweeps make the nominal error: the whole numerical error, or the coupling error of Sec. 3.2.2 only
COUNTED = [("all four", ("elements", "dt", "eps_v", "eps_f")), ("dt, eps_v, eps_f", ("dt", "eps_v", "eps_f"))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alpha", type=float, default=0.8, choices=(0.8, 0.5, 0.2))
    parser.add_argument("--stop-time", type=float, default=None, help="duration T [s] (default: the study's)")
    parser.add_argument("--figure", type=Path, metavar="PNG", help="also write the Fig. 4.8-like plot")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    study = load_truncation_study(args.alpha, args.stop_time)
    started = time.perf_counter()
    result = ConvergenceStudy(study).run()
    total = time.perf_counter() - started
    print(f"# Convergence study, alpha = {args.alpha}, T = {result.t_end:g} s "
          f"({platform.processor() or platform.machine()}, Python {platform.python_version()}), "
          f"{len(result.points)} runs in {total:.0f} s\n")
    print(result.table())
    nominal = [p.wall_per_second for p in result.points if p.value == result.nominal[p.parameter]]
    print(f"\nnominal wall time per simulated s: {np.mean(nominal):.4f} +- {np.std(nominal, ddof=1):.4f} "
          f"(4 runs)\n")
    print("| indicator | sweeps summed | sum of eps(nominal)^2 | (3.13) holds (factor 100) for phi <= |")
    print("|---|---|---|---|")
    for name in result.indicators:
        for label, swept in COUNTED:
            print(f"| {name} | {label} | {result.nominal_error_squared(name, swept):.3g} | "
                  f"{result.phi_limit(name, parameters=swept):.2f} |")
    print("\n| fidelity values | indicator | phi | sweeps summed | eps^2 / 10^(-2 phi) | (3.13) |")
    print("|---|---|---|---|---|---|")
    for label, phi in FIDELITY:
        for counted, swept in COUNTED:
            for v in result.criterion(phi, parameters=swept):
                print(f"| {label} | {v.indicator} | {v.phi:.2f} | {counted} | {v.ratio:.2g} | "
                      f"{'holds' if v.holds else 'fails'} |")
    if args.figure:
        print(f"\nfigure: {result.plot(args.figure)}")
    print("\ndt sweep with the FMUs' own sub-steps (max_internal_step = 10 ms, so 2 to 10 sub-steps above 10 ms):\n")
    print(ConvergenceStudy(study, {"dt": SWEEPS["dt"]}, substep=None).run().table())


if __name__ == "__main__":
    main()
