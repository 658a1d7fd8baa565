"""What runs in a worker process: one task, with its failures, time limit and record.

:func:`execute` never raises for a task's own failure: an exception, a result that cannot be stored or a
time-out becomes a record with status "failed" and its reason. Only a crash of the process itself (a
segfault or abort in an FMU) escapes, and the batch driver deals with it.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.metadata
import json
import os
import platform
import socket
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from fmicpem.execution.tasks import Task

#: One thread per worker for the numerical libraries: the batch already keeps every core busy.
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "OPENTURNS_NUM_THREADS": "1"}
#: Exit status of a worker process that ends itself because a timed-out task still holds one of its threads.
RETIRED = 75
RESULT_KEYS = {"indicators", "status", "reason", "iterations", "series"}
STATUSES = ("ok", "unstable", "failed")


def default_single_threaded() -> None:
    """Set each variable of :data:`THREAD_ENV` the environment does not set: this process's numerical libraries
    then run single-threaded like the workers, so a computation here and the same one on a worker give
    bitwise the same numbers (a multi-threaded BLAS sums in another order). Call it before numpy is imported
    (this module does not import it)."""
    for name, value in THREAD_ENV.items():
        os.environ.setdefault(name, value)


@contextlib.contextmanager
def single_threaded_env() -> Iterator[None]:
    """Set :data:`THREAD_ENV` in ``os.environ`` while worker processes are started (they inherit it)."""
    saved = {name: os.environ.get(name) for name in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@functools.lru_cache(maxsize=1)
def versions() -> str:
    """JSON of the versions of the software a run depends on (None for a package that is not installed)."""
    found: dict[str, str | None] = {"python": platform.python_version()}
    for package in ("fmicpem", "numpy", "openturns", "fmpy"):
        try:
            found[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            found[package] = None
    return json.dumps(found)


def _json(value: Any) -> str:
    def plain(obj: Any) -> Any:
        if hasattr(obj, "tolist"):  # numpy scalars and arrays
            return obj.tolist()
        raise TypeError(f"{type(obj).__name__} is not JSON serialisable")
    return json.dumps(value, default=plain)


def _stamp(seconds: float) -> str:
    return datetime.fromtimestamp(seconds, timezone.utc).isoformat(timespec="milliseconds")


def record(task: Task, outcome: dict, started: float, wall_time: float) -> dict:
    """The store's row for ``task`` from the task function's result ``outcome`` (see :func:`run_batch`)."""
    unknown = set(outcome) - RESULT_KEYS
    if unknown:
        raise ValueError(f"task result has unknown keys {sorted(unknown)} (allowed: {sorted(RESULT_KEYS)})")
    status = outcome.get("status", "ok")
    if status not in STATUSES:
        raise ValueError(f"task result status {status!r} is not one of {STATUSES}")
    return {"key": task.key, "index": task.index, "theta": _json(task.theta), "seed": task.seed,
            "status": status, "reason": str(outcome.get("reason", "")),
            "indicators": _json(outcome.get("indicators", {})), "iterations": _json(outcome.get("iterations", {})),
            "wall_time": wall_time, "started": _stamp(started), "finished": _stamp(started + wall_time),
            "worker": f"{socket.gethostname()}:{os.getpid()}", "versions": versions(),
            "series": outcome.get("series")}


def failure(task: Task, reason: str, started: float | None = None, wall_time: float = 0.0) -> dict:
    """Row of a failed run (also built by the driver for a run whose process died)."""
    return record(task, {"status": "failed", "reason": reason}, time.time() if started is None else started,
                  wall_time)


def _describe(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".splitlines()[0]
    frames = traceback.extract_tb(exc.__traceback__)
    return f"{text} (at {Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else text


class _TimedOut(Exception):
    """The task function has not returned within its time limit."""


def _call_with_limit(fn: Callable[[Task], dict], task: Task, timeout: float) -> Any:
    """``fn(task)`` in a daemon thread; :class:`_TimedOut` if it has not returned after ``timeout`` seconds."""
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn(task)
        except BaseException as exc:  # handed over to the calling thread
            box["error"] = exc

    thread = threading.Thread(target=target, name=f"fmicpem-{task.key}", daemon=True)
    thread.start()
    thread.join(timeout)
    if thread.is_alive():
        raise _TimedOut
    if "error" in box:
        raise box["error"]
    return box["value"]


def execute(fn: Callable[[Task], dict], task: Task, timeout: float | None = None,
            retire_on_timeout: bool = False) -> dict:
    """Run ``fn(task)`` and return the store's row; never raises for the task's own failures.

    With a ``timeout`` the task runs in a thread of this process; if it has not returned in time, the run is
    recorded as failed ("timeout") and, with ``retire_on_timeout``, this process ends itself half a second
    later (status :data:`RETIRED`) so that the runaway thread does not share the worker with later runs.
    """
    started, t0 = time.time(), time.perf_counter()
    try:
        outcome = fn(task) if timeout is None else _call_with_limit(fn, task, timeout)
        if not isinstance(outcome, dict):
            raise TypeError(f"task function returned {type(outcome).__name__}, not a dict")
        return record(task, outcome, started, time.perf_counter() - t0)
    except _TimedOut:
        if retire_on_timeout:
            threading.Timer(0.5, os._exit, args=(RETIRED,)).start()
        return failure(task, f"timeout: no result after {timeout:g} s", started, time.perf_counter() - t0)
    except (Exception, SystemExit) as exc:
        return failure(task, _describe(exc), started, time.perf_counter() - t0)
