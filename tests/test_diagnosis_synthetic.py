"""Synthetic measured records with a withheld effect (fmicpem.diagnosis.synthetic) and the scoring of diagnoses.

The generator is checked independently of the diagnosis: reproducibility, equality with the nominal
co-simulation, a delay seen by cross-correlation of two logged channels, where input and output channel effects
act, the noise level. The scoring is checked on hand-made diagnosis summaries. End-to-end diagnoses of these
records take minutes each: tests/test_diagnosis.py runs two short ones, benchmarks/bench_diagnosis.py the suite.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest

from fmicpem.diagnosis.effects import Effect, Effects
from fmicpem.diagnosis.synthetic import (ACTIVE_TRUNCATION, CASES, OSCILLATOR, REALISATION_SEED_OFFSET,
                                         SyntheticError, TARGETS, Variant, case, drift_estimate,
                                         generate_record, realised_parameters, score_case, suite_totals)
from fmicpem.master import CoSimulation
from fmicpem.study import ExcitationSum, load_study, make_excitation

SHORT = 10.0  # record length of the fast tests [s] (2000 steps of 5 ms)


@pytest.fixture(scope="module")
def study():
    return load_study(OSCILLATOR)


@pytest.fixture(scope="module")
def nominal(study, tmp_path_factory):
    path = tmp_path_factory.mktemp("nominal") / "nominal.csv"
    return pd.read_csv(generate_record(study, Effects(), path, noise=0.0, duration=SHORT))


def test_same_seed_gives_the_same_file_and_another_seed_another(study, tmp_path):
    effects = Effects([Effect("delay", "chain:actuator", {"duration": 0.015})])
    a = generate_record(study, effects, tmp_path / "a.csv", noise=0.01, seed=3, duration=SHORT)
    b = generate_record(study, effects, tmp_path / "b.csv", noise=0.01, seed=3, duration=SHORT)
    c = generate_record(study, effects, tmp_path / "c.csv", noise=0.01, seed=4, duration=SHORT)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


def test_record_has_the_time_column_and_every_logged_channel(study, nominal):
    channels = study.diagnosis["channels"]
    assert list(nominal.columns) == [study.diagnosis["time"], *channels]
    np.testing.assert_allclose(nominal["time"], np.arange(int(SHORT / 5e-3) + 1) * 5e-3, rtol=0, atol=1e-12)


def test_noise_free_record_without_effect_equals_the_nominal_simulation(study, nominal):
    settings = dataclasses.replace(study.settings, t_end=SHORT, record=["Sigma2.v"])
    run = CoSimulation(study.artefact_system(study.nominal), settings, study.excitation).run()
    assert run.status == "ok"
    for column, signal in study.diagnosis["channels"].items():
        np.testing.assert_array_equal(nominal[column].to_numpy(), run[signal], err_msg=column)


def _lag(x: np.ndarray, y: np.ndarray, dt: float = 5e-3, largest: float = 0.05) -> float:
    """The shift d [s] that best maps x onto y, y(t) ~ x(t - d) (x linearly interpolated), by least squares
    over a 0.1 ms grid of [-largest, largest]: the cross-correlation peak of these narrowband signals is too
    flat to locate a few-step delay."""
    t = np.arange(len(x)) * dt
    inner = (t > largest) & (t < t[-1] - largest)
    shifts = np.arange(-largest, largest + 1e-12, 1e-4)
    costs = [np.sum((y[inner] - np.interp(t[inner] - d, t, x)) ** 2) for d in shifts]
    return float(shifts[int(np.argmin(costs))])


@pytest.mark.parametrize("duration, noise", [(0.015, 0.0), (0.0125, 0.01)])
def test_actuator_delay_shows_as_a_shift_from_command_to_actuator(study, tmp_path, duration, noise):
    effects = Effects([Effect("delay", "chain:actuator", {"duration": duration})])
    record = pd.read_csv(generate_record(study, effects, tmp_path / "d.csv", noise=noise, seed=5, duration=SHORT))
    lag = _lag(record["velocity_command"].to_numpy(), record["actuator_velocity"].to_numpy())
    assert abs(lag - duration) < 1e-3


def test_nominal_actuator_has_no_shift(nominal):
    assert abs(_lag(nominal["velocity_command"].to_numpy(), nominal["actuator_velocity"].to_numpy())) < 1e-6


def test_input_channel_effect_acts_on_the_fmu_but_not_on_the_logged_excitation(study, nominal, tmp_path):
    effects = Effects([Effect("gain", "input:Sigma2.F", {"factor": 1.2})])
    record = pd.read_csv(generate_record(study, effects, tmp_path / "i.csv", noise=0.0, duration=SHORT))
    np.testing.assert_array_equal(record["force_excitation"], nominal["force_excitation"])
    # the system is linear: the response is that of a 1.2 times larger commanded load
    bigger = pd.read_csv(generate_record(study, Effects(), tmp_path / "b.csv", noise=0.0, duration=SHORT,
                                         excitation=Variant(scale=1.2).excitation(study)))
    for column in ("force_reading", "velocity_command", "actuator_velocity", "velocity_m2"):
        np.testing.assert_allclose(record[column], bigger[column], rtol=1e-9, atol=1e-12, err_msg=column)
        assert not np.allclose(record[column], nominal[column], rtol=1e-3)


def test_a_variant_changes_the_multisine_terms_of_a_sum_of_entries(study):
    """An input excited by a constant plus a multisine (two [[excitation]] entries): the variant re-seeds and
    scales the multisine term and keeps the constant."""
    offset = make_excitation("constant", {"value": 2.0})
    load = make_excitation("multisine", {"rms": 1.0, "f0": 0.1, "f1": 1.0, "period": 10.0, "seed": 1})
    summed = dataclasses.replace(study, excitation={"Sigma2.F": ExcitationSum((offset, load))})
    varied = Variant(seed_offset=3, scale=2.0).excitation(summed)["Sigma2.F"]
    assert varied.terms == (offset, make_excitation("multisine", {**load.params, "seed": 4, "rms": 2.0}))


def test_input_effect_delays_what_the_fmu_receives(study, nominal, tmp_path):
    effects = Effects([Effect("delay", "input:Sigma2.F", {"duration": 0.05})])
    record = pd.read_csv(generate_record(study, effects, tmp_path / "i.csv", noise=0.0, duration=SHORT))
    np.testing.assert_array_equal(record["force_excitation"], nominal["force_excitation"])
    lag = _lag(nominal["velocity_m2"].to_numpy(), record["velocity_m2"].to_numpy(), largest=0.1)
    assert abs(lag - 0.05) < 1e-3


def test_output_channel_effect_changes_only_its_logged_channel(study, nominal, tmp_path):
    effects = Effects([Effect("gain", "output:Sigma2.v", {"factor": 1.1})])
    record = pd.read_csv(generate_record(study, effects, tmp_path / "o.csv", noise=0.0, duration=SHORT))
    np.testing.assert_allclose(record["velocity_m2"], 1.1 * nominal["velocity_m2"], rtol=1e-12, atol=1e-15)
    for column in ("force_excitation", "force_reading", "velocity_command", "actuator_velocity"):
        np.testing.assert_array_equal(record[column], nominal[column], err_msg=column)


def test_noise_is_white_gaussian_at_the_requested_fraction_of_each_channels_rms(study, nominal, tmp_path):
    record = pd.read_csv(generate_record(study, Effects(), tmp_path / "n.csv", noise=0.02, seed=9, duration=SHORT))
    errors = {}
    for column in study.diagnosis["channels"]:
        e = (record[column] - nominal[column]).to_numpy()
        rms = np.sqrt(np.mean(nominal[column].to_numpy() ** 2))
        assert abs(e.std() / rms - 0.02) < 0.02 * 0.05, column  # 2000 samples: std known to ~1.6 %
        assert abs(np.corrcoef(e[1:], e[:-1])[0, 1]) < 0.1, column  # white
        errors[column] = e
    # independent channels
    assert abs(np.corrcoef(errors["velocity_command"], errors["actuator_velocity"])[0, 1]) < 0.1


def test_random_artefacts_are_drawn_from_the_records_realisation_seed(study, tmp_path):
    loss = Effects([Effect("signal_loss", "chain:actuator", {"probability": 0.01, "rate": 10.0})])
    a = pd.read_csv(generate_record(study, loss, tmp_path / "a.csv", noise=0.0, seed=1, duration=SHORT))
    b = pd.read_csv(generate_record(study, loss, tmp_path / "b.csv", noise=0.0, seed=2, duration=SHORT))
    c = pd.read_csv(generate_record(study, loss, tmp_path / "c.csv", noise=0.0, seed=2, duration=SHORT,
                                    realisation_seed=10_001))
    frozen = lambda r: np.mean(np.diff(r["actuator_velocity"].to_numpy()) == 0)  # noqa: E731
    assert 0.02 < frozen(a) < 0.4  # losses happen: the actuator holds its command
    assert not np.array_equal(a["actuator_velocity"], b["actuator_velocity"])
    np.testing.assert_array_equal(a["actuator_velocity"], c["actuator_velocity"])


def test_one_line_errors_name_the_cause(study, tmp_path):
    with pytest.raises(SyntheticError, match="input:Sigma1.F.*not an excited input"):
        generate_record(study, Effects([Effect("gain", "input:Sigma1.F", {"factor": 2.0})]), tmp_path / "x.csv",
                        duration=SHORT)
    broken = dataclasses.replace(study, diagnosis={"time": "time", "channels": {"bad": "Sigma2.nothing"}})
    with pytest.raises(SyntheticError, match="channel 'bad' = 'Sigma2.nothing' is not an output") as info:
        generate_record(broken, Effects(), tmp_path / "y.csv", duration=SHORT)
    assert "\n" not in str(info.value)
    with pytest.raises(SyntheticError, match="channels"):
        generate_record(dataclasses.replace(study, diagnosis={}), Effects(), tmp_path / "z.csv", duration=SHORT)
    with pytest.raises(SyntheticError, match="noise"):
        generate_record(study, Effects(), tmp_path / "w.csv", noise=-1.0, duration=SHORT)


def test_cases_cover_the_issue_on_both_systems():
    kinds = {"delay", "first_order", "second_order", "signal_loss", "gain", "drift", "quantisation"}
    for system in ("oscillator", "active_truncation"):
        mine = [c for c in CASES if c.system == system]
        assert len({c.name for c in mine}) == len(mine)
        assert kinds <= {e.kind for c in mine for e in c.effects.items}
        assert sum(c.null for c in mine) == 1
        assert any(len(c.effects.items) == 2 for c in mine)
        assert len({tuple(e.params) for c in mine for e in c.effects.items if e.kind == "parameter"}) >= 2
        assert all(c.why for c in mine)
        assert all(c.calibration != c.validation for c in mine)


@pytest.mark.parametrize("path", [OSCILLATOR, ACTIVE_TRUNCATION])
def test_every_case_applies_to_its_model(path):
    study = load_study(path)
    system = study.artefact_system(study.nominal)
    signals = set(study.diagnosis["channels"].values())
    for c in CASES:
        if c.study == path:
            c.effects.apply(system)
            for effect in c.effects.at("output") + c.effects.at("input"):
                assert effect.target in signals, (c.name, effect.location)


def test_active_truncation_study_logs_every_channel(tmp_path):
    study = load_study(ACTIVE_TRUNCATION)
    assert study.settings.t_end == 100.0 and study.settings.dt == 0.01
    record = pd.read_csv(generate_record(study, Effects(), tmp_path / "at.csv", noise=0.0, duration=0.5))
    assert list(record.columns) == ["time", *study.diagnosis["channels"]]
    assert len(record) == 51 and np.all(np.isfinite(record.to_numpy()))
    # the force readings are the total truncation force (static ~ MN), the commands are velocities (m/s)
    assert record["force_reading_x"].abs().min() > 1e5 and record["velocity_command_x"].abs().max() < 10
    names = {p["name"] for p in study.diagnosis["parameter"]}
    assert {"Sigma2.youngs_modulus", "Sigma2.drag_coefficient"} <= names


# ------------------------------------------------------------------------------------------- scoring (hand-made)

def _item(kind: str, location: str, **values: float) -> dict:
    return {"effect": kind, "location": location,
            "parameters": {n: {"value": v, "low": None, "high": None} for n, v in values.items()}}


def _summary(*items: dict, validation: float = 0.9, ambiguous: list | None = None) -> dict:
    return {"significant": bool(items), "verdict": "test", "selected": list(items), "candidates": list(items),
            "ambiguous": ambiguous or [],
            "gap_reduction": {"calibration": validation, "validation": {"v.csv": validation}} if items else {}}


DELAY = case("actuator_delay")
STIFF = case("stiffness_mismatch")


def test_score_right_effect_location_and_parameter():
    row = score_case(DELAY, _summary(_item("delay", "chain:actuator", duration=0.0155), validation=0.95),
                     {"validation": 0.98})
    assert row["effect_ok"] and row["location_ok"] and row["ambiguous_ok"]
    assert math.isclose(row["parameter_error"], 0.0005 / 0.015)
    assert row["parameter_ok"] and row["gap_ok"] and math.isclose(row["gap_ratio"], 0.95 / 0.98)
    assert row["null_ok"] is None


def test_score_wrong_kind_at_the_right_place_and_ambiguity():
    wrong = _item("first_order", "chain:actuator", time_constant=0.015)
    row = score_case(DELAY, _summary(wrong), {"validation": 0.98})
    assert row["effect_ok"] is False and row["location_ok"] is True and row["ambiguous_ok"] is False
    assert math.isnan(row["parameter_error"]) and row["parameter_ok"] is False
    said = [{"candidates": ["first_order at chain:actuator", "delay at chain:actuator"], "reason": "..."}]
    assert score_case(DELAY, _summary(wrong, ambiguous=said), {"validation": 0.98})["ambiguous_ok"] is True
    # two effects: the gain found, the delay taken for a lag; the ambiguity must name the delay
    both, gain = case("delay_and_sensor_gain"), _item("gain", "chain:sensor", factor=1.05)
    assert score_case(both, _summary(gain, wrong), {"validation": 0.98})["ambiguous_ok"] is False
    row = score_case(both, _summary(gain, wrong, ambiguous=said), {"validation": 0.98})
    assert row["ambiguous_ok"] is True and row["effect_ok"] is False and row["location_ok"] is True


def test_score_parameter_error_is_relative_to_the_deviation_and_tolerance_depends_on_noise():
    fit = _summary(_item("parameter", "component:Sigma2", k=1.07))
    quiet = score_case(dataclasses.replace(STIFF, noise=0.0), fit, {"validation": 0.9})
    noisy = score_case(dataclasses.replace(STIFF, noise=0.01), fit, {"validation": 0.9})
    assert math.isclose(quiet["parameter_error"], 0.01 / 0.08)  # nominal k = 1.0, true 1.08
    assert quiet["parameter_ok"] is False and noisy["parameter_ok"] is True
    # the right place but the wrong parameter (damping for a stiffness change) is the wrong effect
    damping = score_case(STIFF, _summary(_item("parameter", "component:Sigma2", c=0.03)), {"validation": 0.9})
    assert damping["effect_ok"] is False and damping["location_ok"] is True
    prefixed = score_case(STIFF, _summary(_item("parameter", "component:Sigma2", **{"Sigma2.k": 1.08})),
                          {"validation": 0.9})
    assert prefixed["effect_ok"] and prefixed["parameter_error"] == 0.0


def test_score_interval_ok_says_whether_the_reported_intervals_hold_the_true_parameters():
    # the delay case's true duration is 15 ms; a parameter is held when low <= 0.015 <= high
    def delay(low, high, location="chain:actuator"):  # noqa: ANN001, ANN202
        return {"effect": "delay", "location": location,
                "parameters": {"duration": {"value": 0.0155, "low": low, "high": high}}}

    def held(c, *items):  # noqa: ANN001, ANN202
        return score_case(c, _summary(*items), {"validation": 0.9})["interval_ok"]

    assert held(DELAY, delay(0.014, 0.016)) is True
    assert held(DELAY, delay(0.0151, 0.016)) is False
    assert held(DELAY, delay(None, None)) is None  # reported without an interval
    assert held(DELAY, delay(0.014, 0.016, "chain:sensor")) is None  # not found
    gain = {"effect": "gain", "location": "chain:sensor",
            "parameters": {"factor": {"value": 1.05, "low": 1.049, "high": 1.051}}}
    combined = case("delay_and_sensor_gain")  # gain 1.05 and the delay: both must be held
    assert held(combined, gain, delay(0.014, 0.016)) is True
    assert held(combined, dict(gain, parameters={"factor": {"value": 1.06, "low": 1.055, "high": 1.065}}),
                delay(0.014, 0.016)) is False
    assert held(case("null"), gain) is None  # a null case has nothing to hold


def test_score_parameter_error_uses_the_fmu_default_when_the_system_file_sets_none():
    stiff = case("axial_stiffness_mismatch", "active_truncation")  # E: 8.513e9 (FMU default) -> 1.0216e10
    row = score_case(stiff, _summary(_item("parameter", "component:Sigma2", youngs_modulus=1.0e10)),
                     {"validation": 0.9})
    assert math.isclose(row["parameter_error"], 0.0216e10 / (1.0216e10 - 8.513e9))


def test_score_combined_case_in_any_order_and_missing_effect():
    combined = case("delay_and_sensor_gain")
    both = _summary(_item("gain", "chain:sensor", factor=1.05), _item("delay", "chain:actuator", duration=0.015))
    row = score_case(combined, both, {"validation": 0.9})
    assert row["effect_ok"] and row["location_ok"] and row["parameter_error"] < 1e-12
    one = score_case(combined, _summary(_item("delay", "chain:actuator", duration=0.015)), {"validation": 0.9})
    assert one["effect_ok"] is False and math.isnan(one["parameter_error"])


def test_score_gap_against_the_true_effect():
    fit = _item("delay", "chain:actuator", duration=0.015)
    assert score_case(DELAY, _summary(fit, validation=0.70), {"validation": 0.9})["gap_ok"] is False
    assert score_case(DELAY, _summary(fit, validation=0.75), {"validation": 0.9})["gap_ok"] is True
    # a true effect that does not reduce the gap (a random realisation): the diagnosis must not do worse
    assert score_case(DELAY, _summary(fit, validation=-0.1), {"validation": -0.2})["gap_ok"] is True
    assert score_case(DELAY, _summary(fit, validation=-0.3), {"validation": -0.2})["gap_ok"] is False
    nothing = score_case(DELAY, _summary(), {"validation": 0.9})
    assert nothing["effect_ok"] is False and nothing["gap_reduction"] == 0.0 and nothing["gap_ok"] is False


def test_score_null_case():
    null = case("null")
    assert score_case(null, _summary(), {"validation": 0.0})["null_ok"] is True
    flagged = score_case(null, _summary(_item("bias", "chain:sensor", value=0.01)), {"validation": 0.0})
    assert flagged["null_ok"] is False and flagged["effect_ok"] is None


def test_realised_drift_is_the_one_the_record_got(study):
    # the master's own realisation: the sensor chain (unit gain, zero delay) adds only the drift, so the logged
    # reading minus the force it was sent is the drawn path; its lag-1 estimate must be realised_parameters'
    drift = dataclasses.replace(case("sensor_drift"), duration=SHORT)
    settings = dataclasses.replace(study.settings, t_end=SHORT, seed=REALISATION_SEED_OFFSET + drift.seed)
    run = CoSimulation(drift.effects.apply(study.artefact_system(study.nominal)), settings, study.excitation).run()
    d = run["Sigma1.F"] - run["Sigma2.f_left"]
    expected = drift_estimate(np.asarray(d), study.settings.dt)
    found = realised_parameters(drift)[("drift", "chain:sensor")]
    assert math.isclose(found["rate"], expected["rate"], rel_tol=1e-9) and math.isclose(found["std"], expected["std"])
    assert abs(found["rate"] / 0.2 - 1) > 0.2  # 2 correlation times in 10 s: far from the drawing rate


@pytest.mark.parametrize("rate, duration, components", [(0.2, 60.0, 1), (0.1, 100.0, 2)])
def test_the_drift_rate_estimate_is_unbiased_over_realisations(rate, duration, components):
    # 1000 realisations of the suite's drifts (the oscillators': 0.2 1/s over 60 s; active truncation's: 0.1 1/s,
    # two components with one rate, over 100 s), drawn by the drift artefact on 50 ms steps: drift_estimate's
    # rates, less the small-sample bias 2 / (T m) (0.033 and 0.010 1/s, 17 % and 10 %), average to the rate
    # that drew them within 3 % (the mean's standard error is 1.5 % and 1.1 %)
    from fmicpem.artefacts import ArtefactChain, ArtefactSpec

    dt, n, draws = 0.05, int(duration / 0.05), 1000
    chain = ArtefactChain.from_specs([ArtefactSpec("drift", {"rate": rate, "std": 0.1})])
    chain.reset(dt, n, 11, "spread", width=draws * components)
    paths = chain.run(np.zeros((n + 1, draws * components)))
    rates = [drift_estimate(paths[:, i * components:(i + 1) * components], dt)["rate"] for i in range(draws)]
    assert abs(np.mean(rates) / rate - 1) < 0.03, np.mean(rates)


@pytest.mark.parametrize("name", ["sensor_drift", "actuator_signal_loss"])
def test_realised_parameters_approach_the_drawing_ones_over_a_long_realisation(name):
    # 12000 s: 2400 correlation times of the drift (standard error of the rate sqrt(2 / (rate T)) = 2.9 %), about
    # 12000 losses; so both estimators must land within 10 % of the parameters that drew the realisation
    long = dataclasses.replace(case(name), duration=12000.0)
    (key, found), = realised_parameters(long).items()
    assert key == (long.effects.items[0].kind, long.effects.items[0].location)
    for parameter, true in long.effects.items[0].params.items():
        assert abs(found[parameter] / true - 1) < 0.10, (parameter, found[parameter], true)


def test_score_realised_error_is_reported_beside_the_parameter_error_which_decides():
    drift = dataclasses.replace(case("sensor_drift"), noise=0.01)  # drawn with rate 0.2 1/s, std 0.1 N
    fit = _summary(_item("drift", "chain:sensor", rate=0.244, std=0.095))
    row = score_case(drift, fit, {"validation": 0.9}, {("drift", "chain:sensor"): {"rate": 0.213, "std": 0.0957}})
    assert math.isclose(row["parameter_error"], 0.044 / 0.2) and row["parameter_ok"] is False
    assert math.isclose(row["realised_error"], 0.031 / 0.213)
    assert math.isclose(score_case(drift, fit, {"validation": 0.9})["realised_error"], row["parameter_error"])


def test_suite_totals_against_the_targets():
    good = _summary(_item("delay", "chain:actuator", duration=0.015))
    rows = [score_case(dataclasses.replace(DELAY, noise=n), good, {"validation": 0.9}) for n in (0.0, 0.01)]
    rows += [score_case(dataclasses.replace(case("null"), noise=n), _summary(), {"validation": 0}) for n in (0.0, 0.01)]
    totals = suite_totals(pd.DataFrame(rows)).set_index("noise")
    assert bool(totals.loc["all", "targets_met"]) and totals.loc["all", "effect_ok"] == 1.0
    rows.append(score_case(dataclasses.replace(STIFF, noise=0.01), _summary(_item("parameter", "component:Sigma2",
                                                                                  c=0.03)), {"validation": 0.9}))
    totals = suite_totals(pd.DataFrame(rows)).set_index("noise")
    assert math.isclose(totals.loc[0.01, "effect_ok"], 0.5) and not totals.loc[0.01, "targets_met"]
    assert bool(totals.loc[0.0, "targets_met"]) and not totals.loc["all", "targets_met"]
    assert set(TARGETS) <= set(totals.columns)
    # interval_ok is counted where a diagnosis reported intervals (none of these did), and decides no target
    assert math.isnan(totals.loc["all", "interval_ok"])
    held = dict(good, selected=[{"effect": "delay", "location": "chain:actuator",
                                 "parameters": {"duration": {"value": 0.0155, "low": 0.0152, "high": 0.016}}}])
    rows.append(score_case(dataclasses.replace(DELAY, noise=0.0), held, {"validation": 0.9}))
    totals = suite_totals(pd.DataFrame(rows)).set_index("noise")
    assert totals.loc[0.0, "interval_ok"] == 0.0 and bool(totals.loc[0.0, "targets_met"])


def test_a_kept_suite_resumes_without_rediagnosing(tmp_path, monkeypatch):
    """run_suite with a folder keeps each case's diagnosis and scored row at once; a rerun reads the scored
    case back (no diagnosis, no records), and a case with only its diagnosis kept is scored again without
    being rediagnosed, to the same row. The diagnosis is a stand-in here (the real one takes minutes); the
    records and the true effect's gap are computed (10 s records)."""
    import fmicpem.diagnosis.engine as engine
    from fmicpem.diagnosis.synthetic import run_suite

    calls = []

    def stand_in(study, measured, validate, workers=1):
        calls.append(measured)
        return _summary(_item("delay", "chain:actuator", duration=0.0155), validation=0.95)

    monkeypatch.setattr(engine, "diagnose", stand_in)
    short = [dataclasses.replace(DELAY, duration=SHORT)]
    first = run_suite(short, [0.01], folder=tmp_path)
    assert len(calls) == 1 and first.loc[0, "effect_ok"] and first.loc[0, "wall_time"] >= 0.0
    stem = short[0].stem(0.01)
    assert {p.name for p in tmp_path.iterdir()} == {f"{stem}_{part}" for part in (
        "calibration.csv", "validation.csv", "diagnosis.json", "score.json")}

    def refuse(*args, **kwargs):
        raise AssertionError("a kept case was rediagnosed")

    monkeypatch.setattr(engine, "diagnose", refuse)
    said = []
    again = run_suite(short, [0.01], folder=tmp_path, progress=said.append)
    assert "scored before" in said[0]
    pd.testing.assert_frame_equal(again, first)
    (tmp_path / f"{stem}_score.json").unlink()
    rescored = run_suite(short, [0.01], folder=tmp_path)
    assert math.isnan(rescored.loc[0, "wall_time"])
    columns = [c for c in first.columns if c != "wall_time"]
    pd.testing.assert_frame_equal(rescored[columns], first[columns])
