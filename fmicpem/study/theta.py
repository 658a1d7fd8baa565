"""The artefact parameters theta of a study: what each one drives in the system, and its distribution.

A parameter drives either one parameter of one elementary artefact of a chain (``chain``, ``artefact`` as
the position in the chain, ``parameter`` as in :mod:`fmicpem.artefacts.spec`, optionally ``connection``: the
position of one connection of a vector chain, for a per-component parameter such as one gain of f_x), or one
FMU parameter of a component (``component``, ``parameter``). theta, its distribution and nominal value are in
the study file's units; the driven parameter receives ``scale`` x theta (``scale`` = 1: the parameter's own
unit). E.g. a signal-loss duration parameter U(0.1, 0.5) per synchronisation step with ``scale = 100`` drives
the artefact's ``rate`` [1/s] at dt = 10 ms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import fmpy

from fmicpem.artefacts.spec import PARAMETERS, PER_COMPONENT
from fmicpem.study.distributions import KINDS, Distribution
from fmicpem.study.fields import Table
from fmicpem.system.model import System

_REAL = ("Real", "Float64", "Float32")


@dataclass(frozen=True)
class ThetaParameter:
    """One component theta_i: its name, distribution, nominal (artefact-free) value and target, which receives
    ``scale`` x theta (distribution and nominal in the units of theta)."""

    name: str
    distribution: Distribution
    nominal: float
    parameter: str
    chain: str | None = None
    artefact: int | None = None
    connection: int | None = None
    component: str | None = None
    scale: float = 1.0

    @property
    def target(self) -> str:
        """Readable target: ``chain 'sensor' artefact 1.duration``, ``component 'Sigma2'.k`` (`` x 100`` appended
        for a scale other than 1)."""
        factor = "" if self.scale == 1 else f" x {self.scale:g}"
        if self.component is not None:
            return f"component '{self.component}'.{self.parameter}{factor}"
        where = "" if self.connection is None else f"[{self.connection}]"
        return f"chain '{self.chain}' artefact {self.artefact}.{self.parameter}{where}{factor}"

    def apply(self, system: System, value: float) -> None:
        """Set ``scale`` x ``value`` (theta in the study file's units) on ``system`` (modified in place; give it a
        copy)."""
        driven = float(self.scale * value)
        if self.component is not None:
            system.component(self.component).parameters[self.parameter] = driven
            return
        params = system.chain(self.chain).artefacts[self.artefact].params
        if self.connection is None:
            params[self.parameter] = driven
        else:
            n = len(system.chain(self.chain).connections)
            current = params[self.parameter]
            values = list(current) if isinstance(current, list) else [float(current)] * n
            values[self.connection] = driven
            params[self.parameter] = values


def read_theta(table: Table, system: System) -> ThetaParameter:
    """Parse one ``[[theta]]`` entry and resolve its target in ``system`` (errors name the field)."""
    name = table.get("name", str)
    spec = table.table("distribution")
    kind = spec.get("kind", str).lower()
    if kind not in KINDS:
        spec.fail("kind", f"unknown distribution '{kind}' (known: {', '.join(KINDS)})")
    try:
        distribution = Distribution(kind, {key: spec.get(key, float) for key in KINDS[kind]})
    except ValueError as error:
        spec.fail(None, str(error))
    spec.finish()
    common = {"name": name, "distribution": distribution, "nominal": table.get("nominal", float),
              "scale": _scale(table)}
    if table.has("component") == table.has("chain"):
        table.fail(None, "give either 'chain' (an artefact parameter) or 'component' (an FMU parameter)")
    theta = _fmu_target(table, system, common) if table.has("component") else _chain_target(table, system, common)
    table.finish()
    return theta


def _scale(table: Table) -> float:
    """The optional ``scale`` (default 1): a finite non-zero number."""
    scale = table.get("scale", float, 1.0)
    if not (math.isfinite(scale) and scale != 0):
        table.fail("scale", f"must be a finite non-zero number, got {scale!r}")
    return scale


def fmu_variables(table: Table, key: str, system: System, component: str) -> dict:
    """The model variables of ``component``'s FMU by name; a failure to read them is an error on ``key``."""
    try:
        description = fmpy.read_model_description(str(system.fmu_path(component)))
    except Exception as error:  # missing file, not a zip, malformed modelDescription.xml
        table.fail(key, f"cannot read the FMU of component '{component}': {error}")
    return {v.name: v for v in description.modelVariables}


def _fmu_target(table: Table, system: System, common: dict) -> ThetaParameter:
    component = table.get("component", str)
    if component not in {c.name for c in system.components}:
        table.fail("component", f"no component '{component}' in the system "
                                f"(components: {', '.join(c.name for c in system.components)})")
    parameter = table.get("parameter", str)
    v = fmu_variables(table, "parameter", system, component).get(parameter)
    if v is None or v.causality != "parameter" or v.type not in _REAL:
        table.fail("parameter", f"'{parameter}' is not a real parameter of component '{component}' "
                                f"({system.fmu_path(component).name})")
    return ThetaParameter(parameter=parameter, component=component, **common)


def _chain_target(table: Table, system: System, common: dict) -> ThetaParameter:
    chain_name = table.get("chain", str)
    if chain_name not in {ch.name for ch in system.chains}:
        table.fail("chain", f"no chain '{chain_name}' in the system "
                            f"(chains: {', '.join(ch.name for ch in system.chains) or 'none'})")
    chain = system.chain(chain_name)
    kinds = [a.kind for a in chain.artefacts]
    selector = table.get("artefact", (str, int))
    if isinstance(selector, int):
        if not 0 <= selector < len(kinds):
            table.fail("artefact", f"chain '{chain_name}' has artefacts 0..{len(kinds) - 1}, got {selector}")
        position = selector
    elif kinds.count(selector) == 1:
        position = kinds.index(selector)
    else:
        table.fail("artefact", f"chain '{chain_name}' has {kinds.count(selector)} '{selector}' artefacts "
                               f"({', '.join(kinds)}); give its position (0-based) instead")
    kind = kinds[position]
    allowed = PARAMETERS[kind][0] + PARAMETERS[kind][1]
    parameter = table.get("parameter", str, allowed[0] if len(allowed) == 1 else None)
    if parameter not in allowed:
        table.fail("parameter", f"a {kind} artefact has {', '.join(allowed)}, got {parameter!r}")
    connection = table.get("connection", str, None)
    index = None
    if connection is not None:
        if connection not in chain.connections:
            table.fail("connection", f"chain '{chain_name}' has no connection {connection}")
        if parameter not in PER_COMPONENT or parameter not in chain.artefacts[position].params:
            table.fail("connection", f"{kind} {parameter} is not a per-component value set in the system file")
        index = chain.connections.index(connection)
    return ThetaParameter(parameter=parameter, chain=chain_name, artefact=position, connection=index, **common)
