"""Benchmark of fmicpem.uq: cost of one AK-MCS enrichment step in 12-D and evaluations to convergence.

Run: ``python benchmarks/bench_uq.py [--large]`` (prints Markdown tables; about 2 min, ``--large`` adds a
1e7-point population scan for its peak memory, a few minutes more).

1. Thesis-like 12-D problem: the marginals of thesis Table 5.1 (lambda = 1/60, dt = 10 ms) and a synthetic
   fidelity phi(theta) (smooth, with interactions and a kink), N = 300 nested-LHS points, 1e6 Monte Carlo
   points: time of the sparse PCE, the PC-Kriging fit (10 BOBYQA starts), the numpy prediction of mean and
   std on 1e6 points (OpenTURNS' own prediction timed on 1e4 points for comparison), peak memory of that
   prediction, and one full AK-MCS enrichment step (fit + population scan + K = 16 selection; forced with
   tolerance 0, as the bounds criterion already holds on the initial design).
2. Thesis Example 12 and the four-branch function (x ~ N(0, I2), failure M <= 0): evaluations to
   convergence, P_f and its CI against crude Monte Carlo with 1e7 points.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
import tracemalloc

import numpy as np
import openturns as ot

from fmicpem.uq import AKMCS, PCK, LimitState, SparsePCE, nested_lhs

LAMBDA, DT = 1 / 60, 0.01
TABLE_5_1 = [ot.Normal(1, 0.015), ot.Normal(1, 0.015), ot.Normal(0, 0.05 / LAMBDA ** 3),
             ot.Normal(0, 0.05 / LAMBDA ** 3), ot.Uniform((0.025 / LAMBDA ** 3) ** 2, (0.05 / LAMBDA ** 3) ** 2),
             ot.Uniform((0.025 / LAMBDA ** 3) ** 2, (0.05 / LAMBDA ** 3) ** 2), ot.Uniform(0, 5 * DT),
             ot.Uniform(0.01, 0.1), ot.Uniform(0.1, 0.5), ot.Uniform(0, 5 * DT), ot.Uniform(0.01, 0.1),
             ot.Uniform(0.1, 0.5)]
DIST12 = ot.JointDistribution(TABLE_5_1)
PHI_ADM = 0.5  # P[phi12 <= 0.5] ~ 4e-3 (crude MC)
MEAN12 = np.array([m.getMean()[0] for m in TABLE_5_1])
STD12 = np.array([m.getStandardDeviation()[0] for m in TABLE_5_1])


def phi12(theta: np.ndarray) -> np.ndarray:
    """Synthetic fidelity: gains and their ratio, gain-bias interactions, signal-loss duration x delays."""
    z = (theta - MEAN12) / STD12
    return (1.32 - 0.05 * z[:, 0] ** 2 - 0.03 * (z[:, 0] - z[:, 1]) ** 2 - 0.02 * z[:, 0] * z[:, 2]
            - 0.04 * np.maximum(z[:, 8], 0) * (1 + 0.5 * z[:, 6]) - 0.02 * z[:, 9] * z[:, 6]
            + 0.03 * np.sin(z[:, 3] + z[:, 1]) - 0.005 * z[:, 4])


def example_12(x: np.ndarray) -> np.ndarray:
    return 20 - (x[:, 0] - x[:, 1]) ** 2 - 8 * (x[:, 0] + x[:, 1] - 4) ** 3


def four_branch(x: np.ndarray) -> np.ndarray:
    a, b = x[:, 0], x[:, 1]
    return np.min([3 + 0.1 * (a - b) ** 2 - (a + b) / np.sqrt(2), 3 + 0.1 * (a - b) ** 2 + (a + b) / np.sqrt(2),
                   (a - b) + 6 / np.sqrt(2), (b - a) + 6 / np.sqrt(2)], axis=0)


def _timed(f, *args, **kw):
    t0 = time.perf_counter()
    out = f(*args, **kw)
    return out, time.perf_counter() - t0


def bench_12d(large: bool) -> None:
    design, t_design = _timed(nested_lhs, DIST12, 75, levels=2, seed=0)
    X, Y = design.x, phi12(design.x)
    pce, t_pce = _timed(SparsePCE(DIST12).fit, X, Y)
    pck, t_pck = _timed(PCK(DIST12, seed=1).fit, X, Y, pce_result=pce)
    xv = np.asarray(DIST12.getSample(10_000))
    yv = phi12(xv)
    err = {name: np.mean((f(xv) - yv) ** 2) / yv.var() for name, f in
           (("PCE", pce.predict), ("PCK", lambda x: pck.predict(x)[0]))}
    population = np.asarray(DIST12.getSample(1_000_000))
    tracemalloc.start()
    _, t_pred = _timed(pck.predict, population)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()

    def ot_predict(x):
        pck.gp.getMetaModel()(x)
        ot.GaussianProcessConditionalCovariance(pck.gp).getConditionalMarginalVariance(x)

    _, t_ot = _timed(ot_predict, population[:10_000])
    ak = AKMCS(DIST12, LimitState(PHI_ADM), batch_size=16, budget=16, n_mc_initial=1_000_000, seed=2,
               tolerance=0.0, pck=PCK(DIST12, seed=1))  # tolerance 0: one enrichment step whatever the bounds
    result, t_ak = _timed(ak.run, X, Y, phi12)
    reference = np.mean(phi12(np.asarray(DIST12.getSample(2_000_000))) <= PHI_ADM)
    print(f"## 12-D step: N = {len(Y)}, thesis Table 5.1 marginals, synthetic phi\n")
    print("| item | value |\n|---|---|")
    rows = [("nested LHS 75 x 2^2 (20 candidates per level)", f"{t_design:.2f} s"),
            ("sparse PCE (LARS, degree scan)", f"{t_pce:.1f} s: degree {pce.degree}, {pce.n_terms} terms, "
                                               f"LOO {pce.loo_error:.2e}, tried {sorted(pce.degree_loo)}"),
            ("PC-Kriging fit (10 BOBYQA starts)", f"{t_pck:.1f} s"),
            ("validation error / Var on 1e4 MC points", f"PCE {err['PCE']:.2e}, PCK {err['PCK']:.2e}"),
            ("numpy mean + std on 1e6 points", f"{t_pred:.1f} s, peak {peak / 2 ** 20:.0f} MiB (tracemalloc)"),
            ("OpenTURNS mean + variance on 1e4 points", f"{t_ot:.1f} s (x 100 = {100 * t_ot:.0f} s for 1e6)"),
            ("AK-MCS, 2 steps (fit + scan 1e6 + select 16, then fit + scan)",
             f"{t_ak:.1f} s = {t_ak / len(result.history):.1f} s per step; {result.history[0].selection}"),
            ("P_f (phi <= 0.5) after the step, 95 % CI; crude MC 2e6",
             f"{result.pf:.3e} [{result.ci[0]:.3e}, {result.ci[1]:.3e}]; {reference:.3e}")]
    for name, value in rows:
        print(f"| {name} | {value} |")
    if large:
        code = "from benchmarks.bench_uq import _large_child; _large_child()"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                             cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        print(out.stdout.strip().splitlines()[-1])


def _rss_mib(field: str) -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(field)) / 1024


def _large_child() -> None:
    """In a fresh process: a budget-0 AK-MCS run on 1e7 points; time and resident memory (peak, and peak
    above the resident memory once the model is fitted)."""
    design = nested_lhs(DIST12, 75, levels=2, seed=0)
    X, Y = design.x, phi12(design.x)
    fitter = PCK(DIST12, seed=1)
    fitter.fit(X, Y)  # imports, caches and a first model, so the baseline holds what a scan needs besides
    base = _rss_mib("VmRSS:")
    big = AKMCS(DIST12, LimitState(PHI_ADM), n_mc_initial=10_000_000, n_mc_max=10_000_000, budget=0, seed=2,
                pck=fitter)
    res, t = _timed(big.run, X, Y, phi12)
    peak = _rss_mib("VmHWM:")
    print(f"| AK-MCS step on 1e7 points (fit + scan, budget 0), fresh process | {t:.0f} s, P_f {res.pf:.3e}; "
          f"peak RSS {peak:.0f} MiB, {peak - base:.0f} MiB above the fitted-model baseline |")


def bench_2d() -> None:
    dist = ot.JointDistribution([ot.Normal()] * 2)
    gen = np.random.default_rng(7)
    print("\n## Evaluations to convergence (x ~ N(0, I2), failure M <= 0, 16 initial LHS points, "
          "stop: (P_f+ - P_f-) <= 5 % P_f, CoV <= 5 %)\n")
    print("| function | K | evaluations | steps | P_f | 95 % CI | crude MC 1e7 | time |")
    print("|---|---|---|---|---|---|---|---|")
    for name, f in (("Example 12", example_12), ("four-branch", four_branch)):
        x_ref = (gen.standard_normal((1_000_000, 2)) for _ in range(10))
        reference = sum(np.count_nonzero(f(x) <= 0) for x in x_ref) / 1e7
        design = nested_lhs(dist, 16, seed=0)
        for k in (4, 8, 16):
            ak = AKMCS(dist, LimitState(0.0), batch_size=k, budget=300, seed=1,
                       pck=PCK(dist, pce=SparsePCE(dist, degrees=range(1, 6)), n_starts=5))
            res, t = _timed(ak.run, design.x, f(design.x), f)
            print(f"| {name} | {k} | {len(res.Y)} ({res.reason}) | {len(res.history)} | {res.pf:.3e} | "
                  f"[{res.ci[0]:.3e}, {res.ci[1]:.3e}] | {reference:.3e} | {t:.1f} s |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--large", action="store_true", help="also scan a 1e7-point population")
    args = parser.parse_args()
    print(f"# fmicpem.uq benchmark ({platform.processor() or platform.machine()}, Python "
          f"{platform.python_version()}, OpenTURNS {ot.__version__}, TBB threads {ot.TBB.GetThreadsNumber()})\n")
    bench_12d(args.large)
    bench_2d()


if __name__ == "__main__":
    main()
