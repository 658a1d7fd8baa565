"""SSP 1.0 reader and writer: System Structure Description (``.ssd``) and package (``.ssp``).

Standard SSP carries the components (``ssd:Component``, connectors, inline ``ssv:ParameterSet`` bindings) and
connections (``ssd:Connection``). A chain made of one connection and only gain and/or bias (gain first) is
written as ``ssc:LinearTransformation factor offset`` (``u = factor * y + offset``) so that other tools apply it.
Everything else lives in ``ssc:Annotation type="org.fmicpem"`` elements holding XML in the namespace
:data:`FMICPEM_NS`, which other tools ignore:

* on a connection: ``<fmicpem:Connection chain="..." absTol="..." relTol="..."/>`` (attributes optional);
* on the system: ``<fmicpem:System version="1.0" absTol="..." relTol="...">`` with, in order, one
  ``<fmicpem:Chain name="...">`` per chain (``<fmicpem:Signal connection="a.y->b.u"/>`` per vector component,
  then ``<fmicpem:Artefact kind="delay" duration="0.02"/>`` per elementary artefact, parameters as
  attributes; or ``transformation="LinearTransformation"`` and no artefact, which then come from the
  connection) and one ``<fmicpem:Bond name="...">`` per power bond (``<fmicpem:Effort connection="..."/>`` and
  ``<fmicpem:Flow connection="..."/>`` elements).
"""

from __future__ import annotations

import math
import zipfile
from functools import lru_cache
from pathlib import Path, PurePosixPath
from urllib.parse import unquote

import fmpy
from lxml import etree

from fmicpem import __version__
from fmicpem.artefacts.spec import ArtefactSpec
from fmicpem.system.model import (ChainSpec, Component, Connection, PowerBond, System, SystemDescriptionError,
                                  Value)

FMICPEM_NS = "https://fmicpem.org/ssp/1.0"
ANNOTATION_TYPE = "org.fmicpem"
FORMAT_VERSION = "1.0"
NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "fmicpem": FMICPEM_NS,
}
SCHEMA_DIR = Path(fmpy.__file__).parent / "ssp" / "schema"
SSD_IN_SSP = "SystemStructure.ssd"
LINEAR = "LinearTransformation"
_FMU_TYPE = "application/x-fmu-sharedlibrary"
_SSV_TYPE = "application/x-ssp-parameter-set"
_TYPES = ((bool, "Boolean"), (int, "Integer"), (float, "Real"), (str, "String"))
_PARSE = {"Real": float, "Integer": int, "Boolean": lambda s: s.strip() in ("true", "1"), "String": str}


def write_ssd(system: System, path: str | Path) -> None:
    """Validate ``system`` and write it as an SSP 1.0 ``.ssd`` file."""
    Path(path).write_bytes(_ssd_bytes(system))


def write_ssp(system: System, path: str | Path, fmus: dict[str, str | Path] | None = None) -> None:
    """Write an ``.ssp`` archive: ``SystemStructure.ssd`` plus ``fmus`` (component name -> FMU file).

    Each FMU is stored under its component's ``source``, which must be a relative path such as
    ``resources/rig.fmu``; components sharing a source share the file.
    """
    members: dict[str, Path] = {}
    for name, file in (fmus or {}).items():
        member = system.component(name).archive_member()
        if members.setdefault(member, Path(file).resolve()) != Path(file).resolve():
            raise SystemDescriptionError(f"component '{name}': two different files for {member}")
    data = _ssd_bytes(system)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(SSD_IN_SSP, data)
        for member, file in members.items():
            zf.write(file, member)


def read_ssd(path: str | Path) -> System:
    """Read a ``.ssd`` file or an ``.ssp`` archive, check it against the SSP 1.0 schemas, and validate it."""
    return _Reader(Path(path)).read()


def _q(name: str) -> str:
    prefix, local = name.split(":")
    return f"{{{NS[prefix]}}}{local}"


def _sub(parent: etree._Element, tag: str, **attrib: str | None) -> etree._Element:
    return etree.SubElement(parent, _q(tag), {k: v for k, v in attrib.items() if v is not None})


def _num(x: float | None) -> str | None:
    """xs:double text that parses back to the same float."""
    if x is None:
        return None
    x = float(x)
    return "NaN" if math.isnan(x) else ("INF" if x > 0 else "-INF") if math.isinf(x) else repr(x)


def _param(value: float | list[float]) -> str:
    """An artefact parameter: a number, or ``[a, b, ...]`` for one value per vector component."""
    return f"[{', '.join(_num(v) for v in value)}]" if isinstance(value, list) else _num(value)


def _type(value: Value) -> str:
    return next(name for kind, name in _TYPES if isinstance(value, kind))


def _text(value: Value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return _num(value) if isinstance(value, float) else str(value)


def _annotation(parent: etree._Element) -> etree._Element:
    return _sub(_sub(parent, "ssd:Annotations"), "ssc:Annotation", type=ANNOTATION_TYPE)


def _linear(chain: ChainSpec) -> dict[str, str] | None:
    """``factor``/``offset`` attributes when ``chain`` is one connection with [gain], [bias] or [gain, bias]."""
    kinds = [a.kind for a in chain.artefacts]
    scalar = all(not isinstance(v, list) for a in chain.artefacts for v in a.params.values())
    if len(chain.connections) != 1 or kinds not in (["gain"], ["bias"], ["gain", "bias"]) or not scalar:
        return None
    params = {a.kind: a.params for a in chain.artefacts}
    return {k: _num(v) for k, v in (("factor", params.get("gain", {}).get("factor")),
                                    ("offset", params.get("bias", {}).get("value"))) if v is not None}


def _ssd_bytes(system: System) -> bytes:
    system.validate()
    root = etree.Element(_q("ssd:SystemStructureDescription"), nsmap=NS, version="1.0", name=system.name,
                         generationTool=f"fmicpem {__version__}")
    sys_el = _sub(root, "ssd:System", name=system.name)
    if system.components:
        elements = _sub(sys_el, "ssd:Elements")
        for component in system.components:
            _write_component(elements, component, system.connections)
    linear = {ch.connections[0]: attrs for ch in system.chains if (attrs := _linear(ch))}
    if system.connections:
        connections = _sub(sys_el, "ssd:Connections")
        for c in system.connections:
            el = _sub(connections, "ssd:Connection", startElement=c.start[0], startConnector=c.start[1],
                      endElement=c.end[0], endConnector=c.end[1])
            if c.name in linear:
                _sub(el, "ssc:LinearTransformation", **linear[c.name])
            if (c.chain, c.abs_tol, c.rel_tol) != (None, None, None):
                _sub(_annotation(el), "fmicpem:Connection", chain=c.chain, absTol=_num(c.abs_tol),
                     relTol=_num(c.rel_tol))
    ours = _sub(_annotation(sys_el), "fmicpem:System", version=FORMAT_VERSION, absTol=_num(system.abs_tol),
                relTol=_num(system.rel_tol))
    for ch in system.chains:
        is_linear = ch.connections[0] in linear
        chain_el = _sub(ours, "fmicpem:Chain", name=ch.name, transformation=LINEAR if is_linear else None)
        for name in ch.connections:
            _sub(chain_el, "fmicpem:Signal", connection=name)
        for artefact in [] if is_linear else ch.artefacts:
            _sub(chain_el, "fmicpem:Artefact", kind=artefact.kind,
                 **{k: _param(v) for k, v in artefact.params.items()})
    for bond in system.bonds:
        bond_el = _sub(ours, "fmicpem:Bond", name=bond.name)
        for role, names in (("Effort", bond.effort), ("Flow", bond.flow)):
            for name in names:
                _sub(bond_el, f"fmicpem:{role}", connection=name)
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def _write_component(elements: etree._Element, component: Component, connections: list[Connection]) -> None:
    el = _sub(elements, "ssd:Component", name=component.name, source=component.source)
    kinds: dict[str, tuple[str, str]] = {}
    for c in connections:
        for (owner, variable), kind in ((c.start, "output"), (c.end, "input")):
            if owner == component.name:
                kinds.setdefault(variable, (kind, "Real"))
    kinds.update({k: ("parameter", _type(v)) for k, v in component.parameters.items()})
    if kinds:
        connectors = _sub(el, "ssd:Connectors")
        for variable, (kind, type_name) in kinds.items():
            _sub(_sub(connectors, "ssd:Connector", name=variable, kind=kind), f"ssc:{type_name}")
    if component.parameters:
        binding = _sub(_sub(el, "ssd:ParameterBindings"), "ssd:ParameterBinding")
        parameter_set = _sub(_sub(binding, "ssd:ParameterValues"), "ssv:ParameterSet", version="1.0",
                             name=component.name)
        parameters = _sub(parameter_set, "ssv:Parameters")
        for key, value in component.parameters.items():
            _sub(_sub(parameters, "ssv:Parameter", name=key), f"ssv:{_type(value)}", value=_text(value))


def _parse_param(text: str) -> float | list[float]:
    text = text.strip()
    if text.startswith("[") and text.endswith("]"):
        return [float(v) for v in text[1:-1].split(",")] if text[1:-1].strip() else []
    return float(text)


@lru_cache(maxsize=None)
def _schema(name: str) -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(SCHEMA_DIR / name)))


class _Reader:
    """Reads one ``.ssd`` (or the ``SystemStructure.ssd`` of an ``.ssp``) into a :class:`System`."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.archive = zipfile.is_zipfile(path)
        self.label = f"{path}!{SSD_IN_SSP}" if self.archive else str(path)
        self.sources = [path]  # files read (an archive counts once)

    def read(self) -> System:
        root = self._parse(self._resource(SSD_IN_SSP if self.archive else None), self.label)
        self._check_schema(root, "SystemStructureDescription.xsd", self.label)
        system = self._system(root.find("ssd:System", NS))
        system.origin, system.sources = self.path, tuple(self.sources)
        try:
            system.validate()
        except SystemDescriptionError as error:
            raise SystemDescriptionError(f"{self.label}: {error}") from None
        return system

    def _resource(self, source: str | None) -> bytes:
        """The ``.ssd`` itself (``source`` None) or a file it references, relative to its folder/archive."""
        try:
            if self.archive:
                with zipfile.ZipFile(self.path) as zf:
                    return zf.read(str(PurePosixPath(unquote(source))))
            path = self.path.parent / unquote(source) if source else self.path
            if source:
                self.sources.append(path)
            return path.read_bytes()
        except (OSError, KeyError) as error:
            raise SystemDescriptionError(f"{self.label}: cannot read {source or ''}: {error}") from None

    def _fail(self, el: etree._Element | None, message: str, label: str | None = None) -> None:
        line = "" if el is None else f":{el.sourceline}"
        raise SystemDescriptionError(f"{label or self.label}{line}: {message}")

    @staticmethod
    def _parse(data: bytes, label: str) -> etree._Element:
        try:
            return etree.fromstring(data, etree.XMLParser(resolve_entities=False, no_network=True))
        except etree.XMLSyntaxError as error:
            raise SystemDescriptionError(f"{label}:{error.lineno}: malformed XML: {error.msg}") from None

    @staticmethod
    def _check_schema(el: etree._Element, schema_file: str, label: str) -> None:
        schema = _schema(schema_file)
        if not schema.validate(el):
            errors = list(schema.error_log)
            message = errors[0].message
            for prefix, uri in NS.items():
                message = message.replace(f"{{{uri}}}", f"{prefix}:")
            more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
            raise SystemDescriptionError(f"{label}:{errors[0].line}: not valid against SSP 1.0 {schema_file}: "
                                         f"{message}{more}")

    def _attr(self, el: etree._Element, name: str, convert=str):
        value = el.get(name)
        if value is None:
            self._fail(el, f"<{etree.QName(el).localname}> needs attribute '{name}'")
        try:
            return convert(value)
        except ValueError:
            self._fail(el, f"<{etree.QName(el).localname}> attribute {name}='{value}' is not a number")

    def _float(self, el: etree._Element | None, name: str) -> float | None:
        return None if el is None or el.get(name) is None else self._attr(el, name, float)

    def _ours(self, el: etree._Element, local: str) -> etree._Element | None:
        """Our ``fmicpem:{local}`` element in the ``org.fmicpem`` annotation of ``el``, if any."""
        for annotation in el.iterfind(f"ssd:Annotations/ssc:Annotation[@type='{ANNOTATION_TYPE}']", NS):
            for child in annotation.iterchildren(etree.Element):
                if child.tag != _q(f"fmicpem:{local}"):
                    self._fail(child, f"expected <fmicpem:{local}> in the {ANNOTATION_TYPE} annotation")
                return child
        return None

    def _system(self, sys_el: etree._Element) -> System:
        components = [self._component(el) for el in sys_el.iterfind("ssd:Elements/*", NS)]
        by_name = {c.name: c for c in components}
        for name, value in self._bindings(sys_el).items():
            owner, _, variable = name.partition(".")
            if owner not in by_name or not variable:
                self._fail(sys_el, f"system-level parameter '{name}' is not 'component.variable' of a component")
            by_name[owner].parameters[variable] = value
        linear: dict[str, list[ArtefactSpec]] = {}
        connections = [self._connection(el, linear) for el in sys_el.iterfind("ssd:Connections/ssd:Connection", NS)]
        system = System(sys_el.get("name"), components, connections)
        ours = self._ours(sys_el, "System")
        if ours is not None:
            self._annotations(ours, system, linear)
        for c in connections:  # a LinearTransformation without our annotation: written by another tool
            if c.name in linear:
                if c.chain is not None:
                    self._fail(None, f"connection {c.name} has an ssc:{LINEAR} but chain '{c.chain}' is not "
                                       f"declared transformation=\"{LINEAR}\"")
                c.chain = c.name
                system.chains.append(ChainSpec(c.name, [c.name], linear.pop(c.name)))
        return system

    def _component(self, el: etree._Element) -> Component:
        if el.tag != _q("ssd:Component") or el.get("type", _FMU_TYPE) != _FMU_TYPE:
            self._fail(el, f"unsupported element <{etree.QName(el).localname} type={el.get('type')}>: only FMU "
                           f"components are supported (no nested systems or signal dictionaries)")
        return Component(el.get("name"), el.get("source"), self._bindings(el))

    def _bindings(self, el: etree._Element) -> dict[str, Value]:
        values: dict[str, Value] = {}
        for binding in el.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            if binding.get("type", _SSV_TYPE) != _SSV_TYPE or binding.find("ssd:ParameterMapping", NS) is not None:
                self._fail(binding, "only parameter bindings to an SSV parameter set without mapping are supported")
            source, label = binding.get("source"), self.label
            if source:
                label = f"{self.path}!{source}" if self.archive else str(self.path.parent / unquote(source))
                parameter_set = self._parse(self._resource(source), label)
            else:
                parameter_set = binding.find("ssd:ParameterValues/ssv:ParameterSet", NS)
            if parameter_set is None:
                continue
            self._check_schema(parameter_set, "SystemStructureParameterValues.xsd", label)
            for p in parameter_set.iterfind("ssv:Parameters/ssv:Parameter", NS):
                typed = next(p.iterchildren(etree.Element))
                kind = etree.QName(typed).localname
                if kind not in _PARSE:
                    self._fail(typed, f"parameter '{p.get('name')}': type {kind} is not supported", label)
                values[binding.get("prefix", "") + p.get("name")] = _PARSE[kind](typed.get("value"))
        return values

    def _connection(self, el: etree._Element, linear: dict[str, list[ArtefactSpec]]) -> Connection:
        if el.get("startElement") is None or el.get("endElement") is None:
            self._fail(el, "connections to the system's own connectors are not supported")
        ours = self._ours(el, "Connection")
        c = Connection((el.get("startElement"), el.get("startConnector")),
                       (el.get("endElement"), el.get("endConnector")),
                       None if ours is None else ours.get("chain"), self._float(ours, "absTol"),
                       self._float(ours, "relTol"))
        for t in el.iterchildren(etree.Element):
            if t.tag == _q(f"ssc:{LINEAR}"):
                artefacts = [ArtefactSpec(kind, {key: self._attr(t, attr, float)})
                             for attr, kind, key in (("factor", "gain", "factor"), ("offset", "bias", "value"))
                             if attr in t.attrib]
                if artefacts:
                    linear[c.name] = artefacts
            elif t.tag.startswith(f"{{{NS['ssc']}}}"):
                self._fail(t, f"connection {c.name}: ssc:{etree.QName(t).localname} is not supported")
        return c

    def _annotations(self, ours: etree._Element, system: System, linear: dict[str, list[ArtefactSpec]]) -> None:
        if not ours.get("version", "").startswith("1."):
            self._fail(ours, f"unsupported fmicpem annotation version '{ours.get('version')}'")
        for attr, name in (("absTol", "abs_tol"), ("relTol", "rel_tol")):
            if (value := self._float(ours, attr)) is not None:
                setattr(system, name, value)
        for el in ours.iterchildren(etree.Element):
            children = list(el.iterchildren(etree.Element))
            if el.tag == _q("fmicpem:Chain"):
                chain = ChainSpec(self._attr(el, "name"), [self._attr(s, "connection") for s in children
                                                           if s.tag == _q("fmicpem:Signal")])
                for a in children:
                    if a.tag == _q("fmicpem:Artefact"):
                        chain.artefacts.append(ArtefactSpec(self._attr(a, "kind"), {
                            k: self._attr(a, k, _parse_param) for k in a.attrib if k != "kind"}))
                    elif a.tag != _q("fmicpem:Signal"):
                        self._fail(a, f"unexpected <{etree.QName(a).localname}> in chain '{chain.name}'")
                self._link(el, chain, linear)
                system.chains.append(chain)
            elif el.tag == _q("fmicpem:Bond"):
                roles: dict[str, list[str]] = {"Effort": [], "Flow": []}
                for child in children:
                    if child.tag not in (_q("fmicpem:Effort"), _q("fmicpem:Flow")):
                        self._fail(child, f"unexpected <{etree.QName(child).localname}> in bond '{el.get('name')}'")
                    roles[etree.QName(child).localname].append(self._attr(child, "connection"))
                system.bonds.append(PowerBond(self._attr(el, "name"), roles["Effort"], roles["Flow"]))
            else:
                self._fail(el, f"unexpected <{etree.QName(el).localname}> in the {ANNOTATION_TYPE} annotation")

    def _link(self, el: etree._Element, chain: ChainSpec, linear: dict[str, list[ArtefactSpec]]) -> None:
        """Take the artefacts of a chain declared as a LinearTransformation from its connection."""
        declared = el.get("transformation")
        if declared not in (None, LINEAR):
            self._fail(el, f"chain '{chain.name}': unknown transformation '{declared}'")
        if declared and (len(chain.connections) != 1 or chain.artefacts):
            self._fail(el, f"chain '{chain.name}': a {LINEAR} chain has one connection and no artefact element")
        for name in chain.connections:
            if name in linear and not declared:
                self._fail(el, f"connection {name} has an ssc:{LINEAR} but chain '{chain.name}' is not "
                               f"declared transformation=\"{LINEAR}\"")
        if declared:
            if chain.connections[0] not in linear:
                self._fail(el, f"chain '{chain.name}' is a {LINEAR} but connection {chain.connections[0]} has none")
            chain.artefacts = linear.pop(chain.connections[0])
