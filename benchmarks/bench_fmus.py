"""Benchmark of the project FMUs (issue 2): cost of one communication step and memory of one instance.

Run: ``python benchmarks/bench_fmus.py`` (prints a Markdown table; about 30 s).
Measured through fmpy's raw ctypes entry points (as the master calls them) and through fmpy's converting
wrappers (as a generic master would), on one core.
"""

from __future__ import annotations

import ctypes
import os
import platform
import subprocess
import sys
import time

import numpy as np

from fmicpem.fmu import fmu_path
from fmicpem.fmu.instance import FMUInstance


def _raw_step_cost(model: str, params: dict, dt: float, seconds: float, drive: str) -> float:
    """Wall time [s] per doStep with one input set (value + derivative) per step, raw ctypes calls."""
    with FMUInstance(fmu_path(model), "bench", params) as inst:
        dll, comp = inst.fmu.dll, inst.fmu.component
        vr = (ctypes.c_uint * 1)(inst.variable(drive).valueReference)
        val, der, order = (ctypes.c_double * 1)(), (ctypes.c_double * 1)(), (ctypes.c_int * 1)(1)
        n = round(seconds / dt)
        t0 = time.perf_counter()
        for k in range(n):
            t = k * dt
            val[0] = 1e4 * np.sin(0.5 * t) if model == "CableSegment" else np.sin(t)
            der[0] = 0.0
            dll.fmi2SetReal(comp, vr, 1, val)
            dll.fmi2SetRealInputDerivatives(comp, vr, 1, order, der)
            dll.fmi2DoStep(comp, t, dt, 1)
        return (time.perf_counter() - t0) / n


def _wrapped_step_cost(model: str, params: dict, dt: float, seconds: float) -> float:
    with FMUInstance(fmu_path(model), "bench", params) as inst:
        n = round(seconds / dt)
        t0 = time.perf_counter()
        for _ in range(n):
            inst.do_step(dt)
        return (time.perf_counter() - t0) / n


def _rss_kib() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return -1


def _instance_memory(n_elements: int) -> int:
    """Resident memory added by one initialised CableSegment instance [KiB], in a fresh process."""
    code = f"from benchmarks.bench_fmus import _memory_child; _memory_child({n_elements})"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    return int(out.stdout.strip().splitlines()[-1])


def _memory_child(n_elements: int) -> None:
    path = fmu_path("CableSegment")
    FMUInstance(path, "warm", {"n_elements": 2}).close()  # load the library and fmpy first
    before = _rss_kib()
    keep = [FMUInstance(path, f"i{k}", {"n_elements": n_elements}) for k in range(10)]
    after = _rss_kib()
    print((after - before) // len(keep))
    for inst in keep:
        inst.close()


def main() -> None:
    print(f"# FMU benchmark ({platform.processor() or platform.machine()}, Python {platform.python_version()})\n")
    print("| FMU | configuration | comm. step | us / step (raw) | us / step (fmpy wrapper) | x real time (raw) |")
    print("|---|---|---|---|---|---|")
    cases = [
        ("CableSegment", {}, "full line, 80 elements", 0.01, 200.0, "fx_top"),
        ("CableSegment", {"length": 0.2 * 1934, "n_elements": 80}, "upper 20 %, 80 elements", 0.01, 200.0, "fx_top"),
        ("CableSegment", {"n_elements": 500}, "full line, 500 elements", 0.01, 50.0, "fx_top"),
        ("Oscillator", {}, "m = k = 1", 0.001, 20.0, "F"),
    ]
    for model, params, label, dt, seconds, drive in cases:
        raw = _raw_step_cost(model, params, dt, seconds, drive)
        wrapped = _wrapped_step_cost(model, params, dt, seconds / 4)
        print(f"| {model} | {label} | {dt * 1e3:g} ms | {raw * 1e6:.1f} | {wrapped * 1e6:.1f} | {dt / raw:,.0f} |")
    print("\n| CableSegment elements | resident memory per instance |")
    print("|---|---|")
    for n in (80, 500):
        print(f"| {n} | {_instance_memory(n)} KiB |")


if __name__ == "__main__":
    main()
