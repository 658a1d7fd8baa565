"""``fmicpem convergence``: convergence study of a study's emulated co-simulation (thesis Sec. 4.2.3, Fig. 4.8)."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict
from pathlib import Path

from fmicpem.cli.options import ProgressLine, add_quiet, parse_floats


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("convergence", help="errors eps_1, eps_2 and cost against elements, dt, eps_v, eps_f",
                       description="Varies the number of elements, the synchronisation step dt and the coupling "
                                   "tolerances eps_v [m/s] and eps_f [N] one at a time around the nominal values "
                                   "(80, 10 ms, 1e-6 m/s, 0.1 N), co-simulates the emulated system for each, and "
                                   "prints the error of every fidelity indicator's QoIs against the finest value "
                                   "of the sweep (thesis Eqs. 4.9-4.10), the wall time per simulated second and "
                                   "criterion (3.13) (docs/convergence.md).")
    p.add_argument("study", type=Path, metavar="STUDY", help="study file (TOML, see docs/study-file.md)")
    p.add_argument("--parameters", default="elements,dt,eps_v,eps_f", metavar="P1,P2,...",
                   help="parameters to sweep (default: all four)")
    p.add_argument("--values", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="values of one sweep, e.g. dt=0.001,0.01,0.1 (the nominal value is always added)")
    p.add_argument("--stop-time", type=float, default=None, help="override the study's duration T [s]")
    p.add_argument("--phi", action="append", default=[], metavar="NAME=VALUE",
                   help="fidelity value to check criterion (3.13) against, e.g. phi_1=1.27 (repeatable)")
    p.add_argument("--factor", type=float, default=100.0,
                   help="'much less' in (3.13): the co-simulation error^2 must be this many times smaller")
    p.add_argument("--fmu-substeps", action="store_true",
                   help="keep the FMUs' own max_internal_step instead of setting it to dt")
    p.add_argument("--figure", type=Path, metavar="PNG", help="write the Fig. 4.8-like plot")
    p.add_argument("--json", action="store_true", help="print the points and the criterion as JSON")
    add_quiet(p)
    p.set_defaults(func=run)


def _sweeps(args: argparse.Namespace) -> dict[str, list[float]]:
    from fmicpem.convergence import PARAMETERS, SWEEPS

    names = [n.strip() for n in args.parameters.split(",") if n.strip()]
    unknown = [n for n in names if n not in PARAMETERS]
    if unknown or not names:
        raise ValueError(f"--parameters: unknown {unknown or names} (known: {', '.join(PARAMETERS)})")
    sweeps = {n: list(SWEEPS[n]) for n in names}
    for item in args.values:
        name, eq, text = item.partition("=")
        if not eq or name.strip() not in sweeps:
            raise ValueError(f"--values '{item}' must be NAME=V1,V2,... with NAME in {', '.join(sweeps)}")
        sweeps[name.strip()] = parse_floats(text, f"--values {name.strip()}")
    return sweeps


def _phi(items: list[str]) -> dict[str, float]:
    out = {}
    for item in items:
        name, eq, text = item.partition("=")
        try:
            out[name.strip()] = float(text)
        except ValueError:
            eq = ""
        if not eq or not name.strip():
            raise ValueError(f"--phi '{item}' is not of the form NAME=VALUE")
    return out


def _finite(value):
    """NaN and infinities (failed runs, zero errors) become None in JSON."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return None if isinstance(value, float) and not math.isfinite(value) else value


def run(args: argparse.Namespace) -> int:
    from fmicpem.convergence import ConvergenceStudy, error_name
    from fmicpem.fmu import build_all
    from fmicpem.study import load_study

    sweeps, phi = _sweeps(args), _phi(args.phi)
    build_all()
    study = load_study(args.study)
    if args.stop_time is not None:
        study = study.with_settings(t_end=args.stop_time)
    convergence = ConvergenceStudy(study, sweeps, substep=None if args.fmu_substeps else "max_internal_step")
    progress = ProgressLine(args.quiet)
    try:
        result = convergence.run(progress)
    finally:
        progress.close()
    verdicts = result.criterion(phi, args.factor)
    limits = {n: result.phi_limit(n, args.factor) for n in result.indicators}
    if args.figure:
        result.plot(args.figure)
    if args.json:
        print(json.dumps(_finite({"t_end": result.t_end, "nominal": result.nominal, "phi_limit": limits,
                                  "points": [asdict(p) for p in result.points],
                                  "criterion": [asdict(v) for v in verdicts]}), indent=2))
        return 0
    print(result.table())
    print(f"\ncriterion (3.13), factor {args.factor:g}: sum of eps(nominal)^2 over the sweeps")
    for name, limit in limits.items():
        print(f"{error_name(name)}^2 = {result.nominal_error_squared(name):.3g}: holds for {name} <= {limit:.2f}")
    for v in verdicts:
        print(f"{v.indicator} = {v.phi:g}: eps^2 / 10^(-2 phi) = {v.ratio:.3g} -> "
              f"{'holds' if v.holds else 'does NOT hold'}")
    return 0
