"""The validation suite: records of every case at every noise level, diagnosed and scored, with totals
(``python benchmarks/bench_diagnosis.py`` prints them)."""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from fmicpem.atomic import write_text_atomic
from fmicpem.diagnosis.synthetic.cases import CASES, SyntheticCase
from fmicpem.diagnosis.synthetic.realised import realised_parameters
from fmicpem.diagnosis.synthetic.scoring import score_case, suite_totals, true_gap


def run_suite(cases: Sequence[SyntheticCase] = CASES, noise_levels: Sequence[float] = (0.0, 0.01), *,
              folder: Path | str | None = None, workers: int = 1,
              progress: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Generate the records of every case at every noise level, diagnose them (calibration record plus the
    validation record) and score them: one row per (case, noise) as :func:`score_case` plus ``wall_time``
    [s] of the diagnosis and ``error`` (a diagnosis that raised is scored as nothing found), followed by the
    :func:`suite_totals` rows (``case == "TOTAL"``). ``workers``: passed to the diagnosis.

    ``folder``: where the records go (default a temporary folder, removed afterwards). Given, it also keeps
    each case's diagnosis summary (``<stem>_diagnosis.json``) and scored row (``<stem>_score.json``) as soon
    as they exist, and a rerun on the same folder resumes: a scored case is read back, a diagnosed one is
    only scored (its records are reused; ``wall_time`` is then NaN), the rest run."""
    import tempfile

    say = progress or (lambda message: None)
    rows = []
    with tempfile.TemporaryDirectory(prefix="fmicpem-synthetic-") as scratch:
        where = Path(folder) if folder is not None else Path(scratch)
        for noise in noise_levels:
            for c in cases:
                c = dataclasses.replace(c, noise=float(noise))
                rows.append(_suite_row(c, where, keep=folder is not None, workers=workers, say=say))
    table = pd.DataFrame(rows)
    return pd.concat([table, suite_totals(table)], ignore_index=True)


def _suite_row(c: SyntheticCase, where: Path, *, keep: bool, workers: int, say: Callable[[str], None]) -> dict:
    """The scored row of case ``c`` (at its noise level) for :func:`run_suite`, kept in ``where`` if ``keep``."""
    from fmicpem.diagnosis.engine import diagnose

    label = f"{c.system}/{c.name} at noise {c.noise:g}"
    kept_score, kept_diagnosis = where / f"{c.stem()}_score.json", where / f"{c.stem()}_diagnosis.json"
    calibration, validation = c.record_paths(where)
    if keep and kept_score.exists():
        say(f"{label}: scored before ({kept_score.name})")
        return json.loads(kept_score.read_text())
    if keep and kept_diagnosis.exists() and calibration.exists() and validation.exists():
        say(f"{label}: diagnosed before ({kept_diagnosis.name}), scoring")
        summary, wall, error = json.loads(kept_diagnosis.read_text()), float("nan"), ""
    else:
        say(f"{label}: records")
        calibration, validation = c.records(where)
        started, error = time.perf_counter(), ""
        try:
            summary = diagnose(c.load_study(), calibration, [validation], workers=workers)
        except Exception as exc:  # noqa: BLE001 - a failed diagnosis is a failed case, not a failed suite
            summary, error = {"significant": False, "verdict": "diagnosis failed"}, f"{type(exc).__name__}: {exc}"
        wall = time.perf_counter() - started
        if keep:
            _keep(kept_diagnosis, summary)
    row = score_case(c, summary, true_gap(c, calibration, validation), realised_parameters(c))
    row.update(wall_time=wall, error=error)
    if keep:
        _keep(kept_score, row)
    say(f"{label}: found {row['found']} ({wall:.0f} s)")
    return row


def _keep(path: Path, value: dict) -> None:
    """Write ``value`` as JSON to ``path`` atomically (a temporary file renamed), so that a suite killed while
    writing leaves no truncated file for the resumed run to trip on."""
    write_text_atomic(path, json.dumps(value, indent=1, default=_plain))


def _plain(value: object) -> object:
    """JSON form of the numpy scalars and other values a summary or a scored row may hold."""
    return value.item() if isinstance(value, np.generic) else str(value)
