"""Checks shared by the project's FMUs: FMI conformance, rollback, serialisation, input ramps, bad input."""

import ctypes

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from fmicpem.fmu import fmu_path
from fmicpem.fmu.instance import FMUError, FMUInstance

MODELS = ["Oscillator", "CableSegment"]
# inputs driven in the rollback and ramp tests, with a ramp slope each [unit/s]
DRIVE = {"Oscillator": {"F": 0.7, "v_left": -0.3}, "CableSegment": {"fx_top": 2e5, "fz_top": -1e5, "vx_bottom": 0.2}}
OUTPUTS = {"Oscillator": ["x", "v", "f_left"], "CableSegment": ["vx_top", "vz_top", "fx_bottom", "fz_bottom"]}


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validation_and_capabilities(model):
    """fmpy's model-description validation passes; the capabilities the master relies on are declared;
    every variable has a description and every Real a unit."""
    path = str(fmu_path(model))
    assert validate_fmu(path) == []
    md = fmpy.read_model_description(path)
    cs = md.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and cs.canInterpolateInputs
    assert cs.canHandleVariableCommunicationStepSize
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit, v.name


@pytest.mark.parametrize("model", MODELS)
def test_plain_fmpy_simulate(model):
    """The FMU runs in fmpy's own master with default settings and stays at rest when nothing drives it
    (oscillator at rest, cable in its static equilibrium)."""
    result = fmpy.simulate_fmu(str(fmu_path(model)), stop_time=2.0, output_interval=0.01)
    first = OUTPUTS[model][0]
    assert len(result) == 201
    assert np.all(np.isfinite(result[first]))
    assert np.max(np.abs(result[OUTPUTS[model][1]])) < 1e-9


def _drive(inst: FMUInstance, model: str, t: float) -> None:
    fmu = inst.fmu
    for name, slope in DRIVE[model].items():
        vr = inst.variable(name).valueReference
        fmu.setReal([vr], [slope * t])
        fmu.setRealInputDerivatives([vr], [1], [slope])


def _outputs(inst: FMUInstance, model: str) -> list[float]:
    return inst.fmu.getReal([inst.variable(n).valueReference for n in OUTPUTS[model]])


@pytest.mark.parametrize("model", MODELS)
def test_rollback_is_bitwise_and_serialised_state_round_trips(model):
    """get state, step, set state, step again: bitwise-identical outputs; a serialised state restored into
    a second, fresh instance continues bitwise identically."""
    dt = 0.01
    with FMUInstance(fmu_path(model), "a") as a, FMUInstance(fmu_path(model), "b") as b:
        for n in range(20):
            _drive(a, model, n * dt)
            a.do_step(dt)
        state = a.fmu.getFMUstate()
        blob = a.fmu.serializeFMUstate(state)
        t_saved = a.time
        runs = []
        for _ in range(2):
            a.fmu.setFMUstate(state)
            a.time = t_saved
            for n in range(20, 35):
                _drive(a, model, n * dt)
                a.do_step(dt)
            runs.append(_outputs(a, model))
        assert runs[0] == runs[1]  # bitwise
        restored = b.fmu.deSerializeFMUstate(blob)
        b.fmu.setFMUstate(restored)
        b.time = t_saved
        for n in range(20, 35):
            _drive(b, model, n * dt)
            b.do_step(dt)
        assert _outputs(b, model) == runs[0]
        assert np.any(np.array(runs[0]) != 0.0)  # the drive really moved the substructure
        a.fmu.freeFMUstate(state)
        b.fmu.freeFMUstate(restored)


@pytest.mark.parametrize("model", MODELS)
def test_ramped_input_over_one_step_equals_many_small_steps(model):
    """One communication step with first-order input derivatives equals 10 steps of a tenth, each given the
    ramp's value and slope at its start (same internal sub-steps, so equal to round-off)."""
    big, small = 0.05, 0.005
    params = {"max_internal_step": small}
    with FMUInstance(fmu_path(model), "one", params) as one, FMUInstance(fmu_path(model), "many", params) as many:
        _drive(one, model, 0.0)
        one.do_step(big)
        for n in range(10):
            _drive(many, model, n * small)
            many.do_step(small)
        a, b = np.array(_outputs(one, model)), np.array(_outputs(many, model))
        scale = np.maximum(np.abs(b), 1e-12)
        assert np.all(np.abs(a - b) <= 1e-9 * scale + 1e-12), (a, b)
        # and holding the input (no derivative) gives a clearly different answer: the ramp is used
        with FMUInstance(fmu_path(model), "held", params) as held:
            for name, slope in DRIVE[model].items():
                held.set(name, 0.0)
            held.do_step(big)
            assert not np.allclose(np.array(_outputs(held, model)), b, rtol=1e-6, atol=1e-12)


BAD = [
    ("Oscillator", {"m": -1.0}, "m = -1"),
    ("Oscillator", {"max_internal_step": 0.0}, "max_internal_step"),
    ("Oscillator", {"c": float("nan")}, "c = nan"),
    ("CableSegment", {"n_elements": 0}, "n_elements = 0"),
    ("CableSegment", {"mass_per_length": -44.7}, "mass_per_length = -44.7"),
    ("CableSegment", {"top_tension": 1e5}, "top_tension = 100000 cannot hold the line"),
    ("CableSegment", {"static_max_iterations": 1}, "did not converge"),
    ("CableSegment", {"diameter": 0.0}, "diameter = 0"),
]


@pytest.mark.parametrize("model,params,expected", BAD)
def test_bad_parameters_fail_initialisation_with_a_named_message(model, params, expected):
    """Out-of-range parameters make initialisation fail with an FMI error status and a log message naming
    the parameter and its value (no crash, no NaN outputs)."""
    with pytest.raises(FMUError) as info:
        FMUInstance(fmu_path(model), "bad", params)
    message = str(info.value)
    assert expected in message and "exitInitializationMode" in message
    assert "\n" not in message


def test_bad_parameter_through_plain_fmpy_is_an_exception_not_a_crash():
    """The same refusal seen by an unrelated master (fmpy.simulate_fmu): an exception, not a crash."""
    with pytest.raises(Exception):
        fmpy.simulate_fmu(str(fmu_path("CableSegment")), stop_time=0.1, start_values={"n_elements": 0})


def test_rollback_to_a_state_of_another_configuration_is_refused():
    """A state from a cable with another number of elements is refused with an error, not applied."""
    with FMUInstance(fmu_path("CableSegment"), "a", {"n_elements": 10}) as a, \
            FMUInstance(fmu_path("CableSegment"), "b", {"n_elements": 20}) as b:
        state = a.fmu.getFMUstate()
        with pytest.raises(Exception):
            b.fmu.setFMUstate(state)
        a.fmu.freeFMUstate(state)


def test_parameters_cannot_change_after_initialisation():
    """Parameters are fixed once initialised (the FMU's derived matrices would otherwise be stale)."""
    with FMUInstance(fmu_path("CableSegment"), "a") as a:
        with pytest.raises(FMUError, match="top_tension cannot be set now"):
            a.set("top_tension", 1e6)


def test_step_from_a_wrong_time_is_refused():
    """doStep with a communication point other than the FMU's time is an error (a master must roll back)."""
    with FMUInstance(fmu_path("Oscillator"), "a") as a:
        status = a.fmu.dll.fmi2DoStep(a.fmu.component, ctypes.c_double(1.0), ctypes.c_double(0.1), 1)
        assert status == 3  # fmi2Error
        assert "differs from the FMU time" in a.messages[-1][1]


@pytest.mark.parametrize("model", MODELS)
def test_variable_communication_step_sizes(model):
    """Steps of 10 ms + 20 ms + 5 ms + 15 ms give the same state as six steps of 5 ms (same internal
    sub-steps of 5 ms, inputs held), to round-off: the FMU handles variable communication step sizes."""
    params = {"max_internal_step": 0.005}
    with FMUInstance(fmu_path(model), "var", params) as var, FMUInstance(fmu_path(model), "uni", params) as uni:
        for inst in (var, uni):
            for name, slope in DRIVE[model].items():
                inst.set(name, slope)
        for h in (0.01, 0.02, 0.005, 0.015):
            var.do_step(h)
        for _ in range(10):
            uni.do_step(0.005)
        a, b = np.array(_outputs(var, model)), np.array(_outputs(uni, model))
        assert var.time == pytest.approx(0.05) and np.any(b != 0)
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
