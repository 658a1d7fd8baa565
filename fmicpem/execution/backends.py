"""Where the runs execute: a local process pool, or a Dask cluster through ``Client.get_executor()``.

Both give the batch driver a ``concurrent.futures.Executor``-like ``submit`` and say which exception means
"the worker process died under this run"; they differ in what that takes down. A dead worker breaks a whole
``ProcessPoolExecutor`` (``shared_fate``): its runs in flight are rerun each in a fresh process of its own
(:func:`isolate`), which tells the culprit from the bystanders, and a new pool is started. Dask itself
reschedules the bystanders and, once the run has killed ``allowed-failures`` + 1 workers, fails it with
``KilledWorker``.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Protocol

from fmicpem.execution.tasks import Task
from fmicpem.execution.worker import THREAD_ENV, execute, failure, single_threaded_env

if TYPE_CHECKING:
    from distributed import Client, LocalCluster

#: Scheduler settings of the LocalCluster that "dask-local" starts: no run waits on a worker behind another
#: (so a worker's death is blamed on the one run it ran), and a run is failed after the second worker it was
#: running on died (Dask's default, 3 deaths, costs worker restarts and results not yet fetched).
LOCAL_CLUSTER_CONFIG = {"distributed.scheduler.worker-saturation": 1.0, "distributed.scheduler.allowed-failures": 1}
#: Extra seconds an isolated process gets beyond the run's time limit (start-up, imports) before it is killed.
ISOLATION_GRACE = 30.0


class Backend(Protocol):
    """What the batch driver needs from an executor."""

    slots: int  # runs to keep in flight (one per worker thread)
    shared_fate: bool  # a dead worker fails every run in flight

    def submit(self, fn: Callable[[Task], dict], task: Task, timeout: float | None) -> Future: ...
    def lost(self, error: BaseException | None) -> bool: ...
    def recover(self, fn: Callable[[Task], dict], tasks: list[Task], timeout: float | None) -> list[dict]: ...
    def executor(self) -> Executor: ...
    def close(self) -> None: ...


def _death(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        return f"killed by signal {signal.Signals(-exitcode).name}"
    return f"exited with status {exitcode} without a result"


class WorkerStartError(RuntimeError):
    """Worker processes cannot start or cannot load the task function: no run can be done, none is recorded."""


_START_HINT = ("is the task function importable there (a module-level function; a script that starts a batch "
               "needs `if __name__ == '__main__':`)?")


def _isolated_main(sender: Connection, fn: Callable[[Task], dict], task: Task, timeout: float | None) -> None:
    sender.send("started")  # the task function and the task were unpickled: a death from now on is the run's
    sender.send(execute(fn, task, timeout))
    sender.close()


def _collect(task: Task, process: multiprocessing.process.BaseProcess, receiver: Connection,
             deadline: float | None, timeout: float | None) -> dict:
    started = False
    try:
        while receiver.poll(None if deadline is None else max(0.0, deadline - time.monotonic())):
            message = receiver.recv()
            if message != "started":
                process.join()
                return message
            started = True
        process.kill()
        process.join()
        return failure(task, f"timeout: process gave no result in {timeout:g} + {ISOLATION_GRACE:g} s")
    except EOFError:  # the process died
        process.join()
        if not started:
            raise WorkerStartError(f"a fresh worker process could not take up run {task.key} "
                                   f"(it {_death(process.exitcode)}): {_START_HINT}") from None
        return failure(task, f"crashed: worker process {_death(process.exitcode)}")
    finally:
        receiver.close()


def isolate(fn: Callable[[Task], dict], tasks: list[Task], timeout: float | None,
            context: multiprocessing.context.BaseContext) -> list[dict]:
    """Rows of ``tasks`` run at the same time, each in a fresh process: a crash is its own run's."""
    running = []
    with single_threaded_env():
        for task in tasks:
            receiver, sender = context.Pipe(duplex=False)
            process = context.Process(target=_isolated_main, args=(sender, fn, task, timeout), daemon=True)
            process.start()
            sender.close()
            running.append((task, process, receiver))
    deadline = None if timeout is None else time.monotonic() + timeout + ISOLATION_GRACE
    return [_collect(task, process, receiver, deadline, timeout) for task, process, receiver in running]


PARENT_POLL = 1.0  # s between a pool worker's checks that the process that started it is alive


def _exit_with_parent(parent: int) -> None:
    """Pool-worker initializer: a daemon thread ends the worker once ``parent`` (the driver's pid) is gone,
    e.g. killed by SIGKILL, instead of leaving an orphan that finishes its run and then waits forever."""
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _start_worker(parent: int, initializer: Callable[..., None] | None, initargs: tuple) -> None:
    """Pool-worker initializer of :func:`spawned_pool`: :func:`_exit_with_parent`, then the caller's own."""
    _exit_with_parent(parent)
    if initializer is not None:
        initializer(*initargs)


def spawned_pool(workers: int, context: multiprocessing.context.BaseContext | None = None,
                 initializer: Callable[..., None] | None = None, initargs: tuple = ()) -> ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` processes started now (``context``, default spawn) with one
    thread per numerical library (:func:`single_threaded_env`; a pool left to start its workers on demand
    would start them outside it), each ending itself when this process dies and then running
    ``initializer(*initargs)`` (a module-level function) if given. Raises ``BrokenProcessPool`` when they die
    at start-up."""
    with single_threaded_env():
        pool = ProcessPoolExecutor(workers, mp_context=context or multiprocessing.get_context("spawn"),
                                   initializer=_start_worker, initargs=(os.getpid(), initializer, initargs))
        wait([pool.submit(os.getpid) for _ in range(workers)])[0].pop().result()
    return pool


class LocalPool:
    """``ProcessPoolExecutor`` of ``workers`` spawned processes (no fork: FMU libraries and OpenTURNS' threads
    start clean), started with one thread per numerical library; a worker exits when the driver dies."""

    shared_fate = True

    def __init__(self, workers: int) -> None:
        self.slots = workers
        self._context = multiprocessing.get_context("spawn")
        self._pool = self._start()

    def _start(self) -> ProcessPoolExecutor:
        try:
            return spawned_pool(self.slots, self._context)
        except BrokenProcessPool:
            raise WorkerStartError(f"the local pool's worker processes died at start-up: {_START_HINT}") from None

    def submit(self, fn: Callable[[Task], dict], task: Task, timeout: float | None) -> Future:
        try:
            return self._pool.submit(execute, fn, task, timeout, True)
        except BrokenProcessPool as error:  # broke since the driver last looked: a lost run like the others
            future: Future = Future()
            future.set_exception(error)
            return future

    def lost(self, error: BaseException | None) -> bool:
        return isinstance(error, BrokenProcessPool)

    def recover(self, fn: Callable[[Task], dict], tasks: list[Task], timeout: float | None) -> list[dict]:
        self._pool.shutdown(wait=True)
        rows = isolate(fn, tasks, timeout, self._context)
        self._pool = self._start()
        return rows

    def executor(self) -> Executor:
        """The workers as an executor of plain calls (``submit(fn, *args)``), e.g. for a surrogate fit between
        batches; it follows the pool when a crash has replaced it."""
        return _CurrentPool(self)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class _CurrentPool(Executor):
    """:meth:`LocalPool.executor`: submits to the pool the LocalPool holds at the time of the call."""

    def __init__(self, local: LocalPool) -> None:
        self._local = local

    def submit(self, fn: Callable, /, *args, **kwargs) -> Future:  # noqa: ANN002, ANN003
        return self._local._pool.submit(fn, *args, **kwargs)


class DaskCluster:
    """A Dask cluster: ``"dask-local"`` starts a ``LocalCluster`` of ``workers`` single-threaded processes,
    an address such as ``"tcp://host:port"`` joins a running scheduler (its workers need fmicpem and the task's
    module; their thread settings are theirs).

    A timed-out run's thread cannot be stopped in a Dask worker: it goes on until it ends or the worker is
    restarted (the worker's process must live on to hand over the results it holds).
    """

    shared_fate = False

    def __init__(self, address: str, workers: int) -> None:
        self._client, self._cluster = dask_client(address, workers)  # first: its error when Dask is missing
        from distributed import KilledWorker

        self._killed = KilledWorker
        self._executor = self._client.get_executor(pure=False)
        self.slots = sum(self._client.nthreads().values())

    def submit(self, fn: Callable[[Task], dict], task: Task, timeout: float | None) -> Future:
        return self._executor.submit(execute, fn, task, timeout, False)

    def lost(self, error: BaseException | None) -> bool:
        return isinstance(error, self._killed)

    def recover(self, fn: Callable[[Task], dict], tasks: list[Task], timeout: float | None) -> list[dict]:
        return [failure(task, "crashed: its Dask worker process died under it on every attempt (KilledWorker)")
                for task in tasks]

    def executor(self) -> Executor:
        """The cluster as an executor of plain calls (``submit(fn, *args)``)."""
        return self._executor

    def close(self) -> None:
        close_dask(self._client, self._cluster)


def dask_client(address: str, workers: int) -> tuple[Client, LocalCluster | None]:
    """A Dask client and, for ``"dask-local"``, the ``LocalCluster`` of ``workers`` single-threaded processes
    it started (:data:`LOCAL_CLUSTER_CONFIG`); for a scheduler address, a client of that running cluster
    (after its first worker has joined) and None."""
    try:
        import dask
        from distributed import Client, LocalCluster
    except ImportError:
        raise ValueError(f"executor {address!r} needs Dask: pip install 'fmicpem[dask]'") from None
    if address != "dask-local":
        client = Client(address)
        client.wait_for_workers(1, timeout=60)
        return client, None
    # The scheduler's HTTP server on a free loopback port (dashboard_address=None would still take 8787).
    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address="127.0.0.1:0", env=dict(THREAD_ENV), silence_logs=logging.ERROR)
    return Client(cluster), cluster


def close_dask(client: Client, cluster: LocalCluster | None) -> None:
    """Close a :func:`dask_client` client and the cluster it started, if any."""
    client.close()
    if cluster is not None:
        cluster.close()


def unknown_executor(executor: str) -> ValueError:
    """The error for an executor that is none of "local", "dask-local" or a scheduler address."""
    return ValueError(f"unknown executor {executor!r}: use 'local', 'dask-local' or a scheduler address "
                      "such as 'tcp://host:8786'")


def is_dask(executor: str) -> bool:
    """Whether ``executor`` names a Dask cluster: ``"dask-local"`` or a scheduler address."""
    return executor == "dask-local" or "://" in executor


@contextlib.contextmanager
def open_backend(executor: str | Backend, workers: int) -> Iterator[Backend]:
    """``"local"`` (process pool), ``"dask-local"`` (Dask LocalCluster) or a Dask scheduler address, closed
    at the end; a backend already open (``executor`` not a string) is used as it is and left open."""
    if not isinstance(executor, str):
        yield executor
        return
    if workers < 1:
        raise ValueError(f"workers must be at least 1, not {workers}")
    if executor == "local":
        backend: Backend = LocalPool(workers)
    elif is_dask(executor):
        backend = DaskCluster(executor, workers)
    else:
        raise unknown_executor(executor)
    try:
        yield backend
    finally:
        backend.close()
