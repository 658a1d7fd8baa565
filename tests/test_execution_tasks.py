"""Task functions for the execution tests (no tests here): module-level, so worker processes can import them.

Each takes a :class:`fmicpem.execution.Task`; what it does depends on ``theta[0]`` where that says so.
"""

from __future__ import annotations

import ctypes
import glob
import os
import time

import numpy as np
import pandas as pd

from fmicpem.execution import Task

ABORT, RAISE, HANG, SEGFAULT = -1.0, -2.0, -3.0, -4.0


def random_indicators(task: Task) -> dict:
    """Deterministic given the task's seed: numbers drawn from a numpy Generator seeded with it."""
    rng = np.random.default_rng(task.seed)
    draws = rng.standard_normal(1000) * task.theta[0]
    return {"indicators": {"mean": draws.mean(), "max": draws.max(), "flags": {"positive": bool(draws.mean() > 0)}},
            "iterations": {"mean": float(rng.integers(1, 5))}}


def misbehave(task: Task) -> dict:
    """Aborts, raises, hangs or segfaults for the codes above; otherwise :func:`random_indicators`."""
    code = task.theta[0]
    if code == ABORT:
        os.abort()
    if code == RAISE:
        raise ValueError("theta out of range")
    if code == HANG:
        time.sleep(60)
    if code == SEGFAULT:
        ctypes.string_at(0)
    return random_indicators(task)


def logged(task: Task, log: str, seconds: float) -> dict:
    """:func:`random_indicators` after ``seconds`` of sleep; appends the task's key to the file ``log`` first."""
    with open(log, "a") as f:
        f.write(task.key + "\n")
    time.sleep(seconds)
    return random_indicators(task)


def with_series(task: Task) -> dict:
    """:func:`random_indicators`, status "unstable" when theta[0] > 2, and a time series when unstable or asked."""
    result = random_indicators(task)
    if task.theta[0] > 2:
        result["status"] = "unstable"
    if task.series or task.theta[0] > 2:
        time_ = pd.Index(np.arange(5) * 0.1, name="time")
        result["series"] = pd.DataFrame({"x": np.random.default_rng(task.seed).random(5)}, index=time_)
    return result


def environment(task: Task) -> dict:
    """The worker's thread-count variables and the thread count of numpy's bundled OpenBLAS (None if absent)."""
    libs = glob.glob(os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs", "libscipy_openblas*"))
    blas = ctypes.CDLL(libs[0]).scipy_openblas_get_num_threads64_() if libs else None
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "OPENTURNS_NUM_THREADS")
    return {"indicators": {"env": {name: os.environ.get(name) for name in names}, "openblas": blas}}
