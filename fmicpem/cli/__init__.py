"""Command-line interface: ``fmicpem <command> ...``.

Each command lives in its own module of this package, exposing ``add_parser(subparsers)`` (which sets
``func`` on its parser) and is listed in :data:`COMMANDS`. Expected failures (bad files, bad parameters, FMU
refusals) are reported as one line on stderr with exit status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = ["example", "modes", "info", "simulate", "evaluate", "fidelity", "assess", "bounds-check", "convergence",
            "diagnose"]


class CLIError(Exception):
    """An error to report to the user as one line (no traceback)."""


def _expected_errors() -> tuple[type[BaseException], ...]:
    from fmicpem.artefacts import ArtefactError
    from fmicpem.fmu.build import BuildError
    from fmicpem.fmu.instance import FMUError
    from fmicpem.system.model import SystemDescriptionError

    return (CLIError, FMUError, BuildError, SystemDescriptionError, ArtefactError, FileNotFoundError, ValueError)


def _internal(exc: BaseException) -> bool:
    """A numerical failure inside fmicpem (numpy's LinAlgError is a ValueError), not bad input: it keeps its
    traceback, which the one-line message would lose."""
    linalg = sys.modules.get("numpy.linalg")
    return linalg is not None and isinstance(exc, linalg.LinAlgError)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fmicpem", description="Fidelity analysis of hybrid tests with FMUs.")
    parser.add_argument("--version", action="version", version=f"fmicpem {__import__('fmicpem').__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"fmicpem.cli.{name.replace('-', '_')}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command. Its numerical libraries run single-threaded unless the environment sets their thread
    counts (the parallelism is in worker processes; the same seed then gives the same numbers whether a
    computation runs here or on a worker)."""
    from fmicpem.execution.worker import default_single_threaded

    default_single_threaded()  # before the command modules import numpy
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except _expected_errors() as exc:
        if _internal(exc):
            raise
        print(f"fmicpem {args.command}: error: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fmicpem {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
