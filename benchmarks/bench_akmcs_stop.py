"""How often AK-MCS ends confidently wrong on the four-branch function, stopping at the first step that meets
the stop rule (stop_steps = 1) or at the second of two consecutive ones (stop_steps = 2).

Run: ``python -m benchmarks.bench_akmcs_stop [--seeds 20] [--initial 16] [--batch 8]`` from the repository
root (prints Markdown; about 6 s per seed, longer for a run that sees no failure for a while: it scans the
largest population, 1e7 points, at each such step). Seed s draws the initial design (16 nested-LHS points) and seeds
the AK-MCS (K = 8, budget 200, tolerance 5 %, CoV 5 %: the set-up of tests/test_uq_akmcs.py). The reference is
crude Monte Carlo with 1e7 points and its 95 % Clopper-Pearson interval. A run is wrong when the reference lies
outside its own 95 % CI ("CI misses"); its P_f lying outside the reference's interval ("P_f outside ref.") mostly
reflects the sampling error of the surrogate's own population (CoV up to 5 %, against +-0.9 % for the reference).
"""

from __future__ import annotations

import argparse

import numpy as np
import openturns as ot

from benchmarks.bench_uq import four_branch
from fmicpem.uq import AKMCS, PCK, LimitState, SparsePCE, nested_lhs
from fmicpem.uq.akmcs import clopper_pearson

DIST = ot.JointDistribution([ot.Normal()] * 2)
N_REF = 10_000_000


def reference() -> tuple[float, tuple[float, float]]:
    """Crude MC P_f of the four-branch function with N_REF points and its 95 % interval."""
    gen = np.random.default_rng(123)
    fails = sum(int(np.count_nonzero(four_branch(gen.standard_normal((1_000_000, 2))) <= 0))
                for _ in range(N_REF // 1_000_000))
    return fails / N_REF, clopper_pearson(fails, N_REF)


def run(seed: int, stop_steps: int, initial: int, batch: int):  # noqa: ANN201 (AKMCSResult)
    """One AK-MCS run with ``initial`` design points, ``batch`` points per step, both seeded by ``seed``."""
    design = nested_lhs(DIST, initial, seed=seed)
    pck = PCK(DIST, pce=SparsePCE(DIST, degrees=range(1, 6)), n_starts=5)
    ak = AKMCS(DIST, LimitState(0.0), batch_size=batch, budget=200, pck=pck, seed=seed, stop_steps=stop_steps)
    return ak.run(design.x, four_branch(design.x), four_branch)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds 0 .. N-1 (default 20)")
    parser.add_argument("--initial", type=int, default=16, help="initial design size (default 16)")
    parser.add_argument("--batch", type=int, default=8, help="AK-MCS batch size K (default 8)")
    args = parser.parse_args()
    seeds = range(args.seeds)
    pf_ref, (lo, hi) = reference()
    print(f"crude MC (1e7 points): P_f = {pf_ref:.4e}, 95 % interval [{lo:.4e}, {hi:.4e}]; AK-MCS from "
          f"{args.initial} points, K = {args.batch}\n")
    print("| stop_steps | seeds | CI misses the reference (seeds) | P_f outside ref. | median / largest rel. error "
          "| mean evaluations | not converged |")
    print("|---|---|---|---|---|---|---|")
    for k in (1, 2):
        results = [run(seed, k, args.initial, args.batch) for seed in seeds]
        misses = [s for s, r in zip(seeds, results) if not r.ci[0] <= pf_ref <= r.ci[1]]
        outside = [s for s, r in zip(seeds, results) if not lo <= r.pf <= hi]
        error = [abs(r.pf - pf_ref) / pf_ref for r in results]
        print(f"| {k} | {len(seeds)} | {len(misses)} {misses} | {len(outside)} | {np.median(error):.1%} / "
              f"{max(error):.1%} | "
              f"{np.mean([len(r.Y) for r in results]):.1f} | {sum(not r.converged for r in results)} |")


if __name__ == "__main__":
    main()
