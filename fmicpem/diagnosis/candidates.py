"""The library of candidate effects a diagnosis tries: every artefact kind of thesis Table 3.1 at every place
of the model (each chain or identity connection, each measured input, each compared output, the logged
received ends of replayed chains included) and the FMU parameters the diagnosis table declares uncertain.

A logged received end is a place of its own: an effect there sits in the logger, after the value has
entered the receiving FMU (``output:COMP.VAR``), where the same effect at the end of the chain acts on the
system. The cut replay cannot tell the two apart (it predicts the logged value either way); the closed loop
can, and the held-out error, measured in the closed loop (:mod:`.engine`), decides between them.

A :class:`Candidate` knows its fitted parameters, their bounds, the value that makes it the identity (no
effect) and its multi-start points, and turns a parameter vector into an :class:`~.effects.Effect`.
Bounds scale with the signal at the place (``amplitude`` = its RMS, ``peak`` = its largest magnitude) and
with ``max_delay`` of the diagnosis table. Stochastic kinds (noise, signal loss, drift) are not calibrated
by least squares: :func:`library` lists them in ``skipped`` with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fmicpem.diagnosis.effects import Effect
from fmicpem.diagnosis.records import Record
from fmicpem.diagnosis.replay import Replayer
from fmicpem.diagnosis.setup import ParameterRange
from fmicpem.fmu.instance import read_description

STOCHASTIC = {
    "noise": "white noise only adds variance: it cannot reduce a residual and is part of the null model",
    "signal_loss": "looked for as hold events only where the cut replay predicts the logged output "
                   "(a replayed chain or a logged output; fmicpem.diagnosis.loss)",
    "drift": "looked for (as a last resort, when no other effect is significant) only on replayed chains: "
             "an FMU output replayed open loop from logged inputs wanders by itself",
}


@dataclass(frozen=True)
class Candidate:
    """One candidate effect: ``kind`` at ``location``; ``names`` the fitted parameters within
    [``lower``, ``upper``]; ``identity`` their no-effect values (None: no such point inside); ``starts`` the
    multi-start points; ``smooth``: whether the cost is smooth enough for a gradient-based refinement."""

    kind: str
    location: str
    names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    identity: tuple[float, ...] | None
    starts: tuple[tuple[float, ...], ...]
    smooth: bool = True

    @property
    def label(self) -> str:
        """``"delay at chain:actuator"``; a parameter change names its parameter: ``"k at component:Sigma2"``."""
        return f"{'/'.join(self.names) if self.kind == 'parameter' else self.kind} at {self.location}"

    def effect(self, x: np.ndarray | tuple[float, ...]) -> Effect:
        """The effect with parameter values ``x`` (in :attr:`names` order)."""
        values = {n: float(v) for n, v in zip(self.names, x)}
        if self.kind == "saturation":
            values = {"lower": -values["limit"], "upper": values["limit"]}
        if self.kind == "parameter":
            return Effect("parameter", self.location, values)
        return Effect(self.kind, self.location, values)

    def report_values(self, x: np.ndarray) -> dict[str, float]:
        """``{name: value}`` for the report (parameter names without the component)."""
        return {n: float(v) for n, v in zip(self.names, x)}


def _grid(lower: float, upper: float, n: int) -> tuple[tuple[float, ...], ...]:
    return tuple((float(v),) for v in np.linspace(lower, upper, n))


def artefact_candidates(kind: str, location: str, amplitude: float, peak: float, dt: float,
                        max_delay: float) -> list[Candidate]:
    """The candidate of ``kind`` at ``location`` for a signal of RMS ``amplitude`` and peak ``peak``."""
    if kind == "gain":
        return [Candidate(kind, location, ("factor",), (0.5,), (2.0,), (1.0,), ((1.0,), (0.8,), (1.25,)))]
    if kind == "bias":
        return [Candidate(kind, location, ("value",), (-2 * amplitude,), (2 * amplitude,), (0.0,), ((0.0,),))]
    if kind in ("delay", "first_order"):
        name = "duration" if kind == "delay" else "time_constant"
        return [Candidate(kind, location, (name,), (0.0,), (max_delay,), (0.0,), _grid(0.0, max_delay, 6))]
    if kind == "second_order":
        lo, hi = 1.0 / max_delay, 0.8 * np.pi / dt
        starts = tuple((float(w), z) for w in np.geomspace(lo * 2, hi / 2, 4) for z in (0.3, 0.8))
        return [Candidate(kind, location, ("natural_frequency", "damping_ratio"), (lo, 0.05), (hi, 2.0), None,
                          starts)]
    if kind == "saturation":
        return [Candidate(kind, location, ("limit",), (0.2 * peak,), (1.05 * peak,), (1.05 * peak,),
                          _grid(0.3 * peak, peak, 6), smooth=False)]
    if kind == "quantisation":
        lo, hi = 1e-4 * amplitude, 0.5 * amplitude
        return [Candidate(kind, location, ("resolution",), (lo,), (hi,), (lo,),
                          tuple((float(v),) for v in np.geomspace(lo * 10, hi, 10)), smooth=False)]
    if kind == "zoh":
        return [Candidate(kind, location, ("period",), (dt,), (max_delay,), (dt,),
                          _grid(dt, max_delay, 6), smooth=False)]
    raise ValueError(f"no candidate of kind '{kind}'")


@dataclass
class Library:
    """The candidates of one diagnosis, and the kinds left out (``skipped``: location -> reason)."""

    candidates: list[Candidate]
    skipped: list[dict]
    nuisance: Candidate | None = None  # the parameters re-tuned with every candidate (setup.refit)


def places(replayer: Replayer) -> list[tuple[str, list[str]]]:
    """``(location, signals whose measurements size it)`` for every place an artefact may sit."""
    out = []
    for spec in replayer.nominal.chains:
        ends = [f"{c.end[0]}.{c.end[1]}" for c in (replayer.nominal.connection(n) for n in spec.connections)]
        starts = [f"{c.start[0]}.{c.start[1]}" for c in (replayer.nominal.connection(n) for n in spec.connections)]
        out.append((f"chain:{spec.name}", ends + starts))
    for c in replayer.nominal.connections:
        if c.chain is None:
            out.append((f"connection:{c.name}", [f"{c.end[0]}.{c.end[1]}", f"{c.start[0]}.{c.start[1]}"]))
    out += [(f"input:{s}", [s]) for s in replayer.inputs]
    out += [(f"output:{s}", [s]) for s in replayer.compared]
    return out


def library(replayer: Replayer, record: Record) -> Library:
    """Every candidate for ``replayer``'s model and setup, sized on ``record``."""
    setup, dt = replayer.setup, record.dt
    candidates, skipped = [], []
    for location, signals in places(replayer):
        measured = [record.signals[s] for s in signals if s in record.signals]
        if not measured:
            continue
        amplitude = float(np.sqrt(np.nanmean(measured[0] ** 2))) or 1.0
        peak = float(np.nanmax(np.abs(measured[0]))) or 1.0
        for kind in setup.kinds:
            place, _, target = location.partition(":")
            last = place == "output" or replayer.chain_of(target) is not None
            if (kind == "signal_loss" and last) or (kind == "drift" and place != "output" and last):
                continue  # random effects, looked for by fmicpem.diagnosis.loss and .drift
            if kind in STOCHASTIC:
                skipped.append({"effect": kind, "location": location, "reason": STOCHASTIC[kind]})
                continue
            candidates += artefact_candidates(kind, location, amplitude, peak, dt, setup.max_delay)
    nuisance = [p for p in setup.parameters if p.name in setup.refit]
    for p in setup.parameters:
        if p in nuisance:
            continue
        start = _value(replayer, p)
        start = start if p.lower <= start <= p.upper else None
        starts = tuple((float(v),) for v in np.linspace(p.lower, p.upper, 5))
        candidates.append(Candidate("parameter", f"component:{p.component}", (p.variable,), (p.lower,),
                                    (p.upper,), None if start is None else (start,),
                                    ((start,),) + starts if start is not None else starts))
    return Library(candidates, skipped, nuisance_candidate(replayer, nuisance) if nuisance else None)


def _value(replayer: Replayer, p: ParameterRange) -> float:
    """A parameter's value in the model: the system's, else the FMU's start value."""
    value = replayer.nominal.component(p.component).parameters.get(p.variable)
    if isinstance(value, (int, float)):
        return float(value)
    variables = {v.name: v for v in read_description(replayer.nominal.fmu_path(p.component)).modelVariables}
    return float(variables[p.variable].start)


def nuisance_candidate(replayer: Replayer, ranges: list[ParameterRange]) -> Candidate:
    """The re-tuned parameters as one candidate whose identity is their value in the model."""
    values = tuple(_value(replayer, p) for p in ranges)
    return Candidate("parameter", f"component:{ranges[0].component}", tuple(p.variable for p in ranges),
                     tuple(p.lower for p in ranges), tuple(p.upper for p in ranges), values, (values,))
