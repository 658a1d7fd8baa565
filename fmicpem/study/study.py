"""A fidelity study: one system, its artefact parameters theta, an excitation, indicators and settings.

:meth:`Study.evaluate` co-simulates the artefact system for theta and, for fidelity indicators, compares it
with the emulated system (no artefacts, FMU parameters driven by theta at their nominal values), which is
co-simulated once per study object and cached. With ``blowup_factor`` > 0 an artefact run is also bounded
relative to the emulated run (:mod:`fmicpem.study.bounds`): a signal beyond its bound makes it "unstable".
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import openturns as ot

from fmicpem.fidelity import Indicator, IndicatorValue
from fmicpem.master import CoSimulation, CoSimulationResult, MasterSettings
from fmicpem.study.analysis import AnalysisSettings
from fmicpem.study.bounds import ports, relative_bounds
from fmicpem.study.distributions import joint_distribution
from fmicpem.study.excitation import Excitation, ExcitationSum
from fmicpem.study.fields import StudyError
from fmicpem.study.theta import ThetaParameter
from fmicpem.system.model import System

Progress = Callable[[float], None]


@dataclass
class Study:
    """See :mod:`fmicpem.study.loader` for the file format; ``path`` is the study file (for messages).

    blowup_factor: the factor c of the artefact runs' relative bounds (:meth:`blowup_bounds`); 0 (the default
    here; a study file's default is 100): none, only ``settings.blowup`` applies.
    """

    system: System
    theta: tuple[ThetaParameter, ...]
    excitation: dict[str, Excitation | ExcitationSum]  # repeated entries on one input add up
    indicators: dict[str, Indicator]
    settings: MasterSettings
    phi_adm: float
    eps_adm: float
    reliability_indicator: str
    path: Path | None = None
    analysis: AnalysisSettings = field(default_factory=AnalysisSettings)
    diagnosis: dict = field(default_factory=dict)  # the raw [diagnosis] table, see fmicpem.diagnosis.setup
    blowup_factor: float = 0.0
    censor: float | None = None  # AK-MCS fits the reliability indicator clipped below at this (< phi_adm)
    _emulated: CoSimulationResult | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def names(self) -> list[str]:
        """Names of the theta components, in order."""
        return [p.name for p in self.theta]

    @property
    def nominal(self) -> np.ndarray:
        """Artefact-free theta (the artefact run then equals the emulated run)."""
        return np.array([p.nominal for p in self.theta])

    def distribution(self) -> ot.JointDistribution:
        """Joint distribution of Theta (independent marginals)."""
        return joint_distribution(self.names, [p.distribution for p in self.theta])

    def with_settings(self, **changes) -> Study:
        """A copy with some :class:`MasterSettings` fields changed (e.g. ``t_end``), without the cached emulated
        run unless only ``seed`` changes (the emulated system has no random artefact)."""
        twin = dataclasses.replace(self, settings=dataclasses.replace(self.settings, **changes))
        if set(changes) <= {"seed"}:
            twin._emulated = self._emulated
        return twin

    def values(self, theta: Sequence[float] | Mapping[str, float]) -> np.ndarray:
        """theta as an array in study order; a mapping must name every component."""
        if isinstance(theta, Mapping):
            missing = [n for n in self.names if n not in theta]
            unknown = [n for n in theta if n not in self.names]
            if missing or unknown:
                raise StudyError(f"{self.path}: theta: missing {missing}, unknown {unknown} (names: {self.names})")
            theta = [theta[n] for n in self.names]
        values = np.asarray(theta, dtype=float)
        if values.shape != (len(self.theta),) or not np.all(np.isfinite(values)):
            raise StudyError(f"{self.path}: theta needs {len(self.theta)} finite values ({', '.join(self.names)}), "
                             f"got {np.atleast_1d(values).tolist()}")
        return values

    def artefact_system(self, theta: Sequence[float] | Mapping[str, float]) -> System:
        """The system with its artefact chains and every theta component applied."""
        system = copy.deepcopy(self.system)
        for parameter, value in zip(self.theta, self.values(theta)):
            parameter.apply(system, value)
        return system

    def emulated_system(self) -> System:
        """No artefact chain; FMU parameters driven by theta at their nominal values."""
        system = self.system.emulated()
        for parameter in self.theta:
            if parameter.component is not None:
                parameter.apply(system, parameter.nominal)
        return system

    def _run(self, system: System, settings: MasterSettings, progress: Progress | None) -> CoSimulationResult:
        return CoSimulation(system, settings, dict(self.excitation)).run(progress)

    def run(self, theta: Sequence[float] | Mapping[str, float], progress: Progress | None = None) -> CoSimulationResult:
        """Co-simulate the artefact system for ``theta``, within :meth:`blowup_bounds` (tighter ones of
        ``settings.blowup_bounds`` kept)."""
        own = self.settings.blowup_bounds
        bounds = {**own, **{s: min(b, own.get(s, b)) for s, b in self.blowup_bounds().items()}}
        return self._run(self.artefact_system(theta), dataclasses.replace(self.settings, blowup_bounds=bounds),
                         progress)

    def blowup_bounds(self) -> dict[str, float]:
        """Bounds of the artefact runs' coupled and recorded signals [their units], blowup_factor x their largest
        magnitude in the emulated run + a floor (:mod:`fmicpem.study.bounds`); {} when ``blowup_factor`` is 0."""
        if not self.blowup_factor:
            return {}
        signals = dict.fromkeys(ports(self.system) + list(self.settings.record))
        return relative_bounds(self.emulated_result(), self.system, signals, self.blowup_factor)

    def emulated_result(self, progress: Progress | None = None) -> CoSimulationResult:
        """The emulated run (computed once; raises StudyError if it did not complete)."""
        if self._emulated is None:
            result = self._run(self.emulated_system(), self.settings, progress)
            if result.status != "ok":
                raise StudyError(f"{self.path}: the emulated system's run is {result.status}: {result.message}")
            self._emulated = result
        return self._emulated

    def assess(self, run: CoSimulationResult) -> dict[str, IndicatorValue]:
        """Every indicator of the study for an artefact run."""
        needed = any(ind.needs_reference for ind in self.indicators.values())
        emulated = self.emulated_result() if needed else None
        return {name: ind.evaluate(run, emulated) for name, ind in self.indicators.items()}

    def evaluate(self, theta: Sequence[float] | Mapping[str, float],
                 progress: Callable[[str, float], None] | None = None) -> dict[str, IndicatorValue]:
        """Indicators for ``theta``; ``progress(label, fraction)`` is told about the "emulated" and "artefacts" runs."""
        def report(label: str) -> Progress | None:
            return None if progress is None else (lambda fraction: progress(label, fraction))

        if self.blowup_factor or any(ind.needs_reference for ind in self.indicators.values()):
            self.emulated_result(report("emulated"))
        return self.assess(self.run(theta, report("artefacts")))
