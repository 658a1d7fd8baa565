"""Loop gain of the active-truncation coupling (an independent check of the delay instability,
docs/active_truncation_study.md; the computation is :mod:`fmicpem.examples.truncation_loop`).

    python benchmarks/loop_gain_active_truncation.py [--alpha 0.8 0.5 0.2] [--force-filter TC] [--time-domain T]

For each truncation ratio, at frequencies f [Hz], the eigenvalues of G = Y_1 H Z_2 (80-element segments,
linear, no drag). ``--force-filter TC``: H is a first-order low-pass 1 / (1 + i omega TC) on the measured
force (the ``first_order`` artefact with time constant TC [s]; the studies' variant uses 0.016 s); without
it H = 1. Also printed: from 5 Hz up, the largest |lambda| and where |lambda| >= 1 (200 log-spaced frequencies),
where a loop delay can make the coupling marginal or unstable; and the delay margin (:func:`delay_margin`, 400
log-spaced frequencies from 0.02 to 50 Hz), the smallest total loop delay (force side plus actuation side) that
makes the linear loop unstable, without and with the drag linearised about the static shape in the current
(:func:`drag_damping`). ``--time-domain T`` checks the margin on the study files (the force-filter variant when
TC is its 0.016 s, the Table 5.1 files when TC = 0): co-simulations of T seconds with pure delays of k tau* / 2 on
each side and no other artefact, k = 0.85, 1.15, 1.5, each with its status and the time it reached.
"""

from __future__ import annotations

import argparse

import numpy as np

from fmicpem.examples.active_truncation import FORCE_FILTER, study_path
from fmicpem.examples.truncation_loop import delay_margin, loop_eigenvalues
from fmicpem.fmu import build_all
from fmicpem.study import load_study

MARGIN_FACTORS = (0.85, 1.15, 1.5)
FREQUENCIES = (0.2, 0.415, 1.0, 2.0, 5.0, 8.0, 10.0, 12.5, 15.0, 20.0, 25.0, 30.0, 37.5, 45.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alpha", type=float, nargs="+", default=[0.8, 0.5, 0.2])
    parser.add_argument("--force-filter", type=float, default=0.0, metavar="TC",
                        help="time constant [s] of a first-order low-pass on the measured force (default: none)")
    parser.add_argument("--time-domain", type=float, default=0.0, metavar="T",
                        help="also co-simulate pure delays around the margin for T seconds (default: no)")
    args = parser.parse_args()
    variants = {0.0: "", FORCE_FILTER: "force_filter"}
    if args.time_domain and args.force_filter not in variants:
        parser.error(f"--time-domain needs --force-filter 0 or {FORCE_FILTER} (the study files' values)")
    build_all()
    high = np.geomspace(5.0, 50.0, 200)
    grid = np.geomspace(0.02, 50.0, 400)
    for alpha in args.alpha:
        lam = loop_eigenvalues(alpha, FREQUENCIES, args.force_filter)
        print(f"alpha = {alpha}, force filter {args.force_filter:g} s: f [Hz], |lambda_1|, |lambda_2|, phase [deg]")
        for f, (a, b) in zip(FREQUENCIES, lam):
            print(f"  {f:6.3f}  {abs(a):.4f} {abs(b):.4f}  "
                  f"{np.degrees(np.angle(a)):7.1f} {np.degrees(np.angle(b)):7.1f}")
        modulus = np.abs(loop_eigenvalues(alpha, high, args.force_filter)).max(axis=1)
        above = high[modulus >= 1.0]
        where = (f"{above.size} of {high.size} frequencies, {above.min():.1f}-{above.max():.1f} Hz" if above.size
                 else "none")
        print(f"  5-50 Hz: largest |lambda| {modulus.max():.3f} at {high[modulus.argmax()]:.1f} Hz; "
              f"|lambda| >= 1: {where}")
        tau, f_c = delay_margin(grid, loop_eigenvalues(alpha, grid, args.force_filter))
        dragged, f_d = delay_margin(grid, loop_eigenvalues(alpha, grid, args.force_filter, drag=True))
        print(f"  delay margin: {tau * 1e3:.1f} ms total loop delay, at {f_c:.2f} Hz; with the drag linearised in "
              f"the current: {dragged * 1e3:.1f} ms, at {f_d:.2f} Hz")
        if args.time_domain:
            study = load_study(study_path(alpha, variants[args.force_filter])).with_settings(t_end=args.time_domain)
            for k in MARGIN_FACTORS:
                run = study.run(dict(zip(study.names, study.nominal), delay_f=k * tau / 2, delay_v=k * tau / 2))
                print(f"    delays 2 x {k * tau / 2 * 1e3:.1f} ms ({k} tau*): {run.status} at t = {run.time[-1]:.2f} s")


if __name__ == "__main__":
    main()
