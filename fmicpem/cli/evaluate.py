"""``fmicpem evaluate``: every indicator of a study for one theta."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fmicpem.cli.options import ProgressLine, add_quiet, parse_floats


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="indicators of a study (fidelity, power mismatch) for one theta",
                       description="Co-simulates the emulated system (no artefacts) and the system with the "
                                   "artefacts set by theta, and prints every indicator of the study: its value "
                                   "phi, the gamma^2 it sums and its flags (identical, capped, unstable, failed, "
                                   "not_converged).")
    p.add_argument("study", type=Path, metavar="STUDY", help="study file (TOML, see docs/study-file.md)")
    p.add_argument("--theta", required=True, metavar="V1,V2,...",
                   help="values in the study's theta order (comma-separated), or 'nominal'")
    p.add_argument("--stop-time", type=float, default=None, help="override the study's duration T [s]")
    p.add_argument("--json", action="store_true", help="print JSON keyed by the indicator names")
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fmicpem.fmu import build_all
    from fmicpem.study import load_study

    build_all()
    study = load_study(args.study)
    if args.stop_time is not None:
        study = study.with_settings(t_end=args.stop_time)
    if args.theta.strip() == "nominal":
        theta = study.nominal
    else:
        theta = parse_floats(args.theta)
    theta = study.values(theta)
    progress = ProgressLine(args.quiet)
    try:
        values = study.evaluate(theta, progress)
    finally:
        progress.close()
    if args.json:
        print(json.dumps({name: v.as_dict() for name, v in values.items()}, indent=2))
        return 0
    print("theta: " + ", ".join(f"{n} = {v:g}" for n, v in zip(study.names, theta)))
    for name, v in values.items():
        gammas = ", ".join(f"{k}: {g:.6g}" for k, g in v.gammas_squared.items())
        flags = f"  flags: {', '.join(v.flags)}" if v.flags else ""
        print(f"{name} = {v.value:.4f}  (gamma^2 {gammas}){flags}")
    return 0
