"""Screening and calibration of candidates on several worker processes, on the executors studies run on.

``"local"``: a local process pool (:func:`fmicpem.execution.backends.spawned_pool`: spawned now, one BLAS
thread each, ending with this process, as the study executors start theirs) whose workers each receive one
copy of the :class:`~.calibrate.Objective` and of the engine's held-out records at start-up.
``"dask-local"`` or a scheduler address: a Dask cluster (:func:`fmicpem.execution.backends.dask_client`);
the pickled objective and records are scattered to every worker once and unpickled there once. Either way
a task carries only a candidate and the effects fixed so far (for a held-out error: the index of the
held-out record and the effects to run it with). Each task is the same computation as in one process, so
the results depend neither on the executor nor on the number of workers, provided the calling process too
runs its numerical libraries single-threaded (the workers do: :data:`fmicpem.execution.worker.THREAD_ENV`;
a multi-threaded BLAS sums in another order and changes the last digits). With one local worker
everything runs in the calling process.

Set ``OMP_NUM_THREADS=1`` before OpenTURNS is imported in a process that uses several workers (every ``fmicpem``
command does, :func:`fmicpem.cli.main`): its OpenMP threads spin in the waiting process and, on a 2-core machine, took
a core from the workers (2 workers were then no faster than 1; with it, 1.4x on one screening round).
"""

from __future__ import annotations

import hashlib
import pickle
from collections.abc import Sequence

from fmicpem.diagnosis.bootstrap import Simulated, Variants, draw_deviation
from fmicpem.diagnosis.calibrate import Fit, Objective, calibrate, screen
from fmicpem.diagnosis.candidates import Candidate
from fmicpem.diagnosis.effects import Effects
from fmicpem.diagnosis.loss import simulate_loss
from fmicpem.execution.backends import close_dask, dask_client, is_dask, spawned_pool, unknown_executor

_OBJECTIVE: Objective | None = None
_HELD: Sequence = ()  # the engine's held-out records (heldout.HeldOut)
_DIGEST: str | None = None  # of the pickled objective a Dask worker holds


def _start(blob: bytes) -> None:
    global _OBJECTIVE, _HELD
    _OBJECTIVE, _HELD = pickle.loads(blob)


def _task(what: str, candidate: Candidate | int, fixed: Effects, extra) -> tuple[object, int]:  # noqa: ANN001
    """One screening, calibration, held-out error (``candidate`` is then the held-out record's index),
    simulated signal-loss record (``candidate``: the arguments of :func:`~.loss.simulate_loss` after the
    effects) or bootstrap draw (``candidate``: its index, ``extra``: the variants, the simulated record and the
    seed; :func:`~.bootstrap.draw_deviation`, ``fixed`` unused)
    on the worker's copies, and the replays it took."""
    if what == "error":
        return _HELD[candidate].closed_rss(fixed), 0
    if what == "noise":
        return draw_deviation(_OBJECTIVE, *extra, candidate), 0
    if what == "loss":
        return simulate_loss(_OBJECTIVE, fixed, *candidate), 0
    before = _OBJECTIVE.evaluations
    out = screen(candidate, _OBJECTIVE, fixed, extra) if what == "screen" else calibrate(candidate, _OBJECTIVE,
                                                                                         fixed, extra)
    return out, _OBJECTIVE.evaluations - before


def _dask_task(blob: bytes, digest: str, what: str, candidate: Candidate | int, fixed: Effects,
               extra) -> tuple[object, int]:  # noqa: ANN001
    """:func:`_task` on a Dask worker, which unpickles the scattered objective ``blob`` once."""
    global _DIGEST
    if _DIGEST != digest:
        _start(blob)
        _DIGEST = digest
    return _task(what, candidate, fixed, extra)


class Workers:
    """``workers`` processes (>= 1) serving screenings and calibrations on ``objective`` and closed-loop
    errors on ``held`` (the engine's held-out records); a context manager. ``executor``: "local" (a process
    pool), "dask-local" (a Dask LocalCluster of ``workers`` processes) or a Dask scheduler address (its
    workers; ``workers`` is then ignored)."""

    def __init__(self, objective: Objective, workers: int = 1, executor: str = "local", held: Sequence = ()):
        if workers < 1:
            raise ValueError(f"workers must be at least 1, not {workers}")
        self.objective, self.held, self._pool, self._dask = objective, list(held), None, None
        if executor == "local":
            if workers > 1:
                self._pool = spawned_pool(workers, initializer=_start,
                                          initargs=(pickle.dumps((objective, self.held)),))
        elif is_dask(executor):
            client, cluster = dask_client(executor, workers)
            blob = pickle.dumps((objective, self.held))
            self._dask = (client, cluster, client.scatter(blob, broadcast=True), hashlib.sha1(blob).hexdigest())
        else:
            raise unknown_executor(executor)

    def _submit(self, what: str, candidate: Candidate | int, fixed: Effects, extra):  # noqa: ANN001, ANN202
        if self._dask is None:
            return self._pool.submit(_task, what, candidate, fixed, extra)
        client, _, blob, digest = self._dask
        return client.submit(_dask_task, blob, digest, what, candidate, fixed, extra, pure=False)

    def _map(self, what: str, tasks: Sequence[tuple[Candidate | int, Effects]], extra) -> list:  # noqa: ANN001
        """The results of ``(candidate or held-out index, effects)`` tasks, in order."""
        if self._pool is None and self._dask is None:
            if what == "error":
                return [self.held[i].closed_rss(effects) for i, effects in tasks]
            if what == "loss":
                return [simulate_loss(self.objective, fixed, *args) for args, fixed in tasks]
            if what == "noise":
                return [draw_deviation(self.objective, *extra, draw) for draw, _ in tasks]
            run = screen if what == "screen" else calibrate
            return [run(c, self.objective, fixed, extra) for c, fixed in tasks]
        futures = [self._submit(what, c, fixed, extra) for c, fixed in tasks]
        results = []
        for future in futures:
            out, evaluations = future.result()
            self.objective.evaluations += evaluations
            results.append(out)
        return results

    def screen(self, candidates: Sequence[Candidate], fixed: Effects, rss0: float) -> list[float]:
        """:func:`~.calibrate.screen` of each candidate, in order."""
        return self._map("screen", [(c, fixed) for c in candidates], rss0)

    def calibrate(self, candidates: Sequence[Candidate], fixed: Effects, nuisance: Candidate | None) -> list[Fit]:
        """:func:`~.calibrate.calibrate` of each candidate, in order."""
        return self._map("calibrate", [(c, fixed) for c in candidates], nuisance)

    def errors(self, wanted: Sequence[tuple[int, Effects]]) -> None:
        """Compute the closed-loop held-out errors ``(held-out index, effects)`` that the held-out records
        do not know yet, and have them remember the results (:meth:`.heldout.HeldOut.remember`)."""
        todo = list({pickle.dumps((i, e.items)): (i, e) for i, e in wanted if not self.held[i].knows(e)}.values())
        for (i, effects), rss in zip(todo, self._map("error", todo, None)):
            self.held[i].remember(effects, rss)

    def simulate_losses(self, tasks: Sequence[tuple]) -> list:
        """:func:`~.loss.simulate_loss` of each ``(others, base, location, probability, rate, seed, noise)``, in
        order (:class:`~.loss.LossProcess`)."""
        return self._map("loss", [(args[1:], args[0]) for args in tasks], None)

    def draw_deviations(self, variants: Variants, simulated: Simulated, seed: int, draws: int) -> list:
        """:func:`~.bootstrap.draw_deviation` of draws 0 .. ``draws`` - 1, in order."""
        return self._map("noise", [(b, variants.base) for b in range(draws)], (variants, simulated, seed))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
        if self._dask is not None:
            close_dask(*self._dask[:2])

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
