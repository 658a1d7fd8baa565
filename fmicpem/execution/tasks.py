"""Tasks of a batch: one sample point theta with a stable key and a seed of its own.

A run's seed is a function of (study seed, run index) only, so a run gives the same numbers on every
executor, worker count and restart. Nothing here imports numpy: worker processes import this package
before they may load numerical libraries (see :mod:`fmicpem.execution.worker`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Task:
    """One independent evaluation.

    key: stable identifier (run index + hash of the study identity, study seed and theta), the store's
    primary key. seed: the run's own seed (give it to ``numpy.random.default_rng`` or OpenTURNS).
    series: ask the task function to return its time series too (see :func:`fmicpem.execution.record_series`).
    """

    key: str
    index: int
    theta: tuple[float, ...]
    seed: int
    series: bool = False


def task_seed(study_seed: int, index: int) -> int:
    """Seed of run ``index`` of a study: 63 bits of SHA-256 of (study seed, index), fits SQLite's INTEGER."""
    digest = hashlib.sha256(f"fmicpem-seed:{int(study_seed)}:{int(index)}".encode()).digest()
    return int.from_bytes(digest[:8], "big") >> 1


def make_tasks(thetas: Iterable[Sequence[float]], study: str, study_seed: int) -> list[Task]:
    """Tasks for the rows of a design; ``study`` names the study (e.g. a hash of its configuration).

    The key is ``<index>-<12 hex digits>``: the same study, seed, index and theta give the same key in every
    session, so a resumed batch recognises its finished runs and another study's runs are not mistaken
    for them.
    """
    tasks = []
    for index, row in enumerate(thetas):
        theta = tuple(float(x) for x in row)
        tasks.append(Task(task_key(study, study_seed, index, theta), index, theta, task_seed(study_seed, index)))
    return tasks


def task_key(study: str, study_seed: int, index: int, theta: Sequence[float]) -> str:
    """The key :func:`make_tasks` gives design row ``index`` with values ``theta``."""
    identity = json.dumps([study, int(study_seed), index, tuple(float(x) for x in theta)])
    return f"{index:05d}-{hashlib.sha256(identity.encode()).hexdigest()[:12]}"
