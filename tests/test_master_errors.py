"""Bad input to the master: one-line FMUError / SystemDescriptionError / ValueError before the run, and FMU
refusals during a run ending it as "failed" with a message, never as an exception."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmicpem.artefacts import ArtefactSpec
from fmicpem.fmu import fmu_path, instance
from fmicpem.fmu.instance import FMUError, FMUInstance, read_description
from fmicpem.master import CoSimulation, MasterSettings
from fmicpem.system.model import Component, System, SystemDescriptionError

SETTINGS = MasterSettings(dt=1e-3, t_end=0.01)


def pair(sigma1: str | None = None, sigma2: str | None = None) -> System:
    path = str(fmu_path("Oscillator"))
    system = System("pair", [Component("Sigma1", sigma1 or path), Component("Sigma2", sigma2 or path)])
    system.connect("Sigma2.f_left", "Sigma1.F")
    system.connect("Sigma1.v", "Sigma2.v_left")
    return system


def rewrite(target: Path, xml=None, extra: dict[str, bytes] | None = None) -> str:  # noqa: ANN001
    """A copy of the Oscillator FMU with its modelDescription.xml passed through ``xml`` and ``extra`` entries."""
    with zipfile.ZipFile(fmu_path("Oscillator")) as source, zipfile.ZipFile(target, "w") as out:
        for item in source.infolist():
            data = source.read(item.filename)
            if item.filename == "modelDescription.xml" and xml is not None:
                data = xml(data.decode()).encode()
            out.writestr(item, data)
        for name, data in (extra or {}).items():
            out.writestr(name, data)
    return str(target)


def fails(error: type[Exception], match: str, system: System, settings: MasterSettings = SETTINGS, **kw) -> str:
    """Constructing the co-simulation raises ``error`` with a one-line message matching ``match``."""
    with pytest.raises(error, match=match) as info:
        CoSimulation(system, settings, **kw)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_missing_fmu(tmp_path):
    fails(FMUError, "FMU file not found", pair(str(tmp_path / "absent.fmu")))


@pytest.mark.parametrize("content", [b"not a zip at all", "truncated"])
def test_corrupt_fmu_archive(tmp_path, content):
    bad = tmp_path / "bad.fmu"
    bad.write_bytes(content if isinstance(content, bytes) else fmu_path("Oscillator").read_bytes()[:3000])
    fails(FMUError, r"bad.fmu: not an FMU \(not a zip archive, or a corrupt one\)", pair(str(bad)))


def test_archive_without_model_description(tmp_path):
    bad = tmp_path / "empty.fmu"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("readme.txt", "hello")
    fails(FMUError, "no modelDescription.xml", pair(str(bad)))


@pytest.mark.parametrize("member", ["../escaped.txt", "binaries/../../escaped.txt", "/tmp/escaped.txt",
                                    "C:/escaped.txt"])
def test_zip_slip_entries_are_refused_before_extracting(tmp_path, member):
    """An entry that would be written outside the extraction folder: refused by name, nothing extracted (also
    when the instance is created directly)."""
    bad = rewrite(tmp_path / "slip.fmu", extra={member: b"owned"})
    fails(FMUError, "would be extracted outside the FMU folder", pair(bad))
    with pytest.raises(FMUError, match="refusing to open the FMU"):
        FMUInstance(bad, "x")
    assert not list(instance._EXTRACT_ROOT.rglob("escaped.txt")) and not Path("/tmp/escaped.txt").exists()


def test_model_exchange_only_fmu(tmp_path):
    me = rewrite(tmp_path / "me.fmu", lambda x: re.sub(r"<CoSimulation.*?</CoSimulation>",
                                                       '<ModelExchange modelIdentifier="Oscillator"/>', x, flags=re.S))
    fails(FMUError, r"does not support Co-Simulation \(only Model Exchange\)", pair(me))


def test_unreadable_model_description(tmp_path):
    broken = rewrite(tmp_path / "broken.fmu", lambda x: x.replace("</fmiModelDescription>", ""))
    fails(FMUError, "broken.fmu: cannot read modelDescription.xml", pair(broken))


def test_connection_naming_an_unknown_component_or_variable():
    system = pair()
    system.connect("Ghost.y", "Sigma2.F")
    fails(SystemDescriptionError, "unknown component 'Ghost'", system)
    system = pair()
    system.connect("Sigma1.nope", "Sigma2.F")
    fails(SystemDescriptionError, "no variable 'nope'", system)


def test_causality_mismatch():
    system = pair()
    system.connect("Sigma1.x", "Sigma2.x")  # an output as the end of a connection
    fails(SystemDescriptionError, "variable 'x' has causality 'output', connection Sigma1.x->Sigma2.x needs an input",
          system)


def test_type_mismatch(tmp_path):
    """An Integer output cannot drive a Real input: only 64-bit floats are exchanged."""
    integer = rewrite(tmp_path / "int.fmu", lambda x: re.sub(
        r'(<ScalarVariable name="x" [^>]*variability=")continuous(".*?>\s*)<Real unit="m"/>', r"\1discrete\2<Integer/>",
        x, flags=re.S))
    system = pair(sigma2=integer)
    system.connect("Sigma2.x", "Sigma1.v_left")
    fails(SystemDescriptionError, r"connection Sigma2.x->Sigma1.v_left: Sigma2.x is Integer; only Real \(FMI 2.0\)",
          system)


def test_unconnected_input_needs_a_start_value(tmp_path):
    """Rule: an input neither connected nor excited keeps its start value, so it must have one (declared, or
    given as a parameter); the error names the component and the variable."""
    no_start = rewrite(tmp_path / "nostart.fmu",
                       lambda x: x.replace('<Real unit="N" start="0.0"/>', '<Real unit="N"/>', 1))
    solo = System("solo", [Component("solo", no_start)])
    fails(SystemDescriptionError, r"component 'solo' \(nostart.fmu\): input 'F' is neither connected nor excited "
                                  "and has no start value", solo)
    assert CoSimulation(solo, SETTINGS, {"solo.F": np.ones_like}).run().status == "ok"
    assert CoSimulation(solo, SETTINGS, parameters={"solo": {"F": 1.0}}).run().status == "ok"
    assert CoSimulation(pair(sigma2=no_start), SETTINGS, {"Sigma2.F": np.ones_like}).run().status == "ok"


def test_bad_excitation():
    fails(SystemDescriptionError, "excitation Sigma1.v: 'v' has causality 'output', not input", pair(),
          excitation={"Sigma1.v": np.ones_like})
    fails(SystemDescriptionError, "excitation Sigma1.F: the input is already driven by a connection", pair(),
          excitation={"Sigma1.F": np.ones_like})
    fails(SystemDescriptionError, "excitation Ghost.F: unknown component 'Ghost'", pair(),
          excitation={"Ghost.F": np.ones_like})
    fails(ValueError, "excitation Sigma2.F: must return one finite value per time instant", pair(),
          excitation={"Sigma2.F": lambda t: np.full_like(t, np.nan)})


def test_bad_record_parameters_order_and_chain():
    fails(SystemDescriptionError, "record Sigma1.nope: component 'Sigma1' .* has no variable 'nope'", pair(),
          MasterSettings(dt=1e-3, t_end=0.01, record=["Sigma1.nope"]))
    fails(SystemDescriptionError, r"parameters given for unknown component\(s\): Ghost", pair(),
          parameters={"Ghost": {"m": 1.0}})
    fails(SystemDescriptionError, "parameters: component 'Sigma1' .* has no variable 'mass'", pair(),
          parameters={"Sigma1": {"mass": 1.0}})
    fails(SystemDescriptionError, "order .* must list every component once", pair(),
          MasterSettings(dt=1e-3, t_end=0.01, order=["Sigma1"]))
    system = pair()
    system.add_chain("both", ["Sigma2.f_left->Sigma1.F", "Sigma1.v->Sigma2.v_left"],
                     [ArtefactSpec("gain", {"factor": 1.0})])
    fails(SystemDescriptionError, "chain 'both': its connections come from several components", system)


@pytest.mark.parametrize("kw,match", [
    ({"dt": 0.0}, "dt must be a positive number"), ({"t_end": 0.0105}, "not a positive multiple of dt"),
    ({"method": "newton"}, "method must be"), ({"max_iterations": 0}, "max_iterations must be >= 1"),
    ({"blowup": 0.0}, "blowup must be > 0"),
    ({"blowup_bounds": {"Sigma2.v": float("nan")}}, r"blowup_bounds must be > 0, got Sigma2.v = nan")])
def test_bad_settings(kw, match):
    fails(ValueError, match, pair(), MasterSettings(**{"dt": 1e-3, "t_end": 0.01, **kw}))


def test_fmu_refusing_a_parameter_ends_the_run_as_failed_without_raising():
    """The FMU rejects m = -1 at initialisation: run() returns status 'failed' with the FMU's own reason, the
    component and the call; nothing recorded; nothing raised."""
    result = CoSimulation(pair(), SETTINGS, parameters={"Sigma1": {"m": -1.0}}).run()
    assert result.status == "failed" and len(result.data) == 0
    assert re.fullmatch(r"Oscillator.fmu: component Sigma1: exitInitializationMode failed: .*m = -1.*", result.message)


def test_fmu_error_during_the_run_names_time_component_and_call(tmp_path):
    """A Duffing spring with a huge step makes the C oscillator's state overflow: its doStep returns fmi2Error
    with a log message; the run ends 'failed' with the time, the component and the FMU's reason."""
    system = pair()
    system.component("Sigma2").parameters.update({"k3": 1e290, "x0": 1e3, "max_internal_step": 10.0})
    result = CoSimulation(system, MasterSettings(dt=1.0, t_end=10.0, blowup=1e308)).run()
    assert result.status == "failed", result.message
    assert re.fullmatch(r"Oscillator.fmu: component Sigma2: doStep at t = 0 s failed: state became non-finite.*",
                        result.message), result.message


def test_read_description_gives_one_line_errors(tmp_path):
    shutil.copy(fmu_path("Oscillator"), tmp_path / "ok.fmu")
    assert read_description(tmp_path / "ok.fmu").coSimulation.modelIdentifier == "Oscillator"
    with pytest.raises(FMUError, match="FMU file not found"):
        read_description(tmp_path / "nope.fmu")


def test_an_fmu_replaced_at_the_same_path_is_read_again(tmp_path):
    """read_description keeps one description per file version: a file written over with another FMU (or
    broken) is read again, not served from the cache."""
    path = tmp_path / "model.fmu"
    shutil.copy(fmu_path("Oscillator"), path)
    assert read_description(path).coSimulation.modelIdentifier == "Oscillator"
    assert read_description(path) is read_description(path)  # the same file version: read once
    shutil.copy(fmu_path("CableSegment"), path)
    assert read_description(path).coSimulation.modelIdentifier == "CableSegment"
    path.write_bytes(b"not a zip")
    with pytest.raises(FMUError, match="not an FMU"):
        read_description(path)


LOGGING = """
import gc, fmpy
from fmicpem.fmu import fmu_path
from fmicpem.fmu.instance import FMUError, FMUInstance
for i in range(20):
    FMUInstance(fmu_path("Oscillator"), f"a{i}").close()
gc.collect()
junk = [bytearray(64) for _ in range(100000)]
try:
    fmpy.simulate_fmu(str(fmu_path("CableSegment")), stop_time=0.1, start_values={"n_elements": 0})
except Exception:
    pass
a = FMUInstance(fmu_path("Oscillator"), "a")
try:
    FMUInstance(fmu_path("Oscillator"), "b", {"m": -1.0})
except FMUError as e:
    print(e)
print(list(a.messages))
"""


def test_fmu_log_messages_reach_their_own_instance_after_others_are_freed():
    """fmpy formats FMI 2.0 log messages in a native proxy that calls one process-wide Python logger. Instances
    that are gone must not leave it dangling (it crashed the process when fmpy's own simulate_fmu later logged
    an error), and each message must reach the instance that logged it. In a subprocess: a crash is a failure,
    not the end of the test session."""
    out = subprocess.run([sys.executable, "-c", LOGGING], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "[ERROR] parameter n_elements = 0 must be >= 1" in out.stdout  # fmpy's printer still gets its own
    assert "component b: exitInitializationMode failed: parameter m = -1 must be > 0" in out.stdout
    assert out.stdout.strip().endswith("[]")  # nothing of b's went to a
