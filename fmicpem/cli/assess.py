"""``fmicpem assess``: Step 4, phi predicted for measured or estimated artefact parameters of a test."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fmicpem.cli.fidelity import default_out


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("assess", help="predict phi (PCE mean, PC-Kriging mean and std) for measured theta",
                       description="Reads the surrogates of a finished `fmicpem fidelity` analysis and predicts "
                                   "the fidelity for each row of a CSV file whose columns are the theta names.")
    p.add_argument("study", type=Path, metavar="STUDY")
    p.add_argument("--theta-file", type=Path, required=True, help="CSV with one column per theta name")
    p.add_argument("--out", type=Path, default=None, help="the analysis folder (default as `fmicpem fidelity`)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import pandas as pd

    from fmicpem.analysis import load_surrogates
    from fmicpem.uq import assess

    surrogates = load_surrogates(args.out or default_out(args.study))
    names = surrogates["names"]
    table = pd.read_csv(args.theta_file)
    missing = [n for n in names if n not in table.columns]
    if missing:
        raise ValueError(f"{args.theta_file}: missing theta column(s) {', '.join(missing)} (need {', '.join(names)})")
    X = table[names].to_numpy(float)
    out = []
    for name, pce in surrogates["pce"].items():
        a = assess(X, pce=pce, pck=surrogates["pck"] if name == next(iter(surrogates["pce"])) else None)
        out.append({"indicator": name, "pce_mean": a.pce.tolist(),
                    **({"pck_mean": a.pck_mean.tolist(), "pck_std": a.pck_std.tolist()}
                       if a.pck_mean is not None else {})})
    print(json.dumps({"theta": table[names].to_dict("records"), "predictions": out}, indent=2))
    return 0
