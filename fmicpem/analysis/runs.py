"""One co-simulation of a study as a task of :func:`fmicpem.execution.run_batch` (runs in a worker process).

The worker loads the study file once per process and the emulated run from the analysis folder (computed once
by the parent, :func:`prepare_reference`), so a batch co-simulates the emulated system exactly once. A run's
artefact realisations come from the task's seed, so its numbers do not depend on where it runs.
"""

from __future__ import annotations

import pickle
from functools import lru_cache
from pathlib import Path

from fmicpem.atomic import atomic_path
from fmicpem.execution import Task
from fmicpem.study import Study, load_study
from fmicpem.study.summary import run_summary

REFERENCE = "emulated.pkl"
REFERENCE_IDENTITY = "emulated.id"  # the run identity the emulated run was made for


@lru_cache(maxsize=4)
def _study(path: str, stop_time: float | None, reference: str | None) -> Study:
    study = load_study(path)
    if stop_time is not None:
        study = study.with_settings(t_end=stop_time)
    if reference is not None:
        with open(reference, "rb") as f:
            study._emulated = pickle.load(f)
    return study


def open_study(path: str | Path, stop_time: float | None = None) -> Study:
    """The study at ``path`` (optionally with another duration T [s])."""
    return _study(str(Path(path).resolve()), stop_time, None)


def prepare_reference(study: Study, folder: Path, identity: str) -> Path:
    """Co-simulate the emulated run and store it in ``folder`` for the workers, or reuse the one stored there
    for the same run ``identity`` (:func:`fmicpem.analysis.run_identity`; a folder of an older fmicpem,
    without the identity file, is trusted)."""
    path, tag = folder / REFERENCE, folder / REFERENCE_IDENTITY
    if not path.exists() or tag.exists() and tag.read_text().strip() != identity:
        result = study.emulated_result()
        with atomic_path(path) as partial, open(partial, "wb") as f:
            pickle.dump(result, f)
        result.save(folder / "emulated.csv")
        tag.write_text(identity + "\n")
    return path


def run_task(task: Task, study_path: str, stop_time: float | None, reference: str) -> dict:
    """Indicators of the study for ``task.theta`` with the task's seed (the contract of ``run_batch``)."""
    study = _study(study_path, stop_time, reference)
    seeded = study.with_settings(seed=task.seed)  # keeps the emulated run
    run = seeded.run(task.theta)
    indicators = seeded.assess(run)
    out = {"indicators": {name: value.as_dict() for name, value in indicators.items()},
           "status": run.status, "reason": run.message or None,
           "iterations": run_summary(run)["iterations"]}
    if task.series or run.status == "unstable":
        out["series"] = run.data.reset_index()
    return out
