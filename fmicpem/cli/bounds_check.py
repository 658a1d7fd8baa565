"""``fmicpem bounds-check``: RQ3, is a control-system configuration admissible, and how sure is the surrogate?"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fmicpem.cli.fidelity import default_out
from fmicpem.cli.options import parse_floats


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bounds-check", help="is theta admissible (phi >= phi_adm)? with the PC-Kriging's confidence",
                       description="Uses the PC-Kriging of a finished `fmicpem fidelity` analysis.")
    p.add_argument("study", type=Path, metavar="STUDY")
    p.add_argument("--theta", required=True, metavar="V1,V2,...", help="values in the study's theta order")
    p.add_argument("--out", type=Path, default=None, help="the analysis folder (default as `fmicpem fidelity`)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from fmicpem.analysis import load_surrogates
    from fmicpem.uq import LimitState

    surrogates = load_surrogates(args.out or default_out(args.study))
    if surrogates["pck"] is None:
        raise ValueError("the analysis has no PC-Kriging (it ran with --budget 0): rerun with a budget")
    theta = np.array(parse_floats(args.theta))
    names = surrogates["names"]
    if theta.shape != (len(names),):
        raise ValueError(f"--theta needs {len(names)} values ({', '.join(names)}), got {len(theta)}")
    mean, std = surrogates["pck"].predict(theta.reshape(1, -1))
    limit = LimitState(surrogates["phi_adm"], "below")
    probability = float(limit.probability_admissible(mean, std)[0])
    print(json.dumps({"theta": dict(zip(names, theta.tolist())), "phi_mean": float(mean[0]), "phi_std": float(std[0]),
                      "phi_adm": surrogates["phi_adm"], "admissible": bool(limit.margin(mean[0]) > 0),
                      "probability_admissible": probability}, indent=2))
    return 0
