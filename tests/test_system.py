"""Tests of the system description (fmicpem.system): data model, validation, SSP 1.0 reader and writer."""

from __future__ import annotations

import copy
import re
import shutil
import zipfile
from pathlib import Path

import fmpy.ssp.ssd
import fmpy.template
import pytest
from lxml import etree

from fmicpem.artefacts.spec import ArtefactSpec
from fmicpem.system import (ChainSpec, Component, Connection, PowerBond, System, SystemDescriptionError, read_ssd,
                            write_ssd, write_ssp)
from fmicpem.system.ssp import NS, SCHEMA_DIR

DATA = Path(__file__).parent / "data" / "system"
FX, FZ, VX, VZ, X = ("vessel.fx->rig.fx", "vessel.fz->rig.fz", "rig.vx->vessel.vx", "rig.vz->vessel.vz",
                     "rig.x->vessel.x")


def truncation() -> System:
    """Vessel and rig exchanging a 2-D force (one chain on [fx, fz]) and velocity, bonded, with all extras."""
    s = System("truncation", [
        Component("vessel", "resources/vessel.fmu", {"mass": 1.5e5, "n_lines": 3, "moored": True, "name": "a b"}),
        Component("rig", "resources/rig.fmu", {"stiffness": 2.0e-7}),
    ], abs_tol=1e-3, rel_tol=0.0)
    for axis in "xz":
        s.connect(f"vessel.f{axis}", f"rig.f{axis}")
        s.connect(f"rig.v{axis}", f"vessel.v{axis}", abs_tol=1e-5, rel_tol=1e-4)
    s.connect("rig.x", "vessel.x")
    s.connect("rig.y", "vessel.y")
    s.connect("rig.z", "vessel.z")
    s.add_chain("force", [FX, FZ], [ArtefactSpec("gain", {"factor": (0.98, 1.02)}),
                                    ArtefactSpec("delay", {"duration": 0.02}),
                                    ArtefactSpec("signal_loss", {"probability": 1e-3, "rate": 10.0})])
    s.add_chain("velocity", [VX, VZ], [ArtefactSpec("noise", {"variance": 1e-6}),
                                       ArtefactSpec("saturation", {"upper": 2.0})])
    s.add_chain("calibration", [X], [ArtefactSpec("gain", {"factor": 1.01}), ArtefactSpec("bias", {"value": -0.5})])
    s.add_chain("offset_only", ["rig.y->vessel.y"], [ArtefactSpec("bias", {"value": 0.25})])
    s.add_chain("bias_then_gain", ["rig.z->vessel.z"], [ArtefactSpec("bias", {"value": 1.0}),
                                                        ArtefactSpec("gain", {"factor": 2.0})])
    s.add_bond("mooring", [FX, FZ], [VX, VZ])
    return s


def connection_element(path: Path, name: str) -> etree._Element:
    start, end = name.split("->")
    (se, sc), (ee, ec) = start.split(".", 1), end.split(".", 1)
    root = etree.parse(str(path)).getroot()
    return root.find(f".//ssd:Connection[@startElement='{se}'][@startConnector='{sc}'][@endElement='{ee}']"
                     f"[@endConnector='{ec}']", NS)


@pytest.mark.parametrize("suffix", [".ssd", ".ssp"])
def test_round_trip_is_exact(tmp_path: Path, suffix: str) -> None:
    """Writing then reading gives an equal System: vector chains, LinearTransformation chains, per-connection
    and default tolerances, bonds, and parameters of all four types with their Python types."""
    original = truncation()
    original.write(tmp_path / f"truncation{suffix}")
    back = read_ssd(tmp_path / f"truncation{suffix}")
    assert back == original
    assert back.origin == tmp_path / f"truncation{suffix}"
    assert [type(v) for v in back.component("vessel").parameters.values()] == [float, int, bool, str]
    assert back.tolerances(VX) == (1e-5, 1e-4) and back.tolerances(FX) == (1e-3, 0.0)
    assert back.chain("force").artefacts[0].params == {"factor": [0.98, 1.02]}  # one value per component
    assert original == copy.deepcopy(original) and back != truncation().emulated()


def test_written_files_are_valid_ssp(tmp_path: Path) -> None:
    """The written .ssd validates against the SSP 1.0 SSD schema shipped with fmpy, and its inline parameter
    sets against the SSV schema (checked here with lxml directly, not through our reader)."""
    write_ssd(truncation(), tmp_path / "s.ssd")
    root = etree.parse(str(tmp_path / "s.ssd")).getroot()
    ssd_schema = etree.XMLSchema(etree.parse(str(SCHEMA_DIR / "SystemStructureDescription.xsd")))
    ssv_schema = etree.XMLSchema(etree.parse(str(SCHEMA_DIR / "SystemStructureParameterValues.xsd")))
    assert ssd_schema.validate(root), ssd_schema.error_log
    parameter_sets = root.findall(".//ssv:ParameterSet", NS)
    assert len(parameter_sets) == 2
    for parameter_set in parameter_sets:
        assert ssv_schema.validate(etree.ElementTree(copy.deepcopy(parameter_set))), ssv_schema.error_log


@pytest.mark.parametrize("old, new, line_of, message", [
    ('kind="output"', 'kind="outlet"', 'kind="outlet"', "ssd:Connector', attribute 'kind'"),
    ('<ssv:Real value="150000.0"/>', '<ssv:Real value="heavy"/>', 'value="heavy"', "'heavy' is not a valid value"),
    (' endConnector="fz"', "", 'startConnector="fz"', "attribute 'endConnector' is required"),
])
def test_schema_violation_is_one_line_with_file_and_line(tmp_path: Path, old: str, new: str, line_of: str,
                                                          message: str) -> None:
    """A broken file is rejected by the SSP 1.0 schema check with one line 'file:line: ...' pointing at the
    first broken element (connector kind, inline parameter value, missing connection attribute)."""
    write_ssd(truncation(), tmp_path / "s.ssd")
    text = (tmp_path / "s.ssd").read_text().replace(old, new, 1)
    (tmp_path / "broken.ssd").write_text(text)
    line = next(i for i, row in enumerate(text.splitlines(), 1) if line_of in row)
    with pytest.raises(SystemDescriptionError) as error:
        read_ssd(tmp_path / "broken.ssd")
    assert str(error.value).startswith(f"{tmp_path / 'broken.ssd'}:{line}: not valid against SSP 1.0")
    assert message in str(error.value) and "\n" not in str(error.value)


def test_malformed_xml_and_wrong_ssp_version(tmp_path: Path) -> None:
    """Truncated XML and an SSP 2.0 version attribute are reported with file and line."""
    write_ssd(truncation(), tmp_path / "s.ssd")
    text = (tmp_path / "s.ssd").read_text()
    (tmp_path / "cut.ssd").write_text(text[:600])
    with pytest.raises(SystemDescriptionError, match=r"cut\.ssd:\d+: malformed XML"):
        read_ssd(tmp_path / "cut.ssd")
    (tmp_path / "v2.ssd").write_text(text.replace('version="1.0" name="truncation"', 'version="2.0" name="x"'))
    with pytest.raises(SystemDescriptionError, match=r"v2\.ssd:2: .*attribute 'version'.*'2\.0'"):
        read_ssd(tmp_path / "v2.ssd")


def test_gain_bias_chains_become_linear_transformations(tmp_path: Path) -> None:
    """A one-connection chain of gain and/or bias (gain first) is written as ssc:LinearTransformation with only
    the attributes it needs and no artefact in the annotation; vector or other chains are not."""
    write_ssd(truncation(), tmp_path / "s.ssd")
    linear = {name: connection_element(tmp_path / "s.ssd", name).find("ssc:LinearTransformation", NS)
              for name in (X, "rig.y->vessel.y", "rig.z->vessel.z", FX, VX)}
    assert dict(linear[X].attrib) == {"factor": "1.01", "offset": "-0.5"}
    assert dict(linear["rig.y->vessel.y"].attrib) == {"offset": "0.25"}
    assert linear["rig.z->vessel.z"] is None and linear[FX] is None and linear[VX] is None
    root = etree.parse(str(tmp_path / "s.ssd")).getroot()
    calibration = root.find(".//fmicpem:Chain[@name='calibration']", NS)
    assert calibration.get("transformation") == "LinearTransformation"
    assert calibration.find("fmicpem:Artefact", NS) is None
    force = root.findall(".//fmicpem:Chain[@name='force']/fmicpem:Artefact", NS)
    assert [dict(a.attrib) for a in force] == [{"kind": "gain", "factor": "[0.98, 1.02]"},
                                               {"kind": "delay", "duration": "0.02"},
                                               {"kind": "signal_loss", "probability": "0.001", "rate": "10.0"}]


def test_linear_transformation_conflicting_with_annotation_is_rejected(tmp_path: Path) -> None:
    """An ssc:LinearTransformation added by hand to a connection of a non-linear chain is not silently dropped."""
    write_ssd(truncation(), tmp_path / "s.ssd")
    text = (tmp_path / "s.ssd").read_text()
    head, tail = text.split('endConnector="fx">', 1)
    (tmp_path / "edited.ssd").write_text(head + 'endConnector="fx"><ssc:LinearTransformation factor="3"/>' + tail)
    with pytest.raises(SystemDescriptionError, match=r"connection vessel\.fx->rig\.fx has an ssc:Linear.*'force'"):
        read_ssd(tmp_path / "edited.ssd")


def test_foreign_ssd_without_annotations_loads() -> None:
    """A hand-written SSD in another tool's style (geometry, units, foreign annotations, an external .ssv bound
    at system level with a prefix, no org.fmicpem annotation) loads; its LinearTransformations become gain and
    bias chains named after their connection, and the defaults apply."""
    system = read_ssd(DATA / "foreign.ssd")
    lt1, lt2 = "mass1.x->mass2.x_in", "mass2.F->mass1.F_in"
    assert system == System("Coupled", [
        Component("mass1", "resources/mass1.fmu", {"m": 1.5, "x0": 0.1}),
        Component("mass2", "resources/mass2.fmu", {"k": 10.0, "c": 0.2, "n_modes": 2, "damped": True}),
    ], [
        Connection(("mass1", "x"), ("mass2", "x_in"), chain=lt1),
        Connection(("mass1", "v"), ("mass2", "v_in")),
        Connection(("mass2", "F"), ("mass1", "F_in"), chain=lt2),
    ], [
        ChainSpec(lt1, [lt1], [ArtefactSpec("gain", {"factor": 2.0})]),
        ChainSpec(lt2, [lt2], [ArtefactSpec("gain", {"factor": -1.0}), ArtefactSpec("bias", {"value": 0.5})]),
    ])
    assert system.fmu_path("mass1") == (DATA / "resources" / "mass1.fmu").resolve()
    assert system.sources == (DATA / "foreign.ssd", DATA / "resources" / "mass2.ssv")  # what input_fingerprint reads


def test_unsupported_foreign_constructs_are_named(tmp_path: Path) -> None:
    """Nested systems and connections to system connectors are refused with a message saying what and where."""
    shutil.copytree(DATA / "resources", tmp_path / "resources")
    text = (DATA / "foreign.ssd").read_text()
    nested = text.replace("<ssd:Elements>", '<ssd:Elements><ssd:System name="inner"/>', 1)
    (tmp_path / "nested.ssd").write_text(nested)
    with pytest.raises(SystemDescriptionError, match=r"nested\.ssd:12: unsupported element <System"):
        read_ssd(tmp_path / "nested.ssd")
    (tmp_path / "boundary.ssd").write_text(text.replace('startElement="mass1" startConnector="v"',
                                                        'startConnector="v"'))
    with pytest.raises(SystemDescriptionError, match=r"boundary\.ssd:\d+: connections to the system's own"):
        read_ssd(tmp_path / "boundary.ssd")


def fake_fmu(path: Path) -> Path:
    """An FMI 3.0 source FMU from fmpy.template: parameters p0 p1, inputs u0 u1, outputs y0 y1, locals x0 x1."""
    fmpy.template.create_fmu(fmpy.template.generate_model_description(2, 2, 2, 2), path)
    return path


def test_fmpy_reads_our_ssp(tmp_path: Path) -> None:
    """fmpy's own SSP reader opens (and schema-validates) an .ssp written by write_ssp, with the FMUs inside,
    and sees the components, connections and parameter values."""
    fmu = fake_fmu(tmp_path / "model.fmu")
    truncation().write(tmp_path / "t.ssp", fmus={"vessel": fmu, "rig": fmu})
    with zipfile.ZipFile(tmp_path / "t.ssp") as zf:
        assert sorted(zf.namelist()) == ["SystemStructure.ssd", "resources/rig.fmu", "resources/vessel.fmu"]
    ssd = fmpy.ssp.ssd.read_ssd(str(tmp_path / "t.ssp"))
    assert [(e.name, e.source) for e in ssd.system.elements] == [("vessel", "resources/vessel.fmu"),
                                                                 ("rig", "resources/rig.fmu")]
    assert [f"{c.startElement}.{c.startConnector}->{c.endElement}.{c.endConnector}"
            for c in ssd.system.connections] == [c.name for c in truncation().connections]
    parameters = ssd.system.elements[0].parameterBindings[0].parameterValues[0].parameters
    assert [(p.name, p.type, p.value) for p in parameters] == [
        ("mass", "Real", "150000.0"), ("n_lines", "Integer", "3"), ("moored", "Boolean", "true"),
        ("name", "String", "a b")]


def test_write_ssp_needs_in_archive_sources(tmp_path: Path) -> None:
    """Packing an FMU for a component whose source is absolute or leaves the archive is refused by name."""
    fmu = fake_fmu(tmp_path / "model.fmu")
    system = truncation()
    system.component("rig").source = "../rig.fmu"
    with pytest.raises(SystemDescriptionError, match=r"component 'rig': source '\.\./rig\.fmu' is not a relative"):
        write_ssp(system, tmp_path / "t.ssp", fmus={"rig": fmu})
    with pytest.raises(SystemDescriptionError, match=r"only be packed into an \.ssp"):
        system.write(tmp_path / "t.ssd", fmus={"rig": fmu})


def rename_chain(s: System) -> None:
    s.chains[0].name = "other"


@pytest.mark.parametrize("mutate, message", [
    (lambda s: s.components.append(Component("rig", "x.fmu")), "duplicate component name 'rig'"),
    (lambda s: s.components.append(Component("a.b", "x.fmu")), "component name 'a.b' must be non-empty"),
    (lambda s: s.connect("vessel.fx", "crane.fx"), "connection vessel.fx->crane.fx: unknown component 'crane'"),
    (lambda s: s.connect("rig.q", "vessel.vx"), "input vessel.vx is driven by both rig.vx->vessel.vx and "
                                                "rig.q->vessel.vx"),
    (lambda s: s.connect("vessel.fx", "rig.fx"), "duplicate connection 'vessel.fx->rig.fx'"),
    (lambda s: s.connect("vessel.x", "rig.w"), "variable vessel.x is both an output (vessel.x->rig.w) and an "
                                               "input (rig.x->vessel.x)"),
    (lambda s: s.connect("vessel.mass", "rig.w"), "connection vessel.mass->rig.w: 'mass' is a parameter of "
                                                  "component 'vessel'"),
    (lambda s: s.chains.append(ChainSpec("extra", ["rig.w->vessel.w"])), "chain 'extra': unknown connection "
                                                                        "rig.w->vessel.w"),
    (lambda s: s.chains.append(ChainSpec("force", [X])), "duplicate chain name 'force'"),
    (lambda s: s.chains.append(ChainSpec("extra", [FX])), "connection vessel.fx->rig.fx is in two chains: "
                                                          "'force' and 'extra'"),
    (lambda s: s.chains.append(ChainSpec("empty", [])), "chain 'empty' lists no connection"),
    (rename_chain, "connection vessel.fx->rig.fx is listed by chain 'other' but its chain is 'force'"),
    (lambda s: setattr(s.chains[2], "connections", [X, X]), "chain 'calibration' lists connection rig.x->vessel.x "
                                                            "twice"),
    (lambda s: setattr(s.connection("rig.y->vessel.y"), "chain", "ghost"),
     "connection rig.y->vessel.y is listed by chain 'offset_only' but its chain is 'ghost'"),
    (lambda s: s.chains.pop(),
     "connection rig.z->vessel.z: chain 'bias_then_gain' does not exist"),
    (lambda s: s.connection("rig.z->vessel.z").__setattr__("chain", None),
     "connection rig.z->vessel.z is listed by chain 'bias_then_gain' but its chain is None"),
    (lambda s: s.chains[0].artefacts.append(ArtefactSpec("dealy", {"duration": 1.0})), "chain 'force': "),
    (lambda s: s.chains[0].artefacts.append(ArtefactSpec("delay", {})), "chain 'force': "),
    (lambda s: s.chains[1].artefacts.append(ArtefactSpec("gain", {"factor": 1.0, "k": 2.0})), "chain 'velocity': "),
    (lambda s: s.chains[1].artefacts.append(ArtefactSpec("bias", {"value": [1.0, 2.0, 3.0]})),
     "chain 'velocity': bias value has 3 values for 2 connections"),
    (lambda s: setattr(s.connection(FX), "abs_tol", -1.0), "connection vessel.fx->rig.fx: abs_tol must be a "
                                                           "finite number >= 0, got -1.0"),
    (lambda s: setattr(s.connection(VX), "rel_tol", float("nan")), "connection rig.vx->vessel.vx: rel_tol must"),
    (lambda s: setattr(s, "abs_tol", 0.0), "system 'truncation': abs_tol and rel_tol are both 0"),
    (lambda s: s.add_bond("mooring", [X], ["vessel.fx->rig.fx"]), "duplicate bond name 'mooring'"),
    (lambda s: s.add_bond("heave", [FZ], []), "bond 'heave' needs as many flow as effort connections"),
    (lambda s: s.add_bond("b2", ["rig.y->vessel.y"], ["rig.q->vessel.q"]), "bond 'b2': unknown connection "
                                                                           "rig.q->vessel.q"),
    (lambda s: s.add_bond("b2", ["rig.y->vessel.y"], ["rig.z->vessel.z"]), "bond 'b2': flow connection "
                                                                           "rig.z->vessel.z does not go from "
                                                                           "'vessel' to 'rig'"),
    (lambda s: s.add_bond("b2", ["rig.y->vessel.y"], [FX]), "connection vessel.fx->rig.fx is in bonds 'mooring' "
                                                            "and 'b2'"),
])
def test_validation_names_the_culprit(tmp_path: Path, mutate, message: str) -> None:
    """Each inconsistency raises SystemDescriptionError with one line naming the component, connection, chain,
    bond or tolerance at fault; writing an invalid system is refused the same way."""
    system = truncation()
    system.validate()
    mutate(system)
    with pytest.raises(SystemDescriptionError) as error:
        system.validate()
    assert message in str(error.value) and "\n" not in str(error.value)
    if message.endswith(": "):  # the artefact module's own message follows; it must name the culprit
        assert re.search(r"dealy|duration|'k'", str(error.value)), error.value
    with pytest.raises(SystemDescriptionError, match=re.escape(message)):
        write_ssd(system, tmp_path / "s.ssd")
    assert not (tmp_path / "s.ssd").exists()


def test_emulated_system_has_identity_connections() -> None:
    """emulated() drops every chain and chain reference, keeps bonds and tolerances, and leaves the original."""
    system = truncation()
    twin = system.emulated()
    assert twin.chains == [] and all(c.chain is None for c in twin.connections)
    assert twin.bonds == system.bonds and twin.tolerances(VX) == system.tolerances(VX)
    assert len(system.chains) == 5 and system.connection(FX).chain == "force"
    twin.validate()


def fmu_system(tmp_path: Path) -> System:
    fake_fmu(tmp_path / "model.fmu")
    return System("pair", [Component("a", "model.fmu", {"p0": 1.0}), Component("b", str(tmp_path / "model.fmu"))],
                  [Connection(("a", "y0"), ("b", "u0")), Connection(("b", "y1"), ("a", "u1"))],
                  origin=tmp_path / "pair.ssd")


@pytest.mark.parametrize("mutate, message", [
    (lambda s: s.connect("a.y9", "b.u1"), "(component 'a'): no variable 'y9' (connection a.y9->b.u1)"),
    (lambda s: s.connect("a.u0", "b.u1"), "(component 'a'): variable 'u0' has causality 'input', connection "
                                          "a.u0->b.u1 needs an output"),
    (lambda s: s.connect("a.y1", "b.p1"), "(component 'b'): variable 'p1' has causality 'parameter', "
                                          "connection a.y1->b.p1 needs an input"),
    (lambda s: s.component("b").parameters.update(q=1), "(component 'b'): no variable 'q' for parameter 'q'"),
    (lambda s: s.component("b").parameters.update(x0=1.0), "(component 'b'): variable 'x0' (causality 'local', "
                                                           "variability 'continuous') cannot be given"),
    (lambda s: setattr(s.component("a"), "source", "missing.fmu"), "(component 'a'): cannot read the model "
                                                                   "description"),
])
def test_fmu_checks_name_file_component_and_variable(tmp_path: Path, mutate, message: str) -> None:
    """validate(check_fmus=True) reads each modelDescription (relative sources from the system file's folder)
    and rejects unknown variables, wrong causalities and unsettable parameters, naming FMU file, component and
    variable."""
    system = fmu_system(tmp_path)
    system.validate(check_fmus=True)
    mutate(system)
    system.validate()
    with pytest.raises(SystemDescriptionError) as error:
        system.validate(check_fmus=True)
    assert re.match(rf"FMU {re.escape(str(tmp_path))}\S*\.fmu \(component", str(error.value)), error.value
    assert message in str(error.value)


def test_fmu_checks_fmi2_constant_parameter(tmp_path: Path) -> None:
    """An FMI 2.0 FMU (hand-written modelDescription.xml in a zip) is checked too: a constant cannot be set."""
    variables = "".join(
        f'<ScalarVariable name="{n}" valueReference="{i}" causality="{c}" variability="{v}"><Real {s}/>'
        f'</ScalarVariable>' for i, (n, c, v, s) in enumerate([
            ("k", "parameter", "fixed", 'start="1"'), ("g", "local", "constant", 'start="9.81"'),
            ("u", "input", "continuous", 'start="0"'), ("y", "output", "continuous", "")], 1))
    with zipfile.ZipFile(tmp_path / "m2.fmu", "w") as zf:
        zf.writestr("modelDescription.xml", f'<?xml version="1.0"?><fmiModelDescription fmiVersion="2.0" '
                    f'modelName="m2" guid="{{0}}"><CoSimulation modelIdentifier="m2"/><ModelVariables>{variables}'
                    f'</ModelVariables><ModelStructure><Outputs><Unknown index="4"/></Outputs></ModelStructure>'
                    f'</fmiModelDescription>')
    system = System("loop", [Component("m", "m2.fmu", {"k": 2.0})], [Connection(("m", "y"), ("m", "u"))],
                    origin=tmp_path / "loop.ssd")
    system.validate(check_fmus=True)
    system.component("m").parameters["g"] = 9.8
    with pytest.raises(SystemDescriptionError, match=r"m2\.fmu \(component 'm'\): variable 'g' .*'constant'"):
        system.validate(check_fmus=True)


def test_fmu_checks_inside_ssp_archive(tmp_path: Path) -> None:
    """A system read from an .ssp checks the FMUs packed in the archive, and fmu_path gives each one extracted
    (the member's bytes, under its path in the archive); a source the archive lacks is named once, in one line,
    by validation as by fmu_path, and a packed file that is no FMU is named with its component."""
    system = fmu_system(tmp_path)
    for component in system.components:
        component.source = "resources/model.fmu"
    system.write(tmp_path / "pair.ssp", fmus={"a": tmp_path / "model.fmu"})
    back = read_ssd(tmp_path / "pair.ssp")
    back.validate(check_fmus=True)
    path = back.fmu_path("a")
    assert path.as_posix().endswith("/resources/model.fmu") and path == back.fmu_path("b")
    assert path.read_bytes() == (tmp_path / "model.fmu").read_bytes()
    back.component("b").source = "resources/other.fmu"
    missing = r"component 'b': .*pair\.ssp!resources/other\.fmu: no such file"
    for check in (lambda: back.validate(check_fmus=True), lambda: back.fmu_path("b")):
        with pytest.raises(SystemDescriptionError, match=missing) as error:
            check()
        assert str(error.value).count("other.fmu") == 1 and "\n" not in str(error.value)  # one line, the member once
    (tmp_path / "broken.fmu").write_bytes(b"not a zip")
    system.write(tmp_path / "broken.ssp", fmus={"a": tmp_path / "broken.fmu"})
    broken = read_ssd(tmp_path / "broken.ssp")
    unreadable = r"broken\.ssp!resources/model\.fmu \(component 'a'\): cannot read the model description"
    with pytest.raises(SystemDescriptionError, match=unreadable):
        broken.validate(check_fmus=True)


def test_component_path_resolution(tmp_path: Path) -> None:
    """Relative sources resolve against the given folder (percent-decoded), file: URIs and absolute paths are
    kept, and other URI schemes are refused."""
    assert Component("c", "resources/my%20model.fmu").path(tmp_path) == tmp_path / "resources" / "my model.fmu"
    assert Component("c", (tmp_path / "m.fmu").as_uri()).path("/elsewhere") == tmp_path / "m.fmu"
    assert Component("c", str(tmp_path / "m.fmu")).path("/elsewhere") == tmp_path / "m.fmu"
    with pytest.raises(SystemDescriptionError, match="component 'c': unsupported source URI 'http://x/m.fmu'"):
        Component("c", "http://x/m.fmu").path()


def test_builder_helpers_and_bond_sides() -> None:
    """connect/add_chain/add_bond build the same model as the dataclasses, and a bond's sent and received values
    are found through its connection names; an unknown connection is a KeyError naming it."""
    built = truncation()
    chain = built.chain("force")
    assert chain == ChainSpec("force", [FX, FZ], chain.artefacts) and built.connection(FZ).chain == "force"
    assert built.bonds == [PowerBond("mooring", [FX, FZ], [VX, VZ])]
    effort = [built.connection(n) for n in built.bonds[0].effort]
    assert [(c.start, c.end) for c in effort] == [(("vessel", "fx"), ("rig", "fx")), (("vessel", "fz"), ("rig", "fz"))]
    assert Connection(["a", "y"], ["b", "u"]) == Connection(("a", "y"), ("b", "u"))
    with pytest.raises(KeyError, match="no connection 'a.y->b.u'"):
        built.add_chain("x", ["a.y->b.u"], [])
    with pytest.raises(SystemDescriptionError, match="port 'vessel' is not of the form"):
        built.connect("vessel", "rig.fx")
