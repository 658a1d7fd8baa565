"""Fingerprints of what produced a run: the code (fmicpem and the FMUs) and the study's input files.

The ``code`` fingerprint is stored with every run. A resumed analysis reuses stored runs on the assumption that
the code is unchanged; the fingerprint lets it check. It hashes the fmicpem package's ``*.py`` files (sorted
relative paths and contents) but those whose code never runs in a co-simulation (``NOT_IN_RUNS``: the
surrogates, the diagnosis, the command line and the analysis that decides which runs to make and sums them up;
a test profiles the runs of the oscillator and active-truncation studies to keep that list true), and every FMU
the system uses (the archive members' names and contents, not the zip's bytes: rebuilding an FMU from the same
sources changes only the members' timestamps). So a change to the AK-MCS does not make stored runs "other code".

The ``input`` fingerprint enters the run keys: a run whose system file, parameter files or excitation data
changed is a different run.
"""

from __future__ import annotations

import hashlib
import zipfile
from collections.abc import Iterator
from itertools import chain
from pathlib import Path

import fmicpem
from fmicpem.study import Study
from fmicpem.system.model import System

PACKAGE = Path(fmicpem.__file__).resolve().parent
LENGTH = 12  # hex digits kept
#: Parts of the package (folders or files, relative to it) whose code no co-simulation runs.
NOT_IN_RUNS = ("cli/", "diagnosis/", "uq/", "analysis/fidelity_analysis.py", "analysis/report.py",
               "analysis/summary.py", "analysis/values.py")


def in_runs(path: Path) -> bool:
    """Whether the source file ``path`` of the package enters the code fingerprint (it is not ``NOT_IN_RUNS``)."""
    relative = path.resolve().relative_to(PACKAGE).as_posix()
    return not relative.startswith(NOT_IN_RUNS)


def _package() -> Iterator[bytes]:
    for path in sorted(filter(in_runs, PACKAGE.rglob("*.py"))):
        yield path.relative_to(PACKAGE).as_posix().encode() + b"\0" + path.read_bytes() + b"\0"


def _fmu(path: Path) -> Iterator[bytes]:
    with zipfile.ZipFile(path) as archive:
        for member in sorted(archive.namelist()):
            yield member.encode() + b"\0" + archive.read(member) + b"\0"


def code_fingerprint(system: System) -> str:
    """First 12 hex digits of SHA-256 over the fmicpem sources that runs execute and the FMU archives of
    ``system``."""
    h = hashlib.sha256()
    fmus = sorted({system.fmu_path(c.name) for c in system.components})
    for part in chain(_package(), *map(_fmu, fmus)):
        h.update(part)
    return h.hexdigest()[:LENGTH]


def input_fingerprint(study: Study) -> str:
    """First 12 hex digits of SHA-256 over the files the study's system was read from (the ``.ssd`` or ``.ssp``
    and the parameter files it references, in reading order) and the samples of its CSV excitations (by input)."""
    h = hashlib.sha256()
    for path in study.system.sources:
        h.update(Path(path).read_bytes() + b"\0")
    for port in sorted(study.excitation):
        tau = study.excitation[port]
        for term in getattr(tau, "terms", (tau,)):
            for array in term.samples or ():
                h.update(port.encode() + b"\0" + array.tobytes())
    return h.hexdigest()[:LENGTH]
