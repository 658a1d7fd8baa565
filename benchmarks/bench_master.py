"""Benchmark of the co-simulation master (issue 3): overhead per macro step per FMU, and the thesis oscillators.

Run: ``python benchmarks/bench_master.py`` (prints Markdown tables; about a minute on one core).

1. Overhead: the project Oscillator (a few floating-point operations per step, so the time is the master's)
   stepped with dt = 1 ms, all outputs recorded, one pass per step; beside ``fmpy.simulate_fmu`` stepping the
   same FMU (Co-Simulation, output_interval = dt) in the same process. Reported per macro step per FMU.
2. Thesis Sec. 3.3 coupled oscillators, T = 100 s, dt = 1 ms, eps = 2.22e-15, Gauss-Seidel (Sigma2, Sigma1),
   unit step force on m2, with and without theta = (0.990, 0.01853, 0.993, 0.01717): wall time and mean
   iterations (passes) per step.
"""

from __future__ import annotations

import platform
import time
import warnings

import fmpy
import numpy as np

from fmicpem.artefacts import ArtefactSpec
from fmicpem.fmu import fmu_path
from fmicpem.master import CoSimulation, MasterSettings
from fmicpem.system.model import Component, System

THETA = (0.990, 0.01853, 0.993, 0.01717)
OUTPUTS = ["x", "v", "a", "x_left", "f_left", "power_left"]


def _best(func, repeat: int = 3) -> float:  # noqa: ANN001
    """Smallest wall time [s] of ``repeat`` calls (the least disturbed by the machine)."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        func()
        times.append(time.perf_counter() - start)
    return min(times)


def _pair(theta: tuple[float, ...] | None = None) -> System:
    path = str(fmu_path("Oscillator"))
    system = System("pair", [Component("Sigma1", path), Component("Sigma2", path)], abs_tol=2.22e-15, rel_tol=0.0)
    system.connect("Sigma2.f_left", "Sigma1.F")
    system.connect("Sigma1.v", "Sigma2.v_left")
    if theta is not None:
        system.add_chain("sensor", ["Sigma2.f_left->Sigma1.F"], [ArtefactSpec("gain", {"factor": theta[0]}),
                                                                 ArtefactSpec("delay", {"duration": theta[1]})])
        system.add_chain("actuator", ["Sigma1.v->Sigma2.v_left"], [ArtefactSpec("gain", {"factor": theta[2]}),
                                                                   ArtefactSpec("delay", {"duration": theta[3]})])
    return system


def overhead(t_end: float = 20.0, dt: float = 1e-3) -> list[tuple[str, float]]:
    """(case, microseconds per macro step per FMU)."""
    n = round(t_end / dt)
    path = str(fmu_path("Oscillator"))
    rows = [("fmpy.simulate_fmu, 1 FMU", _best(lambda: fmpy.simulate_fmu(
        path, stop_time=t_end, output_interval=dt, output=OUTPUTS)) / n)]
    solo = System("solo", [Component("osc", path)])
    one = MasterSettings(dt=dt, t_end=t_end, max_iterations=1, record=[f"osc.{v}" for v in OUTPUTS])
    rows.append(("fmicpem master, 1 FMU, 1 pass", _best(lambda: CoSimulation(solo, one).run()) / n))
    for label, hold in (("held", True), ("ramped", False)):
        settings = MasterSettings(dt=dt, t_end=t_end, max_iterations=1, hold_inputs=hold, order=["Sigma2", "Sigma1"],
                                  record=["Sigma2.v"])
        rows.append((f"fmicpem master, 2 coupled FMUs, 1 pass, inputs {label}",
                     _best(lambda: CoSimulation(_pair(), settings, {"Sigma2.F": np.ones_like}).run()) / (2 * n)))
    return [(label, seconds * 1e6) for label, seconds in rows]


def oscillators(t_end: float = 100.0) -> list[tuple[str, float, float]]:
    """(case, wall time [s], mean passes per step) for the thesis pair."""
    rows = []
    cases = (("emulated system", None, "gauss-seidel"), ("with artefacts theta", THETA, "gauss-seidel"),
             ("emulated system, Jacobi", None, "jacobi"))
    for label, theta, method in cases:
        settings = MasterSettings(dt=1e-3, t_end=t_end, method=method, order=["Sigma2", "Sigma1"], record=["Sigma2.v"])
        result = CoSimulation(_pair(theta), settings, {"Sigma2.F": np.ones_like}).run()
        assert result.status == "ok", result.message
        rows.append((label, result.wall_time, float(result["iterations"][1:].mean())))
    return rows


def main() -> None:
    warnings.simplefilter("ignore")
    print(f"# Master benchmark ({platform.processor() or platform.machine()}, Python {platform.python_version()}, "
          f"fmpy {fmpy.__version__})\n")
    rows = overhead()
    reference = rows[0][1]
    print("| case (Oscillator FMU, dt = 1 ms, T = 20 s) | us per macro step per FMU | x fmpy |")
    print("|---|---|---|")
    for label, us in rows:
        print(f"| {label} | {us:.2f} | {us / reference:.2f} |")
    print("\n| thesis oscillators, T = 100 s, dt = 1 ms, eps = 2.22e-15 | wall time [s] | mean passes per step |")
    print("|---|---|---|")
    for label, wall, passes in oscillators():
        print(f"| {label} | {wall:.2f} | {passes:.3f} |")


if __name__ == "__main__":
    main()
