"""Screening and calibration of candidates on several worker processes.

A local process pool (spawned, one BLAS thread each, as the study executors start theirs:
:func:`fmicpem.execution.worker.single_threaded_env`) whose workers each receive one copy of the
:class:`~.calibrate.Objective` at start-up, so that a task carries only a candidate and the effects fixed
so far. Each task is the same computation as in one process, so the results do not depend on the number of
workers. With one worker everything runs in the calling process.

Set ``OMP_NUM_THREADS=1`` before OpenTURNS is imported in a process that uses several workers (``fmicpem
diagnose --workers N`` does): its OpenMP threads spin in the waiting process and, on a 2-core machine, took
a core from the workers (2 workers were then no faster than 1; with it, 1.4x on one screening round).
"""

from __future__ import annotations

import multiprocessing
import pickle
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

from fmicpem.diagnosis.calibrate import Fit, Objective, calibrate, screen
from fmicpem.diagnosis.candidates import Candidate
from fmicpem.diagnosis.effects import Effects
from fmicpem.execution.worker import single_threaded_env

_OBJECTIVE: Objective | None = None


def _start(blob: bytes) -> None:
    global _OBJECTIVE
    _OBJECTIVE = pickle.loads(blob)


def _task(what: str, candidate: Candidate, fixed: Effects, extra) -> tuple[object, int]:  # noqa: ANN001
    """One screening or calibration on the worker's objective, and the replays it took."""
    before = _OBJECTIVE.evaluations
    out = screen(candidate, _OBJECTIVE, fixed, extra) if what == "screen" else calibrate(candidate, _OBJECTIVE,
                                                                                         fixed, extra)
    return out, _OBJECTIVE.evaluations - before


class Workers:
    """``workers`` processes (>= 1) serving screenings and calibrations on ``objective``; a context manager."""

    def __init__(self, objective: Objective, workers: int = 1):
        if workers < 1:
            raise ValueError(f"workers must be at least 1, not {workers}")
        self.objective, self._pool = objective, None
        if workers > 1:
            with single_threaded_env():
                self._pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                                 initializer=_start, initargs=(pickle.dumps(objective),))

    def _map(self, what: str, candidates: Sequence[Candidate], fixed: Effects, extra) -> list:  # noqa: ANN001
        if self._pool is None:
            run = screen if what == "screen" else calibrate
            return [run(c, self.objective, fixed, extra) for c in candidates]
        futures = [self._pool.submit(_task, what, c, fixed, extra) for c in candidates]
        results = []
        for future in futures:
            out, evaluations = future.result()
            self.objective.evaluations += evaluations
            results.append(out)
        return results

    def screen(self, candidates: Sequence[Candidate], fixed: Effects, rss0: float) -> list[float]:
        """:func:`~.calibrate.screen` of each candidate, in order."""
        return self._map("screen", candidates, fixed, rss0)

    def calibrate(self, candidates: Sequence[Candidate], fixed: Effects, nuisance: Candidate | None) -> list[Fit]:
        """:func:`~.calibrate.calibrate` of each candidate, in order."""
        return self._map("calibrate", candidates, fixed, nuisance)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
