"""Parsing helpers shared by the commands."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:
    from fmicpem.system import System


def parse_value(text: str) -> float | int | bool | str:
    """``"3"`` -> 3, ``"2.5e6"`` -> 2.5e6, ``"true"`` -> True, anything else stays a string."""
    lowered = text.strip().lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def parse_assignments(items: list[str]) -> dict[str, float | int | bool | str]:
    """``["a=1", "b=x"]`` -> ``{"a": 1, "b": "x"}``; ValueError naming the item when there is no ``=``."""
    out = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"'{item}' is not of the form NAME=VALUE")
        out[key.strip()] = parse_value(value)
    return out


def add_executor(parser: argparse.ArgumentParser, workers: int, what: str) -> None:
    """``--workers N`` (default ``workers``) and ``--dask ADDRESS|local``: where ``what`` runs (the value of
    :func:`executor`)."""
    parser.add_argument("--workers", type=int, default=workers,
                        help=f"worker processes that run {what}, locally or in a Dask LocalCluster (default "
                             f"{workers}; the results do not depend on it)")
    parser.add_argument("--dask", metavar="ADDRESS|local", default=None,
                        help="run on Dask: 'local' starts a LocalCluster of --workers processes, or the address "
                             "tcp://host:port of a running scheduler (its workers need fmicpem)")


def executor(args: argparse.Namespace) -> str:
    """The executor ``add_executor``'s options name: "local", "dask-local" or a scheduler address."""
    return "local" if args.dask is None else ("dask-local" if args.dask == "local" else args.dask)


def add_quiet(parser: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress display (for scripts)."""
    parser.add_argument("--quiet", action="store_true", help="no progress display on stderr")


class ProgressLine:
    """``label:  42%`` on stderr, rewritten in place as a run advances; nothing when ``quiet``.

    Call it with ``(label, fraction)``; :meth:`close` ends the line (a run may stop before 100 %).
    """

    def __init__(self, quiet: bool, stream: TextIO | None = None):
        self.quiet, self.stream = quiet, stream or sys.stderr
        self._shown: tuple[str, int] | None = None

    def __call__(self, label: str, fraction: float) -> None:
        percent = int(100 * fraction)
        if self.quiet or self._shown == (label, percent):
            return
        if self._shown is not None and self._shown[0] != label:
            self.stream.write("\n")
        self.stream.write(f"\r{label}: {percent:3d}%")
        self.stream.flush()
        self._shown = (label, percent)

    def close(self) -> None:
        """End the current line, if any."""
        if self._shown is not None:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = None


def read_system(path: Path) -> System:
    """Build the project FMUs (systems in ``models/`` refer to them), then read an ``.ssd``/``.ssp`` file."""
    from fmicpem.fmu import build_all
    from fmicpem.system import read_ssd

    if path.suffix.lower() not in (".ssd", ".ssp"):
        raise ValueError(f"{path}: expected a system file (.ssd or .ssp)")
    build_all()
    return read_ssd(path)


def parse_floats(text: str, option: str = "--theta") -> list[float]:
    """``"1,2.5e-3"`` -> ``[1.0, 0.0025]``; ValueError naming the option otherwise."""
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"{option} '{text}' is not comma-separated numbers") from None
