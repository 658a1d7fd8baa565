"""Effects that a diagnosis adds to a model, and that a synthetic record injects: where and what.

An :class:`Effect` is an elementary artefact of thesis Table 3.1 (:mod:`fmicpem.artefacts`) or a change of
FMU parameters, at a location written as text:

- ``chain:NAME``: appended to the artefact chain NAME (all its connections, shared events);
- ``connection:START->END``: on a connection without a chain (a scalar chain named after it is created;
  a connection that has a chain is addressed through its chain);
- ``input:COMP.VAR``: on an excited input, between the measured excitation and the FMU (the lab's actuator
  of the excitation);
- ``output:COMP.VAR``: on a measured model signal, between the model and the logged channel (a logging
  sensor; it does not act on the system);
- ``component:NAME``: ``kind = "parameter"``, ``params`` are FMU parameter values of that component.

:class:`Effects` groups several and applies them: to a :class:`~fmicpem.system.System` (chains and
components) and to sampled signals (input and output channels).
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from fmicpem.artefacts import ArtefactChain, ArtefactSpec
from fmicpem.system.model import System, SystemDescriptionError

PLACES = ("chain", "connection", "input", "output", "component")


@dataclass(frozen=True)
class Effect:
    """``kind``: an artefact kind or ``"parameter"``; ``location``: see the module docstring; ``params``:
    the artefact's parameters (SI units, as :mod:`fmicpem.artefacts.spec`) or FMU parameter values."""

    kind: str
    location: str
    params: dict = field(default_factory=dict, hash=False)

    @property
    def place(self) -> str:
        """The part of :attr:`location` before the colon (``chain``, ``input``...)."""
        return self.location.partition(":")[0]

    @property
    def target(self) -> str:
        """The part of :attr:`location` after the colon (a chain, connection, port or component name)."""
        return self.location.partition(":")[2]

    def __post_init__(self) -> None:
        if self.place not in PLACES or not self.target:
            raise ValueError(f"effect location '{self.location}': expected one of "
                             f"{', '.join(p + ':NAME' for p in PLACES)}")
        if (self.kind == "parameter") != (self.place == "component"):
            raise ValueError(f"effect {self.kind} at '{self.location}': parameter changes go at 'component:NAME', "
                             "artefacts elsewhere")

    def spec(self) -> ArtefactSpec:
        """The artefact specification (not for parameter changes)."""
        return ArtefactSpec(self.kind, dict(self.params))

    def describe(self) -> str:
        """``"delay at chain:actuator (duration=0.02)"``."""
        values = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.params.items())
        return f"{self.kind} at {self.location} ({values})"


@dataclass
class Effects:
    """An ordered set of effects (artefacts at one location apply in list order)."""

    items: list[Effect] = field(default_factory=list)

    def __add__(self, other: Effects | Iterable[Effect]) -> Effects:
        return Effects(self.items + list(other.items if isinstance(other, Effects) else other))

    def at(self, place: str, target: str | None = None) -> list[Effect]:
        """The effects at one kind of place (and one target)."""
        return [e for e in self.items if e.place == place and (target is None or e.target == target)]

    def apply(self, system: System) -> System:
        """A copy of ``system`` with the chain, connection and component effects applied."""
        system = copy.deepcopy(system)
        for effect in self.items:
            if effect.place == "chain":
                _chain(system, effect.target, effect.location).artefacts.append(effect.spec())
            elif effect.place == "connection":
                _connection_chain(system, effect.target).artefacts.append(effect.spec())
            elif effect.place == "component":
                _component(system, effect.target).parameters.update({k: float(v) for k, v in effect.params.items()})
        return system

    def channel(self, place: str, signal: str, values: np.ndarray, dt: float, seed: int = 0) -> np.ndarray:
        """``values`` (one per grid instant ``k dt``) passed through the effects at ``place:signal``
        (``place`` = ``"input"`` or ``"output"``); the same array object if there are none."""
        effects = self.at(place, signal)
        if not effects:
            return values
        return apply_chain([e.spec() for e in effects], values, dt, seed, f"{place}:{signal}")


def apply_chain(specs: list[ArtefactSpec], values: np.ndarray, dt: float, seed: int, name: str) -> np.ndarray:
    """Run an artefact chain over a sampled signal: ``values`` has shape (n,) or (n, m) on the grid ``k dt``;
    random blocks draw from (``seed``, ``name``) as on a connection of that name."""
    values = np.asarray(values, dtype=float)
    samples = values.reshape(len(values), -1)
    chain = ArtefactChain.from_specs(specs)
    chain.reset(dt, len(samples) - 1, seed, name, width=samples.shape[1])
    return chain.run(samples).reshape(values.shape)


def _chain(system: System, name: str, location: str):
    try:
        return system.chain(name)
    except KeyError:
        raise SystemDescriptionError(f"effect at '{location}': the system has no chain '{name}' "
                                     f"(chains: {', '.join(c.name for c in system.chains) or 'none'})") from None


def _connection_chain(system: System, name: str):
    try:
        connection = system.connection(name)
    except KeyError:
        raise SystemDescriptionError(f"effect at 'connection:{name}': the system has no such connection "
                                     f"(connections: {', '.join(c.name for c in system.connections)})") from None
    if connection.chain is not None:
        raise SystemDescriptionError(f"effect at 'connection:{name}': this connection has chain "
                                     f"'{connection.chain}'; use 'chain:{connection.chain}'")
    return system.add_chain(name, [name], [])


def _component(system: System, name: str):
    try:
        return system.component(name)
    except KeyError:
        raise SystemDescriptionError(f"effect at 'component:{name}': the system has no such component "
                                     f"(components: {', '.join(c.name for c in system.components)})") from None
