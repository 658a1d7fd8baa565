"""``fmicpem diagnose``: where a measured record and the model differ, which effect explains it, how far the
gap shrinks once the effect is modelled."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from fmicpem.cli.options import add_executor, add_quiet, executor


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("diagnose", help="sim-to-real gap diagnosis of a measured record",
                       description="Replays the study's model on a measured record (CSV or Parquet, a time column "
                                   "and one column per logged channel, mapped by the study's [diagnosis] table "
                                   "or --channels), localises the gap (per channel, interface, block, time window "
                                   "and frequency), calibrates candidate effects (artefacts on every connection "
                                   "and channel, uncertain FMU parameters), selects the ones that explain the gap "
                                   "(BIC on the effective sample size, held-out error) and reports the gap before "
                                   "and after on the calibration and validation records.")
    p.add_argument("study", type=Path, metavar="STUDY", help="study file (TOML) with a [diagnosis] table")
    p.add_argument("--measured", type=Path, required=True, metavar="RUN.csv", help="the calibration record")
    p.add_argument("--validate", type=Path, nargs="*", default=[], metavar="RUN2.csv",
                   help="records with another excitation, for the held-out checks (default: the record's "
                        "last quarter is held out)")
    p.add_argument("--channels", type=Path, default=None, metavar="FILE",
                   help="TOML file with a [diagnosis] table to use instead of the study's")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="write diagnosis.json, figures and report.html here")
    add_executor(p, 1, "the screenings and calibrations of candidates (speed-up: docs/diagnosis.md)")
    p.add_argument("--json", action="store_true", help="print diagnosis.json to stdout")
    add_quiet(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from fmicpem.diagnosis.engine import diagnose
    from fmicpem.diagnosis.report import parameters_text
    from fmicpem.fmu import build_all

    build_all()
    progress = None if args.quiet else (lambda message: print(f"diagnose: {message}", file=sys.stderr))
    summary = diagnose(args.study, args.measured, args.validate, out=args.out, channels=args.channels,
                       workers=args.workers, progress=progress, executor=executor(args))
    if args.json:
        from fmicpem.diagnosis.output import _json_default

        print(json.dumps(summary, indent=2, default=_json_default))
        return 0
    print(summary["verdict"])
    for c in summary["selected"]:
        print(f"  {c['effect']} at {c['location']}: {parameters_text(c['parameters'])} "
              f"(delta BIC {c['delta_bic']:.1f})")
    intervals = (summary.get("gap_reduction") or {}).get("interval")
    if intervals:
        pairs = [("calibration", intervals.get("calibration")), ("held-out window", intervals.get("held_out_window")),
                 *((f"validation {k}", v) for k, v in intervals["validation"].items())]
        print("  gap reduction, 95 % interval: " + "; ".join(
            f"{name} [{100 * pair[0]:.1f} %, {100 * pair[1]:.1f} %]" for name, pair in pairs if pair))
    for p in summary.get("pruned", []):
        print(f"  pruned: {p['label']}: {p['reason']}")
    for r in summary.get("refused", []):
        print(f"  refused: {r['label']}: {r['reason']}")
    for a in summary["ambiguous"]:
        print(f"  ambiguous: {' / '.join(a['candidates'])}: {a['reason']}")
    for note in summary["notes"]:
        print(f"  note: {note}")
    if args.out is not None:
        print(f"report: {args.out / 'report.html'}")
    return 0
