"""Convergence study of the emulated co-simulation (thesis Sec. 4.2.3, Fig. 4.8) and criterion (3.13).

Each numerical parameter is varied alone, the others at their nominal values (thesis: 80 elements,
dt = 10 ms, eps_v = 1e-6 m/s, eps_f = 0.1 N):

* ``elements``: number of elements of every cable segment [-] (see :func:`mesh_of`);
* ``dt``: synchronisation step [s]; by default every FMU's ``max_internal_step`` is set to dt too (one
  integration step per synchronisation step, as at the nominal 10 ms), so dt refines the coupling and the
  FMUs' time integration together (see ``substep`` of :class:`ConvergenceStudy`);
* ``eps_v``: convergence tolerance [m/s] on the flow (velocity) connections of the system's power bonds;
* ``eps_f``: convergence tolerance [N] on their effort (force) connections.

For every run of the emulated system and every fidelity indicator of the study (phi_1: top velocity,
phi_2: anchor force), the error against the reference run, the finest value of that sweep (most elements,
smallest dt or tolerance), is Eqs. (4.9)-(4.10): eps = (sum_q gamma_q^2)^(1/2) over the indicator's QoIs
[-]. Criterion (3.13), gamma^2(x_bar, x*) << gamma^2(x|theta, x_bar) = 10^(-2 phi), is checked by
:meth:`ConvergenceResult.criterion` with the nominal error sum_p eps_p(nominal)^2 over the four sweeps.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fmicpem.fidelity import FidelityIndicator, gamma_squared
from fmicpem.master import CoSimulation, CoSimulationResult, MasterSettings
from fmicpem.study import Study
from fmicpem.system.model import System

PARAMETERS = ("elements", "dt", "eps_v", "eps_f")
UNITS = {"elements": "-", "dt": "s", "eps_v": "m/s", "eps_f": "N"}
NOMINAL: dict[str, float] = {"elements": 80, "dt": 0.01, "eps_v": 1e-6, "eps_f": 0.1}
SWEEPS: dict[str, tuple[float, ...]] = {
    "elements": (20, 40, 80, 160, 320),
    "dt": (0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001),
    "eps_v": (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9),
    "eps_f": (100.0, 10.0, 1.0, 0.1, 0.01, 0.001),
}
Progress = Callable[[str, float], None]


def mesh_of(study: Study) -> Callable[[int], System]:
    """How ``elements`` rebuilds the emulated system. An active-truncation system (named
    ``active_truncation_alpha_A``) is rebuilt by :func:`~fmicpem.examples.active_truncation.truncated_system`,
    so that both segments start in static equilibrium for that mesh (Sigma_1's static top force depends on the
    mesh by up to 0.3 N, more than eps_f); any other system gets ``n_elements`` set on every component that has it.
    """
    match = re.fullmatch(r"active_truncation_alpha_([0-9.]+)", study.system.name)
    if match:
        from fmicpem.examples.active_truncation import truncated_system

        fmu = str(study.system.fmu_path("Sigma1"))
        return lambda n: truncated_system(float(match.group(1)), fmu, n).emulated()

    def generic(n: int) -> System:
        system = study.emulated_system()
        for component in system.components:
            if "n_elements" in component.parameters:
                component.parameters["n_elements"] = n
        return system

    return generic


@dataclass(frozen=True)
class Point:
    """One run of a sweep: ``value`` of ``parameter`` (unit :data:`UNITS`), ``errors`` eps [-] by fidelity
    indicator name (0 for the reference run, NaN if the run did not complete), wall time per simulated second
    [s/s] (instantiation and static analysis included), mean passes of Algorithm 1 per step, steps that hit
    max_iterations, and the run's status ("ok", "unstable", "failed")."""

    parameter: str
    value: float
    errors: dict[str, float]
    wall_per_second: float
    passes: float
    non_converged: int
    status: str


@dataclass(frozen=True)
class Verdict:
    """Criterion (3.13) for one indicator: the nominal co-simulation error ``error_squared`` = sum over the
    sweeps of eps(nominal)^2 [-] against the artefact error 10^(-2 phi) [-]; ``ratio`` is their quotient and
    ``holds`` is ratio <= 1 / factor ("much less": by ``factor``, 100 by default)."""

    indicator: str
    phi: float
    error_squared: float
    ratio: float
    holds: bool


@dataclass
class ConvergenceResult:
    """Points of every sweep, in sweep order, and the nominal values used (units: :data:`UNITS`)."""

    points: list[Point]
    nominal: dict[str, float]
    t_end: float

    @property
    def indicators(self) -> list[str]:
        """Names of the fidelity indicators whose errors were computed."""
        return list(self.points[0].errors) if self.points else []

    def sweep(self, parameter: str) -> list[Point]:
        """The points of one parameter's sweep."""
        return [p for p in self.points if p.parameter == parameter]

    def nominal_error_squared(self, indicator: str, parameters: Sequence[str] = PARAMETERS) -> float:
        """sum over the sweeps of ``parameters`` of eps(nominal)^2 [-]: the estimate of gamma^2(x_bar, x*) of
        (3.13) (all four: the whole numerical error; dt, eps_v, eps_f: the coupling error of Sec. 3.2.2)."""
        return float(sum(p.errors[indicator] ** 2 for p in self.points
                         if p.parameter in parameters and p.value == self.nominal[p.parameter]))

    def criterion(self, phi: Mapping[str, float], factor: float = 100.0,
                  parameters: Sequence[str] = PARAMETERS) -> list[Verdict]:
        """Criterion (3.13) against fidelity values ``phi`` by indicator name (e.g. the largest phi of a study)."""
        if not factor >= 1:
            raise ValueError(f"factor: must be >= 1, got {factor}")
        verdicts = []
        for name, value in phi.items():
            if name not in self.indicators:
                raise ValueError(f"phi: no error computed for indicator '{name}' (have: {', '.join(self.indicators)})")
            error = self.nominal_error_squared(name, parameters)
            ratio = error / 10.0 ** (-2.0 * value)
            verdicts.append(Verdict(name, float(value), error, ratio, bool(ratio <= 1.0 / factor)))
        return verdicts

    def phi_limit(self, indicator: str, factor: float = 100.0, parameters: Sequence[str] = PARAMETERS) -> float:
        """Largest fidelity phi [-] for which (3.13) holds by ``factor``: -1/2 log10(factor sum eps(nominal)^2)."""
        error = self.nominal_error_squared(indicator, parameters)
        return math.inf if error == 0 else -0.5 * math.log10(factor * error)

    def table(self) -> str:
        """Markdown table of every point."""
        names = [error_name(n) for n in self.indicators]
        lines = [f"| parameter | value | {' | '.join(names)} | wall s per simulated s | passes per step | status |",
                 "|---|---|" + "---|" * (len(names) + 3)]
        for p in self.points:
            mark = " (nominal)" if p.value == self.nominal[p.parameter] else ""
            errors = " | ".join(f"{p.errors[n]:.2e}" for n in self.indicators)
            status = p.status + (f", {p.non_converged} steps not converged" if p.non_converged else "")
            lines.append(f"| {p.parameter} | {p.value:g} {UNITS[p.parameter]}{mark} | {errors} | "
                         f"{p.wall_per_second:.4f} | {p.passes:.2f} | {status} |")
        return "\n".join(lines)

    def plot(self, path: str | Path) -> Path:
        """Fig. 4.8 layout: eps against each parameter (a-d), wall time per simulated second of the completed
        runs (e), dashed: mean +- standard deviation of the nominal runs."""
        import matplotlib
        import matplotlib.ticker

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(3, 2, figsize=(10, 11))
        swept = [q for q in PARAMETERS if self.sweep(q)]
        for ax, parameter in zip(axes.flat, PARAMETERS):
            if parameter not in swept:
                ax.axis("off")
                continue
            points = [p for p in self.sweep(parameter) if p.value != self._reference(parameter)]
            for name, marker in zip(self.indicators, "os^v"):
                ax.loglog([p.value for p in points], [p.errors[name] for p in points], marker + "-",
                          label=error_name(name))
            ax.axvline(self.nominal[parameter], color="0.6", ls=":")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_xlabel(f"{parameter} [{UNITS[parameter]}]")
            ax.set_ylabel("error [-]")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=8)
        ax = axes.flat[4]
        for parameter in swept:
            points = [p for p in self.sweep(parameter) if p.status == "ok"]  # failed runs stop early
            ref = self.nominal[parameter]
            ax.semilogy([math.log10(p.value / ref) for p in points], [p.wall_per_second for p in points], "o-",
                        label=parameter)
        nominal = [p.wall_per_second for p in self.points if p.value == self.nominal[p.parameter]]
        for level in (np.mean(nominal) - np.std(nominal), np.mean(nominal) + np.std(nominal)):
            ax.axhline(level, color="k", ls="--", lw=0.8)
        ax.set_xlabel("log10(value / nominal value)")
        ax.set_ylabel("wall s per simulated s")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
        axes.flat[5].axis("off")
        fig.suptitle(f"Convergence study (thesis Fig. 4.8), T = {self.t_end:g} s")
        fig.tight_layout()
        fig.savefig(path, dpi=90)
        plt.close(fig)
        return Path(path)

    def _reference(self, parameter: str) -> float:
        values = [p.value for p in self.sweep(parameter)]
        return max(values) if parameter == "elements" else min(values)


def error_name(indicator: str) -> str:
    """``phi_1`` -> ``eps_1`` (thesis notation); other names -> ``eps(name)``."""
    return "eps_" + indicator[4:] if indicator.startswith("phi_") else f"eps({indicator})"


class ConvergenceStudy:
    """Sweeps ``values`` (parameter -> values, default :data:`SWEEPS`; each sweep gets its nominal value
    added) around ``nominal`` (default :data:`NOMINAL`) for the emulated system of ``study``, over the
    study's duration T. ``mesh`` rebuilds the system for a number of elements (default :func:`mesh_of`).
    ``substep``: FMU parameter set to dt on every component (the FMU's largest internal step [s]); None keeps
    the FMUs' own values (the CableSegment's 10 ms: several sub-steps per synchronisation step above 10 ms)."""

    def __init__(self, study: Study, values: Mapping[str, Sequence[float]] | None = None,
                 nominal: Mapping[str, float] | None = None, mesh: Callable[[int], System] | None = None,
                 substep: str | None = "max_internal_step"):
        self.study, self.substep = study, substep
        self.nominal = {**NOMINAL, **(nominal or {})}
        self.values = {q: self._check(q, v) for q, v in (SWEEPS if values is None else values).items()}
        self.mesh = mesh or mesh_of(study)
        self.indicators = {n: i for n, i in study.indicators.items() if isinstance(i, FidelityIndicator)}
        if not self.indicators:
            raise ValueError(f"{study.path}: the study has no fidelity indicator to measure errors with")

    def _check(self, parameter: str, values: Sequence[float]) -> list[float]:
        if parameter not in PARAMETERS:
            raise ValueError(f"unknown parameter '{parameter}' (known: {', '.join(PARAMETERS)})")
        nominal = self.nominal[parameter]
        values = sorted({float(v) for v in values} | {float(nominal)})
        if not all(math.isfinite(v) and v > 0 for v in values):
            raise ValueError(f"{parameter}: values must be positive numbers, got {values}")
        if parameter == "elements" and not all(v == int(v) for v in values):
            raise ValueError(f"elements: values must be whole numbers, got {values}")
        if parameter == "dt":
            t_end = self.study.settings.t_end
            bad = [v for v in values if abs(round(t_end / v) * v - t_end) > 1e-9 * t_end]
            if bad:
                raise ValueError(f"dt: {bad} s do not divide the duration T = {t_end:g} s")
        finer = [v for v in values if (v > nominal if parameter == "elements" else v < nominal)]
        if not finer:
            raise ValueError(f"{parameter}: needs a value finer than the nominal {nominal:g} {UNITS[parameter]}")
        return values[::-1] if parameter == "elements" else values  # reference (finest) first

    def case(self, parameter: str, value: float) -> tuple[System, MasterSettings]:
        """The emulated system and master settings of one point (other parameters nominal)."""
        setting = {**self.nominal, parameter: value}
        system = self.mesh(int(setting["elements"]))
        for bond in system.bonds:
            for names, tol in ((bond.flow, setting["eps_v"]), (bond.effort, setting["eps_f"])):
                for name in names:
                    system.connection(name).abs_tol = tol
                    system.connection(name).rel_tol = 0.0
        if not system.bonds and parameter in ("eps_v", "eps_f"):
            raise ValueError(f"{parameter}: the system has no power bond naming its velocity and force connections")
        if self.substep:
            for component in system.components:
                component.parameters[self.substep] = float(setting["dt"])
        return system, dataclasses.replace(self.study.settings, dt=setting["dt"])

    def _simulate(self, parameter: str, value: float, progress: Progress | None) -> CoSimulationResult:
        system, settings = self.case(parameter, value)
        label = f"{parameter} = {value:g} {UNITS[parameter]}"
        report = None if progress is None else (lambda fraction: progress(label, fraction))
        return CoSimulation(system, settings, dict(self.study.excitation)).run(report)

    def run(self, progress: Progress | None = None) -> ConvergenceResult:
        """Every sweep, reference first; ``progress(label, fraction)`` is told about each run."""
        points = []
        for parameter, values in self.values.items():
            reference = None
            for value in values:
                run = self._simulate(parameter, value, progress)
                if reference is None:
                    if run.status != "ok":
                        raise ValueError(f"{parameter}: the reference run ({value:g}) is {run.status}: {run.message}")
                    reference = run
                points.append(self._point(parameter, value, run, reference))
        return ConvergenceResult(points, dict(self.nominal), self.study.settings.t_end)

    def _point(self, parameter: str, value: float, run: CoSimulationResult, ref: CoSimulationResult) -> Point:
        t = run.time
        complete = run.status == "ok"
        errors = {}
        for name, indicator in self.indicators.items():
            if not complete:
                errors[name] = math.nan
                continue
            total = 0.0
            for qoi in indicator.qois:  # series: the reference sampled on the run's grid (nested grids: exact)
                total += (gamma_squared(run[qoi.signal], np.interp(t, ref.time, ref[qoi.signal]), t)
                          if qoi.measure == "series" else qoi.gamma_squared(run, ref))
            errors[name] = math.sqrt(total)
        passes = float(np.mean(run["iterations"][1:])) if len(t) > 1 else math.nan
        return Point(parameter, value, errors, run.wall_time / self.study.settings.t_end, passes,
                     len(run.non_converged), run.status)
