"""``fmicpem example``: co-simulate the coupled oscillators of thesis Sec. 3.3 and plot the result."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from fmicpem.cli.options import parse_floats


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("example", help="run the bundled coupled-oscillator example (thesis Sec. 3.3)",
                       description="Builds the Oscillator FMU if needed, co-simulates Sigma_1 and Sigma_2 under "
                                   "a unit step force (models/oscillator/study.toml), with and without the "
                                   "sensor/actuator artefacts theta, prints the fidelity phi and writes the "
                                   "signals and a figure.")
    p.add_argument("--out", type=Path, default=Path("out/example"), help="output folder (default out/example)")
    p.add_argument("--stop-time", type=float, default=100.0, help="duration T [s] (default 100)")
    p.add_argument("--theta", default="0.990,0.01853,0.993,0.01717",
                   help="alpha_s,tau_s,alpha_a,tau_a: sensor gain, sensor delay [s], actuator gain, actuator "
                        "delay [s] (default: the worst case of thesis Fig. 3.6)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fmicpem.examples.oscillators import run_example

    theta = parse_floats(args.theta)
    if len(theta) != 4:
        raise ValueError(f"--theta needs 4 comma-separated values, got {args.theta!r}")
    summary = run_example(args.out, args.stop_time, theta)
    print(json.dumps(summary, indent=2))
    return 0
