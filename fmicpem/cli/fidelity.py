"""``fmicpem fidelity``: the fidelity analysis of a study (thesis Steps 1-3), in parallel and resumable."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from fmicpem.cli.options import ProgressLine, add_executor, add_quiet, executor


def default_out(study: Path) -> Path:
    """Where an analysis of ``study`` goes unless --out says otherwise: out/<study folder>-<study stem>."""
    return Path("out") / f"{study.resolve().parent.name}-{study.stem}"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fidelity", help="fidelity analysis of a study: PCE, Sobol', AK-MCS, bounds (RQ1-RQ3)",
                       description="Co-simulates a nested Latin hypercube of theta in parallel (each run stored at "
                                   "once in OUT/runs.sqlite), fits sparse PCEs of every indicator (moments, Sobol' "
                                   "indices, convergence with N), estimates P[phi < phi_adm] by AK-MCS with "
                                   "PC-Kriging, and writes OUT/summary.json, figures and OUT/report.html.")
    p.add_argument("study", type=Path, metavar="STUDY", help="study file (TOML, see docs/study-file.md)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default out/<folder>-<study name>)")
    add_executor(p, 2, "the co-simulations")
    p.add_argument("--resume", action="store_true", help="continue an analysis in OUT without redoing finished runs")
    p.add_argument("--budget", type=int, default=None, help="most AK-MCS co-simulations (0 skips Step 3)")
    p.add_argument("--stop-time", type=float, default=None, help="override the study's duration T [s]")
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fmicpem.analysis import FidelityAnalysis
    from fmicpem.execution import format_progress
    from fmicpem.fmu import build_all

    build_all()

    line = ProgressLine(args.quiet)

    def log(text: str) -> None:  # warnings are shown even with --quiet
        line.close()
        if not args.quiet or text.startswith("warning:"):
            print(text, file=sys.stderr, flush=True)

    def progress(p) -> None:  # noqa: ANN001 (fmicpem.execution.Progress)
        line(format_progress(p), p.done / p.total)

    out = args.out or default_out(args.study)
    result = FidelityAnalysis(args.study, out, executor=executor(args), workers=args.workers, resume=args.resume,
                              budget=args.budget, stop_time=args.stop_time, log=log,
                              progress=progress).run()
    line.close()
    s = result.summary
    brief = {"out": str(out), "evaluations": s["evaluations"],
             "indicators": {k: {"mean": v["mean"], "std": v["std"], "loo_error": v["loo_error"],
                                "total_order": v["total_order"]} for k, v in s["indicators"].items()}}
    if "reliability" in s:
        brief["reliability"] = {k: s["reliability"][k] for k in ("pf", "ci", "converged", "reason", "verdict")}
    if "design" in s:
        brief["design"] = s["design"]
    print(json.dumps(brief, indent=2))
    return 0
