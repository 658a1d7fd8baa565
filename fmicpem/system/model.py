"""Data model of a system: substructures (FMU components) connected port to port (thesis Sec. 3.1.1).

A :class:`Connection` carries ``u_ij = y_j`` in the emulated system (Eq. 3.3). Connections grouped in a
:class:`ChainSpec` are passed through the artefact ``Delta_ij`` (Eq. 3.4) of the control system. A
:class:`PowerBond` tells which connections exchange effort and flow between two substructures.

Conventions: a port is ``(component, variable)``; component names contain no ``.``, so the text forms
``"comp.var"`` and ``"comp.var->comp.var"`` (:attr:`Connection.name`) split without ambiguity at the first dot.
Signals are in the units of the FMU variables (SI expected); time is in seconds.
"""

from __future__ import annotations

import copy
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from urllib.parse import unquote, urlparse
from urllib.request import url2pathname

import numpy as np

from fmicpem.artefacts.spec import ArtefactSpec
from fmicpem.system.archive import extracted

Value = float | int | bool | str


class SystemDescriptionError(ValueError):
    """An invalid or unsupported system description; the one-line message names the culprit."""


def parse_port(text: str) -> tuple[str, str]:
    """``"comp.var"`` -> ``("comp", "var")`` (split at the first dot; the variable may contain dots)."""
    component, dot, variable = text.partition(".")
    if not dot or not component or not variable:
        raise SystemDescriptionError(f"port '{text}' is not of the form 'component.variable'")
    return component, variable


@dataclass
class Component:
    """A substructure ``Sigma_i``: one FMU and the values given to its parameters before initialisation.

    ``source`` is the FMU as written in the system file: a relative URI reference (resolved against the folder
    of the system file, see :meth:`path`), an absolute path or a ``file:`` URI. ``parameters`` maps FMU
    variable names to start values; the Python type selects the SSP type (float Real, int Integer,
    bool Boolean, str String).
    """

    name: str
    source: str
    parameters: dict[str, Value] = field(default_factory=dict)

    def path(self, base_dir: str | Path | None = None) -> Path:
        """Absolute path of the FMU file; a relative ``source`` is taken relative to ``base_dir`` (default cwd)."""
        uri = urlparse(self.source)
        if uri.scheme == "file":
            path = Path(url2pathname(uri.path))
        elif len(uri.scheme) > 1:  # one letter is a Windows drive
            raise SystemDescriptionError(f"component '{self.name}': unsupported source URI '{self.source}'")
        else:
            path = Path(unquote(self.source))
        return path if path.is_absolute() else (Path(base_dir or ".") / path).resolve()

    def archive_member(self) -> str:
        """Name of the FMU inside an ``.ssp`` archive: ``source`` must then be a relative path in the archive."""
        member = PurePosixPath(unquote(self.source))
        if urlparse(self.source).scheme or member.is_absolute() or ".." in member.parts:
            raise SystemDescriptionError(f"component '{self.name}': source '{self.source}' is not a relative "
                                         f"path inside the archive (such as resources/{self.name}.fmu)")
        return str(member)


@dataclass
class Connection:
    """Signal from output ``start = (component, variable)`` to input ``end = (component, variable)``.

    ``chain`` names the :class:`ChainSpec` acting on this connection (``None``: identity, ``u = y``).
    ``abs_tol``/``rel_tol`` override the system's convergence thresholds ``epsilon_ij`` of Algorithm 1 (line 8):
    the iteration on this signal has converged when ``|u_k - u_{k-1}| <= abs_tol + rel_tol * |u_k|``;
    ``abs_tol`` is in the unit of the signal, ``rel_tol`` is dimensionless.
    """

    start: tuple[str, str]
    end: tuple[str, str]
    chain: str | None = None
    abs_tol: float | None = None
    rel_tol: float | None = None

    def __post_init__(self) -> None:
        self.start, self.end = tuple(self.start), tuple(self.end)
        for port in (self.start, self.end):
            if len(port) != 2 or not all(isinstance(p, str) and p for p in port):
                raise SystemDescriptionError(f"a port is (component, variable), got {port!r}")

    @property
    def name(self) -> str:
        """``"comp.var->comp.var"``, the key used by chains and bonds."""
        return f"{self.start[0]}.{self.start[1]}->{self.end[0]}.{self.end[1]}"


@dataclass
class ChainSpec:
    """An artefact acting on the vector formed by ``connections`` (connection names, in order).

    The elementary ``artefacts`` apply in list order (the first acts on the sent signal ``y``, the last
    produces the received ``u``) and share their events across the vector components, e.g. one delay and
    one signal-loss process for both force components fx and fz. One connection is the scalar case.
    Per-component parameters (:data:`~fmicpem.artefacts.spec.PER_COMPONENT`) may list one value per
    connection; tuples and arrays are stored as lists (copies of the given specs).
    """

    name: str
    connections: list[str]
    artefacts: list[ArtefactSpec] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.connections = list(self.connections)
        self.artefacts = [ArtefactSpec(a.kind, {k: list(v) if isinstance(v, (tuple, np.ndarray)) else v
                                                for k, v in a.params.items()}) for a in self.artefacts]


@dataclass
class PowerBond:
    """Power exchanged between two substructures through dual signals (thesis Sec. 1.1.5).

    ``effort`` (force, voltage) and ``flow`` (velocity, current) list connection names; ``effort[k]`` and
    ``flow[k]`` are dual, the power is ``sum_k effort_k * flow_k``. All effort connections go from one
    substructure to the other and all flow connections the opposite way. For each connection the sent value
    is its ``start`` port (before the artefacts) and the received value its ``end`` port (after them), see
    :meth:`System.connection`.
    """

    name: str
    effort: list[str]
    flow: list[str]

    def __post_init__(self) -> None:
        self.effort, self.flow = list(self.effort), list(self.flow)


@dataclass
class System:
    """Substructures, their interconnections, the artefact chains and power bonds of a CPEM.

    ``abs_tol``/``rel_tol`` are the default convergence thresholds of :class:`Connection`. ``origin`` is the
    file the system was read from (``.ssd`` or ``.ssp``) and ``sources`` every file read for it (``origin`` and
    the parameter files it references); neither is part of the description (not compared).
    """

    name: str
    components: list[Component] = field(default_factory=list)
    connections: list[Connection] = field(default_factory=list)
    chains: list[ChainSpec] = field(default_factory=list)
    bonds: list[PowerBond] = field(default_factory=list)
    abs_tol: float = 1e-6
    rel_tol: float = 1e-6
    origin: Path | None = field(default=None, compare=False, repr=False)
    sources: tuple[Path, ...] = field(default=(), compare=False, repr=False)

    def component(self, name: str) -> Component:
        """The component called ``name``."""
        return _find(self.components, lambda c: c.name == name, f"no component '{name}'")

    def connection(self, name: str) -> Connection:
        """The connection called ``name`` (``"comp.var->comp.var"``)."""
        return _find(self.connections, lambda c: c.name == name, f"no connection '{name}'")

    def chain(self, name: str) -> ChainSpec:
        """The chain called ``name``."""
        return _find(self.chains, lambda c: c.name == name, f"no chain '{name}'")

    def connect(self, start: str, end: str, abs_tol: float | None = None,
                rel_tol: float | None = None) -> Connection:
        """Append and return the connection ``start`` (``"comp.output"``) -> ``end`` (``"comp.input"``)."""
        connection = Connection(parse_port(start), parse_port(end), abs_tol=abs_tol, rel_tol=rel_tol)
        self.connections.append(connection)
        return connection

    def add_chain(self, name: str, connections: list[str], artefacts: list[ArtefactSpec]) -> ChainSpec:
        """Append and return a chain, and set :attr:`Connection.chain` of its connections."""
        for connection_name in connections:
            self.connection(connection_name).chain = name
        chain = ChainSpec(name, connections, artefacts)
        self.chains.append(chain)
        return chain

    def add_bond(self, name: str, effort: list[str], flow: list[str]) -> PowerBond:
        """Append and return a power bond (connection names, see :class:`PowerBond`)."""
        bond = PowerBond(name, effort, flow)
        self.bonds.append(bond)
        return bond

    def tolerances(self, connection: str) -> tuple[float, float]:
        """``(abs_tol, rel_tol)`` in force on a connection (its own values, else the system defaults)."""
        c = self.connection(connection)
        return (self.abs_tol if c.abs_tol is None else c.abs_tol,
                self.rel_tol if c.rel_tol is None else c.rel_tol)

    def fmu_path(self, component: str) -> Path:
        """Absolute path of a component's FMU, relative sources taken from the folder of :attr:`origin`; for a
        system read from an ``.ssp``, the FMU packed in it, extracted (:func:`.archive.extracted`)."""
        if self.origin is not None and zipfile.is_zipfile(self.origin):
            c = self.component(component)
            member = c.archive_member()
            try:
                return extracted(self.origin, member)
            except KeyError:
                raise SystemDescriptionError(f"component '{component}': {self.origin}!{member}: no such file in "
                                             "the archive") from None
        return self.component(component).path(self.origin.parent if self.origin else None)

    def emulated(self) -> System:
        """A copy with identity connections, no artefact chain: the emulated system (thesis Def. 7, Eq. 3.3)."""
        twin = copy.deepcopy(self)
        twin.chains = []
        for connection in twin.connections:
            connection.chain = None
        return twin

    def validate(self, check_fmus: bool = False) -> None:
        """Raise :class:`SystemDescriptionError` on the first inconsistency found.

        With ``check_fmus`` each FMU's modelDescription is read, and the connected variables and parameters
        are checked against it (existence, causality).
        """
        from fmicpem.system.validation import validate_system

        validate_system(self, check_fmus)

    def write(self, path: str | Path, fmus: dict[str, str | Path] | None = None) -> None:
        """Write an ``.ssp`` archive (with ``fmus``, see :func:`~fmicpem.system.ssp.write_ssp`) or an ``.ssd``."""
        from fmicpem.system.ssp import write_ssd, write_ssp

        if Path(path).suffix.lower() == ".ssp":
            write_ssp(self, path, fmus)
        elif fmus:
            raise SystemDescriptionError(f"{path}: FMUs can only be packed into an .ssp archive")
        else:
            write_ssd(self, path)


def _find(items: list, match, message: str):
    for item in items:
        if match(item):
            return item
    raise KeyError(message)
