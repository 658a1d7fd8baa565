"""The diagnosis core: records onto the grid, cut replays that localise a mismatch to one block, calibration
of a withheld effect, and the end-to-end selection (a withheld actuator delay is found; a record with no
effect is not flagged). Records are made here by co-simulating the coupled oscillators with the effect
injected (independently of the diagnosis code)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fmicpem.diagnosis.calibrate import Objective, calibrate
from fmicpem.diagnosis.candidates import artefact_candidates
from fmicpem.diagnosis.effects import Effect, Effects
from fmicpem.diagnosis.engine import Diagnosis
from fmicpem.diagnosis.parallel import Workers
from fmicpem.diagnosis.records import RecordError, denoise, read_record
from fmicpem.diagnosis.replay import Replayer, residuals, scales
from fmicpem.diagnosis.setup import read_setup
from fmicpem.fmu import build_all
from fmicpem.master import CoSimulation
from fmicpem.study import load_study
from fmicpem.study.excitation import make_excitation
from fmicpem.study.fields import StudyError

STUDY = Path(__file__).parents[1] / "models" / "oscillator" / "diagnose.toml"
DELAY = Effect("delay", "chain:actuator", {"duration": 0.015})


@pytest.fixture(scope="module")
def study():
    build_all()
    return load_study(STUDY)


def make_record(study, effects: Effects, path: Path, seed: int, duration: float = 20.0, rms: float = 1.0,
                noise: float = 0.0) -> Path:
    """Co-simulate the nominal system with ``effects`` under a multisine of 0.02-3 Hz and log every channel."""
    setup = read_setup(study)
    system = effects.apply(study.artefact_system(study.nominal))
    settings = dataclasses.replace(study.settings, t_end=duration, record=["Sigma2.v"])
    load = make_excitation("multisine", {"rms": rms, "f0": 0.05, "f1": 3.0, "period": duration, "seed": seed})
    run = CoSimulation(system, settings, {"Sigma2.F": load}).run()
    rng = np.random.default_rng(seed)
    columns = {c: run[s] + noise * run[s].std() * rng.standard_normal(len(run.time))
               for c, s in setup.channels.items()}
    pd.DataFrame({"time": run.time, **columns}).to_csv(path, index=False)
    return path


def channel_file(tmp_path: Path, kinds: list[str]) -> Path:
    """The study's [diagnosis] table with the candidate kinds restricted (keeps the tests fast)."""
    text = STUDY.read_text().split("\n[diagnosis]\n", 1)[1]
    path = tmp_path / "channels.toml"
    path.write_text("[diagnosis]\nkinds = [" + ", ".join(f'"{k}"' for k in kinds) + "]\n" + text)
    return path


def test_record_onto_grid_offsets_rates_gaps_and_errors(tmp_path):
    t = 5.0 + np.arange(0, 2.0001, 0.002)  # 500 Hz, starting at 5 s, onto a 5 ms grid
    frame = pd.DataFrame({"t": t, "u": np.sin(t), "y": np.cos(t), "extra": 0.0})
    frame.loc[100, "y"] = np.nan
    frame.loc[200:203, "u"] = np.nan
    frame.to_csv(tmp_path / "r.csv", index=False)
    rec = read_record(tmp_path / "r.csv", {"u": "a.F", "y": "a.x"}, 5e-3, "t", inputs=["a.F"])
    assert rec.time[0] == 0 and rec.dt == pytest.approx(5e-3) and rec.duration == pytest.approx(2.0)
    assert np.allclose(rec.signals["a.F"], np.sin(rec.time + 5.0), atol=1e-5)  # gap bridged, offset removed
    assert np.isnan(rec.signals["a.x"]).sum() >= 1  # a missing compared sample stays missing
    assert any("shifted" in n for n in rec.notes) and any("extra" in n for n in rec.notes)
    frame.loc[300:320, "u"] = np.nan
    frame.to_csv(tmp_path / "r.csv", index=False)
    with pytest.raises(RecordError, match="input channel 'u'.*gap of 21"):
        read_record(tmp_path / "r.csv", {"u": "a.F", "y": "a.x"}, 5e-3, "t", inputs=["a.F"])
    with pytest.raises(RecordError, match="no column 'z' \\(mapped to a.v\\)"):
        read_record(tmp_path / "r.csv", {"z": "a.v"}, 5e-3, "t")


def test_setup_errors_name_the_field(study, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[diagnosis]\n[diagnosis.channels]\nx = "Nobody.v"\n')
    with pytest.raises(StudyError, match="diagnosis.channels.x: no component 'Nobody'"):
        read_setup(study, bad)


def test_denoise_keeps_the_band_and_removes_noise():
    dt = 5e-3
    t = np.arange(0, 60, dt)
    clean = np.sin(2 * np.pi * 0.5 * t)
    noisy = clean + 0.01 * np.random.default_rng(0).standard_normal(len(t))
    filtered, cutoff = denoise(noisy, dt)
    assert cutoff is not None and 0.5 < cutoff < 20
    assert np.std(filtered - clean) < 0.3 * 0.01  # most of the white noise removed
    assert np.std(filtered - clean) > 0  # and not by returning the clean signal


def test_denoise_on_a_short_record_does_not_take_a_noise_bin_for_its_band():
    """A 6 s record (1200 samples: one Welch segment, whose noise bins scatter as chi-square with 2 degrees of
    freedom) of lines at 0.5 and 2 Hz plus 1 % noise, over 200 noise seeds: the band's top must be the 2 Hz
    line (cut-off 3 x 2 Hz, give or take a bin) every time. With a bar of ten times the floor, a noise bin
    passed in 6 of the 200 and put the cut-off at up to 54 Hz."""
    dt = 5e-3
    t = np.arange(1200) * dt
    clean = np.sin(2 * np.pi * 0.5 * t) + 0.5 * np.sin(2 * np.pi * 2.0 * t + 1)
    cutoffs = [denoise(clean + 0.01 * np.random.default_rng(seed).standard_normal(len(t)), dt)[1]
               for seed in range(200)]
    assert all(c is not None and 5.5 < c < 7.5 for c in cutoffs), sorted(c or 0 for c in cutoffs)[-5:]


def test_cut_replay_localises_a_withheld_actuator_delay(study, tmp_path):
    """Closed loop, the delay spoils every signal; with the logged connections cut only the actuator chain's
    output differs, and adding the true delay makes the replay match the record to rounding."""
    path = make_record(study, Effects([DELAY]), tmp_path / "cal.csv", seed=1)
    setup = read_setup(study)
    rep = Replayer(study, setup)
    rec = read_record(path, setup.channels, study.settings.dt, inputs=rep.inputs)
    sc = scales(rec, rep.compared)
    rms = lambda p, s: float(np.sqrt(np.mean(residuals(rec, p, [s], sc) ** 2)))  # noqa: E731
    closed, cut = rep.closed_loop(rec), rep.cut(rec)
    assert all(rms(closed, s) > 1e-3 for s in rep.compared)
    assert rms(cut, "Sigma2.v_left") > 1e-2
    assert all(rms(cut, s) < 1e-9 for s in rep.compared if s != "Sigma2.v_left")
    fixed = rep.cut(rec, Effects([DELAY]), cut)
    assert all(rms(fixed, s) < 1e-9 for s in rep.compared)


def test_a_chain_can_be_fed_a_chosen_input(study, tmp_path):
    """``Replayer.feed``: the actuator chain fed its own sent log replays as it does from the sending FMU
    (noise-free record: the same to rounding); fed twice that log, its received signal doubles (the nominal
    chain is linear). A signal no cut chain sends, or a series of the wrong length, is refused by name."""
    path = make_record(study, Effects(), tmp_path / "cal.csv", seed=1)
    setup = read_setup(study)
    rep = Replayer(study, setup)
    rec = read_record(path, setup.channels, study.settings.dt, inputs=rep.inputs)
    chain = rep.chain_of("actuator")
    (sent,), (received,) = chain.sent, chain.received
    own = rep.cut(rec)[received]
    rep.feed(rec, sent, rec.signals[sent])
    assert np.max(np.abs(rep.cut(rec)[received] - own)) < 1e-9 * np.max(np.abs(own))
    rep.feed(rec, sent, 2 * rec.signals[sent])
    assert rep.cut(rec)[received] == pytest.approx(2 * own, abs=1e-9 * np.max(np.abs(own)))
    with pytest.raises(ValueError, match="no cut chain sends 'Sigma2.F'"):
        rep.feed(rec, "Sigma2.F", rec.signals[sent])
    with pytest.raises(ValueError, match=f"'{sent}': 3 values for a record of {len(rec.time)} samples"):
        rep.feed(rec, sent, np.zeros(3))


def test_evaluations_on_top_of_fixed_effects_reuse_their_replay_and_give_the_same_numbers(study, tmp_path,
                                                                                          monkeypatch):
    """With the selected effects fixed (:meth:`Objective.fix`), a candidate's evaluation re-runs only what the
    candidate touches: a sensor gain on top of a mass change of Sigma2 and a bias on a logged output does not
    re-run Sigma2's FMU, and its prediction equals the full cut replay's exactly (the output bias is applied
    once, not twice). A candidate on Sigma2's input still re-runs it."""
    path = make_record(study, Effects([DELAY]), tmp_path / "cal.csv", seed=1, duration=10.0)
    objective = _objective(study, path)
    rep = objective.replayer
    output = rep.compared[0]
    fixed = Effects([Effect("parameter", "component:Sigma2", {"m": 1.1}),
                     Effect("bias", f"output:{output}", {"value": 0.3})])
    objective.fix(fixed)
    runs = []
    run_group = rep._run_group

    def counted(system, group, *args):  # noqa: ANN001, ANN002, ANN202
        runs.append(group)
        return run_group(system, group, *args)

    monkeypatch.setattr(rep, "_run_group", counted)
    for extra, reruns in ((Effect("gain", "chain:sensor", {"factor": 1.05}), []),
                          (Effect("bias", f"output:{output}", {"value": -0.1}), []),
                          (Effect("gain", "input:Sigma2.F", {"factor": 0.9}), [["Sigma2"]])):
        runs.clear()
        got = objective.prediction(fixed + [extra])
        assert runs == reruns, extra
        full = rep.cut(objective.record, fixed + [extra])
        assert all(np.array_equal(got[s], full[s]) for s in rep.compared), extra


def test_calibration_recovers_the_delay_with_an_interval(study, tmp_path):
    path = make_record(study, Effects([DELAY]), tmp_path / "cal.csv", seed=1, noise=0.01)
    setup = read_setup(study)
    rep = Replayer(study, setup)
    rec = read_record(path, setup.channels, study.settings.dt, inputs=rep.inputs)
    objective = Objective(rep, rec, scales(rec, rep.compared))
    (candidate,) = artefact_candidates("delay", "chain:actuator", 1.0, 1.0, rec.dt, setup.max_delay)
    fit = calibrate(candidate, objective)
    from fmicpem.diagnosis.calibrate import effective_size, intervals

    iv = intervals(fit, len(fit.residual), effective_size(fit.residual, [len(rec.time)] * len(rep.compared)))
    assert fit.x[0] == pytest.approx(0.015, rel=0.05)  # within 5 % with 1 % noise
    assert iv[0, 0] < fit.x[0] < iv[0, 1] and iv[0, 1] - iv[0, 0] < 0.002
    # the Gauss-Newton interval covers the noise on the compared signals, not the small bias that noise on
    # the driving signals leaves (errors in variables): allow the truth within three half-widths
    assert abs(fit.x[0] - 0.015) < 3 * (iv[0, 1] - iv[0, 0]) / 2


def test_diagnosis_finds_the_delay_and_does_not_flag_a_clean_record(study, tmp_path):
    channels = channel_file(tmp_path, ["gain", "delay", "first_order"])
    cal = make_record(study, Effects([DELAY]), tmp_path / "cal.csv", seed=1, noise=0.01)
    val = make_record(study, Effects([DELAY]), tmp_path / "val.csv", seed=2, rms=1.5, noise=0.01)
    result = Diagnosis(study, cal, [val], channels=channels).run()
    s = result.summary
    assert s["significant"] and len(s["selected"]) == 1
    top = s["selected"][0]
    assert (top["effect"], top["location"]) == ("delay", "chain:actuator")
    assert top["parameters"]["duration"]["value"] == pytest.approx(0.015, rel=0.1)
    assert s["gap_reduction"]["validation"][str(val)] > 0.8
    blocks = sorted(s["localisation"]["blocks"], key=lambda b: -b["rms_over_noise"])
    assert blocks[0]["block"] == "chain actuator" and blocks[0]["verdict"] == "differs"
    assert blocks[0]["rms_over_noise"] > 1.5 * blocks[1]["rms_over_noise"]  # localised to the actuator

    # two worker processes screen and calibrate, in a local pool and in a Dask LocalCluster: the same numbers
    for executor in ("local", "dask-local"):
        twin = Diagnosis(study, cal, [val], channels=channels, workers=2, executor=executor).run().summary
        assert twin["rounds"] == s["rounds"] and twin["gap_reduction"] == s["gap_reduction"], executor

    clean = make_record(study, Effects(), tmp_path / "clean.csv", seed=3, noise=0.01)
    clean_val = make_record(study, Effects(), tmp_path / "clean_val.csv", seed=4, rms=1.5, noise=0.01)
    s = Diagnosis(study, clean, [clean_val], channels=channels).run().summary
    assert not s["significant"] and s["verdict"].startswith("no significant gap")


def _objective(study, path: Path) -> Objective:
    setup = read_setup(study)
    rep = Replayer(study, setup)
    rec = read_record(path, setup.channels, study.settings.dt, inputs=rep.inputs)
    return Objective(rep, rec, scales(rec, rep.compared))


def _suite_loss_record(tmp_path: Path, seed: int, noise: float):
    """The suite's oscillator signal loss (0.5 % per step, rate 10 1/s) with a 60 s calibration record of
    ``seed`` and ``noise``, as ``benchmarks/loss_process_seeds.py`` makes it: (case, study, objective)."""
    from fmicpem.diagnosis import synthetic
    from fmicpem.diagnosis.synthetic.generator import generate_record

    case = dataclasses.replace(synthetic.case("actuator_signal_loss", "oscillator"), seed=seed, duration=60.0,
                               noise=noise)
    study = case.load_study()
    path = generate_record(study, case.effects, tmp_path / "r.csv", excitation=case.calibration.excitation(study),
                           noise=noise, seed=seed, duration=60.0)
    return case, study, _objective(study, path)


def test_signal_loss_events_are_found_and_their_parameters_estimated(study, tmp_path):
    """A withheld loss process on the actuator (0.5 % per 5 ms step, mean 0.1 s): hold events are found on
    the actuator chain only and explain most of its residual. The search misses short losses, so the
    events as found undercount the process; the indirect inference on closed-loop simulated records
    (LossProcess) corrects that: both parameters come out within their 95 % intervals and within 30 %
    (a 30 s record has about 20 detectable losses), and its simulations give the same numbers on 2
    workers as in this process."""
    from fmicpem.diagnosis.loss import LossProcess, signal_loss_fits

    loss = Effect("signal_loss", "chain:actuator", {"probability": 0.005, "rate": 10.0})
    objective = _objective(study, make_record(study, Effects([loss]), tmp_path / "r.csv", seed=1, duration=30,
                                              noise=0.01))
    fits = signal_loss_fits(objective, Effects(), ["chain:actuator", "chain:sensor", "output:Sigma2.v"])
    fit = min(fits, key=lambda f: f.rss)
    assert fit.candidate.location == "chain:actuator", [(f.candidate.location, f.events) for f in fits]
    assert fit.events >= 8 and fit.rss < 0.5 * objective.rss(Effects())
    assert all(f.events <= 2 for f in fits if f is not fit), [(f.candidate.location, f.events) for f in fits]
    assert fit.x[0] < 0.8 * 0.005, fit.x  # as found: losses missed, so fewer per step than the process has
    process = LossProcess(objective, Effects(), fit, seed=0)
    estimate = process.run()
    for name, true in (("probability", 0.005), ("rate", 10.0)):
        value = estimate[name]
        assert value["low"] <= true <= value["high"] and abs(value["value"] / true - 1) < 0.3, (name, value)
    theta = np.log([estimate["probability"]["value"], estimate["rate"]["value"]])
    with Workers(objective, workers=2) as workers:  # the simulations give the same numbers on 2 workers
        twin = LossProcess(objective, Effects(), fit, seed=0, simulate=workers.simulate_losses)
        assert np.array_equal(twin.statistics(theta), process.statistics(theta))


def test_simulated_loss_records_are_searched_with_the_records_threshold(study, tmp_path):
    """LossProcess prices the events of every simulated record with one noise level, the measured record's
    (hold_noise), not with each simulated record's own: that changes from one realisation to the next where
    losses set it, and with each record's own the probability came out low (docs/diagnosis.md, Limits).
    Checked on a record with 1 % noise, whose residual after the found holds is not much quieter than the
    record (so the search is not repeated): the process holds the record's level, and its ratios follow
    the price it holds (a hundred times the price finds fewer of the drawn losses)."""
    from fmicpem.diagnosis.loss import LossProcess, hold_noise, signal_loss_fits

    loss = Effect("signal_loss", "chain:actuator", {"probability": 0.005, "rate": 10.0})
    objective = _objective(study, make_record(study, Effects([loss]), tmp_path / "r.csv", seed=1, duration=30,
                                              noise=0.01))
    (fit,) = signal_loss_fits(objective, Effects(), ["chain:actuator"])
    process = LossProcess(objective, Effects(), fit, seed=0)
    assert not process.quiet and process.events == fit.events
    assert process.noise == hold_noise(objective.record, objective.last_stage("chain:actuator"), objective.scales)
    theta = np.log(fit.x)
    count = np.exp(process.statistics(theta)[0])
    process.noise *= 100
    assert np.exp(process.statistics(theta)[0]) < 0.9 * count, count


def test_a_noise_free_records_losses_are_searched_again_at_the_residuals_noise_level(tmp_path):
    """On a noise-free record the noise level that prices a loss event is the high-frequency content of the
    losses themselves, so the search misses the small ones (38 of the 54 that the suite's 60 s oscillator
    record holds). The residual left by the found holds is far quieter: LossProcess searches the record
    again at its level until it stops falling, and then holds the realisation's events: their probability
    and rate, as from a realisation (loss_parameters), within 3 % of what the record's realisation holds
    (realised_parameters; measured: 54 events, both to every digit), where those found at the record's
    level are 30 % and 23 % low."""
    from fmicpem.diagnosis import synthetic
    from fmicpem.diagnosis.loss import QUIET, LossProcess, hold_noise, loss_parameters, signal_loss_fits

    case, study, objective = _suite_loss_record(tmp_path, seed=0, noise=0.0)  # the suite's own record
    (fit,) = signal_loss_fits(objective, Effects(), ["chain:actuator"])
    process = LossProcess(objective, Effects(), fit, seed=0)
    record_level = hold_noise(objective.record, objective.last_stage("chain:actuator"), objective.scales)
    assert process.quiet and process.noise < QUIET * record_level and process.events > fit.events
    (realised,) = synthetic.realised_parameters(case).values()
    again = loss_parameters(process.events, process.lengths.mean(), len(objective.record.time) - 1, study.settings.dt)
    for name, value, first in zip(("probability", "rate"), again, fit.x):
        assert abs(value / realised[name] - 1) < 0.03, (name, value, first, realised[name])
    assert fit.x[0] < 0.8 * realised["probability"]  # at the record's level the search misses many losses


def test_an_event_counts_as_found_on_a_drawn_loss_where_they_share_a_step():
    """simulate_loss counts only the events found on a drawn loss (one found elsewhere is a loss of the
    measured record that its search missed). on_drawn against a brute-force overlap of the steps covered,
    on 200 random sets of disjoint drawn losses and of found events, and with no loss drawn."""
    from fmicpem.diagnosis.loss import on_drawn

    rng = np.random.default_rng(0)
    for _ in range(200):
        starts = np.sort(rng.choice(np.arange(1, 300), 10, replace=False))
        lengths = np.minimum(np.diff(np.append(starts, 310)), rng.integers(1, 8, 10))  # disjoint
        covered = np.zeros(400, bool)
        for s, n in zip(starts, lengths):
            covered[s:s + n] = True
        found, found_lengths = rng.integers(1, 320, 15), rng.integers(1, 10, 15)
        expected = [covered[s:s + n].any() for s, n in zip(found, found_lengths)]
        assert on_drawn(found, found_lengths, starts, lengths).tolist() == expected
    assert not on_drawn(np.array([5]), np.array([3]), np.zeros(0, int), np.zeros(0, int)).any()


def test_the_loss_process_corrects_the_events_found_by_the_share_found_in_simulated_records(tmp_path):
    """The suite's oscillator signal loss (0.5 % per step, rate 10 1/s) on a 60 s record at 1 % noise with
    seed 13, as ``benchmarks/loss_process_seeds.py --noise 0.01`` makes it. The search finds fewer losses
    than the record holds; LossProcess divides the events found by the share found (in number and in mean
    length) of losses drawn in closed-loop simulated records, at its own estimate. Checked: the fixed point
    is reached (the estimate moves less than LOSS_TOLERANCE at the last step), the estimate is the record's
    events so corrected by the ratios at it, both parameters are within 15 % of the truth (measured +13 %
    and -8 %; the Broyden solve this replaced gave +9 % and -6.5 %, a chord-Newton one -31 % and -36 %) and
    their intervals hold the truth."""
    from fmicpem.diagnosis.loss import LOSS_TOLERANCE, LossProcess, loss_parameters, signal_loss_fits

    _, study, objective = _suite_loss_record(tmp_path, seed=13, noise=0.01)
    (fit,) = signal_loss_fits(objective, Effects(), ["chain:actuator"])
    process = LossProcess(objective, Effects(), fit, seed=13)
    estimate = process.run()
    assert process.mismatch < LOSS_TOLERANCE
    theta = np.log([estimate["probability"]["value"], estimate["rate"]["value"]])
    found, length = np.exp(process.statistics(theta))  # found / drawn, in number and in mean length
    corrected = loss_parameters(process.events / found, process.lengths.mean() / length, len(objective.record.time) - 1,
                                study.settings.dt)
    assert np.allclose(np.log(corrected), theta, atol=LOSS_TOLERANCE), (corrected, np.exp(theta))
    for name, true in (("probability", 0.005), ("rate", 10.0)):
        value = estimate[name]
        assert abs(value["value"] / true - 1) < 0.15 and value["low"] <= true <= value["high"], (name, value)


def test_drift_is_estimated_and_a_clean_record_shows_none(study, tmp_path):
    """A withheld first-order Markov drift of the force sensor (rate 0.2 1/s, std 0.1 N): found on the sensor
    chain with rate and std within their intervals; on a record without it no drift is found anywhere."""
    from fmicpem.diagnosis.drift import drift_fits

    drift = Effect("drift", "chain:sensor", {"rate": 0.2, "std": 0.1})
    objective = _objective(study, make_record(study, Effects([drift]), tmp_path / "d.csv", seed=1, duration=30,
                                              noise=0.01))
    (fit,) = drift_fits(objective, Effects(), ["chain:actuator", "chain:sensor"])
    assert fit.candidate.location == "chain:sensor" and fit.delta_bic < -100
    (r_lo, r_hi), (s_lo, s_hi) = fit.interval
    assert r_lo <= 0.2 <= r_hi and s_lo <= 0.1 <= s_hi
    clean = _objective(study, make_record(study, Effects(), tmp_path / "c.csv", seed=3, duration=30, noise=0.01))
    assert drift_fits(clean, Effects(), ["chain:actuator", "chain:sensor"]) == []


class _TwoComponentChain:
    """A stand-in objective for a replayed two-component chain (``chain:c``, logged ends A.x and A.y): the
    logs are the prediction plus ``offset`` (per component) plus white noise of std ``noise`` (per component,
    also the error scales); the replay does not wander."""

    signals = ["A.x", "A.y"]

    def __init__(self, offset: np.ndarray, noise: np.ndarray, dt: float, seed: int):
        from types import SimpleNamespace

        t = np.arange(len(offset)) * dt
        self.pred = {"A.x": 5 * np.sin(0.3 * t), "A.y": 50 * np.cos(0.2 * t)}
        white = np.random.default_rng(seed).standard_normal(offset.shape) * noise
        logged = {s: self.pred[s] + offset[:, i] + white[:, i] for i, s in enumerate(self.signals)}
        self.record = SimpleNamespace(signals=logged, dt=dt, time=t)
        self.scales, self.mask = dict(zip(self.signals, noise)), None
        self.replayer = SimpleNamespace(wander=lambda record, fixed: {s: np.zeros(len(t)) for s in self.signals})

    def prediction(self, effects: Effects) -> dict:
        return self.pred

    def last_stage(self, location: str) -> list[str]:
        return self.signals if location == "chain:c" else []

    def residuals(self, effects: Effects) -> np.ndarray:
        from fmicpem.diagnosis.effects import apply_chain

        x = np.column_stack([self.pred[s] for s in self.signals])
        y = apply_chain([e.spec() for e in effects.items], x, self.record.dt, 0, "c") if effects.items else x
        return np.concatenate([(y[:, i] - self.record.signals[s]) / self.scales[s]
                               for i, s in enumerate(self.signals)])


def test_a_noise_free_drift_is_estimated_as_its_realisation_holds():
    """Drifts (rate 0.2 1/s, std 0.1, 5 ms steps, 60 s: the oscillator suite's) logged with next to no noise:
    the channel's noise level, the PSD floor of the log, then overstates the noise, and the fit must not take
    the drift's increments for it. Its rate must be within 10 % of the least-squares AR(1) rate of the drawn
    paths themselves (both corrected for the same small-sample bias)."""
    from fmicpem.artefacts import ArtefactSpec
    from fmicpem.diagnosis.effects import apply_chain
    from fmicpem.diagnosis.drift import drift_fits
    from fmicpem.diagnosis.synthetic import drift_estimate

    dt, n, noise = 5e-3, 12001, np.array([1e-9, 1e-9])
    drift = apply_chain([ArtefactSpec("drift", {"rate": 0.2, "std": 0.1})], np.zeros((n, 2)), dt, 7, "truth")
    realised = drift_estimate(drift, dt)["rate"]  # both components
    (fit,) = drift_fits(_TwoComponentChain(drift, noise, dt, seed=6), Effects(), ["chain:c"])
    assert fit.x[0] == pytest.approx(realised, rel=0.10), (fit.x, realised)


def test_a_drift_on_a_two_component_chain_is_estimated_with_one_std_for_both():
    """Independent drifts of both components (rate 0.1 1/s, std 2 in the signal unit, drawn by the drift
    artefact) under white noise of 0.5 and 1.0: the fit on the two-component chain gives rate and std within
    their 95 % intervals and within 25 % of the truth, and its realisation (a two-column profile) follows each
    component's drift (correlation > 0.95). Without the drift nothing is found."""
    from fmicpem.artefacts import ArtefactSpec
    from fmicpem.diagnosis.effects import apply_chain
    from fmicpem.diagnosis.drift import drift_fits

    dt, n, noise = 0.1, 8001, np.array([0.5, 1.0])
    drift = apply_chain([ArtefactSpec("drift", {"rate": 0.1, "std": 2.0})], np.zeros((n, 2)), dt, 5, "truth")
    (fit,) = drift_fits(_TwoComponentChain(drift, noise, dt, seed=6), Effects(), ["chain:c"])
    (r_lo, r_hi), (s_lo, s_hi) = fit.interval
    assert r_lo <= 0.1 <= r_hi and s_lo <= 2.0 <= s_hi, (fit.x, fit.interval)
    assert fit.x[0] == pytest.approx(0.1, rel=0.25) and fit.x[1] == pytest.approx(2.0, rel=0.25)
    (profile,) = fit.realisation.items
    values = np.array(profile.params["values"])
    assert values.shape == (n, 2)
    assert min(np.corrcoef(values[:, i], drift[:, i])[0, 1] for i in range(2)) > 0.95
    assert drift_fits(_TwoComponentChain(np.zeros((n, 2)), noise, dt, seed=6), Effects(), ["chain:c"]) == []
