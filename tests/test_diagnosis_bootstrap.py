"""The parametric bootstrap (:mod:`fmicpem.diagnosis.bootstrap`): its spread and bias of a fitted parameter
are checked against the scatter and mean of the estimates over independently generated noisy records (crude
Monte Carlo), its draws against their seed and the number of workers, and its linearised closed-loop
predictions against closed-loop runs at the drawn parameters."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fmicpem.diagnosis import bootstrap, synthetic
from fmicpem.diagnosis.bootstrap import (STREAM, NoiseBootstrap, NoiseDraws, Variants, draw_deviation, draw_predictions,
                                        simulate, simulated_record)
from fmicpem.diagnosis.calibrate import Objective, calibrate, effective_size, intervals
from fmicpem.diagnosis.candidates import library
from fmicpem.diagnosis.effects import Effect, Effects
from fmicpem.diagnosis.parallel import Workers
from fmicpem.diagnosis.records import read_record
from fmicpem.diagnosis.replay import Replayer, error_scales, residuals
from fmicpem.diagnosis.setup import read_setup
from fmicpem.fmu import build_all
from fmicpem.study import load_study

TRUE_K = 1.08  # the oscillators' stiffness mismatch case: Sigma2.k 8 % above nominal
STIFFNESS = Effects([Effect("parameter", "component:Sigma2", {"k": TRUE_K})])
DURATION = 20.0  # s; 1 % noise on every channel


@pytest.fixture(scope="module")
def setting(tmp_path_factory):
    """(replayer, objective-maker); the objective of seed s is the engine's (error scales) on a record of
    the stiffness case, its excitation fixed and its measurement noise drawn from seed s."""
    build_all()
    case = synthetic.case("stiffness_mismatch", "oscillator")
    study = load_study(case.study)
    setup = read_setup(study)
    rep = Replayer(study, setup)
    folder = tmp_path_factory.mktemp("bootstrap")

    def objective(seed: int) -> Objective:
        path = synthetic.generate_record(study, STIFFNESS, folder / f"record_{seed}.csv", noise=0.01,
                                         excitation=case.calibration.excitation(study), seed=seed, duration=DURATION)
        record = read_record(path, setup.channels, study.settings.dt, inputs=rep.inputs)
        return Objective(rep, record, error_scales(rep, record))

    return rep, objective


@pytest.fixture(scope="module")
def fitted(setting):
    rep, objective = setting
    o = objective(0)
    (candidate,) = [c for c in library(rep, o.record).candidates
                    if c.kind == "parameter" and c.location == "component:Sigma2" and list(c.names) == ["k"]]
    return o, calibrate(candidate, o)


def test_the_spread_matches_the_scatter_of_the_fit_over_noise_seeds(setting, fitted):
    """30 more records, each with its own measurement noise, give 30 estimates of k (one Gauss-Newton step from
    the truth with the fit's Jacobian: the least-squares estimate to first order). The bootstrap, run on the
    first record alone, must give their scatter within a factor of 1.6 (its standard error is about 13 % from
    30 seeds, 10 % from 50 draws). The least-squares interval's standard deviation is a quarter of it (noise on
    the inputs, correlated through the model, which a lag-1 effective size does not see): the reason for the
    bootstrap, and what it would give if it left the inputs' noise out. The estimates have no bias to speak of,
    and the bootstrap's bias must be as small (within three of its standard errors, spread / sqrt(50))."""
    _, objective = setting
    o, fit = fitted
    assert fit.x[0] == pytest.approx(TRUE_K, abs=0.002)
    draws = NoiseBootstrap(o, [fit], fit.effects, seed=7).run()
    spread = draws.spread(0)
    assert spread.shape == (1,) and draws.used == 50
    assert abs(draws.bias[0][0]) < 3 * spread[0] / np.sqrt(draws.used), (draws.bias[0], spread)
    pinv = np.linalg.pinv(fit.jac)
    estimates = np.array([TRUE_K - (pinv @ objective(seed).residuals(STIFFNESS))[0] for seed in range(1, 31)])
    scatter = estimates.std(ddof=1)
    assert abs(estimates.mean() - TRUE_K) < 3 * scatter / np.sqrt(len(estimates))  # no bias to speak of
    assert 1 / 1.6 < spread[0] / scatter < 1.6, (spread[0], scatter)
    lengths = [len(o.record.time)] * len(o.replayer.compared)
    low, high = intervals(fit, len(fit.residual), effective_size(fit.residual, lengths))[0]
    assert (high - low) / 2 / 1.96 < 0.4 * scatter
    widened = intervals(fit, len(fit.residual), effective_size(fit.residual, lengths), at_least=spread)[0]
    assert widened[1] - widened[0] == pytest.approx(2 * 1.96 * spread[0], rel=1e-4)  # z(97.5 %) = 1.95996


def test_draws_follow_their_seed_not_the_workers(fitted):
    o, fit = fitted
    simulated = simulate(o.replayer, o.record, fit.effects)
    variants = Variants.of([fit], fit.effects)
    local = [draw_deviation(o, variants, simulated, 7, b) for b in range(3)]
    with Workers(o, workers=2) as workers:
        pooled = workers.draw_deviations(variants, simulated, 7, 3)
    assert all(np.array_equal(a, b) for a, b in zip(local, pooled))
    assert not np.array_equal(local[0], local[1])  # each draw its own noise
    assert not np.array_equal(local[0], draw_deviation(o, variants, simulated, 8, 0))  # and each seed


def test_the_simulated_record_is_the_fitted_models_own(fitted):
    """Without noise, the cut replay of the record the closed loop makes with the fitted effects reproduces
    it: the residual is nil to rounding (1e-9 of the signals' scale), so a draw's residual is its noise and
    the pipeline's own error, and a noise-free draw's deviation is nil (1e-9 of k). Missing samples stay
    missing."""
    o, fit = fitted
    simulated = simulate(o.replayer, o.record, fit.effects)
    assert set(simulated.signals) == set(o.record.signals)
    assert all(level > 0 for level in simulated.levels.values())
    quiet = dataclasses.replace(simulated, levels={s: 0.0 for s in simulated.levels})
    record = simulated_record(o.record, quiet, np.random.default_rng(7))
    rep = o.replayer
    assert np.max(np.abs(residuals(record, rep.cut(record, fit.effects), rep.compared, o.scales))) < 1e-9
    assert abs(draw_deviation(o, Variants.of([fit], fit.effects), quiet, 7, 0)[0]) < 1e-9 * fit.x[0]
    measured = o.record.signals[o.replayer.compared[0]]
    gappy = dataclasses.replace(o.record, signals=dict(o.record.signals, **{o.replayer.compared[0]: np.where(
        np.arange(len(measured)) % 100 == 0, np.nan, measured)}))
    hole = simulate(o.replayer, gappy, fit.effects).signals[o.replayer.compared[0]]
    assert np.isnan(hole[::100]).all() and np.isfinite(hole[1::100]).all()


def test_a_draws_step_is_the_full_refit_of_its_record(fitted):
    """Each draw's deviation is two Gauss-Newton steps, each with the draw's own Jacobian where it starts. On
    four draws it must give the full least-squares refit of the draw's record (the fit's own calibration,
    started afresh) to 1 % of how far the refit moves k from the fit (measured: 0.06-0.42 %; one step:
    0.13-0.45 %, the move is small enough here). A step with the measured record's Jacobian missed draw 3 by
    5.3 % (its drivers' noise is not the record's). The variants move k by 1e-3 of its range (forward)."""
    o, fit = fitted
    simulated = simulate(o.replayer, o.record, fit.effects)
    variants = Variants.of([fit], fit.effects)
    width = fit.candidate.upper[0] - fit.candidate.lower[0]
    start, effects, steps = variants.at(np.zeros(1))
    assert steps == pytest.approx([1e-3 * width]) and len(effects) == 2 and start == pytest.approx([0.0])
    for b in range(4):
        record = simulated_record(o.record, simulated, np.random.default_rng([7, STREAM, b]))
        refit = calibrate(fit.candidate, Objective(o.replayer, record, o.scales))
        deviation = draw_deviation(o, variants, simulated, 7, b)
        moved = refit.x[0] - fit.x[0]
        assert abs(moved) > 0
        assert abs(fit.x[0] + deviation[0] - refit.x[0]) < 0.01 * abs(moved), (b, deviation, moved)


def test_a_fit_that_is_not_smooth_takes_one_step_per_draw(fitted, monkeypatch):
    """A quantiser's cost jumps with its resolution, so the finite differences straddle its jumps and a second
    step from them wanders (on the oscillators' quantiser full refits scatter 1.3e-4, one step spreads
    2.0e-4, two 3.5e-4). A fit marked not smooth must get exactly the one-step deviation whatever
    ``NEWTON_STEPS`` is; the same fit marked smooth gets two steps, which differ from one (here slightly:
    the stiffness's cost is nearly quadratic in k)."""
    o, fit = fitted
    rough = dataclasses.replace(fit, candidate=dataclasses.replace(fit.candidate, smooth=False))
    simulated = simulate(o.replayer, o.record, fit.effects)
    two = draw_deviation(o, Variants.of([rough], fit.effects), simulated, 7, 0)
    smooth_two = draw_deviation(o, Variants.of([fit], fit.effects), simulated, 7, 0)
    monkeypatch.setattr(bootstrap, "NEWTON_STEPS", 1)
    one = draw_deviation(o, Variants.of([fit], fit.effects), simulated, 7, 0)
    assert np.array_equal(two, one)
    assert not np.array_equal(smooth_two, one)


def test_linearised_closed_loop_predictions_match_runs_at_the_drawn_parameters(setting, fitted):
    """The gap reduction's interval uses the closed loop linearised in the parameters by a secant one spread
    long; at three draws it must agree with closed-loop runs at the drawn k to 2 % of how far those runs move
    from the fitted one."""
    rep, _ = setting
    o, fit = fitted
    draws = NoiseBootstrap(o, [fit], fit.effects, seed=7, draws=3).run()
    after = rep.closed_loop(o.record, fit.effects)
    for b, linear in enumerate(draw_predictions(rep, o.record, fit.effects, after, draws)):
        k = fit.x[0] - draws.deviations[0][b, 0]
        run = rep.closed_loop(o.record, Effects([Effect("parameter", "component:Sigma2", {"k": k})]))
        for s in rep.compared:
            moved = np.linalg.norm(run[s] - after[s])
            assert moved > 0
            assert np.linalg.norm(linear[s] - run[s]) < 0.02 * moved, (b, s)


def test_a_fit_without_a_jacobian_is_not_spread(fitted):
    o, fit = fitted
    bare = dataclasses.replace(fit, jac=None)
    draws = NoiseBootstrap(o, [bare], fit.effects, seed=7).run()
    assert draws.used == 0 and draws.spread(0) is None
    with pytest.raises(ValueError, match="at least 2"):
        NoiseBootstrap(o, [fit], fit.effects, seed=7, draws=1)


def test_a_closed_loop_that_does_not_run_through_gives_no_draws(fitted):
    """The fitted model's own record cannot be made when its closed loop diverges (a negative stiffness):
    no draws, no spread and no bias (the engine then says so in the record's notes)."""
    o, fit = fitted
    diverging = Effects([Effect("parameter", "component:Sigma2", {"k": -1e3})])
    assert simulate(o.replayer, o.record, diverging) is None
    draws = NoiseBootstrap(o, [fit], diverging, seed=7).run()
    assert draws.used == 0 and draws.spread(0) is None and draws.bias[0] is None


def test_a_secant_steps_away_from_the_upper_bound_and_a_missing_effect_is_named(fitted):
    from fmicpem.diagnosis.bootstrap import _moved, _swap

    _, fit = fitted
    at_top = dataclasses.replace(fit, x=np.array(fit.candidate.upper, dtype=float))
    moved, step = _moved(at_top, 0, 0.01)
    assert step == -0.01 and moved.x[0] == pytest.approx(fit.candidate.upper[0] - 0.01)
    moved, step = _moved(fit, 0, 0.01)
    assert step == 0.01 and moved.x[0] == pytest.approx(fit.x[0] + 0.01) and fit.x[0] != moved.x[0]
    other = Effects([Effect("gain", "chain:sensor", {"factor": 1.1})])
    assert _swap(other + fit.effects, fit.effects, moved.effects).items == [other.items[0], *moved.effects.items]
    with pytest.raises(ValueError, match="parameter at component:Sigma2 is not among the effects replayed"):
        _swap(other, fit.effects, moved.effects)


def test_no_linearised_interval_through_an_effect_that_is_not_smooth(setting, fitted):
    """A quantiser's closed loop jumps with its resolution: a secant one spread long through those jumps
    would overstate the gap reduction's spread (it did: [11 %, 43 %] around a reduction of 54 %), so the
    linearisation refuses it and says why."""
    rep, _ = setting
    o, fit = fitted
    rough = dataclasses.replace(fit, candidate=dataclasses.replace(fit.candidate, smooth=False))
    draws = NoiseDraws([rough], [np.full((3, 1), 1e-4)], [np.zeros(1)], 3, 3, 7)
    with pytest.raises(ValueError, match="not smooth in the parameters of"):
        list(draw_predictions(rep, o.record, fit.effects, {}, draws))


def test_the_draws_spread_at_least_as_the_reported_interval(fitted):
    """Where a least-squares standard deviation is wider than the bootstrap's spread (a residual that is the
    model's error more than the noise: Silverbox's k3), the reported interval is the least-squares one, and
    the draws behind the gap reduction's interval are scaled up to it column by column; their correlation
    stays. NaN (an undetermined parameter) and a spread already wider leave a column alone."""
    _, fit = fitted
    rng = np.random.default_rng(3)
    base = rng.normal(size=(40, 3)) @ np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    draws = NoiseDraws([fit], [base * [1e-3, 2e-3, 5e-3]], [np.zeros(3)], 40, 40, 7)
    before = draws.spread(0)
    draws.at_least(0, np.array([4e-3, 1e-3, np.nan]))
    after = draws.spread(0)
    assert after == pytest.approx([4e-3, before[1], before[2]], rel=1e-12)
    assert np.corrcoef(draws.deviations[0].T) == pytest.approx(np.corrcoef(base.T), abs=1e-12)
    zero = NoiseDraws([fit], [np.zeros((5, 1))], [np.zeros(1)], 5, 5, 7)
    zero.at_least(0, np.array([1.0]))
    assert np.all(zero.deviations[0] == 0)


def test_the_bias_of_a_chain_fed_the_denoised_command_is_found_and_removed(tmp_path, monkeypatch):
    """Active truncation, second-order actuator (12.566 rad/s, damping 0.6), 1 % noise: the replayed command
    wanders from its log, so the actuator chain is fed the denoised log (low-passed at about 3.8 Hz), and the
    fit comes out about 2 % low on every noise seed. Crude Monte Carlo: the fits on four records with their
    own noise give that bias; the bootstrap on the first record alone must find it within 25 %, and the fit
    minus it must lie within 0.5 % of the truth. The draws move the fit 2 % too, far enough for the cut replay
    to bend: on two draws, each draw's deviation (two Gauss-Newton steps) must give the full refit of its
    record to 1.5 % of the refit's move in both parameters (measured: 0.1-0.3 %), where one step
    overshoots it by more than 4 % (measured: 6-9 %)."""
    build_all()
    case = synthetic.case("actuator_second_order", "active_truncation")
    study = load_study(case.study)
    setup = read_setup(study)
    rep = Replayer(study, setup)
    (effect,) = case.effects.items
    truth = np.array(list(effect.params.values()))

    def fit_on(seed: int):
        path = synthetic.generate_record(study, case.effects, tmp_path / f"record_{seed}.csv", noise=0.01,
                                         excitation=case.calibration.excitation(study), seed=seed,
                                         duration=case.duration)
        record = read_record(path, setup.channels, study.settings.dt, setup.time_column, rep.inputs)
        o = Objective(rep, record, error_scales(rep, record))
        (candidate,) = [c for c in library(rep, record).candidates
                        if c.kind == "second_order" and c.location == "chain:actuator"]
        return o, calibrate(candidate, o)

    o, fit = fit_on(0)
    assert any("the denoised log is used" in n for n in o.record.notes)
    assert fit.x[0] < 0.985 * truth[0]  # the bias this test is about
    monte_carlo = np.mean([fit.x] + [fit_on(seed)[1].x for seed in (1, 2, 3)], axis=0) - truth
    draws = NoiseBootstrap(o, [fit], fit.effects, seed=7, draws=20).run()
    assert draws.used == 20
    assert draws.bias[0] == pytest.approx(monte_carlo, rel=0.25), (draws.bias[0], monte_carlo)
    assert fit.x - draws.bias[0] == pytest.approx(truth, rel=0.005)
    simulated = simulate(rep, o.record, fit.effects)
    variants = Variants.of([fit], fit.effects)
    monkeypatch.setattr(bootstrap, "NEWTON_STEPS", 1)
    for b in range(2):
        record = simulated_record(o.record, simulated, np.random.default_rng([7, STREAM, b]))
        moved = calibrate(fit.candidate, Objective(rep, record, o.scales)).x - fit.x
        two_steps = draws.deviations[0][b] + draws.bias[0]
        assert np.all(np.abs(two_steps - moved) < 0.015 * np.abs(moved)), (b, two_steps, moved)
        one_step = draw_deviation(o, variants, simulated, 7, b)
        assert np.all(np.abs(one_step - moved) > 0.04 * np.abs(moved)), (b, one_step, moved)


def test_the_report_says_what_bias_was_removed():
    from fmicpem.diagnosis.report import parameters_text

    corrected = {"omega": {"value": 12.57, "low": 12.5, "high": 12.64, "noise_sd": 0.03, "bias": -0.2862}}
    assert parameters_text(corrected) == "omega = 12.57 [12.5, 12.64] (bias -0.2862 removed)"
    assert parameters_text({"k": {"value": 1.08, "low": 1.07, "high": 1.09, "bias": 0.0}}) == "k = 1.08 [1.07, 1.09]"
    assert parameters_text({"p": {"value": 0.1, "low": None, "high": None}}) == "p = 0.1"


def test_re_tuned_parameters_are_drawn_and_corrected_with_the_effect(setting, fitted):
    """A fit with re-tuned (nuisance) parameters, here k with Sigma2's damping c re-tuned beside it: each
    draw moves k and c one at a time (two variants, 1e-3 of each range), and its step gives both. On two
    draws the step must give the joint refit of the draw's record, k and c each to 1 % of how far the refit
    moves them (measured: 0.01-0.17 %). The bias correction moves c too, within its bounds."""
    from fmicpem.diagnosis.candidates import nuisance_candidate
    from fmicpem.diagnosis.setup import ParameterRange

    rep, _ = setting
    o, fit_k = fitted
    nuisance = nuisance_candidate(rep, [ParameterRange("Sigma2", "c", 0.0, 0.2)])
    fit = calibrate(fit_k.candidate, o, nuisance=nuisance)
    assert fit.jac.shape[1] == 2 and fit.nuisance_x.shape == (1,)
    variants = Variants.of([fit], fit.effects)
    _, (base, *moved), steps = variants.at(np.zeros(2))
    assert base == fit.effects and steps == pytest.approx([1e-3 * 1.5, 1e-3 * 0.2])
    (c_same, k_moved), (c_moved, k_same) = ([e.items[0].params["c"], e.items[1].params["k"]] for e in moved)
    assert k_same == fit.x[0] and c_same == fit.nuisance_x[0]
    assert k_moved == pytest.approx(fit.x[0] + 1.5e-3) and c_moved == pytest.approx(fit.nuisance_x[0] + 2e-4)
    simulated = simulate(rep, o.record, fit.effects)
    for b in range(2):
        record = simulated_record(o.record, simulated, np.random.default_rng([7, STREAM, b]))
        refit = calibrate(fit.candidate, Objective(rep, record, o.scales), nuisance=nuisance)
        moved = np.r_[refit.x - fit.x, refit.nuisance_x - fit.nuisance_x]
        step = draw_deviation(o, variants, simulated, 7, b)
        assert np.all(np.abs(step - moved) < 0.01 * np.abs(moved)), (b, step, moved)
    draws = NoiseBootstrap(o, [fit], fit.effects, seed=7, draws=5).run()
    assert draws.deviations[0].shape == (5, 2) and draws.bias[0].shape == (2,)
    c_before = fit.nuisance_x[0]
    draws.correct(0)
    assert fit.nuisance_x[0] == pytest.approx(c_before - draws.bias[0][1]) and fit.bias.shape == (1,)
