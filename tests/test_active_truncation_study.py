"""The active-truncation studies of models/active_truncation (thesis Ch. 5): excitation, Froude scaling, files."""

from pathlib import Path

import numpy as np
import pytest

from fmicpem import scaling
from fmicpem.examples.active_truncation import FORCE_FILTER, signal_loss_theta, study_path
from fmicpem.examples.truncation_loop import delay_margin, drag_damping, loop_eigenvalues
from fmicpem.examples.active_truncation import segment_parameters
from fmicpem.substructures import analyse_cable
from fmicpem.study import load_study, make_excitation
from fmicpem.study.fields import StudyError

ROOT = Path(__file__).resolve().parents[1]
ALPHAS = (0.8, 0.5, 0.2)
LAMBDA = 1 / 60


def _chirp(**params):
    return make_excitation("chirp", params)


def _crossing_frequencies(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(midpoints [s], frequencies [Hz]) of the half periods between successive zero crossings of ``y``; for a
    linear sweep the mean frequency over a half period is the instantaneous frequency at its midpoint."""
    s = np.flatnonzero(np.diff(np.sign(y)) != 0)
    crossings = t[s] - y[s] * (t[s + 1] - t[s]) / (y[s + 1] - y[s])
    return (crossings[1:] + crossings[:-1]) / 2, 0.5 / np.diff(crossings)


def test_chirp_sweeps_linearly_from_f0_to_f1_then_stays():
    """A scalar chirp has the amplitude given, starts at 0 with zero slope (f0 = 0), its instantaneous
    frequency (from zero crossings) is f0 + (f1 - f0) t / duration, from f0 at the start to f1 at the end of
    the sweep, and f1 after it."""
    t = np.linspace(0.0, 300.0, 300001)
    y = _chirp(amplitude=2.5e5, f1=0.2, duration=200.0)(t)
    assert np.max(np.abs(y)) == pytest.approx(2.5e5, rel=1e-6)
    assert y[0] == 0.0 and abs(y[10]) < 1e-6 * 2.5e5  # t = 10 ms: A pi f1 t^2 / T = 0.08 N
    for f0 in (0.0, 0.05):
        mid, f = _crossing_frequencies(t, _chirp(amplitude=1.0, f0=f0, f1=0.2, duration=200.0)(t))
        expected = np.where(mid < 200.0, f0 + (0.2 - f0) * mid / 200.0, 0.2)
        np.testing.assert_allclose(f, expected, rtol=2e-3)
        assert mid[0] < 16.0 and mid[-1] > 295.0  # first half period: t = 0 to 31.6 s at f0 = 0


def test_chirp_direction_is_fixed_or_turns_at_the_given_rate():
    """x and z entries with the same parameters form a vector load: the low-frequency band stays along
    ``angle`` from the vertical, the magnitude is |A sin psi|, and the second band's direction turns at
    ``angle_rate_2`` (modulo 180 deg, a sweep changes sign)."""
    t = np.linspace(0.0, 200.0, 20001)
    band = {"amplitude": 1e6, "f1": 0.02, "duration": 200.0, "angle": 50.0}
    fx, fz = (_chirp(axis=a, **band)(t) for a in ("x", "z"))
    big = np.hypot(fx, fz) > 1e3
    np.testing.assert_allclose(np.degrees(np.arctan2(fx, fz))[big] % 180, 50.0, atol=1e-9)
    assert np.max(np.hypot(fx, fz)) == pytest.approx(1e6, rel=1e-6)
    turning = {"amplitude": 0.0, "f1": 0.02, "duration": 200.0, "amplitude_2": 2.5e5, "f1_2": 0.2,
               "angle_2": 50.0, "angle_rate_2": 1.8}
    wx, wz = (_chirp(axis=a, **turning)(t) for a in ("x", "z"))
    big = np.hypot(wx, wz) > 1e3
    angle = np.degrees(np.arctan2(wx, wz))[big] % 180
    np.testing.assert_allclose(np.cos(np.radians(2 * angle)), np.cos(np.radians(2 * (50.0 + 1.8 * t[big]))),
                               atol=1e-9)
    np.testing.assert_allclose(_chirp(axis="x", **band, **{k: v for k, v in turning.items() if k.endswith("_2")})(t),
                               fx + wx, atol=1e-6)
    with pytest.raises(ValueError, match="axis must be one of"):
        _chirp(axis="y", **band)
    with pytest.raises(ValueError, match="duration must be > 0"):
        _chirp(amplitude=1.0, f1=0.1, duration=0.0)


def test_froude_conversions_round_trip_and_match_the_thesis_example():
    """lambda = 1/64 (thesis Sec. 4.1.3): 200 kN is 0.76 N and time runs 8 times faster at model scale;
    Table 5.1's 0.05 lambda^-3 N is 10.8 kN at lambda = 1/60; every quantity converts back exactly."""
    assert scaling.to_model(200e3, "force", 1 / 64) == pytest.approx(0.763, abs=5e-4)
    assert scaling.factor("time", 1 / 64) == 0.125 and scaling.factor("frequency", 1 / 64) == 8.0
    assert scaling.factor("velocity", 1 / 64) == 0.125 and scaling.factor("acceleration", 1 / 64) == 1.0
    assert scaling.to_full(0.05, "force", LAMBDA) == pytest.approx(10800.0)
    assert scaling.to_full(0.05 ** 2, "force_squared", LAMBDA) == pytest.approx(10800.0 ** 2)
    for quantity in scaling.DIMENSIONS:
        assert scaling.to_full(scaling.to_model(3.7, quantity, LAMBDA), quantity, LAMBDA) == pytest.approx(3.7)
    assert scaling.factor("force", 0.5, density_ratio=1000 / 1025) == pytest.approx(0.125 * 1000 / 1025)
    with pytest.raises(ValueError, match="unknown quantity"):
        scaling.factor("charge", 0.5)
    with pytest.raises(ValueError, match="scale lambda"):
        scaling.factor("force", 60.0)


def test_study_files_load_encode_table_5_1_and_differ_only_in_the_system():
    """The three study files load, have the 12 parameters of Table 5.1 at full scale (biases and noise from
    the model-scale 0.05 N and 0.025 N by Froude scaling, signal-loss rates per step / dt), three indicators,
    and are the same text but for the system file."""
    texts = {a: study_path(a).read_text() for a in ALPHAS}
    for a in ALPHAS:
        assert texts[a].replace(f'"alpha_{a}.ssd"', '"alpha_0.8.ssd"') == texts[0.8]
        variant = study_path(a, "force_filter").read_text()
        assert variant.partition("\n\n")[2].replace(f'"alpha_{a}_force_filter.ssd"', f'"alpha_{a}.ssd"') == \
            texts[a].partition("\n\n")[2], a
    study = load_study(study_path(0.8))
    assert len(study.theta) == 12 and list(study.indicators) == ["phi_1", "phi_2", "phi_3"]
    dist = {p.name: p.distribution.params for p in study.theta}
    bias, low = scaling.to_full(0.05, "force", LAMBDA), scaling.to_full(0.025, "force", LAMBDA)
    assert dist["gain_fx"] == dist["gain_fz"] == {"mu": 1.0, "sigma": 0.015}
    assert dist["bias_fx"] == pytest.approx({"mu": 0.0, "sigma": bias})
    assert dist["noise_fz"] == pytest.approx({"a": low ** 2, "b": bias ** 2})
    assert dist["delay_f"] == dist["delay_v"] == pytest.approx({"a": 0.0, "b": 5 * study.settings.dt})
    assert dist["loss_probability_v"] == pytest.approx({"a": 0.01, "b": 0.10})
    assert dist["loss_rate_f"] == pytest.approx({"a": 0.1 / study.settings.dt, "b": 0.5 / study.settings.dt})
    assert (study.phi_adm, study.eps_adm, study.reliability_indicator) == (0.8, 1e-3, "phi_1")
    assert study.analysis.sizes == [32, 64, 128, 256, 512] and study.analysis.batch_size == 16
    assert study.settings.t_end == 200.0 and study.excitation["Sigma2.fx_top"].params["duration"] == 200.0
    with pytest.raises(StudyError, match="theta needs 12"):
        study.values([1.0])


@pytest.mark.parametrize("alpha", [0.8, 0.2])
def test_nominal_theta_reproduces_the_emulated_run(alpha):
    """The identity chains at nominal theta change nothing: every indicator is flagged identical (2 s)."""
    study = load_study(study_path(alpha)).with_settings(t_end=2.0)
    values = study.evaluate(study.nominal)
    assert all(v.flags == ("identical",) for v in values.values()), values


def test_artefacts_give_finite_indicators_below_the_cap():
    """Every Table 5.1 artefact active (a mid-range theta) over 10 s: the run converges and phi_1..phi_3 are
    finite, below the cap, with no flag; the signal-loss case of Sec. 4.3.2 differs from the emulated run.
    (Over 5 s the emulated run's peaks, the base of the study files' blowup_factor 20 bounds, are still those
    of the excitation's start, about 0.6 m/s, and the first steps' force noise passes them.)"""
    study = load_study(study_path(0.8)).with_settings(t_end=10.0)
    theta = {"gain_fx": 1.01, "gain_fz": 0.99, "bias_fx": 5e3, "bias_fz": -5e3, "noise_fx": 5e7, "noise_fz": 5e7,
             "delay_f": 0.01, "loss_probability_f": 0.05, "loss_rate_f": 30.0, "delay_v": 0.005,
             "loss_probability_v": 0.05, "loss_rate_v": 30.0}
    for values in (study.evaluate(theta), study.evaluate(signal_loss_theta(study))):
        for name, v in values.items():
            assert np.isfinite(v.value) and -2.0 < v.value < 15.0 and v.flags == (), (name, v)


def test_force_filter_removes_the_marginal_delay_loop():
    """Loop gain from the FMUs' own M, K, C (fmicpem.examples.truncation_loop, independent of the master): at
    the impedance-matched cut one eigenvalue of Y_1 Z_2 has modulus within 1 % of 1 from 12.5 to 45 Hz, so a
    loop delay makes the coupling marginal there; the variant's 16 ms force low-pass brings every eigenvalue
    below 0.97 from 5 to 50 Hz at every alpha."""
    high = np.geomspace(5.0, 50.0, 40)
    band = high[high >= 12.5]
    for alpha in ALPHAS:
        bare = np.abs(loop_eigenvalues(alpha, band)).max(axis=1)
        assert np.all(np.abs(bare - 1.0) < 0.01) or alpha == 0.2 and np.all(bare > 0.99), (alpha, bare)
        filtered = np.abs(loop_eigenvalues(alpha, high, FORCE_FILTER)).max(axis=1)
        assert filtered.max() < 0.97, (alpha, filtered.max())


def test_delay_margin_of_a_first_order_loop_is_its_closed_form():
    """G = k / (1 + i omega T) (k = 3, T = 50 ms) has |G| = 1 at omega_c = sqrt(k^2 - 1) / T and phase
    -atan(omega_c T) there, so the delay margin is (pi - atan(omega_c T)) / omega_c = 35.7 ms. A second branch
    that never reaches modulus 1 changes nothing, and a loop below 1 everywhere has no margin to lose (inf)."""
    k, T = 3.0, 0.05
    f = np.geomspace(0.1, 100.0, 400)
    g = k / (1 + 2j * np.pi * f * T)
    omega_c = np.sqrt(k * k - 1) / T
    tau, f_c = delay_margin(f, np.column_stack([g, 0.5 * g / k]))
    assert tau == pytest.approx((np.pi - np.arctan(omega_c * T)) / omega_c, rel=1e-3)
    assert f_c == pytest.approx(omega_c / (2 * np.pi), rel=1e-3)
    assert delay_margin(f, (0.9 * g / k)[:, None]) == (np.inf, pytest.approx(np.nan, nan_ok=True))


def test_linearised_drag_damps_the_transverse_loop_and_raises_the_alpha_0_8_margin():
    """drag_damping: symmetric, positive semi-definite, zero without current, within 5 % proportional to C_d
    (the static shape in the current moves with C_d). In the loop it changes only the transverse eigenvalue
    branch, which raises the force-filter margin at alpha = 0.8 from 83 to about 95 ms (the design's unstable
    runs start at 90.8 ms total delay) and leaves alpha = 0.5's (the axial branch, 130 ms) as it is."""
    lower, upper = segment_parameters(0.8)
    analysis = analyse_cable(upper, 1)
    d = drag_damping(analysis)
    assert np.allclose(d, d.T) and np.linalg.eigvalsh(d).min() > -1e-9 * np.abs(d).max() and np.trace(d) > 0
    assert not drag_damping(analyse_cable({**upper, "current_surface": 0.0}, 1)).any()
    doubled = drag_damping(analyse_cable({**upper, "drag_coefficient": 3.2}, 1)) - 2 * d  # the shape moves a little
    assert np.linalg.norm(doubled) < 0.05 * np.linalg.norm(2 * d)
    grid = np.geomspace(0.02, 50.0, 200)
    bare = delay_margin(grid, loop_eigenvalues(0.8, grid, FORCE_FILTER))[0]
    dragged = delay_margin(grid, loop_eigenvalues(0.8, grid, FORCE_FILTER, drag=True))[0]
    assert 0.080 < bare < 0.086 and 0.090 < dragged < 0.100, (bare, dragged)
    half = [delay_margin(grid, loop_eigenvalues(0.5, grid, FORCE_FILTER, drag=drag))[0] for drag in (False, True)]
    assert half[0] == pytest.approx(half[1], abs=1e-4), half


def test_linear_delay_margin_separates_stable_from_unstable_pure_delays():
    """alpha = 0.2, force-filter variant: the linear loop (no drag) has a delay margin of about 103 ms at 3.9 Hz.
    The co-simulation with pure delays split evenly and no other artefact, 30 s: 0.85 of the margin runs,
    1.15 of it diverges (unstable before 30 s; measured at 14 s). About 15 s."""
    grid = np.geomspace(0.02, 50.0, 200)
    tau, f_c = delay_margin(grid, loop_eigenvalues(0.2, grid, FORCE_FILTER))
    assert 0.09 < tau < 0.12 and 3.0 < f_c < 5.0, (tau, f_c)
    study = load_study(study_path(0.2, "force_filter")).with_settings(t_end=30.0)
    status = {}
    for k in (0.85, 1.15):
        status[k] = study.run(dict(zip(study.names, study.nominal), delay_f=k * tau / 2, delay_v=k * tau / 2)).status
    assert status == {0.85: "ok", 1.15: "unstable"}, status


def test_force_filter_variant_stabilises_a_delay_that_diverges_without_it():
    """alpha = 0.5, delays 20 + 20 ms and no other artefact, 20 s: the Table 5.1 system diverges (the error
    grows near 1 / (2 x 40 ms) = 12.5 Hz), the force-filter variant runs with phi_1 > 2 (about 25 s)."""
    results = {}
    for variant in ("", "force_filter"):
        study = load_study(study_path(0.5, variant)).with_settings(t_end=20.0)
        theta = dict(zip(study.names, study.nominal), delay_f=0.02, delay_v=0.02)
        results[variant] = study.evaluate(theta)["phi_1"]
    assert {"unstable", "failed"} & set(results[""].flags), results[""]
    assert results["force_filter"].flags == () and results["force_filter"].value > 2.0, results["force_filter"]


def test_a_diverging_alpha_0_2_sample_is_unstable_before_the_drag_iterations_give_up():
    """Sample 57 of the alpha = 0.2 force-filter design (theta and noise seed as stored by `fmicpem fidelity`,
    total delay 63 ms): the coupling diverges and, with blowup_factor 100, Sigma_1's drag iterations gave up
    at t = 2.72 s (vz_top about 13 m/s), so the run counted as failed and left the analysis. The study files'
    blowup_factor 20 (bound 20 x the emulated peak of the 200 s run + floor, about 12 m/s on vz_top) ends it
    as "unstable" first, so it enters the analysis with its capped indicator (about 20 s: the emulated run)."""
    theta = [1.0094866717476056, 0.971178685294577, 10582.543447348326, -10601.2514743575, 55225457.76130006,
             59949663.62289818, 0.045376290832415726, 0.01733581623353903, 18.686953954964746,
             0.040086490730500454, 0.018197387296738646, 44.24744177662652]
    study = load_study(study_path(0.2, "force_filter")).with_settings(seed=4985477096032156801)
    assert study.blowup_factor == 20.0
    run = study.run(theta)
    assert run.status == "unstable" and "exceeds its bound (blowup_bounds)" in run.message, run.message
    assert run.time[-1] < 2.72, run.time[-1]
    assert study.assess(run)["phi_1"].flags == ("unstable",)
