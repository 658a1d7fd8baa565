"""The master, and the diagnosis, on FMUs the project did not build: a pythonfmu FMI 2.0 oscillator and an FMI 3.0
FMU from fmpy's template.

Both FMUs are generated and built here, by the tools themselves (pythonfmu's builder; fmpy.template plus the C
compiler), so the tests need pythonfmu and cc and skip without them.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import warnings
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

from fmicpem.artefacts import ArtefactSpec
from fmicpem.diagnosis.effects import Effect, Effects
from fmicpem.diagnosis.engine import Diagnosis
from fmicpem.diagnosis.records import read_record
from fmicpem.diagnosis.replay import Replayer
from fmicpem.diagnosis.setup import read_setup
from fmicpem.fmu import fmu_path
from fmicpem.fmu.instance import FMUInstance
from fmicpem.master import CoSimulation, MasterSettings
from fmicpem.study import Study, load_study
from fmicpem.system import write_ssd
from fmicpem.system.model import Component, System
from test_diagnosis import STUDY as DIAGNOSE_STUDY, channel_file, make_record

# The project's Oscillator (fmus/oscillator) in Python, with the same arithmetic so that, inputs held, the two
# agree to round-off. Outputs are computed when read, like the C FMU. nan_after / error_after inject failures.
PY_OSCILLATOR = '''
import math
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class PyOscillator(Fmi2Slave):
    """Mass-spring-damper with a velocity-driven left end (inputs F, v_left; outputs x, v, f_left)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.m, self.k, self.c, self.k3, self.max_internal_step = 1.0, 1.0, 0.02, 0.0, 1e-3
        self.nan_after = self.error_after = 1e300
        self.F = self.v_left = self.xm = self.vm = self.xl = self.t = 0.0
        for name in ("m", "k", "c", "k3", "max_internal_step", "nan_after", "error_after"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        for name in ("F", "v_left"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        for name in ("xm", "vm", "xl", "t"):  # the state, saved and restored by --handle-state
            self.register_variable(Real(name, causality=Fmi2Causality.local))
        for name in ("x", "v", "f_left"):
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        getter=lambda n=name: self.output(n), setter=lambda value: None))

    def force(self, e, edot):
        return self.k * e + self.k3 * e * e * e + self.c * edot

    def rhs(self, x):
        return (x[1], (self.F - self.force(x[0] - x[2], x[1] - self.v_left)) / self.m, self.v_left)

    def output(self, name):
        if name == "x":
            return self.xm
        if name == "v":
            return math.nan if self.t > self.nan_after else self.vm
        return self.force(self.xm - self.xl, self.vm - self.v_left)

    def do_step(self, current_time, step_size):
        if current_time >= self.error_after:
            self.log(f"injected failure at t = {current_time}", Fmi2Status.error)
            return False
        n = max(1, math.ceil(step_size / self.max_internal_step - 1e-9))
        h = step_size / n
        x = (self.xm, self.vm, self.xl)
        for _ in range(n):
            k1 = self.rhs(x)
            k2 = self.rhs([x[i] + 0.5 * h * k1[i] for i in range(3)])
            k3 = self.rhs([x[i] + 0.5 * h * k2[i] for i in range(3)])
            k4 = self.rhs([x[i] + h * k3[i] for i in range(3)])
            x = [x[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(3)]
        self.xm, self.vm, self.xl = x
        self.t = current_time + step_size
        return True
'''

# fmi3DoStep of fmpy's template FMU does nothing: fill it in as an integrator, x0' = u0, y0 = p0 x0.
INTEGRATOR_STEP = """    Model* model = (Model*)instance;
    model->x0 += communicationStepSize * model->u0;
    model->y0 = model->p0 * model->x0;
    model->time = currentCommunicationPoint + communicationStepSize;
"""


def build_py_oscillator(folder: Path, state: bool) -> str:
    """PyOscillator.fmu built by pythonfmu, with get/set FMU state (--handle-state) or without."""
    pythonfmu = pytest.importorskip("pythonfmu")
    script = folder / "PyOscillator.py"
    script.write_text(PY_OSCILLATOR)
    return str(pythonfmu.FmuBuilder.build_FMU(script, dest=folder, canGetAndSetFMUstate=state))


@pytest.fixture(scope="module")
def py_oscillator(tmp_path_factory) -> str:
    """PyOscillator.fmu with get/set FMU state."""
    return build_py_oscillator(tmp_path_factory.mktemp("pythonfmu"), state=True)


# ... and, for the rollback variant, its get/set/free FMU state (a copy of the instance's struct).
INTEGRATOR_STATE = {
    "fmi3GetFMUState": """fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState* FMUState) {
    if (!*FMUState) *FMUState = malloc(sizeof(Model));
    if (!*FMUState) return fmi3Error;
    memcpy(*FMUState, instance, sizeof(Model));
    return fmi3OK;
}""",
    "fmi3SetFMUState": """fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    memcpy(instance, FMUState, sizeof(Model));
    return fmi3OK;
}""",
    "fmi3FreeFMUState": """fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState* FMUState) {
    (void)instance;
    free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}"""}


def build_integrator(folder: Path, rollback: bool) -> str:
    """An FMI 3.0 Co-Simulation FMU generated by fmpy.template (p0, u0, y0, x0), filled in and compiled with cc."""
    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    from fmpy.template import create_fmu, generate_model_description

    create_fmu(generate_model_description(n_parameters=1, n_inputs=1, n_outputs=1), folder / "source.fmu")
    tree = folder / "tree"
    with zipfile.ZipFile(folder / "source.fmu") as z:
        z.extractall(tree)
    source = tree / "sources" / "model.c"
    code = source.read_text().replace("#include <string.h>", "#include <stdlib.h>\n#include <string.h>", 1)
    start = code.index("fmi3Status fmi3DoStep(")
    code = code[:start] + code[start:].replace("    UNUSED(instance);\n    UNUSED(currentCommunicationPoint);\n"
                                               "    UNUSED(communicationStepSize);\n", INTEGRATOR_STEP, 1)
    if rollback:
        for name, function in INTEGRATOR_STATE.items():
            start = code.index(f"fmi3Status {name}(")
            code = code[:start] + function + code[code.index("\n}\n", start) + 2:]
        xml = tree / "modelDescription.xml"
        xml.write_text(xml.read_text().replace('<CoSimulation modelIdentifier="model"/>',
                                               '<CoSimulation modelIdentifier="model" canGetAndSetFMUState="true"/>'))
    source.write_text(code)
    binary = tree / "binaries" / fmpy.platform_tuple / "model.so"
    binary.parent.mkdir(parents=True)
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(["cc", "-std=c99", "-O2", "-shared", "-fPIC", f"-I{headers}", "-o", str(binary), str(source)],
                   check=True, capture_output=True)
    target = folder / "Integrator.fmu"
    with zipfile.ZipFile(target, "w") as z:
        for path in sorted(tree.rglob("*")):
            if path.is_file():
                z.write(path, path.relative_to(tree).as_posix())
    return str(target)


@pytest.fixture(scope="module")
def fmi3_integrator(tmp_path_factory) -> str:
    """The template FMU as generated: canGetAndSetFMUState is false."""
    return build_integrator(tmp_path_factory.mktemp("fmi3"), rollback=False)


@pytest.fixture(scope="module")
def fmi3_rollback_integrator(tmp_path_factory) -> str:
    """The template FMU with its FMU-state functions filled in (canGetAndSetFMUState = true)."""
    return build_integrator(tmp_path_factory.mktemp("fmi3_state"), rollback=True)


def pair(sigma2: str, sigma1: str | None = None) -> System:
    """Thesis Sec. 3.3 oscillators: Sigma2's left-end force drives Sigma1's mass, Sigma1's velocity Sigma2's end."""
    system = System("pair", [Component("Sigma1", sigma1 or str(fmu_path("Oscillator"))), Component("Sigma2", sigma2)],
                    abs_tol=1e-13, rel_tol=0.0)
    system.connect("Sigma2.f_left", "Sigma1.F")
    system.connect("Sigma1.v", "Sigma2.v_left")
    return system


SETTINGS = dict(dt=1e-3, t_end=4.0, record=["Sigma2.v"], order=["Sigma2", "Sigma1"])
STEP = {"Sigma2.F": np.ones_like}


def test_python_oscillator_equals_the_c_oscillator_with_inputs_held(py_oscillator):
    """Python Sigma2 + C Sigma1, inputs held, iterated with rollback (pythonfmu state): the same signals as two C
    oscillators run with hold_inputs, to round-off (same arithmetic, different languages)."""
    held = MasterSettings(**SETTINGS, hold_inputs=True)
    with pytest.warns(UserWarning, match="held"):
        mixed = CoSimulation(pair(py_oscillator), held, STEP).run()
    with pytest.warns(UserWarning, match="held"):
        c_pair = CoSimulation(pair(str(fmu_path("Oscillator"))), held, STEP).run()
    assert mixed.status == c_pair.status == "ok", mixed.message
    assert mixed["iterations"][1:].mean() > 2  # iterated: the pythonfmu state really rolls back
    assert np.array_equal(mixed["iterations"], c_pair["iterations"])
    for column in ("Sigma2.f_left", "Sigma1.v", "Sigma2.v"):
        assert np.allclose(mixed[column], c_pair[column], rtol=1e-12, atol=1e-14), column
    assert not any("non-iterative" in n for n in mixed.notes)


def test_python_oscillator_against_ramped_c_pair_within_the_hold_error(py_oscillator):
    """Default settings: the C oscillator ramps its input, the Python one holds (said once, in the notes). The
    difference from the all-ramped C pair is the O(dt) error of holding u(t + dt) over a step: at most
    dt * max|dv/dt| (0.5 dt max|v'| per step, not accumulating for this damped stable pair), far above
    round-off."""
    settings = MasterSettings(**SETTINGS)
    with pytest.warns(UserWarning, match="Sigma2 cannot interpolate inputs"):
        mixed = CoSimulation(pair(py_oscillator), settings, STEP).run()
    ramped = CoSimulation(pair(str(fmu_path("Oscillator"))), settings, STEP).run()
    assert mixed.notes == ["Sigma2 cannot interpolate inputs: they are held at their latest value over each step "
                           "instead of ramped"]
    v_mixed, v_ramped = mixed["Sigma2.v"], ramped["Sigma2.v"]
    bound = settings.dt * np.max(np.abs(np.diff(v_ramped) / settings.dt))
    error = np.max(np.abs(v_mixed - v_ramped))
    assert 1e-9 < error < bound, (error, bound)


def test_fmi3_template_fmu_runs_non_iteratively_with_held_inputs(fmi3_integrator):
    """fmpy's FMI 3.0 template FMU cannot roll back: the master says so once and takes one pass per step. In
    Gauss-Seidel order (oscillator first) the integrator holds v(t + dt) over each step, so its output is the
    backward rectangle rule of the oscillator's recorded velocity, exactly."""
    system = System("fmi3", [Component("osc", str(fmu_path("Oscillator"))),
                             Component("integ", fmi3_integrator, {"p0": 1.0})], abs_tol=1e-12, rel_tol=0.0)
    system.connect("osc.v", "integ.u0")
    settings = MasterSettings(dt=1e-2, t_end=10.0, record=["integ.y0", "osc.x"], order=["osc", "integ"])
    with pytest.warns(UserWarning) as caught:
        result = CoSimulation(system, settings, {"osc.F": np.ones_like}).run()
    assert [str(w.message) for w in caught] == result.notes
    assert result.status == "ok", result.message
    assert result.notes[0].startswith("non-iterative coupling: integ")
    assert "integ cannot interpolate inputs" in result.notes[1]
    assert np.all(result["iterations"][1:] == 1) and not result.non_converged
    v = result["osc.v"]
    expected = np.concatenate([[0.0], np.cumsum(settings.dt * v[1:])])
    assert np.allclose(result["integ.y0"], expected, rtol=1e-12, atol=1e-15)
    assert np.max(np.abs(result["integ.y0"] - result["osc.x"])) < settings.dt * np.max(np.abs(v))


def test_fmi3_fmu_in_a_feedback_loop_matches_the_analytic_solution(fmi3_integrator):
    """The integrator closes a loop: osc (m = k = 1, c = 0, x(0) = 1) receives F = -(x - 1) from the FMI 3.0
    FMU, an extra unit spring: x(t) = 1/2 + 1/2 cos(sqrt(2) t). The explicit (one-pass, held) coupling is
    accurate to second order in dt here: halving dt divides the error by about 4."""
    errors = []
    for dt in (2e-3, 1e-3):
        system = System("loop", [Component("osc", str(fmu_path("Oscillator")), {"c": 0.0, "x0": 1.0}),
                                 Component("integ", fmi3_integrator, {"p0": -1.0})], abs_tol=1e-12, rel_tol=0.0)
        system.connect("osc.v", "integ.u0")
        system.connect("integ.y0", "osc.F")
        with pytest.warns(UserWarning):
            result = CoSimulation(system, MasterSettings(dt=dt, t_end=10.0, record=["osc.x"],
                                                         order=["osc", "integ"])).run()
        assert result.status == "ok", result.message
        errors.append(np.max(np.abs(result["osc.x"] - (0.5 + 0.5 * np.cos(np.sqrt(2.0) * result.time)))))
    assert errors[1] < 1e-6
    assert 3.5 < errors[0] / errors[1] < 4.5, errors


def test_fmi3_fmu_with_fmu_state_is_iterated(fmi3_rollback_integrator):
    """The same loop with the FMI 3.0 FMU's state functions filled in: the master rolls it back (fmi3GetFMUState,
    fmi3SetFMUState) and iterates every step to convergence. Its input stays held (FMI 3.0 has no input
    derivatives) while the oscillator's is ramped, so the converged coupling is first order in dt."""
    errors = []
    for dt in (2e-3, 1e-3):
        system = System("loop", [Component("osc", str(fmu_path("Oscillator")), {"c": 0.0, "x0": 1.0}),
                                 Component("integ", fmi3_rollback_integrator, {"p0": -1.0})], abs_tol=1e-12,
                        rel_tol=0.0)
        system.connect("osc.v", "integ.u0")
        system.connect("integ.y0", "osc.F")
        with pytest.warns(UserWarning, match="integ cannot interpolate inputs"):
            result = CoSimulation(system, MasterSettings(dt=dt, t_end=10.0, record=["osc.x"],
                                                         order=["osc", "integ"])).run()
        assert result.status == "ok" and not result.non_converged, result.message
        assert result["iterations"][1:].mean() > 2.5 and len(result.notes) == 1
        errors.append(np.max(np.abs(result["osc.x"] - (0.5 + 0.5 * np.cos(np.sqrt(2.0) * result.time)))))
    assert errors[1] < 2 * 1e-3
    assert 1.8 < errors[0] / errors[1] < 2.2, errors


def test_fmu_instance_drives_an_fmi3_fmu(fmi3_integrator):
    """FMUInstance on FMI 3.0: parameters in initialisation mode, set/get Float64, doStep's tuple handled."""
    with FMUInstance(fmi3_integrator, "integ", {"p0": 2.0}) as inst:
        assert inst.fmi_version == 3 and not inst.can_rollback and not inst.can_interpolate
        inst.set("u0", 0.5)
        for _ in range(4):
            inst.do_step(0.25)
        assert inst.time == 1.0
        assert inst.get("y0") == pytest.approx(1.0, rel=1e-15)


def test_python_fmu_failure_during_the_run_ends_it_as_failed(py_oscillator):
    """The Python FMU refuses a step (doStep returns Discard, with an error logged): status "failed", the
    one-line message says when, which component and why; the steps before are kept; nothing is raised."""
    system = pair(py_oscillator)
    system.component("Sigma2").parameters["error_after"] = 0.5
    with pytest.warns(UserWarning):
        result = CoSimulation(system, MasterSettings(**SETTINGS), STEP).run()
    assert result.status == "failed"
    assert "component Sigma2: doStep at t = 0.5 s failed" in result.message
    assert "injected failure" in result.message and "\n" not in result.message
    assert result.time[-1] == pytest.approx(0.5)


@pytest.mark.parametrize("side", ["Sigma1", "Sigma2"])
def test_python_fmu_returning_nan_ends_the_run_as_failed(py_oscillator, side):
    """NaN from an FMU output, coupled (Sigma1.v drives Sigma2) or only recorded (Sigma2.v): "failed", naming the
    component, the variable and the time, before the NaN reaches another FMU."""
    python_first = side == "Sigma1"
    system = pair(str(fmu_path("Oscillator")) if python_first else py_oscillator,
                  py_oscillator if python_first else None)
    system.component(side).parameters["nan_after"] = 0.3
    with pytest.warns(UserWarning):
        result = CoSimulation(system, MasterSettings(**SETTINGS), STEP).run()
    assert result.status == "failed"
    assert f"component {side}: output 'v' is nan at t = 0.301 s" in result.message
    assert len(result.data) == 301


def python_substructure_study(folder: Path, system: System, order: list[str]) -> Study:
    """The oscillators' diagnosis study (models/oscillator/diagnose.toml) on ``system``, written to ``folder``."""
    write_ssd(system, folder / "system.ssd")
    text = DIAGNOSE_STUDY.read_text().replace('order = ["Sigma2", "Sigma1"]', f"order = {json.dumps(order)}")
    (folder / "diagnose.toml").write_text(text)
    return load_study(folder / "diagnose.toml")


def oscillator_chain(sigma2: str, sigma0: bool) -> System:
    """The diagnosis study's pair with Sigma2 from ``sigma2`` and identity sensor and actuator chains; with
    ``sigma0``, a third oscillator on Sigma1's left end, coupled through connections that are not logged."""
    c_fmu, params = str(fmu_path("Oscillator").resolve()), {"m": 1.0, "k": 1.0, "c": 0.02}
    names = (["Sigma0"] if sigma0 else []) + ["Sigma1"]
    system = System("oscillator chain", [Component(n, c_fmu, dict(params)) for n in names]
                    + [Component("Sigma2", sigma2, dict(params))], abs_tol=2.22e-15, rel_tol=0.0)
    for chain, (sent, received) in (("sensor", ("Sigma2.f_left", "Sigma1.F")), ("actuator", ("Sigma1.v", "Sigma2.v_left"))):
        system.connect(sent, received)
        system.add_chain(chain, [f"{sent}->{received}"], [ArtefactSpec("gain", {"factor": 1.0}),
                                                          ArtefactSpec("delay", {"duration": 0.0})])
    if sigma0:
        system.connect("Sigma1.f_left", "Sigma0.F")
        system.connect("Sigma0.v", "Sigma1.v_left")
    return system


def test_a_model_coupled_without_iterations_replays_its_own_record_cut_as_closed(tmp_path):
    """Three oscillators, Sigma0 - Sigma1 - Sigma2, with Sigma2 the pythonfmu oscillator without FMU state: the
    master couples the model without iterating. The diagnosis cuts the logged sensor and actuator chains,
    so {Sigma0, Sigma1} is replayed as a group and Sigma2 alone, driven by its logged actuator velocity, which
    the one-pass loop (order Sigma2, Sigma1, Sigma0) feeds it at the step's start. On the model's own
    noise-free record, made by the master, the cut replay must give every compared signal to round-off, as
    the closed loop does. (With the group iterated and Sigma2 fed the velocity at the step's end, the cut
    replay missed Sigma1.v by 0.4 % of its sd, and with two oscillators the force reading by 0.8 %.)"""
    study = python_substructure_study(tmp_path, oscillator_chain(build_py_oscillator(tmp_path, state=False), True),
                                      ["Sigma2", "Sigma1", "Sigma0"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the master's notes on Sigma2
        clean = make_record(study, Effects(), tmp_path / "clean.csv", seed=3, duration=6.0)
    setup = read_setup(study)
    replayer = Replayer(study, setup)
    assert replayer.groups == [["Sigma0", "Sigma1"], ["Sigma2"]] and not replayer.iterated
    assert replayer.late == {"Sigma2.v_left"}  # read before Sigma1 produces it; Sigma1.F comes from Sigma2
    record = read_record(clean, setup.channels, study.settings.dt, inputs=replayer.inputs)
    for prediction in (replayer.cut(record), replayer.closed_loop(record)):
        for signal in replayer.compared:
            measured = record.signals[signal]
            assert np.max(np.abs(prediction[signal] - measured)) <= 1e-12 * np.std(measured), signal


def test_a_study_with_a_python_fmu_that_cannot_roll_back_is_diagnosed(tmp_path):
    """The oscillators' diagnosis study with its physical substructure Sigma2 the pythonfmu oscillator built
    without FMU state: the master couples it without iterating, and Sigma2 cannot interpolate its inputs
    either. Records with a +5 % force-sensor gain withheld, made by the master on that model (6 s, 1 % noise;
    a validation at 1.5 x the load): the gain is found on the sensor chain, its 95 % interval holds 1.05, the
    validation gap falls by more than 80 %, and the notes say how the master ran Sigma2. (Before its cut
    replays fed Sigma2 as the loop does, the gain's fit was 1.058 before the bootstrap's bias correction.)"""
    study = python_substructure_study(tmp_path, oscillator_chain(build_py_oscillator(tmp_path, state=False), False),
                                      ["Sigma2", "Sigma1"])
    assert Path(study.artefact_system(study.nominal).fmu_path("Sigma2")).name == "PyOscillator.fmu"
    gain = Effects([Effect("gain", "chain:sensor", {"factor": 1.05})])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the master's notes, checked below in the diagnosis's
        cal = make_record(study, gain, tmp_path / "cal.csv", seed=1, duration=6.0, noise=0.01)
        val = make_record(study, gain, tmp_path / "val.csv", seed=2, duration=6.0, rms=1.5, noise=0.01)
    s = Diagnosis(study, cal, [val], channels=channel_file(tmp_path, ["gain", "delay"])).run().summary
    assert [(x["effect"], x["location"]) for x in s["selected"]] == [("gain", "chain:sensor")]
    factor = s["selected"][0]["parameters"]["factor"]
    assert factor["low"] < 1.05 < factor["high"] and factor["high"] - factor["low"] < 0.02
    assert s["gap_reduction"]["validation"][str(val)] > 0.8
    for note in ("non-iterative coupling: Sigma2 cannot get/set its FMU state",
                 "Sigma2 cannot interpolate inputs: they are held at their latest value over each step"):
        assert any(n.startswith(f"model: {note}") for n in s["notes"]), note
