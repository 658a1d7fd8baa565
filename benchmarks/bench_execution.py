"""Benchmark of fmicpem.execution (issue 4): overhead per run of each executor, speed-up of 2 workers.

Run: ``python benchmarks/bench_execution.py`` (prints Markdown tables; about a minute).
Overhead: trivial runs (a few microseconds of work) through the batch driver and the store (one SQLite
commit with fsync per run), after the executor has started; start-up is timed apart. Speed-up: 8 CPU-bound
pure-Python runs of about 1.5 s each, with 1 worker and with 2 (a mean run time above the 1-worker one
means that other processes took CPU: the speed-up is then not the executor's).
"""

from __future__ import annotations

import os
import tempfile
import time

from fmicpem.execution import Store, Task, make_tasks, run_batch
from fmicpem.execution.backends import open_backend
from fmicpem.execution.batch import _drive
from fmicpem.execution.worker import execute


def trivial(task: Task) -> dict:
    """Almost no work: the run's cost is the executor's and the store's."""
    return {"indicators": {"x": task.theta[0] * 2.0}}


def spin(task: Task) -> dict:
    """CPU-bound: ``theta[0]`` million iterations of a pure-Python loop."""
    total = 0
    for i in range(int(task.theta[0] * 1e6)):
        total += i % 7
    return {"indicators": {"total": total}}


def _overhead(executor: str, workers: int, n: int) -> tuple[float, float]:
    """(start-up [s], wall time per run [ms]) of ``n`` trivial runs, stored."""
    tasks = make_tasks([[float(i)] for i in range(n)], "bench-overhead", 0)
    with tempfile.TemporaryDirectory() as folder, Store(folder) as store:
        t0 = time.perf_counter()
        with open_backend(executor, workers) as backend:
            t1 = time.perf_counter()
            for row in _drive(backend, trivial, tasks, None):
                store.record(row)
            t2 = time.perf_counter()
    return t1 - t0, (t2 - t1) / n * 1e3


def _commit_cost(n: int) -> float:
    """Wall time per run [ms] of building and committing the rows alone, in this process."""
    tasks = make_tasks([[float(i)] for i in range(n)], "bench-commit", 0)
    with tempfile.TemporaryDirectory() as folder, Store(folder) as store:
        t0 = time.perf_counter()
        for task in tasks:
            store.record(execute(trivial, task))
        return (time.perf_counter() - t0) / n * 1e3


def _batch_time(executor: str, workers: int, tasks: list[Task]) -> tuple[float, float]:
    """(batch wall time, mean wall time of one run) [s]: runs slower than alone mean a busy machine."""
    with tempfile.TemporaryDirectory() as folder, Store(folder) as store:
        t0 = time.perf_counter()
        rows = run_batch(spin, tasks, store, executor=executor, workers=workers)
        return time.perf_counter() - t0, sum(row["wall_time"] for row in rows) / len(rows)


def main() -> None:
    print(f"Machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start\n")
    print("| executor | workers | start-up [s] | per trivial run [ms] |\n|---|---|---|---|")
    for executor, workers in (("local", 1), ("local", 2), ("dask-local", 2)):
        start, per_run = _overhead(executor, workers, 400)
        print(f"| {executor} | {workers} | {start:.2f} | {per_run:.2f} |")
    print(f"| (store only: row + commit in this process) | - | - | {_commit_cost(400):.2f} |\n")

    t0 = time.perf_counter()
    spin(Task("calibrate", 0, (1.0,), 0))
    millions = 1.5 / (time.perf_counter() - t0)  # about 1.5 s per run
    tasks = make_tasks([[millions]] * 8, "bench-speedup", 0)
    print(f"8 runs of {millions:.1f} M loop iterations (about 1.5 s each on one core)\n")
    print("| executor | workers | batch [s] | mean run [s] | speed-up |\n|---|---|---|---|---|")
    serial, run = _batch_time("local", 1, tasks)
    print(f"| local | 1 | {serial:.1f} | {run:.2f} | 1.00 |")
    for executor in ("local", "dask-local"):
        wall, run = _batch_time(executor, 2, tasks)
        print(f"| {executor} | 2 | {wall:.1f} | {run:.2f} | {serial / wall:.2f} |")
    print(f"\nLoad average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
