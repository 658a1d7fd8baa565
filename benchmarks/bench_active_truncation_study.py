"""The 12-D active-truncation fidelity studies (thesis Ch. 5, Table 5.1) beside the thesis's numbers.

    python benchmarks/bench_active_truncation_study.py [--alpha 0.8 0.5 0.2] [--out DIR] [--workers 2]
                                                       [--budget N] [--variant force_filter] [--report-only]

For each alpha it runs ``fmicpem fidelity models/active_truncation/study_alpha_<alpha>.toml --out DIR/alpha_<alpha>``
(``--resume`` when the folder holds runs, so an interrupted benchmark continues), then prints, from the
summary.json files: E[phi_i] and std[phi_i] beside Table 5.2, the leading total Sobol' indices, P_f = P[phi_1 < 0.8]
with its interval beside the thesis's 3.6e-4, 8.7e-5, 4.8e-5, the number of co-simulations (thesis: 256 +
about 60 x 16 at alpha = 0.8), the wall time and the peak resident memory of the study process, and the
acceptance checks of issue 5, each PASS or FAIL. ``--report-only`` reads existing folders without running.
``--variant force_filter`` runs ``study_alpha_<alpha>_force_filter.toml`` instead (Table 5.1 plus a low-pass on
the measured force, docs/active_truncation_study.md).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

from fmicpem.examples.active_truncation import study_path

ROOT = Path(__file__).resolve().parents[1]
THESIS_MEAN = {"phi_1": {0.8: 1.32, 0.5: 1.43, 0.2: 1.68}, "phi_2": {0.8: 1.77, 0.5: 1.74, 0.2: 1.72},
               "phi_3": {0.8: 1.01, 0.5: 0.86, 0.2: 0.50}}
THESIS_STD = {"phi_1": {0.8: 0.13, 0.5: 0.13, 0.2: 0.12}, "phi_2": {0.8: 0.17, 0.5: 0.18, 0.2: 0.18},
              "phi_3": {0.8: 0.18, 0.5: 0.18, 0.2: 0.18}}
THESIS_PF = {0.8: 3.6e-4, 0.5: 8.7e-5, 0.2: 4.8e-5}
THESIS_NAMES = {"gain_fx": 1, "gain_fz": 2, "bias_fx": 3, "bias_fz": 4, "noise_fx": 5, "noise_fz": 6, "delay_f": 7,
                "loss_probability_f": 8, "loss_rate_f": 9, "delay_v": 10, "loss_probability_v": 11,
                "loss_rate_v": 12}


def run_study(alpha: float, out: Path, workers: int, budget: int | None, variant: str = "") -> dict:
    """Run (or resume) one study (``variant`` as in :func:`study_path`) in a child process; wall time [s] and
    peak RSS [MiB] from /usr/bin/time."""
    study = study_path(alpha, variant)
    cmd = ["fmicpem", "fidelity", str(study), "--out", str(out), "--workers", str(workers)]
    if budget is not None:
        cmd += ["--budget", str(budget)]
    if (out / "runs.sqlite").exists():
        cmd.append("--resume")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    report = out.parent / f".time_alpha_{alpha}.txt"  # /usr/bin/time's report; the child's progress shows on stderr
    timed = ["/usr/bin/time", "-v", "-o", str(report), *cmd] if Path("/usr/bin/time").exists() else cmd
    out.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    proc = subprocess.run(timed, env=env)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        sys.exit(f"alpha = {alpha}: fmicpem fidelity failed (exit status {proc.returncode}; its message is above)")
    peak = re.search(r"Maximum resident set size \(kbytes\): (\d+)", report.read_text()) if report.exists() else None
    return {"wall_s": wall, "peak_mib": int(peak.group(1)) / 1024 if peak else None}


def leading(total: dict[str, float], k: int = 3) -> list[str]:
    """The k largest total Sobol' indices as thesis theta numbers, e.g. ['9', '1', '2']."""
    return [str(THESIS_NAMES[n]) for n, _ in sorted(total.items(), key=lambda kv: -(kv[1] or 0.0))[:k]]


def table(summaries: dict[float, dict]) -> list[str]:
    """Markdown rows: moments and Sobol' leaders against the thesis, P_f, evaluations."""
    lines = ["| alpha | indicator | E[phi] (thesis) | diff | std (thesis) | diff | LOO | leading S_T (theta_i) |",
             "|---|---|---|---|---|---|---|---|"]
    for alpha, s in summaries.items():
        for name, ind in s["indicators"].items():
            m, sd = ind["mean"], ind["std"]
            tm, ts = THESIS_MEAN[name][alpha], THESIS_STD[name][alpha]
            lines.append(f"| {alpha} | {name} | {m:.3f} ({tm}) | {100 * (m / tm - 1):+.0f} % | {sd:.3f} ({ts}) | "
                         f"{100 * (sd / ts - 1):+.0f} % | {ind['loo_error']:.3f} | "
                         f"{', '.join(leading(ind['total_order']))} |")
    lines += ["", "| alpha | P_f = P[phi_1 < 0.8] | 95 % interval | design fraction (95 %) | thesis | ratio | "
              "co-simulations (design + enrichment) |", "|---|---|---|---|---|---|---|"]
    for alpha, s in summaries.items():
        ev = s["evaluations"]
        rel = s.get("reliability")
        if rel:
            pf, ci = rel["pf"], rel["ci"]
            own = rel.get("design_fraction")  # summaries of fmicpem since session 12
            fraction = f"{own['fraction']:.3g} ({own['ci'][0]:.3g}-{own['ci'][1]:.3g})" if own else "-"
            lines.append(f"| {alpha} | {pf:.3g} ({'converged' if rel['converged'] else rel['reason']}) | "
                         f"[{ci[0]:.3g}, {ci[1]:.3g}] | {fraction} | {THESIS_PF[alpha]:.2g} | "
                         f"{pf / THESIS_PF[alpha]:.3g} | {ev['design']} + {ev['enrichment']} |")
        else:
            lines.append(f"| {alpha} | - (no AK-MCS) | - | - | {THESIS_PF[alpha]:.2g} | - | {ev['design']} + 0 |")
    return lines


def checks(summaries: dict[float, dict]) -> list[tuple[str, bool]]:
    """Issue 5's acceptance checks that the available alphas allow."""
    out = []
    for alpha, s in summaries.items():
        for name, ind in s["indicators"].items():
            out.append((f"alpha {alpha} {name}: E within 10 % of Table 5.2",
                        abs(ind["mean"] / THESIS_MEAN[name][alpha] - 1) <= 0.10))
            out.append((f"alpha {alpha} {name}: std within 30 %",
                        abs(ind["std"] / THESIS_STD[name][alpha] - 1) <= 0.30))
            out.append((f"alpha {alpha} {name}: S_T of noise_fx, noise_fz < 0.02",
                        max(ind["total_order"]["noise_fx"], ind["total_order"]["noise_fz"]) < 0.02))
        ind = s["indicators"]
        if alpha == 0.8:
            out.append(("alpha 0.8 phi_1: theta_9, 1, 2 the three largest S_T",
                        set(leading(ind["phi_1"]["total_order"])) == {"9", "1", "2"}))
        out.append((f"alpha {alpha} phi_2: theta_1 then theta_2 lead",
                    leading(ind["phi_2"]["total_order"], 2) == ["1", "2"]))
        out.append((f"alpha {alpha} phi_3: led by theta_10..12",
                    leading(ind["phi_3"]["total_order"], 1)[0] in {"10", "11", "12"}))
        rel = s.get("reliability")
        if rel:
            out.append((f"alpha {alpha}: P_f within a factor 3 of the thesis",
                        1 / 3 <= rel["pf"] / THESIS_PF[alpha] <= 3))
    alphas = sorted(summaries, reverse=True)
    if len(alphas) == 3:
        mean = {n: [summaries[a]["indicators"][n]["mean"] for a in alphas] for n in THESIS_MEAN}
        out.append(("E[phi_1] rises as alpha falls", mean["phi_1"][0] < mean["phi_1"][1] < mean["phi_1"][2]))
        out.append(("E[phi_3] falls as alpha falls", mean["phi_3"][0] > mean["phi_3"][1] > mean["phi_3"][2]))
        out.append(("E[phi_2] nearly flat (within 10 %)", max(mean["phi_2"]) / min(mean["phi_2"]) <= 1.10))
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alpha", type=float, nargs="+", default=[0.8, 0.5, 0.2])
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "active_truncation_study")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--budget", type=int, default=None, help="most AK-MCS runs (default: the study file's)")
    parser.add_argument("--variant", default="", choices=("", "force_filter"),
                        help="study variant (default: Table 5.1 as written)")
    parser.add_argument("--report-only", action="store_true", help="read existing folders, run nothing")
    args = parser.parse_args(argv)
    summaries, costs = {}, {}
    for alpha in args.alpha:
        folder = args.out / f"alpha_{alpha}"
        if not args.report_only:
            costs[alpha] = run_study(alpha, folder, args.workers, args.budget, args.variant)
        summaries[alpha] = json.loads((folder / "summary.json").read_text())
    print("\n".join(table(summaries)))
    print()
    for alpha, s in summaries.items():
        extra = costs.get(alpha, {})
        peak = f", peak RSS {extra['peak_mib']:.0f} MiB" if extra.get("peak_mib") else ""
        wall = f"{extra['wall_s'] / 60:.1f} min wall" if extra else "wall not measured here"
        print(f"alpha {alpha}: {s['evaluations']['total']} co-simulations, {wall}{peak}, "
              f"sum of run times {s['evaluations']['wall_time_s'] / 60:.1f} min")
    print()
    for label, ok in checks(summaries):
        print(f"{'PASS' if ok else 'FAIL'}  {label}")


if __name__ == "__main__":
    main()
