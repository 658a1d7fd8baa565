"""``fmicpem modes``: eigenperiods of a CableSegment configuration, as JSON, or thesis Table 4.2."""

from __future__ import annotations

import argparse
import json

from fmicpem.cli.options import parse_assignments


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("modes", help="eigenperiods of a CableSegment (JSON), or the thesis Table 4.2 comparison",
                       description="Static and modal analysis of the CableSegment FMU with its own matrices. "
                                   "Defaults: the polyester line of thesis Table 4.1.")
    p.add_argument("--elements", type=int, default=None, help="number of elements (FMU default 80)")
    p.add_argument("--modes", type=int, default=15, help="number of modes (default 15)")
    p.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                   help="any CableSegment parameter, e.g. --set top_angle=0 (repeatable)")
    p.add_argument("--table-4-2", action="store_true", help="print the thesis Table 4.2 comparison (Markdown)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.table_4_2:
        from fmicpem.substructures.table_4_2 import compare, markdown

        print(markdown(compare(args.modes)), end="")
        return 0
    from fmicpem.substructures import analyse_cable

    params = parse_assignments(args.set)
    if args.elements is not None:
        params["n_elements"] = args.elements
    analysis = analyse_cable(params, args.modes)
    print(json.dumps({
        "parameters": params,
        "periods_s": [round(float(p), 6) for p in analysis.periods],
        "damping_ratios": [round(float(z), 6) for z in analysis.damping_ratios],
        "axial": [bool(a) for a in analysis.axial_fraction() > 0.5],
        "top_position_m": [round(float(c), 6) for c in analysis.nodes[-1]],
        "tension_bottom_top_N": [round(float(analysis.tension[0]), 3), round(float(analysis.tension[-1]), 3)],
    }, indent=2))
    return 0
