"""``fmicpem simulate``: co-simulate a system file and write its signals and a run summary."""

from __future__ import annotations

import argparse
import importlib.util
import json
from pathlib import Path

from fmicpem.cli.options import ProgressLine, add_quiet, parse_assignments, read_system


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="co-simulate a system (.ssd/.ssp), write signals and a summary",
                       description="Runs the master (thesis Algorithm 1) on the system with its artefact chains "
                                   "and writes DIR/signals.csv (and signals.parquet when pyarrow or fastparquet "
                                   "is installed): one column per port, sent values at connection starts, received "
                                   "values at their ends, plus iterations and residual; and DIR/summary.json "
                                   "(status, iterations mean/max, non-converged steps, wall time). The summary "
                                   "is also printed. Exit status 1 if the run is unstable or failed.")
    p.add_argument("system", type=Path, metavar="SYSTEM", help=".ssd or .ssp file")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--stop-time", type=float, default=10.0, help="duration T [s] (default 10)")
    p.add_argument("--step", type=float, default=1e-3, help="synchronisation step dt [s] (default 1e-3)")
    p.add_argument("--tol", type=float, default=None,
                   help="absolute convergence threshold of every connection without its own (signal unit)")
    p.add_argument("--rel-tol", type=float, default=None, help="relative convergence threshold, likewise")
    p.add_argument("--max-iterations", type=int, default=100, help="per step (default 100)")
    p.add_argument("--method", choices=["gauss-seidel", "jacobi"], default="gauss-seidel")
    p.add_argument("--order", default=None, help="comma-separated Gauss-Seidel component order")
    p.add_argument("--set", action="append", default=[], metavar="COMP.PARAM=VALUE",
                   help="FMU parameter of a component, e.g. --set Sigma1.c=0.05 (repeatable)")
    p.add_argument("--excite", action="append", default=[], metavar="COMP.INPUT=KIND:KEY=VALUE,...",
                   help="excitation of an input, e.g. Sigma2.F=step:value=1 or Sigma2.F=sine:amplitude=1,"
                        "frequency=0.2 or Sigma2.F=csv:file=load.csv,column=F (repeatable)")
    p.add_argument("--record", action="append", default=[], metavar="COMP.VAR",
                   help="also record this output (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="seed of random artefacts (default 0)")
    p.add_argument("--emulated", action="store_true", help="drop the artefact chains (the emulated system)")
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fmicpem.master import CoSimulation, MasterSettings
    from fmicpem.study import parse_excitation
    from fmicpem.study.summary import run_summary
    from fmicpem.system import parse_port

    system = read_system(args.system)
    if args.emulated:
        system = system.emulated()
    for key, value in (("abs_tol", args.tol), ("rel_tol", args.rel_tol)):
        if value is not None:
            setattr(system, key, value)
    system.validate()
    parameters: dict[str, dict] = {}
    for port, value in parse_assignments(args.set).items():
        component, name = parse_port(port)
        parameters.setdefault(component, {})[name] = value
    excitation = {}
    for item in args.excite:
        port, eq, spec = item.partition("=")
        if not eq:
            raise ValueError(f"--excite '{item}' is not COMP.INPUT=KIND:KEY=VALUE,...")
        parse_port(port.strip())
        excitation[port.strip()] = parse_excitation(spec)
    settings = MasterSettings(dt=args.step, t_end=args.stop_time, max_iterations=args.max_iterations,
                              method=args.method, order=args.order.split(",") if args.order else None,
                              seed=args.seed, record=args.record)
    progress = ProgressLine(args.quiet)
    try:
        result = CoSimulation(system, settings, excitation, parameters).run(lambda f: progress("simulate", f))
    finally:
        progress.close()
    args.out.mkdir(parents=True, exist_ok=True)
    files = [result.save(args.out / "signals.csv")]
    if any(importlib.util.find_spec(m) for m in ("pyarrow", "fastparquet")):
        files.append(result.save(args.out / "signals.parquet"))
    files.append(args.out / "summary.json")
    summary = {"system": str(args.system), **run_summary(result), "files": [str(f) for f in files]}
    files[-1].write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return 0 if result.status == "ok" else 1
