"""Localisation numerics of the gap diagnosis against closed forms and independent computations (gamma^2 of a
scaled signal, windows locating a burst, Welch peak, band and coherence, delays, energy errors on power
bonds, NaN samples left out), and the figures and HTML report written from them."""

import numpy as np
import pytest
from scipy import signal as sps

from fmicpem.diagnosis import figures, localise
from fmicpem.diagnosis.report import write_report

DT = 1e-3
RNG = np.random.default_rng(12)


def grid(duration: float, dt: float = DT) -> np.ndarray:
    return np.arange(round(duration / dt) + 1) * dt


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x ** 2)))


# ---------------------------------------------------------------------------------------------------- channels

def test_gap_of_a_signal_scaled_by_1_1_is_gamma2_0_01_and_phi_1():
    t = grid(3.0)
    x = np.sin(2 * np.pi * t) + 0.5
    gaps = localise.channel_gaps(t, {"Sigma2.v": x, "only.measured": x}, {"Sigma2.v": 1.1 * x, "only.model": x})
    assert list(gaps) == ["Sigma2.v"]
    g = gaps["Sigma2.v"]
    assert g["gamma2"] == pytest.approx(0.01, rel=1e-9)
    assert g["phi"] == pytest.approx(1.0, rel=1e-9)
    assert g["rms"] == pytest.approx(0.1 * rms(x), rel=1e-12)
    assert g["nrmse"] == pytest.approx(0.1, rel=1e-12)
    assert g["samples"] == t.size


def test_nan_samples_are_left_out_of_every_channel_sum():
    """Garbage in the model where the measurement is missing must not count; a zero reference gives None."""
    t = grid(2.0)
    x = np.cos(3 * t) + 2.0
    measured, simulated = x.copy(), 1.1 * x
    missing = RNG.choice(np.arange(1, t.size - 1), size=t.size // 10, replace=False)
    measured[missing] = np.nan
    simulated[missing] += 1e6
    g = localise.channel_gaps(t, {"a": measured}, {"a": simulated})["a"]
    assert g["samples"] == t.size - missing.size
    assert g["gamma2"] == pytest.approx(0.01, rel=1e-9)
    ok = np.isfinite(measured)
    assert g["rms"] == pytest.approx(0.1 * rms(x[ok]), rel=1e-12)
    zero = localise.channel_gaps(t, {"z": 0 * t}, {"z": t})["z"]
    assert zero["gamma2"] is None and zero["nrmse"] is None and zero["rms"] == pytest.approx(rms(t))
    with pytest.raises(ValueError, match="'gone'"):
        localise.channel_gaps(t, {"gone": np.full_like(t, np.nan)}, {"gone": t})
    with pytest.raises(ValueError, match="'short'"):
        localise.channel_gaps(t, {"short": t[:-1]}, {"short": t[:-1]})


# ---------------------------------------------------------------------------------------------------- windows

def test_window_gaps_locate_a_burst_and_average_to_the_record_gap():
    t = grid(10.0)
    measured = np.sin(2 * np.pi * 1.3 * t)
    simulated = measured + np.where((t > 6.2) & (t < 6.8), 0.5 * np.sin(2 * np.pi * 20 * t), 0.0)
    w = localise.window_gaps(t, {"x": measured}, {"x": simulated}, width=1.0, step=1.0)
    assert w["start"] == pytest.approx(np.arange(10.0))
    g = np.array(w["gamma2"]["x"], float)
    assert int(np.argmax(g)) == 6 and w["worst"] == {"signal": "x", "start": 6.0, "gamma2": g[6]}
    assert np.all(np.delete(g, 6) < 1e-12)
    # record normalisation: non-overlapping windows average to the record's integral ratio
    record = np.trapezoid((simulated - measured) ** 2, t) / np.trapezoid(measured ** 2, t)
    assert g.mean() == pytest.approx(record, rel=1e-3)
    # default step width / 2: the burst lies in the windows starting at 5.5, 6.0 and 6.5 s, all of it in 6.0
    half = localise.window_gaps(t, {"x": measured}, {"x": simulated}, width=1.0)
    assert half["step"] == 0.5 and half["start"][-1] == pytest.approx(9.0)
    hit = [a for a, v in zip(half["start"], half["gamma2"]["x"]) if v > 1e-12]
    assert hit == pytest.approx([5.5, 6.0, 6.5]) and half["worst"]["start"] == pytest.approx(6.0)


def test_window_gaps_per_window_normalisation_and_errors():
    t = grid(4.0)
    x = np.sin(2 * np.pi * t) + 0.2
    w = localise.window_gaps(t, {"x": x}, {"x": 1.1 * x}, width=1.0, normalise="window")
    assert np.allclose(w["gamma2"]["x"], 0.01, rtol=1e-9)
    with pytest.raises(ValueError, match="width"):
        localise.window_gaps(t, {"x": x}, {"x": x}, width=5.0)


# ---------------------------------------------------------------------------------------------------- spectra

def test_residual_spectrum_peaks_at_a_residual_sine_and_its_band_holds_it():
    t = grid(16.0)
    residual = 0.3 * np.sin(2 * np.pi * 37.0 * t) + 0.01 * RNG.standard_normal(t.size)
    residual[RNG.choice(t.size, 50, replace=False)] = np.nan  # filled by interpolation
    s = localise.residual_spectrum(t, residual)
    df = s["frequency"][1] - s["frequency"][0]
    assert abs(s["peak_frequency"] - 37.0) <= df
    lo, hi = s["band"]
    assert lo <= 37.0 <= hi and hi - lo <= 4 * df
    assert s["power"] == pytest.approx(0.3 ** 2 / 2 + 0.01 ** 2, rel=0.05)
    assert s["coherence"] is None
    summary = localise.spectrum_summary(s)
    assert "psd" not in summary and "frequency" not in summary and summary["band"] == [lo, hi]


def test_a_finer_resolution_resolves_a_slow_residual():
    """60 s at 200 Hz, a 0.3 Hz residual: bins of at most 0.05 Hz when asked, and the peak within one bin."""
    t = grid(60.0, 5e-3)
    s = localise.residual_spectrum(t, np.sin(2 * np.pi * 0.3 * t), resolution=0.05)
    df = s["frequency"][1] - s["frequency"][0]
    assert df <= 0.05 and abs(s["peak_frequency"] - 0.3) <= df and s["band"][0] <= 0.3 <= s["band"][1]
    assert localise.residual_spectrum(t, t, nperseg=100)["nperseg"] == 100


def test_band_holds_80_percent_of_a_white_residuals_power():
    """White noise: flat PSD up to Nyquist, so the band is about [0.1, 0.9] x fs / 2."""
    t = grid(16.0)
    s = localise.residual_spectrum(t, RNG.standard_normal(t.size))
    assert s["band"][0] == pytest.approx(50.0, abs=10.0) and s["band"][1] == pytest.approx(450.0, abs=10.0)


def test_coherence_is_near_1_for_a_filtered_copy_and_near_0_for_independent_noise():
    t = grid(32.0)
    excitation = RNG.standard_normal(t.size)
    b, a = sps.butter(2, 50.0, fs=1 / DT)
    copy = sps.lfilter(b, a, excitation) + 0.01 * RNG.standard_normal(t.size)
    assert localise.residual_spectrum(t, copy, excitation)["coherence"] > 0.95
    independent = localise.residual_spectrum(t, RNG.standard_normal(t.size), excitation)
    assert independent["coherence"] < 0.1


# ---------------------------------------------------------------------------------------------------- interfaces

def multisine(t: np.ndarray) -> np.ndarray:
    return sum(np.sin(2 * np.pi * f * t + p) for f, p in ((0.7, 0.1), (2.3, 1.0), (5.1, 2.0), (11.0, 0.5)))


def test_a_pure_delay_is_recovered_as_lag_within_one_sample():
    t = grid(8.0)
    delay = 0.0237
    sent, received = multisine(t), multisine(t - delay)
    received[RNG.choice(t.size, 80, replace=False)] = np.nan
    connections = [("actuator", "Sigma2.f_left", "Sigma1.F"), ("back", "Sigma1.F", "Sigma2.f_left"),
                   ("absent", "Sigma1.v", "Sigma2.v_left")]
    items = localise.interface_residuals(t, {"Sigma2.f_left": sent, "Sigma1.F": received}, connections)
    assert [i["connection"] for i in items] == ["actuator", "back"]
    forward, backward = items
    assert abs(forward["lag"] - delay) < DT and abs(backward["lag"] + delay) < DT
    ok = np.isfinite(received)
    assert forward["rms"] == pytest.approx(rms(received[ok] - sent[ok]), rel=1e-12)
    assert forward["relative"] == pytest.approx(forward["rms"] / rms(sent[ok]), rel=1e-12)
    assert forward["correlation"] == pytest.approx(np.corrcoef(sent[ok], received[ok])[0, 1], rel=1e-9)
    assert forward["samples"] == ok.sum()


def test_a_gain_and_a_bias_on_an_interface():
    t = grid(4.0)
    sent = multisine(t)
    gain, = localise.interface_residuals(t, {"s": sent, "r": 1.05 * sent}, [("c", "s", "r")])
    assert gain["gain"] == pytest.approx(1.05) and gain["lag"] == pytest.approx(0.0, abs=DT / 10)
    assert gain["relative"] == pytest.approx(0.05) and gain["correlation"] == pytest.approx(1.0)
    bias, = localise.interface_residuals(t, {"s": sent, "r": sent + 0.2}, [("c", "s", "r")])
    assert bias["bias"] == pytest.approx(0.2) and bias["rms"] == pytest.approx(0.2)


# ---------------------------------------------------------------------------------------------------- bonds

BOND = {"name": "interface", "effort": ("Sigma2.f_left", "Sigma1.F"), "flow": ("Sigma1.v", "Sigma2.v_left")}


def test_energy_error_of_a_force_gain_equals_the_analytic_integral():
    """f_sent = 2 N, f_received = 0.9 f_sent, v = 0.5 m/s both sides over 4 s: E = 0.1 x 2 x 0.5 x 4 = 0.4 J."""
    t = grid(4.0)
    f, v = np.full(t.size, 2.0), np.full(t.size, 0.5)
    v_received = v.copy()
    v_received[100:300] = np.nan  # inside the record: the trapezoid bridges it exactly for constants
    signals = {"Sigma2.f_left": f, "Sigma1.F": 0.9 * f, "Sigma1.v": v, "Sigma2.v_left": v_received}
    b, = localise.bond_energy_errors(t, signals, [BOND])
    assert b["energy_error"] == pytest.approx(0.4, rel=1e-9)
    assert b["energy_a"] == pytest.approx(4.0, rel=1e-9) and b["energy_b"] == pytest.approx(3.6, rel=1e-9)
    assert b["relative"] == pytest.approx(0.1, rel=1e-9)
    assert b["rms_power_mismatch"] == pytest.approx(0.1, rel=1e-9)
    assert b["gamma2"] == pytest.approx(0.01, rel=1e-9) and b["phi"] == pytest.approx(1.0, rel=1e-9)
    assert b["samples"] == t.size - 200


def test_energy_error_of_a_delayed_force_and_a_missing_signal():
    """f_received = A sin(w t - d): E = A B T / 2 (1 - cos d) over whole periods (P_a = A B sin^2)."""
    t = grid(5.0)
    w, d, amplitude, b_flow = 2 * np.pi, 0.3, 3.0, 0.4
    signals = {"Sigma2.f_left": amplitude * np.sin(w * t), "Sigma1.F": amplitude * np.sin(w * t - d),
               "Sigma1.v": b_flow * np.sin(w * t), "Sigma2.v_left": b_flow * np.sin(w * t)}
    other = {"name": "gone", "effort": ("Sigma2.f_left", "Sigma1.F"), "flow": ("X.v", "Sigma2.v_left")}
    b, gone = localise.bond_energy_errors(t, signals, [BOND, other])
    assert b["energy_error"] == pytest.approx(amplitude * b_flow * 5.0 / 2 * (1 - np.cos(d)), rel=1e-6)
    assert gone == {"name": "gone", "missing": ["X.v"]}
    with pytest.raises(ValueError, match="bond 'bad'"):
        localise.bond_energy_errors(t, signals, [{"name": "bad", "effort": "Sigma1.F"}])


# ---------------------------------------------------------------------------------------------------- figures, report

def is_png(path) -> bool:  # noqa: ANN001
    return path.is_file() and path.stat().st_size > 2000 and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


CANDIDATES = [
    {"effect": "delay", "location": "chain:actuator", "parameters": {"delay": {"value": 0.012, "low": 0.011,
     "high": 0.013}}, "score": 40.0, "delta_bic": -120.0, "gap_removed": 0.93, "validation_gap_removed": 0.9,
     "rank": 1, "note": "<best>"},
    {"effect": "first_order", "location": "chain:actuator", "parameters": {"tau": {"value": 0.02, "low": None,
     "high": None}}, "score": 35.0, "delta_bic": -110.0, "gap_removed": 0.9, "validation_gap_removed": None,
     "rank": 2, "note": ""},
    {"effect": "parameter", "location": "component:Sigma2", "parameters": {"k": {"value": 1.1e4, "low": 1e4,
     "high": 1.2e4}}, "score": 2.0, "delta_bic": 5.0, "gap_removed": 0.05, "validation_gap_removed": -0.1,
     "rank": 3, "note": ""},
]


def diagnosis_dict(t: np.ndarray, measured: dict, simulated: dict) -> dict:
    residual = simulated["Sigma2.v"] - measured["Sigma2.v"]
    gaps = localise.channel_gaps(t, measured, simulated)
    return {
        "study": "models/oscillator/study.toml", "measured": "run.csv", "validate": ["run2.csv"],
        "notes": ["run.csv: columns not mapped, ignored: <spare>", "model: Sigma2 cannot interpolate inputs"],
        "verdict": "an actuator delay of 12 ms on chain actuator explains 93 % of the gap", "significant": True,
        "gap_before": gaps,
        "localisation": {"channels": gaps, "windows": localise.window_gaps(t, measured, simulated, 1.0),
                         "interfaces": localise.interface_residuals(t, measured, [("c", "Sigma2.v", "Sigma1.v")]),
                         "bonds": [{"name": "interface", "missing": ["Sigma1.F"]}],
                         "spectrum": {"Sigma2.v": localise.spectrum_summary(localise.residual_spectrum(t, residual))},
                         "blocks": [{"block": "component Sigma2", "kind": "fmu", "signal": "Sigma2.v", "gamma2": 1e-5,
                                     "phi": 2.5, "verdict": "matches"},
                                    {"block": "chain actuator", "kind": "chain", "signal": "Sigma2.f_left",
                                     "gamma2": 0.2, "phi": 0.35, "verdict": "differs"}]},
        "candidates": CANDIDATES, "selected": CANDIDATES[:1],
        "ambiguous": [{"candidates": ["delay @ chain:actuator", "first_order @ chain:actuator"],
                       "reason": "narrowband excitation"}],
        "gap_after": {"calibration": gaps, "validation": {"run2.csv": gaps}},
        "gap_reduction": {"calibration": 0.93, "validation": {"run2.csv": 0.9},
                          "interval": {"calibration": [0.88, 0.95], "validation": {"run2.csv": [0.85, 0.92]}}},
        "timings": {"total_s": 12.5, "calibration_s": 10.0},
    }


def test_figures_and_report_are_written(tmp_path):
    t = grid(4.0, 1e-2)
    measured = {"Sigma2.v": np.sin(2 * np.pi * t), "Sigma1.v": np.cos(2 * np.pi * t)}
    before = {k: 1.2 * v for k, v in measured.items()}
    after = {k: 1.01 * v for k, v in measured.items()}
    residual = before["Sigma2.v"] - measured["Sigma2.v"]
    d = diagnosis_dict(t, measured, before)
    paths = {
        "before and after": figures.plot_before_after(t, measured, before, after, tmp_path / "ba.png", zoom=(1, 2),
                                                      units={"Sigma2.v": "m/s"}),
        "before only": figures.plot_before_after(t, measured, before, None, tmp_path / "b.png"),
        "residual": figures.plot_residual(t, {"Sigma2.v": residual},
                                          {"Sigma2.v": localise.residual_spectrum(t, residual)}, tmp_path / "r.png"),
        "windows": figures.plot_windows(d["localisation"]["windows"], tmp_path / "w.png"),
        "ranking": figures.plot_ranking(CANDIDATES, tmp_path / "rank.png", selected=CANDIDATES[:1]),
        "blocks": figures.plot_blocks(d["localisation"]["blocks"], tmp_path / "blocks.png"),
        "no candidate": figures.plot_ranking([], tmp_path / "none.png"),
    }
    assert all(is_png(p) for p in paths.values()), {k: p.stat().st_size for k, p in paths.items()}
    with pytest.raises(ValueError, match="no signal"):
        figures.plot_before_after(t, measured, {}, None, tmp_path / "x.png")
    page = write_report(d, paths, tmp_path / "report.html").read_text()
    assert d["verdict"] in page
    for c in CANDIDATES:
        assert c["effect"] in page and c["location"] in page
    assert "&lt;best&gt;" in page and "<best>" not in page  # text is escaped
    assert page.count("data:image/png;base64,") == len(paths) and "src='ba.png'" not in page
    assert "93.0 %" in page and "[88.0 %, 95.0 %]" in page and "run2.csv" in page and "Sigma1.F" in page
    assert "[85.0 %, 92.0 %]" in page  # the validation record's gap-reduction interval
    assert "Intervals are 95 %" in page  # the intervals' caveat, under the selected effects
    assert "<li>run.csv: columns not mapped, ignored: &lt;spare&gt;</li>" in page  # the notes, escaped
    assert "<li>model: Sigma2 cannot interpolate inputs</li>" in page


def test_report_tolerates_a_minimal_diagnosis(tmp_path):
    page = write_report({"verdict": "no significant gap", "significant": False}, {}, tmp_path / "r.html").read_text()
    assert "no significant gap" in page and "Candidates" not in page and "Intervals are 95 %" not in page
    assert "Notes:" not in page
    missing = write_report({"verdict": "v"}, {"gone": tmp_path / "gone.png"}, tmp_path / "m.html").read_text()
    assert "figure gone missing" in missing
