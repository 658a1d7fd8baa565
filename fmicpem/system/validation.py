"""Consistency checks of a :class:`~fmicpem.system.model.System`, optionally against its FMUs."""

from __future__ import annotations

import math
import zipfile
from collections import Counter

import numpy as np
from fmpy import read_model_description

from fmicpem.artefacts import PER_COMPONENT, ArtefactError, ArtefactSpec, make_artefact
from fmicpem.system.model import ChainSpec, Component, System, SystemDescriptionError


def validate_system(system: System, check_fmus: bool = False) -> None:
    """Raise :class:`SystemDescriptionError` naming the first faulty component, connection, chain or bond."""
    _check_components(system)
    _check_connections(system)
    _check_chains(system)
    _check_bonds(system)
    if check_fmus:
        for component in system.components:
            _check_fmu(system, component)


def _fail(message: str) -> None:
    raise SystemDescriptionError(message)


def _duplicate(names: list[str], what: str) -> None:
    for name, count in Counter(names).items():
        if count > 1:
            _fail(f"duplicate {what} '{name}'")


def _check_components(system: System) -> None:
    if not system.name:
        _fail("the system has no name")
    _duplicate([c.name for c in system.components], "component name")
    for c in system.components:
        if not c.name or "." in c.name:
            _fail(f"component name '{c.name}' must be non-empty and contain no '.'")
        if not c.source:
            _fail(f"component '{c.name}' has no source")
        for key, value in c.parameters.items():
            if not key or not isinstance(value, (float, int, bool, str)):
                _fail(f"component '{c.name}': parameter '{key}' must be named and be a float, int, bool or str")


def _check_tolerance(owner: str, abs_tol: float | None, rel_tol: float | None) -> None:
    for label, tol in (("abs_tol", abs_tol), ("rel_tol", rel_tol)):
        if tol is not None and (isinstance(tol, bool) or not isinstance(tol, (int, float))
                                or not math.isfinite(tol) or tol < 0):
            _fail(f"{owner}: {label} must be a finite number >= 0, got {tol!r}")
    if abs_tol == 0 and rel_tol == 0:
        _fail(f"{owner}: abs_tol and rel_tol are both 0, the iteration could never converge")


def _check_connections(system: System) -> None:
    _check_tolerance(f"system '{system.name}'", system.abs_tol, system.rel_tol)
    _duplicate([c.name for c in system.connections], "connection")
    components = {c.name: c for c in system.components}
    driver: dict[tuple[str, str], str] = {}
    outputs: dict[tuple[str, str], str] = {}
    for c in system.connections:
        for port in (c.start, c.end):
            if port[0] not in components:
                _fail(f"connection {c.name}: unknown component '{port[0]}'")
            if port[1] in components[port[0]].parameters:
                _fail(f"connection {c.name}: '{port[1]}' is a parameter of component '{port[0]}'")
        if c.end in driver:
            _fail(f"input {'.'.join(c.end)} is driven by both {driver[c.end]} and {c.name}")
        driver[c.end] = outputs[c.start] = c.name
        _check_tolerance(f"connection {c.name}", *system.tolerances(c.name))
    for port, name in outputs.items():
        if port in driver:
            _fail(f"variable {'.'.join(port)} is both an output ({name}) and an input ({driver[port]})")


def _check_chains(system: System) -> None:
    _duplicate([ch.name for ch in system.chains], "chain name")
    connections = {c.name: c for c in system.connections}
    member: dict[str, str] = {}
    for ch in system.chains:
        if not ch.connections:
            _fail(f"chain '{ch.name}' lists no connection")
        for name in ch.connections:
            if ch.connections.count(name) > 1:
                _fail(f"chain '{ch.name}' lists connection {name} twice")
            if name not in connections:
                _fail(f"chain '{ch.name}': unknown connection {name}")
            if name in member:
                _fail(f"connection {name} is in two chains: '{member[name]}' and '{ch.name}'")
            member[name] = ch.name
            if connections[name].chain != ch.name:
                _fail(f"connection {name} is listed by chain '{ch.name}' but its chain is "
                      f"{connections[name].chain!r}")
        for artefact in ch.artefacts:
            _check_artefact(ch, artefact)
    for c in system.connections:
        if c.chain is not None and c.name not in member:
            _fail(f"connection {c.name}: chain '{c.chain}' does not exist or does not list it")


def _check_artefact(chain: ChainSpec, artefact: ArtefactSpec) -> None:
    try:
        make_artefact(artefact)
    except ArtefactError as error:
        _fail(f"chain '{chain.name}': {error}")
    for key, value in artefact.params.items():
        if key in PER_COMPONENT and np.ndim(value) == 1 and len(value) != len(chain.connections):
            _fail(f"chain '{chain.name}': {artefact.kind} {key} has {len(value)} values for "
                  f"{len(chain.connections)} connections")


def _check_bonds(system: System) -> None:
    _duplicate([b.name for b in system.bonds], "bond name")
    connections = {c.name: c for c in system.connections}
    member: dict[str, str] = {}
    for b in system.bonds:
        if not b.effort or len(b.effort) != len(b.flow):
            _fail(f"bond '{b.name}' needs as many flow as effort connections (at least one), "
                  f"got {len(b.effort)} and {len(b.flow)}")
        for name in b.effort + b.flow:
            if name not in connections:
                _fail(f"bond '{b.name}': unknown connection {name}")
            if name in member:
                _fail(f"connection {name} is in bonds '{member[name]}' and '{b.name}'")
            member[name] = b.name
        first = connections[b.effort[0]]
        sides = (first.start[0], first.end[0])
        for names, expected, role in ((b.effort, sides, "effort"), (b.flow, sides[::-1], "flow")):
            for name in names:
                c = connections[name]
                if (c.start[0], c.end[0]) != expected:
                    _fail(f"bond '{b.name}': {role} connection {name} does not go from "
                          f"'{expected[0]}' to '{expected[1]}'")


def _settable(variable) -> bool:
    """FMI rule for parameter bindings: not a constant, and a parameter, an input or an exact/approx start."""
    return variable.variability != "constant" and (
        variable.causality in ("parameter", "structuralParameter", "input")
        or variable.initial in ("exact", "approx"))


def _check_fmu(system: System, component: Component) -> None:
    archive = system.origin if system.origin and zipfile.is_zipfile(system.origin) else None
    label = f"FMU {archive}!{component.source}" if archive else f"FMU {system.fmu_path(component.name)}"
    label += f" (component '{component.name}')"
    fmu = str(system.fmu_path(component.name))  # a packed FMU is read where fmu_path extracts it, as runs read it
    try:
        variables = {v.name: v for v in read_model_description(fmu, validate=False).modelVariables}
    except Exception as error:  # missing file, not a zip, no or broken modelDescription.xml
        raise SystemDescriptionError(f"{label}: cannot read the model description: {error}") from None
    for c in system.connections:
        for (owner, name), causality in ((c.start, "output"), (c.end, "input")):
            if owner != component.name:
                continue
            if name not in variables:
                _fail(f"{label}: no variable '{name}' (connection {c.name})")
            if variables[name].causality != causality:
                _fail(f"{label}: variable '{name}' has causality '{variables[name].causality}', "
                      f"connection {c.name} needs an {causality}")
    for name in component.parameters:
        if name not in variables:
            _fail(f"{label}: no variable '{name}' for parameter '{name}'")
        if not _settable(variables[name]):
            _fail(f"{label}: variable '{name}' (causality '{variables[name].causality}', variability "
                  f"'{variables[name].variability}') cannot be given a parameter value")
