"""Tests of fmicpem.execution: store, determinism across executors, failure isolation, kill -9 and resume."""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest

from fmicpem.execution import (SERIES_FORMAT, Progress, Store, StudyFolderError, WorkerStartError,
                               format_progress, make_tasks, record_series, run_batch, task_seed)
from fmicpem.execution.store import COLUMNS
from fmicpem.execution.worker import execute

import test_execution_tasks as T

HERE = Path(__file__).parent
SAME = ("key", "index", "theta", "seed", "status", "indicators", "iterations")  # what must not vary


def _same(rows: list[dict]) -> list[dict]:
    return [{name: row[name] for name in SAME} for row in rows]


def _done(folder: Path) -> set[str]:
    with Store(folder) as store:
        return store.done()


def _direct(fn, tasks) -> list[dict]:
    """Rows computed in this process, one task after another: the reference."""
    return [{**row, **{c: json.loads(row[c]) for c in ("theta", "indicators", "iterations")}}
            for row in (execute(fn, task) for task in tasks)]


def test_keys_and_seeds_depend_on_the_study_and_index_only():
    """Keys are stable and change with the study, its seed or theta; seeds depend on (study seed, index) only."""
    design = [[1.0, 2.0], [3.0, 4.0]]
    tasks = make_tasks(design, "study-a", 7)
    assert tasks == make_tasks(design, "study-a", 7)
    assert [t.key for t in tasks] != [t.key for t in make_tasks(design, "study-b", 7)]
    assert [t.key for t in tasks] != [t.key for t in make_tasks(design, "study-a", 8)]
    assert tasks[1].key != make_tasks([[1.0, 2.0], [3.0, 4.5]], "study-a", 7)[1].key
    assert [t.seed for t in make_tasks([[9.0], [9.0]], "other", 7)] == [t.seed for t in tasks]
    assert tasks[0].seed != tasks[1].seed and task_seed(7, 1) == tasks[1].seed and 0 <= task_seed(7, 1) < 2**63
    assert tasks[1].key.startswith("00001-") and tasks[1].theta == (3.0, 4.0)


def test_store_round_trip_and_immediate_commit(tmp_path):
    """A recorded run is visible at once to another connection, decodes to what was stored (floats exactly),
    and the time series of the unstable run is written (Parquet or CSV) and reads back; the journal is WAL."""
    tasks = make_tasks([[0.5], [3.0]], "store", 1)
    rows = [execute(T.with_series, task) for task in tasks]
    with Store(tmp_path) as store:
        store.record(rows[0])
        assert Store(tmp_path).done() == {tasks[0].key}  # second connection while the first stays open
        store.record(rows[1])
        got = Store(tmp_path).records([t.key for t in tasks])
        assert [r["indicators"] for r in got] == [json.loads(r["indicators"]) for r in rows]
        assert [r["status"] for r in got] == ["ok", "unstable"] and got[1]["theta"] == [3.0]
        assert set(got[0]["versions"]) == {"python", "fmicpem", "numpy", "openturns", "fmpy"}
        table = store.table()
        assert list(table["indicator.mean"]) == [r["indicators"]["mean"] for r in got]
        assert list(table["indicator.flags.positive"]) == [r["indicators"]["flags"]["positive"] for r in got]
        assert {"key", "index", "seed", "status", "reason", "wall_time", "started", "theta.0",
                "iterations.mean", "version.numpy"} <= set(table.columns)
        path = store.series_path(tasks[1].key, "unstable")
        assert path.exists() and path.suffix == f".{SERIES_FORMAT}"
        assert not store.series_path(tasks[0].key, "ok").exists()
        assert store.load_series(tasks[1].key, "unstable")["x"].tolist() == rows[1]["series"]["x"].tolist()
    assert sqlite3.connect(tmp_path / "runs.sqlite").execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_store_keeps_the_code_fingerprint_and_opens_a_folder_without_that_column(tmp_path):
    """A folder written before the ``code`` column existed opens (the column is added, its old row reads
    None, counted as "unrecorded"); each row recorded through ``Store(folder, code=...)`` carries that code."""
    tasks = make_tasks([[0.5], [3.0]], "code", 1)
    old = sqlite3.connect(tmp_path / "runs.sqlite")
    old.execute("CREATE TABLE runs (key TEXT PRIMARY KEY, \"index\" INTEGER, theta TEXT, seed INTEGER, status TEXT, "
                "reason TEXT, indicators TEXT, iterations TEXT, wall_time REAL, started TEXT, finished TEXT, "
                "worker TEXT, versions TEXT)")
    row = execute(T.random_indicators, tasks[0])
    old.execute(f"INSERT INTO runs VALUES ({', '.join('?' * 13)})", [row[c] for c in COLUMNS if c != "code"])
    old.commit()
    old.close()
    with Store(tmp_path, code="0123456789ab") as store:
        assert store.records()[0]["code"] is None and store.code_versions() == {"unrecorded": 1}
        store.record(execute(T.random_indicators, tasks[1]))
        assert [r["code"] for r in store.records()] == [None, "0123456789ab"]
        assert store.code_versions() == {"0123456789ab": 1, "unrecorded": 1}
    with Store(tmp_path / "fresh", code="ba9876543210") as fresh:
        run_batch(T.random_indicators, tasks, fresh, workers=1)
        assert fresh.code_versions() == {"ba9876543210": 2}


def test_non_empty_store_is_refused_without_resume(tmp_path):
    """A second batch into a folder that holds runs fails with one line asking for --resume; with resume it
    runs nothing again; a folder of another study is refused even with resume."""
    tasks = make_tasks([[1.0], [2.0]], "refuse", 3)
    with Store(tmp_path) as store:
        first = run_batch(T.random_indicators, tasks[:1], store, workers=1)
        with pytest.raises(StudyFolderError) as refused:
            run_batch(T.random_indicators, tasks, store, workers=1)
        message = str(refused.value)
        assert "--resume" in message and "\n" not in message and str(tmp_path) in message
        assert run_batch(T.random_indicators, tasks[:1], store, resume=True) == first  # nothing to run
        with pytest.raises(StudyFolderError, match="another study"):
            run_batch(T.random_indicators, make_tasks([[1.0]], "other", 3), store, resume=True)


def test_same_numbers_on_every_executor(tmp_path):
    """A local pool with 1 and 2 workers, a Dask LocalCluster of 2 worker processes and a running Dask cluster
    joined by its address store bitwise the same indicators as a run in this process, for tasks drawing from
    numpy Generators seeded with the task seed; the workers run with one thread per numerical library."""
    from distributed import LocalCluster

    tasks = make_tasks([[1.0 + i / 10] for i in range(12)], "determinism", 2024)
    reference = _same(_direct(T.random_indicators, tasks))
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address="127.0.0.1:0",
                      env={"OPENTURNS_NUM_THREADS": "1"}) as cluster:
        _compare_executors(tmp_path, tasks, reference, cluster.scheduler_address)


def _compare_executors(tmp_path: Path, tasks, reference: list[dict], address: str) -> None:
    for label, executor, workers in (("local-1", "local", 1), ("local-2", "local", 2),
                                     ("dask-local", "dask-local", 2), ("joined", address, 2)):
        with Store(tmp_path / label) as store:
            rows = run_batch(T.random_indicators, tasks, store, executor=executor, workers=workers)
        assert _same(rows) == reference, label
        if label != "joined":  # the joined cluster's workers and their settings are the test's own
            with Store(tmp_path / f"env-{label}") as store:
                env = run_batch(T.environment, tasks[:1], store, executor=executor, workers=workers)[0]
            assert len({row["worker"] for row in rows}) == workers, label
            assert set(env["indicators"]["env"].values()) == {"1"}, (label, env)
            assert env["indicators"]["openblas"] in (1, None), (label, env)


@pytest.mark.parametrize("executor", ["local", "dask-local"])
def test_failures_are_recorded_and_the_batch_goes_on(tmp_path, executor):
    """An exception, an abort, a segfault and a run past its time limit are each recorded as failed with their
    reason; every other run of the batch is stored with the numbers it has when run alone."""
    codes = [1.0, T.ABORT, 2.0, T.RAISE, 3.0, T.HANG, 4.0, T.SEGFAULT, 5.0, 6.0]
    tasks = make_tasks([[c] for c in codes], "failures", 5)
    with Store(tmp_path) as store:
        rows = {r["index"]: r for r in run_batch(T.misbehave, tasks, store, executor=executor, workers=2,
                                                 timeout=2.0)}
    crash = "signal SIGABRT" if executor == "local" else "KilledWorker"
    segv = "signal SIGSEGV" if executor == "local" else "KilledWorker"
    expected = {1: crash, 3: "ValueError: theta out of range (at test_execution_tasks.py",
                5: "timeout: no result after 2 s", 7: segv}
    for index, reason in expected.items():
        assert rows[index]["status"] == "failed" and reason in rows[index]["reason"], rows[index]
    fine = [t for t in tasks if t.index not in expected]
    assert _same([rows[t.index] for t in fine]) == _same(_direct(T.misbehave, fine))


_KILLED_BATCH = """
import functools, sys
sys.path.insert(0, {tests!r})
import test_execution_tasks as T
from fmicpem.execution import Store, make_tasks, run_batch
tasks = make_tasks([[1.0 + i] for i in range(12)], "kill", 9)
run_batch(functools.partial(T.logged, log={log!r}, seconds=0.3), tasks, Store({folder!r}), workers=2)
"""


def test_kill_9_then_resume_recomputes_nothing_and_ends_as_an_uninterrupted_run(tmp_path):
    """A batch killed with SIGKILL (its whole process group, pool workers included) leaves a sound store;
    resuming runs none of the stored runs again and ends with the rows of an uninterrupted batch."""
    log, folder = tmp_path / "executions.log", tmp_path / "killed"
    script = _KILLED_BATCH.format(tests=str(HERE), log=str(log), folder=str(folder))
    child = subprocess.Popen([sys.executable, "-c", script], start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not (folder / "runs.sqlite").exists() or len(_done(folder)) < 4:
            assert child.poll() is None and time.monotonic() < deadline, "the batch ended before it was killed"
            time.sleep(0.05)
    finally:
        os.killpg(child.pid, signal.SIGKILL)
        child.wait()
    assert sqlite3.connect(folder / "runs.sqlite").execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    stored = _done(folder)
    assert 4 <= len(stored) < 12
    tasks = make_tasks([[1.0 + i] for i in range(12)], "kill", 9)
    before = log.read_text().splitlines()
    seen: list[Progress] = []
    fn = functools.partial(T.logged, log=str(log), seconds=0.0)
    with Store(folder) as store:
        resumed = run_batch(fn, tasks, store, workers=2, resume=True, progress=seen.append)
    again = log.read_text().splitlines()[len(before):]
    assert not stored & set(again) and sorted(again) == sorted(t.key for t in tasks if t.key not in stored)
    assert seen[0].resumed == len(stored) and seen[-1].done == 12 and seen[-1].failed == 0
    with Store(tmp_path / "uninterrupted") as whole:
        assert _same(resumed) == _same(run_batch(fn, tasks, whole, workers=2))


def test_a_task_function_the_workers_cannot_load_stops_the_batch(tmp_path, monkeypatch):
    """A task function that worker processes cannot import stops the batch with WorkerStartError and records no
    run (a failed row would make a resumed batch skip a run that never ran)."""
    module = types.ModuleType("only_in_the_test_process")
    module.run = lambda task: {"indicators": {}}
    module.run.__module__, module.run.__qualname__ = module.__name__, "run"
    monkeypatch.setitem(sys.modules, module.__name__, module)
    with Store(tmp_path) as store:
        with pytest.raises(WorkerStartError, match="importable"):
            run_batch(module.run, make_tasks([[1.0], [2.0]], "unloadable", 1), store, workers=2)
        assert store.done() == set()


def test_series_of_best_median_worst_and_unstable_runs(tmp_path):
    """Unstable runs keep the series the task returns; record_series reruns the best, median and worst runs
    by an indicator and keeps their series, which are those of a run in this process."""
    tasks = make_tasks([[0.5], [1.0], [1.5], [2.0], [3.0]], "series", 11)
    with Store(tmp_path) as store:
        rows = run_batch(T.with_series, tasks, store, workers=2)
        unstable = [r["key"] for r in rows if r["status"] == "unstable"]
        assert unstable == [tasks[4].key] and store.series_path(unstable[0], "unstable").exists()
        paths = record_series(T.with_series, tasks, store, "max", workers=2)
        ok = sorted((r for r in rows if r["status"] == "ok"), key=lambda r: -r["indicators"]["max"])
        picks = {"best": ok[0]["key"], "median": ok[1]["key"], "worst": ok[-1]["key"]}
        assert paths == {label: store.series_path(key, label) for label, key in picks.items()}
        by_key = {t.key: t for t in tasks}
        for label, key in picks.items():
            expected = execute(T.with_series, dataclasses.replace(by_key[key], series=True))
            assert store.load_series(key, label)["x"].tolist() == expected["series"]["x"].tolist()


def test_progress_line():
    """The progress line counts done, failed and resumed runs and estimates the time left from this session."""
    p = Progress(total=100, done=30, failed=2, resumed=10, elapsed=40.0)
    assert p.eta == pytest.approx(140.0)
    assert format_progress(p) == "30/100 runs done (2 failed, 10 stored before), 0:00:40 elapsed, about 0:02:20 left"
    assert "time left unknown" in format_progress(Progress(5, 0, 0, 0, 1.0))


def test_execution_package_imports_no_master_fmu_or_numerical_code():
    """fmicpem.execution is generic (no master, no FMU code) and imports no numpy at import time, so worker
    processes can set their thread counts before any numerical library loads."""
    code = ("import sys, fmicpem.execution; print(sorted(m for m in sys.modules if m.startswith(('fmicpem.master',"
            " 'fmicpem.fmu', 'numpy', 'pandas', 'openturns', 'fmpy', 'distributed'))))")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout == "[]\n"


_ORPHAN_DRIVER = """
import os, sys, time
from fmicpem.execution.backends import LocalPool
pool = LocalPool(1)
print(pool._pool.submit(os.getpid).result(), flush=True)
future = pool._pool.submit(time.sleep, 60)  # the worker is busy in a task when the driver dies
time.sleep(60)
"""


def test_pool_workers_exit_when_the_driver_is_killed(tmp_path):
    """SIGKILL of the driving process (a study killed mid-way) takes its local pool's worker with it within a
    few seconds (fmicpem.execution.backends.PARENT_POLL), instead of leaving an orphan running its task."""
    driver = subprocess.Popen([sys.executable, "-c", _ORPHAN_DRIVER], stdout=subprocess.PIPE, text=True,
                              cwd=tmp_path)
    worker = int(driver.stdout.readline())
    os.kill(worker, 0)  # alive while the driver lives
    driver.kill()
    driver.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            return
        time.sleep(0.2)
    os.kill(worker, signal.SIGKILL)
    pytest.fail(f"worker {worker} outlived its killed driver by 10 s")
