"""Progress of a batch: counts and the estimated time left, for a callback (the CLI prints it on stderr)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Progress:
    """State of a batch after a run has been stored.

    done counts every stored run (ok, unstable and failed, including those of an earlier session, ``resumed``);
    elapsed is the time since this session's batch started.
    """

    total: int
    done: int
    failed: int
    resumed: int
    elapsed: float

    @property
    def eta(self) -> float | None:
        """Seconds left at this session's rate of runs; None before its first run."""
        finished_now = self.done - self.resumed
        return None if finished_now <= 0 else (self.total - self.done) * self.elapsed / finished_now


def _clock(seconds: float) -> str:
    minutes, secs = divmod(round(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}"


def format_progress(p: Progress) -> str:
    """One line, e.g. ``37/1000 runs done (2 failed, 10 stored before), 0:01:23 elapsed, about 0:10:05 left``
    ("stored before": found in the store when the batch started, from an earlier session or, in an AK-MCS
    batch, from the design and the earlier steps)."""
    left = "time left unknown" if p.eta is None else f"about {_clock(p.eta)} left"
    resumed = f", {p.resumed} stored before" if p.resumed else ""
    return f"{p.done}/{p.total} runs done ({p.failed} failed{resumed}), {_clock(p.elapsed)} elapsed, {left}"


@dataclass
class Tracker:
    """Counts the runs of a batch and calls ``callback`` with a :class:`Progress` after each one."""

    total: int
    resumed: int
    failed: int
    callback: Callable[[Progress], None] | None = None
    done: int = field(init=False)
    start: float = field(init=False, default_factory=time.perf_counter)

    def __post_init__(self) -> None:
        self.done = self.resumed

    def update(self, status: str) -> None:
        """Count one stored run of the given status."""
        self.done += 1
        self.failed += status == "failed"
        if self.callback is not None:
            self.callback(Progress(self.total, self.done, self.failed, self.resumed,
                                   time.perf_counter() - self.start))
