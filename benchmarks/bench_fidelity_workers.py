"""Parallel speed-up of `fmicpem fidelity` on the oscillator study: 1 and 2 local workers (issue 4).

Run: ``python benchmarks/bench_fidelity_workers.py [N]`` (design of N points at T = 100 s, no AK-MCS; about
N x 3 s per worker count). Prints wall times, the speed-up and whether both give the same summary.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

from fmicpem.analysis import FidelityAnalysis

ROOT = Path(__file__).resolve().parents[1]


def _study(folder: Path, n: int) -> Path:
    text = (ROOT / "models" / "oscillator" / "study.toml").read_text()
    text = text.replace('system = "system.ssd"',
                        f'system = "{(ROOT / "models" / "oscillator" / "system.ssd").as_posix()}"')
    head, _, _ = text.partition("[analysis]")
    path = folder / "study.toml"
    path.write_text(head + f"[analysis]\ninitial_size = {n}\ndoublings = 0\nbudget = 0\n")
    return path


def main(n: int = 16) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        study = _study(Path(tmp), n)
        times, summaries = {}, {}
        for workers in (1, 2):
            out = Path(tmp) / f"w{workers}"
            started = time.perf_counter()
            summary = FidelityAnalysis(study, out, workers=workers, budget=0).run().summary
            times[workers] = time.perf_counter() - started
            for key in ("study", "series"):
                summary.pop(key)
            summary["evaluations"].pop("wall_time_s")
            summaries[workers] = json.dumps(summary, sort_keys=True)
    print(f"| workers | wall time for {n} runs (T = 100 s) + emulated run + PCE |\n|---|---|")
    for workers, t in times.items():
        print(f"| {workers} | {t:.1f} s |")
    print(f"\nspeed-up 2 vs 1: {times[1] / times[2]:.2f}x; identical summaries: {summaries[1] == summaries[2]}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 16)
