"""Paired speed-up of a study's batch phase, 2 against 1 local workers, on the oscillator study (issue 4).

A whole study with 1 worker and another with 2 run one after the other; on a virtual machine whose speed
drifts by tens of percent over an hour, their ratio mixes the speed-up with the drift. Here the same batch of
N runs (the study's first N design points, its seeds) is run in alternating order, 1, 2, 2, 1, 1, 2, ... worker(s),
for R rounds, each time into a fresh store, on one pool per worker count started beforehand (pool start-up is
not timed, as in a study). Each round's ratio compares two neighbouring measurements, so a slow drift of the
machine cancels out. Printed: per measurement the wall time of the batch and the sum of the runs' own times;
per round the speed-up; their mean and range; and whether every repetition stored the same indicators.

Run: ``python benchmarks/bench_batch_pairs.py [N] [R]`` (defaults 16 runs, 3 rounds; about R x (N x 7.5 s +
N x 3.5 s) on this machine).
"""

from __future__ import annotations

import functools
import sys
import tempfile
import time
from pathlib import Path

from fmicpem.analysis.runs import open_study, prepare_reference, run_task
from fmicpem.execution import Store, make_tasks, run_batch
from fmicpem.execution.backends import open_backend
from fmicpem.uq import nested_lhs

STUDY = Path(__file__).resolve().parents[1] / "models" / "oscillator" / "study.toml"


def main(n: int = 16, rounds: int = 3) -> None:
    study = open_study(STUDY)
    settings = study.analysis
    design = nested_lhs(study.distribution(), settings.initial_size, settings.doublings, seed=study.settings.seed)
    tasks = make_tasks(design.x, "pairs", study.settings.seed)[:n]
    order = [(1, 2) if r % 2 == 0 else (2, 1) for r in range(rounds)]
    with tempfile.TemporaryDirectory() as tmp, open_backend("local", 1) as one, open_backend("local", 2) as two:
        task = functools.partial(run_task, study_path=str(STUDY), stop_time=None,
                                 reference=str(prepare_reference(study, Path(tmp), "bench")))
        backends, results, indicators = {1: one, 2: two}, [], set()
        for r, pair in enumerate(order):
            wall = {}
            for workers in pair:
                store = Store(Path(tmp) / f"r{r}w{workers}")
                started = time.perf_counter()
                rows = run_batch(task, tasks, store, executor=backends[workers])
                wall[workers] = time.perf_counter() - started
                own = sum(row["wall_time"] for row in rows)
                indicators.add(tuple(str(row["indicators"]) for row in rows))
                store.close()
                print(f"round {r} workers {workers}: {n} runs in {wall[workers]:.1f} s, "
                      f"sum of their own times {own:.1f} s",
                      flush=True)
            results.append(wall[1] / wall[2])
    print(f"\nspeed-up per round: {', '.join(f'{s:.3f}' for s in results)}; mean {sum(results) / len(results):.3f} "
          f"(range {min(results):.3f}-{max(results):.3f}); same indicators in every repetition: {len(indicators) == 1}")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
