"""Study files: the thesis Sec. 3.3 study as encoded, its system file, theta mapping and scale, excitation (repeated
entries add up), the emulated reference, unstable runs (absolute and relative bounds), and one-line errors naming
file and field."""

import dataclasses
import importlib.util
import math
import pickle
from pathlib import Path

import numpy as np
import openturns as ot
import pytest

from fmicpem.artefacts import ArtefactSpec
from fmicpem.fidelity import GAMMA2_CAP, PHI_CAP, PHI_MIN, FidelityIndicator, QoI, bond_powers
from fmicpem.fmu import build_all, fmu_path
from fmicpem.master import MasterSettings
from fmicpem.study import (Excitation, ExcitationSum, StudyError, ThetaParameter, load_study, make_excitation,
                           parse_excitation)
from fmicpem.study import Study
from fmicpem.study.distributions import Distribution
from fmicpem.system import ChainSpec, Component, System, read_ssd

MODEL = Path(__file__).resolve().parents[1] / "models" / "oscillator"
STUDY = MODEL / "study.toml"


@pytest.fixture(scope="module")
def study():
    build_all()
    return load_study(STUDY)


def test_the_oscillator_study_encodes_thesis_section_3_3(study):
    """T = 100 s, dt = 1 ms, eps = 2.22e-15, gains N(1, 0.005), delays U(0, 20 ms), nominal (1, 0, 1, 0), unit
    step on Sigma2.F, QoI V_2 = Sigma2.v, phi_adm = 0.70; m = k = 1 and c = 0.02 in the system; picklable."""
    assert study.names == ["alpha_s", "tau_s", "alpha_a", "tau_a"]
    np.testing.assert_array_equal(study.nominal, [1.0, 0.0, 1.0, 0.0])
    assert (study.settings.dt, study.settings.t_end) == (1e-3, 100.0)
    assert (study.system.abs_tol, study.system.rel_tol) == (2.22e-15, 0.0)
    assert [study.system.tolerances(c.name) for c in study.system.connections] == [(2.22e-15, 0.0)] * 2
    joint = study.distribution()
    assert isinstance(joint, ot.JointDistribution) and list(joint.getDescription()) == study.names
    assert str(joint.getMarginal(0)) == str(ot.Normal(1.0, 0.005))
    assert str(joint.getMarginal(3)) == str(ot.Uniform(0.0, 0.02))
    assert [(p.chain, p.artefact, p.parameter) for p in study.theta] == [
        ("sensor", 0, "factor"), ("sensor", 1, "duration"), ("actuator", 0, "factor"), ("actuator", 1, "duration")]
    np.testing.assert_array_equal(study.excitation["Sigma2.F"](np.array([0.0, 1.0, 50.0])), [1.0, 1.0, 1.0])
    assert study.indicators["phi"].qois[0].signal == "Sigma2.v"
    assert (study.phi_adm, study.reliability_indicator) == (0.70, "phi")
    assert (study.analysis.tolerance, study.analysis.stop_steps,
            study.analysis.stall_steps) == (0.05, 2, 20)  # defaults
    for component in study.system.components:
        assert component.parameters == {"m": 1.0, "k": 1.0, "c": 0.02}
    assert pickle.loads(pickle.dumps(study)).theta == study.theta  # can be sent to worker processes


def test_the_committed_system_file_is_what_the_generator_writes_and_validates():
    """models/oscillator/system.ssd equals make_system.oscillator_system() and passes the FMU checks."""
    spec = importlib.util.spec_from_file_location("make_system", MODEL / "make_system.py")
    generator = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(generator)
    build_all()
    committed = read_ssd(MODEL / "system.ssd")
    assert committed == generator.oscillator_system()
    committed.validate(check_fmus=True)


def test_theta_drives_the_chains_and_the_emulated_system_has_none(study):
    """artefact_system(theta) sets gain factors and delay durations; emulated_system() drops every chain."""
    system = study.artefact_system([0.99, 0.018, 0.993, 0.017])
    assert system.chain("sensor").artefacts == [ArtefactSpec("gain", {"factor": 0.99}),
                                                 ArtefactSpec("delay", {"duration": 0.018})]
    assert system.chain("actuator").artefacts[1].params == {"duration": 0.017}
    assert study.system.chain("sensor").artefacts[0].params == {"factor": 1.0}  # the study's copy is untouched
    assert study.emulated_system().chains == []
    assert study.values({"alpha_s": 1, "tau_s": 0, "alpha_a": 1, "tau_a": 0.01}).tolist() == [1, 0, 1, 0.01]
    with pytest.raises(StudyError, match="needs 4 finite values"):
        study.values([1.0, 0.0])


def test_a_vector_chain_parameter_sets_one_component_only():
    """connection index 1 of a two-signal gain: [1, 1] becomes [1, 1.02] (thesis Table 5.1, gain on f_z)."""
    system = System("s", [Component("A", "a.fmu")], chains=[
        ChainSpec("force", ["A.fx->B.fx", "A.fz->B.fz"], [ArtefactSpec("gain", {"factor": 1.0})])])
    theta = ThetaParameter("g_z", Distribution("normal", {"mu": 1.0, "sigma": 0.015}), 1.0, "factor",
                           chain="force", artefact=0, connection=1)
    theta.apply(system, 1.02)
    assert system.chain("force").artefacts[0].params["factor"] == [1.0, 1.02]
    assert theta.target == "chain 'force' artefact 0.factor[1]"


def test_nominal_theta_reproduces_the_emulated_run_exactly(study):
    """With gains 1 and delays 0 the artefact run equals the emulated run bit for bit: phi capped, 'identical'."""
    short = study.with_settings(t_end=2.0)
    values = short.evaluate(short.nominal)
    assert {name: (v.value, v.flags) for name, v in values.items()} == {
        "phi": (PHI_CAP, ("identical",)), "power_mismatch": (PHI_CAP, ("identical",))}
    artefact = short.run(short.nominal)
    assert artefact.data.drop(columns=["residual"]).equals(short.emulated_result().data.drop(columns=["residual"]))
    assert short.emulated_result() is short.emulated_result()  # cached per study object
    assert short.with_settings(seed=3).emulated_result() is short.emulated_result()  # no random artefact in it
    assert short.with_settings(t_end=1.0)._emulated is None


def test_bond_powers_follow_the_fmu_sign_convention(study):
    """P_p = f_left * v_left is the power Sigma_2 gives to the interface = -power_left of the FMU; P_n = F * v."""
    short = study.with_settings(t_end=1.0, record=["Sigma2.v", "Sigma2.power_left"])
    result = short.run([0.99, 0.005, 1.0, 0.0])
    sender, receiver = bond_powers(result, short.system, short.system.bonds[0])
    np.testing.assert_allclose(sender, -result["Sigma2.power_left"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(receiver, result["Sigma1.F"] * result["Sigma1.v"])


def test_an_unstable_artefact_run_is_kept_with_a_capped_gamma(study):
    """A sensor gain of -3 (sign error) makes the coupling unstable (|signal| > 1e3 before t = 10 s): both
    indicators PHI_MIN with gamma^2 = GAMMA2_CAP, flag unstable."""
    short = study.with_settings(t_end=10.0, blowup=1e3)
    values = short.evaluate([-3.0, 0.0, 1.0, 0.0])
    for v in values.values():
        assert (v.value, v.flags) == (PHI_MIN, ("unstable",))
        assert list(v.gammas_squared.values()) == [GAMMA2_CAP]


def diverging_pair(blowup_factor: float) -> Study:
    """The Sec. 3.3 pair built here with sensor and actuator gains 2 and delays 0.2 s (theta: the sensor delay),
    dt = 10 ms, T = 60 s: the coupling diverges, passing 100 x the emulated peaks near t = 11 s but not the
    absolute blowup 1e15 before T."""
    path = str(fmu_path("Oscillator"))
    system = System("pair", [Component("Sigma1", path, {"c": 0.02}), Component("Sigma2", path, {"c": 0.02})],
                    abs_tol=2.22e-15, rel_tol=0.0)
    system.connect("Sigma2.f_left", "Sigma1.F")
    system.connect("Sigma1.v", "Sigma2.v_left")
    for chain, connection in (("sensor", "Sigma2.f_left->Sigma1.F"), ("actuator", "Sigma1.v->Sigma2.v_left")):
        system.add_chain(chain, [connection], [ArtefactSpec("gain", {"factor": 2.0}),
                                               ArtefactSpec("delay", {"duration": 0.2})])
    theta = ThetaParameter("tau_s", Distribution("uniform", {"a": 0.0, "b": 0.2}), 0.0, "duration",
                           chain="sensor", artefact=1)
    phi = FidelityIndicator("phi", (QoI("V2", "Sigma2.v"),))
    settings = MasterSettings(dt=1e-2, t_end=60.0, order=["Sigma2", "Sigma1"], record=["Sigma2.v"])
    return Study(system, (theta,), {"Sigma2.F": make_excitation("step", {"value": 1.0})}, {"phi": phi}, settings,
                 phi_adm=0.7, eps_adm=1e-3, reliability_indicator="phi", blowup_factor=blowup_factor)


def test_a_run_beyond_blowup_factor_times_the_emulated_signals_is_unstable():
    """blowup_factor = 100: the diverging pair stops as 'unstable' when a coupled or recorded signal exceeds
    100 x its emulated peak + the peak of its unit (N or m/s), named in the message with the bound and the time;
    phi = PHI_MIN flagged unstable. Without the factor (API default 0) the same run ends 'ok' at 60 s."""
    study = diverging_pair(100.0)
    emulated = study.emulated_result()
    bounds = study.blowup_bounds()
    peak = {s: float(np.max(np.abs(emulated[s]))) for s in bounds}
    assert set(bounds) == {"Sigma2.f_left", "Sigma1.F", "Sigma1.v", "Sigma2.v_left", "Sigma2.v"}
    for signal, unit in (("Sigma1.F", ("Sigma2.f_left", "Sigma1.F")), ("Sigma2.v", ("Sigma1.v", "Sigma2.v"))):
        assert bounds[signal] == 100.0 * peak[signal] + max(peak[s] for s in unit)
    run = study.run([0.2])
    assert run.status == "unstable" and 5.0 < run.time[-1] < 30.0
    assert run.message.startswith("unstable coupling: Sigma1.v->Sigma2.v_left = ") and (
        f"exceeds its bound (blowup_bounds) = {bounds['Sigma2.v_left']:g} at t = " in run.message), run.message
    assert all(np.max(np.abs(run[s])) <= b for s, b in bounds.items())
    value = study.assess(run)["phi"]
    assert (value.value, value.flags, value.gammas_squared) == (PHI_MIN, ("unstable",), {"V2": GAMMA2_CAP})
    free = diverging_pair(0.0)
    assert free.blowup_bounds() == {} and free.run([0.2]).status == "ok"


def test_bounds_do_not_change_a_run_that_stays_inside_them(study):
    """The worst case of Fig. 3.6 over 5 s with blowup_factor 100 (the study file's default) and 0: every
    recorded value, iteration count and residual bitwise the same."""
    short = study.with_settings(t_end=5.0)
    assert short.blowup_factor == 100.0 and short.blowup_bounds()
    bounded = short.run([0.990, 0.01853, 0.993, 0.01717])
    free = dataclasses.replace(short, blowup_factor=0.0).run([0.990, 0.01853, 0.993, 0.01717])
    assert bounded.status == free.status == "ok" and bounded.data.equals(free.data)


def test_excitation_kinds_and_their_text_form(tmp_path):
    """step, sine, constant and CSV (linear interpolation, end values held) give the documented values."""
    t = np.array([0.0, 0.5, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(parse_excitation("step:value=2,time=1,initial=-1")(t), [-1, -1, 2, 2, 2])
    np.testing.assert_allclose(parse_excitation("sine:amplitude=2,frequency=0.25,offset=1")(t),
                               1 + 2 * np.sin(2 * np.pi * 0.25 * t))
    np.testing.assert_array_equal(make_excitation("constant", {"value": 3})(t), [3.0] * 5)
    (tmp_path / "load.csv").write_text("time,F\n0.5,0\n1.5,10\n2.5,0\n")
    np.testing.assert_allclose(parse_excitation("csv:file=load.csv,column=F", tmp_path)(t), [0, 0, 5, 5, 0])
    for bad, message in (("ramp:value=1", "unknown excitation kind"), ("step:time=1", "missing value"),
                         ("sine:amplitude=1,frequency=1,phi=0", "unknown phi"),
                         ("csv:file=load.csv,column=G", "no column 'G'"), ("step:value=x", "not a number")):
        with pytest.raises(ValueError, match=message):
            parse_excitation(bad, tmp_path)


def write_study(tmp_path: Path, edit) -> Path:
    """The oscillator study with ``edit(text) -> text`` applied, its system referred to by absolute path."""
    text = STUDY.read_text().replace('system = "system.ssd"', f'system = "{MODEL / "system.ssd"}"')
    path = tmp_path / "study.toml"
    path.write_text(edit(text))
    return path


@pytest.mark.parametrize("edit, field, message", [
    (lambda s: s.replace("dt = 1e-3 ", "", 1), "settings.dt", "missing"),
    (lambda s: s.replace('chain = "sensor"', 'chain = "sensr"', 1), "theta[0].chain", "no chain 'sensr'"),
    (lambda s: s.replace('artefact = "gain"', 'artefact = "noise"', 1), "theta[0].artefact", "0 'noise'"),
    (lambda s: s.replace('artefact = "gain"', "artefact = 5", 1), "theta[0].artefact", "artefacts 0..1"),
    (lambda s: s.replace('parameter = "factor"', 'parameter = "duration"', 1), "theta[0].parameter",
     "gain artefact has factor"),
    (lambda s: s.replace('chain = "sensor"\nartefact = "gain"', 'component = "Sigma2"', 1)
     .replace('parameter = "factor"', 'parameter = "f_left"', 1), "theta[0].parameter", "not a real parameter"),
    (lambda s: s.replace('chain = "sensor"\nartefact = "gain"', 'component = "Sigma9"', 1), "theta[0].component",
     "no component 'Sigma9'"),
    (lambda s: s.replace("nominal = 1.0", "nominal = 1.0\nnominl = 2", 1), "theta[0].nominl", "unknown field"),
    (lambda s: s.replace("sigma = 0.005", "sigma = -1", 1), "theta[0].distribution", "sigma must be > 0"),
    (lambda s: s.replace('signal = "Sigma2.v"', 'signal = "Sigma2.vv"', 1), "qoi[0].signal", "not an output"),
    (lambda s: s.replace('signal = "Sigma2.v"', 'signal = "Sigma2.v"\nmeasure = "median"', 1), "qoi[0].measure",
     "unknown measure"),
    (lambda s: s.replace('input = "Sigma2.F"', 'input = "Sigma2.v_left"', 1), "excitation[0].input",
     "not an unconnected input"),
    (lambda s: s.replace("value = 1.0", "value = 1.0\ntime = \"x\"", 1), "excitation[0]", "time must be a number"),
    (lambda s: s.replace('qoi = ["V2"]', 'qoi = ["V3"]', 1), "indicator[0].qoi", "V3"),
    (lambda s: s.replace('bond = "interface"', 'bond = "face"', 1), "indicator[1].bond", "no bond 'face'"),
    (lambda s: s.replace("phi_adm = 0.70", "", 1), "reliability.phi_adm", "missing"),
    (lambda s: s.replace("phi_adm = 0.70", "phi_adm = 0.70\ncensor = 0.8", 1), "reliability.censor",
     "must be below phi_adm = 0.7"),
    (lambda s: s.replace("stop_time = 100.0", "stop_time = 1.0005", 1), "settings", "not a positive multiple"),
    (lambda s: s.replace("nominal = 1.0", "nominal = 1.0\nscale = 0.0", 1), "theta[0].scale", "finite non-zero"),
    (lambda s: s.replace("nominal = 0.0", "nominal = 0.0\nscale = inf", 1), "theta[1].scale", "got inf"),
    (lambda s: s.replace("nominal = 1.0", "nominal = 1.0\nscale = nan", 1), "theta[0].scale", "got nan"),
    (lambda s: s.replace("nominal = 1.0", 'nominal = 1.0\nscale = "x"', 1), "theta[0].scale", "must be a number"),
    (lambda s: s.replace("seed = 0", "seed = 0\nblowup_factor = -1", 1), "settings.blowup_factor", ">= 0, got -1.0"),
    (lambda s: s.replace("tolerance = 0.05", "tolerance = 0.05\nstop_steps = 0", 1), "analysis.stop_steps",
     "must be >= 1, got 0"),
    (lambda s: s.replace("tolerance = 0.05", "tolerance = 0.05\nstall_steps = -1", 1), "analysis.stall_steps",
     "must be >= 0, got -1"),
    (lambda s: s.replace("seed = 0", "seed = 0\nextrapolate = 4", 1), "settings.extrapolate", "order 0-3, got 4"),
    (lambda s: s.replace("seed = 0", 'seed = 0\nextrapolate = "yes"', 1), "settings.extrapolate", "must be"),
])
def test_study_file_errors_name_the_file_and_the_field(tmp_path, edit, field, message):
    """Missing fields, typos and theta targets that map to nothing raise one line 'file: field: message'."""
    path = write_study(tmp_path, edit)
    with pytest.raises(StudyError) as error:
        load_study(path)
    text = str(error.value)
    assert text.startswith(f"{path}: {field}: ") and message in text and "\n" not in text


def test_a_theta_on_an_fmu_parameter_keeps_its_nominal_value_in_the_emulated_system(tmp_path):
    """component/parameter targets: the artefact system gets theta, the emulated system the nominal value."""
    extra = ('\n[[theta]]\nname = "k2"\ncomponent = "Sigma2"\nparameter = "k"\n'
             'distribution = { kind = "uniform", a = 0.9, b = 1.1 }\nnominal = 1.0\n')
    study = load_study(write_study(tmp_path, lambda s: s.replace("[[excitation]]", extra + "\n[[excitation]]", 1)))
    assert study.names[-1] == "k2" and study.theta[-1].target == "component 'Sigma2'.k"
    assert study.artefact_system([1, 0, 1, 0, 1.07]).component("Sigma2").parameters["k"] == 1.07
    assert study.emulated_system().component("Sigma2").parameters["k"] == 1.0
    assert math.isclose(study.distribution().getMarginal(4).getMean()[0], 1.0)


def test_repeated_excitation_entries_on_one_input_add_up(tmp_path):
    """A second [[excitation]] on Sigma2.F (a sine) adds to the unit step: tau = step + sine, as both functions
    evaluated directly, and the co-simulation receives that sum; an input named once keeps its own function."""
    extra = ('\n[[excitation]]\ninput = "Sigma2.F"\nkind = "sine"\namplitude = 0.5\nfrequency = 0.25\n'
             'offset = -0.2\n')
    study = load_study(write_study(tmp_path, lambda s: s.replace("[[qoi]]", extra + "\n[[qoi]]", 1)))
    step = make_excitation("step", {"value": 1.0})
    sine = make_excitation("sine", {"amplitude": 0.5, "frequency": 0.25, "offset": -0.2})
    tau = study.excitation["Sigma2.F"]
    assert isinstance(tau, ExcitationSum) and tau.terms == (step, sine) and list(study.excitation) == ["Sigma2.F"]
    t = np.linspace(0.0, 10.0, 1001)
    np.testing.assert_array_equal(tau(t), step(t) + sine(t))
    assert not np.allclose(tau(t), step(t)) and not np.allclose(tau(t), sine(t))
    run = study.with_settings(t_end=0.5).emulated_result()
    np.testing.assert_array_equal(run["Sigma2.F"], step(run.time) + sine(run.time))
    assert isinstance(load_study(write_study(tmp_path, lambda s: s)).excitation["Sigma2.F"], Excitation)


def test_theta_scale_multiplies_what_the_system_receives(tmp_path):
    """scale = 1e-3 on tau_s: theta (and distribution, nominal) in ms, the delay artefact gets seconds; the
    emulated system gets scale x nominal; the default scale 1 passes theta unchanged."""
    study = load_study(write_study(tmp_path, lambda s: s.replace(
        "distribution = { kind = \"uniform\", a = 0.0, b = 0.020 }\nnominal = 0.0",
        "distribution = { kind = \"uniform\", a = 0.0, b = 20.0 }\nnominal = 0.0\nscale = 1e-3", 1)))
    assert [p.scale for p in study.theta] == [1.0, 1e-3, 1.0, 1.0]
    assert study.theta[1].target == "chain 'sensor' artefact 1.duration x 0.001"
    assert study.distribution().getMarginal(1).getRange().getUpperBound()[0] == 20.0
    system = study.artefact_system([0.99, 18.0, 0.993, 0.017])
    assert system.chain("sensor").artefacts[1].params == {"duration": 18.0 * 1e-3}
    assert system.chain("sensor").artefacts[0].params == {"factor": 0.99}
    assert system.chain("actuator").artefacts[1].params == {"duration": 0.017}
    component = ThetaParameter("k2", Distribution("uniform", {"a": 90.0, "b": 110.0}), 100.0, "k",
                               component="Sigma2", scale=0.01)
    twin = dataclasses.replace(study, theta=(*study.theta, component))
    assert twin.emulated_system().component("Sigma2").parameters["k"] == 1.0
    assert twin.artefact_system([1, 0, 1, 0, 107.0]).component("Sigma2").parameters["k"] == 1.07
