"""Turn a model's ``model.toml`` variable table into ``modelDescription.xml`` and the C header ``vars.h``.

One table feeds both files, so value references, causalities and start values cannot drift between the
XML that masters read and the C code that runs. Value references are assigned per type in table order.
"""

from __future__ import annotations

import hashlib
import tomllib
import uuid
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

CAUSALITY_CODE = {"parameter": "p", "input": "i", "output": "o", "local": "l"}


@dataclass(frozen=True)
class Variable:
    """One FMI variable of a project FMU; ``vr`` is its value reference within its type."""

    name: str
    type: str  # "Real" or "Integer"
    vr: int
    causality: str
    description: str
    unit: str | None = None
    start: float | int | None = None


@dataclass(frozen=True)
class ModelSpec:
    """A parsed ``model.toml``: identifier, description, C sources and variables."""

    model_identifier: str
    description: str
    sources: tuple[str, ...]
    variables: tuple[Variable, ...]
    folder: Path

    @property
    def guid(self) -> str:
        """A GUID derived from the variable table, so that a changed interface gets a new GUID."""
        digest = hashlib.sha1(repr((self.model_identifier, self.variables)).encode()).hexdigest()
        return "{" + str(uuid.UUID(digest[:32])) + "}"


def read_spec(folder: Path) -> ModelSpec:
    """Read ``folder/model.toml``; raise ValueError naming the file and variable on a malformed entry."""
    path = folder / "model.toml"
    data = tomllib.loads(path.read_text())
    variables: list[Variable] = []
    for type_key, type_name in (("real", "Real"), ("integer", "Integer")):
        for vr, entry in enumerate(data.get(type_key, [])):
            name = entry.get("name", f"#{vr}")
            causality = entry.get("causality")
            if causality not in CAUSALITY_CODE:
                raise ValueError(f"{path}: variable {name}: causality must be one of {sorted(CAUSALITY_CODE)}")
            if causality in ("parameter", "input") and "start" not in entry:
                raise ValueError(f"{path}: variable {name}: a {causality} needs a start value")
            if not entry.get("description"):
                raise ValueError(f"{path}: variable {name}: description missing")
            variables.append(Variable(name, type_name, vr, causality, entry["description"],
                                      entry.get("unit"), entry.get("start")))
    return ModelSpec(data["model_identifier"], data["description"], tuple(data["sources"]),
                     tuple(variables), folder)


def _c_number(value: float | int | None) -> str:
    return "0.0" if value is None else repr(float(value))


def vars_header(spec: ModelSpec) -> str:
    """C header with value-reference macros ``VR_<name>``, start values, causalities and names."""
    reals = [v for v in spec.variables if v.type == "Real"]
    ints = [v for v in spec.variables if v.type == "Integer"]
    lines = [
        "/* Generated from model.toml by fmicpem.fmu.modeldesc: do not edit. */",
        "#ifndef FMICPEM_VARS_H", "#define FMICPEM_VARS_H",
        f'#define MODEL_IDENTIFIER "{spec.model_identifier}"',
        f'#define MODEL_GUID "{spec.guid}"',
        f"#define NR {len(reals)}", f"#define NI {len(ints)}",
    ]
    lines += [f"#define VR_{v.name} {v.vr}" for v in reals]
    lines += [f"#define VI_{v.name} {v.vr}" for v in ints]
    for prefix, group, ctype, fmt in (("R", reals, "double", _c_number),
                                      ("I", ints, "int", lambda s: str(int(s or 0)))):
        values = ", ".join(fmt(v.start) for v in group) or "0"
        codes = ", ".join(f"'{CAUSALITY_CODE[v.causality]}'" for v in group) or "0"
        names = ", ".join(f'"{v.name}"' for v in group) or '""'
        lines += [f"static const {ctype} {prefix}_START[] = {{{values}}};",
                  f"static const char {prefix}_CAUSALITY[] = {{{codes}}};",
                  f"static const char *const {prefix}_NAME[] = {{{names}}};"]
    lines.append("#endif")
    return "\n".join(lines) + "\n"


def model_description(spec: ModelSpec) -> str:
    """FMI 2.0 Co-Simulation modelDescription.xml for ``spec`` (capabilities of fmus/common/fmi2_cs.c)."""
    units = sorted({v.unit for v in spec.variables if v.unit})
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<fmiModelDescription fmiVersion="2.0" modelName={quoteattr(spec.model_identifier)} '
        f'guid="{spec.guid}" description={quoteattr(spec.description)} generationTool="fmicpem" '
        'variableNamingConvention="flat" numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier="{spec.model_identifier}" canHandleVariableCommunicationStepSize="true" '
        'canInterpolateInputs="true" maxOutputDerivativeOrder="0" canRunAsynchronuously="false" '
        'canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true" '
        'canGetAndSetFMUstate="true" canSerializeFMUstate="true" providesDirectionalDerivative="false">',
        "    <SourceFiles>",
        *[f'      <File name="{s}"/>' for s in ("fmi2_cs.c", *spec.sources)],
        "    </SourceFiles>",
        "  </CoSimulation>",
    ]
    if units:
        out += ["  <UnitDefinitions>", *[f"    <Unit name={quoteattr(u)}/>" for u in units], "  </UnitDefinitions>"]
    out += ['  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.001"/>', "  <ModelVariables>"]
    outputs: list[int] = []
    for index, v in enumerate(spec.variables, start=1):
        variability = "fixed" if v.causality == "parameter" else ("discrete" if v.type == "Integer" else "continuous")
        initial = ' initial="exact"' if v.causality == "parameter" else ""
        out.append(f"    <ScalarVariable name={quoteattr(v.name)} valueReference=\"{v.vr}\" "
                   f"causality=\"{v.causality}\" variability=\"{variability}\"{initial} "
                   f"description={quoteattr(v.description)}>")
        attrs = f' unit="{v.unit}"' if v.unit else ""
        if v.start is not None and v.causality in ("parameter", "input"):
            attrs += f' start="{v.start!r}"'
        out += [f"      <{v.type}{attrs}/>", "    </ScalarVariable>"]
        if v.causality == "output":
            outputs.append(index)
    out += ["  </ModelVariables>", "  <ModelStructure>", "    <Outputs>",
            *[f'      <Unknown index="{i}"/>' for i in outputs], "    </Outputs>", "    <InitialUnknowns>",
            *[f'      <Unknown index="{i}"/>' for i in outputs], "    </InitialUnknowns>",
            "  </ModelStructure>", "</fmiModelDescription>"]
    return "\n".join(out) + "\n"
