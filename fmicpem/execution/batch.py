"""Run a batch of independent tasks in parallel, storing each run as soon as it ends; resume after a crash."""

from __future__ import annotations

import json
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import replace
from pathlib import Path

from fmicpem.execution.backends import Backend, open_backend
from fmicpem.execution.progress import Progress, Tracker
from fmicpem.execution.store import Store
from fmicpem.execution.tasks import Task

TaskFunction = Callable[[Task], dict]


class StudyFolderError(ValueError):
    """The study folder does not fit this batch (it already holds runs, or another study's)."""


def _drive(backend: Backend, fn: TaskFunction, tasks: list[Task], timeout: float | None) -> Iterator[dict]:
    """Rows of ``tasks`` as they finish, with at most ``backend.slots`` runs in flight."""
    queue, inflight = deque(tasks), {}
    while queue or inflight:
        while queue and len(inflight) < backend.slots:
            task = queue.popleft()
            inflight[backend.submit(fn, task, timeout)] = task
        done = wait(inflight, return_when=FIRST_COMPLETED).done
        if backend.shared_fate and any(backend.lost(future.exception()) for future in done):
            done = wait(inflight).done  # the pool is broken: every run in flight ends now
        lost = []
        for future in done:
            task = inflight.pop(future)
            error = future.exception()
            if error is None:
                yield future.result()
            elif backend.lost(error):
                lost.append(task)
            else:
                raise error  # the executor itself failed: stop (stored runs stay, resume later)
        if lost:
            yield from backend.recover(fn, lost, timeout)


def _todo(store: Store, tasks: list[Task], resume: bool) -> list[Task]:
    keys = {task.key for task in tasks}
    if len(keys) != len(tasks):
        raise ValueError("tasks with the same key in one batch")
    done = store.done()
    if done and not resume:
        raise StudyFolderError(f"{store.folder} already holds {len(done)} finished runs: pass --resume to "
                               "continue that study, or choose another folder")
    if done and not done & keys:
        raise StudyFolderError(f"{store.folder} holds {len(done)} runs of another study (none is in this batch):"
                               " choose another folder")
    return [task for task in tasks if task.key not in done]


def run_batch(task: TaskFunction, tasks: list[Task], store: Store, *, executor: str | Backend = "local",
              workers: int = 2, timeout: float | None = None, resume: bool = False,
              progress: Callable[[Progress], None] | None = None) -> list[dict]:
    """Run ``task(t)`` for every ``t`` in ``tasks`` in parallel; return the stored rows in ``tasks`` order.

    task: a picklable callable (a module-level function, or a ``functools.partial`` of one with data),
    called in a worker process; it returns a dict with "indicators" (name -> JSON-able value, e.g. a number
    or a dict of a value and flags) and optionally "status" ("ok", "unstable", "failed"; default "ok"),
    "reason", "iterations" (a JSON-able summary) and "series" (a DataFrame, kept as a file labelled with the
    status: return it for the runs worth looking at, e.g. unstable ones).
    executor: "local" (process pool of ``workers`` processes), "dask-local" (Dask LocalCluster of ``workers``
    processes) or a Dask scheduler address ("tcp://host:port", all its worker threads are used); or a backend
    already open (:func:`fmicpem.execution.backends.open_backend`; ``workers`` is then its own), which stays
    open, so batches in a row share one pool instead of starting one each (seconds per batch).
    timeout: seconds a run may take before it is recorded as failed. Each run's row is committed as soon as
    it ends; a run that raises, times out or kills its worker process is recorded as "failed" with its
    reason, and the batch goes on. resume: skip the runs already in ``store`` (without it a non-empty store
    is refused). progress: called with a :class:`Progress` after each stored run.
    """
    todo = _todo(store, tasks, resume)
    pending = {t.key for t in todo}
    resumed = store.records([t.key for t in tasks if t.key not in pending])
    tracker = Tracker(len(tasks), len(resumed), sum(r["status"] == "failed" for r in resumed), progress)
    if todo:
        with open_backend(executor, workers) as backend:
            for row in _drive(backend, task, todo, timeout):
                store.record(row)
                tracker.update(row["status"])
    return store.records([t.key for t in tasks])


def record_series(task: TaskFunction, tasks: list[Task], store: Store, indicator: str, *,
                  higher_is_better: bool = True, executor: str | Backend = "local", workers: int = 2,
                  timeout: float | None = None) -> dict[str, Path]:
    """Keep the time series of the best, median and worst stored "ok" runs of ``tasks`` by ``indicator``
    (runs the store holds beyond them, e.g. of a longer enrichment than this analysis's, are left out).

    The three runs are run again with ``Task.series`` set (the task function must then return "series");
    as a run's numbers depend on its seed only, the rerun must reproduce the stored indicators, which is
    checked. Returns the files by label ("best", "median", "worst").
    """
    by_key = {t.key: t for t in tasks}
    table = store.table()
    ok = table[(table["status"] == "ok") & table["key"].isin(by_key)]
    ok = ok.sort_values([f"indicator.{indicator}", "index"], ascending=[not higher_is_better, True])
    if ok.empty:
        return {}
    picks = {"best": ok["key"].iloc[0], "median": ok["key"].iloc[(len(ok) - 1) // 2], "worst": ok["key"].iloc[-1]}
    chosen = [replace(by_key[key], series=True) for key in dict.fromkeys(picks.values())]
    with open_backend(executor, workers) as backend:
        rows = {row["key"]: row for row in _drive(backend, task, chosen, timeout)}
    stored = {r["key"]: r for r in store.records(list(rows))}
    for key, row in rows.items():
        if row["series"] is None or row["indicators"] != json.dumps(stored[key]["indicators"]):
            raise RuntimeError(f"run {key} run again gave no series or other indicators ({row['reason'] or 'ok'}):"
                               " the task function must return 'series' and depend on the task's seed only")
    return {label: store.save_series(key, rows[key]["series"], label) for label, key in picks.items()}
