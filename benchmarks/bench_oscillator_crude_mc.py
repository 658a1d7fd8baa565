"""Crude Monte Carlo check of the oscillator study's P[phi < 0.70] (issue 4) through the exact 2-D reduction.

The coupled oscillators' transfer function (thesis Eq. 3.18) depends on theta = (alpha_s, tau_s, alpha_a,
tau_a) only through alpha = alpha_s alpha_a and tau = tau_s + tau_a, so phi(theta) = g(alpha, tau). This
script, on REAL co-simulations of ``models/oscillator/study.toml`` (T = 100 s, dt = 1 ms):

1. checks the reduction: pairs of theta with equal (alpha, tau) but different splits (fractional delays);
2. finds the limit state g = phi_adm: on each of ``--lines`` tau lines in [0, 40 ms], the failure region is
   alpha < a_lo(tau) or alpha > a_hi(tau); both roots by Brent's method in alpha (co-simulations at the split
   alpha_s = alpha_a = sqrt(alpha), tau_s = tau_a = tau / 2), after checking the sign of g - phi_adm at
   1 -+ 2 sigma_alpha (else alpha = 1) and at 1 -+ 5 sigma_alpha;
3. interpolates a_lo, a_hi in tau (cubic splines), then draws ``--samples`` theta from the study's own input
   distribution (seeded) and counts failures through the reduction: P_f with its 95 % Clopper-Pearson
   interval, an interpolation bracket (both root curves shifted outward / inward by the leave-one-out spline
   error + the reduction error + the root tolerance), and the same probability by 1-D quadrature over tau.

Run from the repository root: ``python -m benchmarks.bench_oscillator_crude_mc [--workers 1] [--budget 300]
[--seed 0] [--lines 9] [--samples 10000000]``. About 12 + 9 x 12 = 120 co-simulations of 7-15 s each on one
core: 20-35 min; the Monte Carlo itself takes seconds.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path

import numpy as np
import openturns as ot
from scipy.integrate import quad
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq

from fmicpem.study.loader import load_study
from fmicpem.study.study import Study
from fmicpem.uq.akmcs import clopper_pearson

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "models" / "oscillator" / "study.toml"
DOC = ROOT / "docs" / "oscillator_study.md"
XTOL = 2e-5  # root tolerance in alpha (sigma_alpha ~ 7e-3)
SPAN, INNER = 5.0, 2.0  # alpha brackets [1 - SPAN sigma, 1 - INNER sigma] and its mirror (sigma of alpha)
# (alpha, tau) of the reduction check; each point is run at the grid's split and at another one
CHECK = [(0.98, 0.0), (0.98, 0.0123457), (1.02, 0.0250003), (0.985, 0.0387), (1.015, 0.0391234), (1.0, 0.0305)]

_study: Study | None = None


def study() -> Study:
    """The oscillator study of this process (loaded once, with its emulated run)."""
    global _study
    if _study is None:
        _study = load_study(STUDY)
    return _study


def split(alpha: float, tau: float, f: float = 0.5, r: float = 1.0) -> list[float]:
    """theta (alpha_s, tau_s, alpha_a, tau_a) with alpha_s alpha_a = alpha and tau_s + tau_a = tau: tau_s at
    fraction f of its feasible range [max(0, tau - 20 ms), min(20 ms, tau)], alpha_s = r sqrt(alpha)."""
    lo, hi = max(0.0, tau - 0.02), min(0.02, tau)
    tau_s = lo + f * (hi - lo)
    return [r * math.sqrt(alpha), tau_s, math.sqrt(alpha) / r, tau - tau_s]


def phi(theta: list[float]) -> float:
    """phi of one real co-simulation of the study."""
    return study().evaluate(theta)["phi"].value


def check_pair(point: tuple[float, float]) -> tuple[float, float]:
    """phi at ``point`` = (alpha, tau) for two splits (the grid's and f = 0.137, r = 1.006)."""
    return phi(split(*point)), phi(split(*point, f=0.137, r=1.006))


def tau_line(tau: float, sigma: float, phi_adm: float) -> dict:
    """Roots a_lo < 1 < a_hi of g(alpha, tau) = phi_adm and the co-simulations spent on the line."""
    runs: dict[float, float] = {}

    def margin(alpha: float) -> float:
        if alpha not in runs:
            runs[alpha] = phi(split(alpha, tau))
        return runs[alpha] - phi_adm

    outer = (1.0 - SPAN * sigma, 1.0 + SPAN * sigma)
    inner = (1.0 - INNER * sigma, 1.0 + INNER * sigma)
    if not all(margin(a) < 0 for a in outer):
        raise RuntimeError(f"tau = {tau}: phi >= phi_adm at 1 -+ {SPAN} sigma_alpha, phi = {runs}")
    if not all(margin(a) > 0 for a in inner):  # fall back to alpha = 1 (phi there is the line's largest)
        inner = (1.0, 1.0)
        if margin(1.0) <= 0:
            raise RuntimeError(f"tau = {tau}: phi <= phi_adm at alpha = 1, phi = {runs}")
    a_lo, a_hi = brentq(margin, outer[0], inner[0], xtol=XTOL), brentq(margin, inner[1], outer[1], xtol=XTOL)

    def slope(root: float) -> float:  # |dphi/dalpha| from the two runs nearest the root on each side
        below = max((a for a in runs if a <= root), key=lambda a: a - root)
        above = min((a for a in runs if a > root), key=lambda a: a - root)
        return abs(runs[above] - runs[below]) / (above - below)

    print(f"tau = {tau * 1e3:.1f} ms: roots {a_lo:.6f}, {a_hi:.6f} ({len(runs)} runs)", file=sys.stderr, flush=True)
    return {"tau": tau, "a_lo": a_lo, "a_hi": a_hi, "slope": min(slope(a_lo), slope(a_hi)), "runs": runs}


def loo_error(x: np.ndarray, y: np.ndarray) -> float:
    """Largest error of the cubic spline through (x, y) without node i at x_i, over the interior nodes."""
    keep = np.ones(len(x), bool)
    errors = []
    for i in range(1, len(x) - 1):
        keep[:] = True
        keep[i] = False
        errors.append(abs(float(CubicSpline(x[keep], y[keep])(x[i])) - y[i]))
    return max(errors)


def run_map(fn: Callable, items: Iterable, workers: int) -> list:
    """``map(fn, items)`` in-process (1 worker) or on a process pool."""
    if workers <= 1:
        return list(map(fn, items))
    with ProcessPoolExecutor(workers) as pool:
        return list(pool.map(fn, items))


def crude_mc(dist: ot.Distribution, curves: dict[str, tuple[CubicSpline, CubicSpline]], n: int, seed: int,
             chunk: int = 1_000_000) -> dict[str, int]:
    """Failures among ``n`` draws of theta from ``dist`` for each named pair of root curves (a_lo, a_hi)."""
    ot.RandomGenerator.SetSeed(seed)
    fails = dict.fromkeys(curves, 0)
    for start in range(0, n, chunk):
        x = np.asarray(dist.getSample(min(chunk, n - start)))
        alpha, tau = x[:, 0] * x[:, 2], x[:, 1] + x[:, 3]
        for name, (a_lo, a_hi) in curves.items():
            fails[name] += int(np.count_nonzero((alpha < a_lo(tau)) | (alpha > a_hi(tau))))
    return fails


def integral(alpha: ot.Distribution, tau: ot.Distribution, a_lo: CubicSpline, a_hi: CubicSpline) -> float:
    """P_f = int f_tau(t) (F_alpha(a_lo(t)) + 1 - F_alpha(a_hi(t))) dt over the support of tau."""
    def integrand(t: float) -> float:
        return tau.computePDF(t) * (alpha.computeCDF(float(a_lo(t))) + alpha.computeComplementaryCDF(float(a_hi(t))))

    lo, hi = tau.getRange().getLowerBound()[0], tau.getRange().getUpperBound()[0]
    return quad(integrand, lo, hi, points=[0.5 * (lo + hi)], epsabs=1e-10, limit=200)[0]


def akmcs_from_docs() -> tuple[str, str]:
    """The AK-MCS rows 'P[phi < 0.70]' and 'co-simulations' of docs/oscillator_study.md, as written there."""
    text = DOC.read_text()
    rows = [re.search(rf"^\| {label} \| ([^|]+) \|", text, re.M) for label in (r"P\[phi < 0\.70\]", "co-simulations")]
    return tuple(row.group(1).strip() if row else "(not found)" for row in rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=1, help="co-simulation processes (default 1)")
    parser.add_argument("--budget", type=int, default=300, help="most co-simulations (default 300)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the Monte Carlo population (default 0)")
    parser.add_argument("--lines", type=int, default=9, help="tau lines in [0, 40 ms] (default 9)")
    parser.add_argument("--samples", type=int, default=10_000_000, help="Monte Carlo size (default 1e7)")
    args = parser.parse_args()
    start = time.perf_counter()
    s = study()
    dist, phi_adm = s.distribution(), s.phi_adm
    m = [dist.getMarginal(i) for i in range(4)]
    alpha_dist, tau_dist = m[0] * m[2], m[1] + m[3]
    sigma = alpha_dist.getStandardDeviation()[0]
    if 2 * len(CHECK) + 16 * args.lines > args.budget:
        raise SystemExit(f"about {2 * len(CHECK) + 16 * args.lines} co-simulations exceed --budget {args.budget}")

    pairs = run_map(check_pair, CHECK, args.workers)
    d_phi = max(abs(a - b) for a, b in pairs)
    taus = np.linspace(tau_dist.getRange().getLowerBound()[0], tau_dist.getRange().getUpperBound()[0], args.lines)
    lines = run_map(partial(tau_line, sigma=sigma, phi_adm=phi_adm), taus, args.workers)
    n_runs = 2 * len(CHECK) + sum(len(line["runs"]) for line in lines)

    lo_y, hi_y = np.array([line["a_lo"] for line in lines]), np.array([line["a_hi"] for line in lines])
    d_red = d_phi / min(line["slope"] for line in lines)  # reduction error as an alpha shift
    shift = max(loo_error(taus, lo_y), loo_error(taus, hi_y)) + d_red + XTOL
    curves = {name: (CubicSpline(taus, lo_y + k * shift), CubicSpline(taus, hi_y - k * shift))
              for name, k in (("central", 0), ("low", -1), ("high", 1))}
    fails = crude_mc(dist, curves, args.samples, args.seed)
    n = args.samples
    ci = clopper_pearson(fails["central"], n)
    exact = {name: integral(alpha_dist, tau_dist, *c) for name, c in curves.items()}
    wall = time.perf_counter() - start

    print("Reduction check (same alpha_s alpha_a, tau_s + tau_a; splits (f, r) = (0.5, 1) and (0.137, 1.006)):\n")
    print("| alpha | tau [ms] | phi, split 1 | phi, split 2 | abs. difference |\n|---|---|---|---|---|")
    for (a, t), (p1, p2) in zip(CHECK, pairs):
        print(f"| {a} | {t * 1e3:.4f} | {p1:.10f} | {p2:.10f} | {abs(p1 - p2):.2e} |")
    print(f"\nLimit state phi = {phi_adm} (sigma_alpha = {sigma:.5f}):\n")
    print("| tau [ms] | a_lo | a_hi | (a_lo - 1) / sigma | (a_hi - 1) / sigma | co-simulations |\n"
          "|---|---|---|---|---|---|")
    for line in lines:
        print(f"| {line['tau'] * 1e3:.1f} | {line['a_lo']:.6f} | {line['a_hi']:.6f} | {(line['a_lo'] - 1) / sigma:.3f} "
              f"| {(line['a_hi'] - 1) / sigma:.3f} | {len(line['runs'])} |")
    print(f"\nRoot-curve shift of the bracket: {shift:.2e} in alpha ({shift / sigma:.3f} sigma) = LOO spline error "
          f"{shift - d_red - XTOL:.2e} + reduction {d_red:.1e} + tolerance {XTOL:.0e}\n")
    print("| method | P[phi < 0.70] | 95 % interval | co-simulations |\n|---|---|---|---|")
    pf_doc, runs_doc = akmcs_from_docs()
    print(f"| AK-MCS (docs/oscillator_study.md) | {pf_doc} | | {runs_doc} |")
    print(f"| crude MC via the reduction, N = {n:.0e}, seed {args.seed} | {fails['central'] / n:.5f} "
          f"({fails['central']} failures) | [{ci[0]:.5f}, {ci[1]:.5f}] | {n_runs} |")
    print(f"| interpolation bracket (MC, same draws) | | [{fails['low'] / n:.5f}, {fails['high'] / n:.5f}] | |")
    print(f"| quadrature over tau (central; bracket) | {exact['central']:.5f} | "
          f"[{exact['low']:.5f}, {exact['high']:.5f}] | |")
    print(f"\nWall time {wall:.0f} s ({args.workers} worker(s)), {n_runs} co-simulations.")


if __name__ == "__main__":
    main()
