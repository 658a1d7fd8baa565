"""Fidelity numerics against closed forms: gamma^2 (Eq. 4.2), scalar QoIs, phi (Eq. 3.6), caps and flags,
and the power mismatch of Eqs. 5.5-5.6 on synthetic signals."""

import math

import numpy as np
import pandas as pd
import pytest

from fmicpem.fidelity import (GAMMA2_CAP, PHI_CAP, PHI_MIN, FidelityIndicator, PowerMismatchIndicator, QoI,
                              bond_powers, fidelity, gamma_squared, power_mismatch, scalar_gamma_squared)
from fmicpem.master import CoSimulationResult
from fmicpem.system import Component, System

DT = 1e-3


def run(columns: dict[str, np.ndarray], status: str = "ok", non_converged: tuple = ()) -> CoSimulationResult:
    """A recorded run on the grid k * DT holding ``columns``."""
    n = len(next(iter(columns.values())))
    frame = pd.DataFrame(columns, index=pd.Index(np.arange(n) * DT, name="time"))
    return CoSimulationResult(frame, status, non_converged=list(non_converged))


def periods(omega: float, count: int) -> np.ndarray:
    """A grid of step DT over ``count`` periods of 2 pi / omega (choose omega so that a period is a multiple of DT)."""
    n = round(count * 2 * np.pi / omega / DT)
    return np.arange(n + 1) * DT


def test_gamma_of_a_phase_shifted_sinusoid_is_2_1_minus_cos_delta():
    """sin(w t + d) against sin(w t) over whole periods: gamma^2 = int (s - r)^2 / int r^2 = 2 (1 - cos d)."""
    omega = 2 * np.pi  # period 1 s = 1000 steps
    t = periods(omega, 10)
    for delta in (0.01, 0.3, 2.0):
        g2 = gamma_squared(np.sin(omega * t + delta), np.sin(omega * t), t)
        assert g2 == pytest.approx(2 * (1 - math.cos(delta)), rel=1e-9)


def test_gamma_of_a_scaled_signal_and_of_vector_signals():
    """a r against r gives (a - 1)^2; a 2-column signal sums both components in both integrals."""
    t = periods(2 * np.pi, 3)
    r = np.cos(2 * np.pi * t) + 0.5
    assert gamma_squared(1.1 * r, r, t) == pytest.approx(0.01, rel=1e-12)
    two = np.column_stack([r, 2 * r])
    assert gamma_squared(two * [1.1, 1.0], two, t) == pytest.approx(0.01 / 5, rel=1e-12)
    with pytest.raises(ValueError, match="identically zero"):
        gamma_squared(r, 0 * r, t)


def test_phi_is_minus_half_log10_of_the_sum_with_caps():
    """phi(0.01) = 1 (10 % RMS error), Eq. 4.1 sums the gamma^2; 0 gives PHI_CAP, huge values PHI_MIN = -2."""
    assert fidelity(0.01) == pytest.approx(1.0)
    assert fidelity([0.005, 0.005]) == pytest.approx(1.0)
    assert fidelity([0.0]) == PHI_CAP
    assert fidelity(1e9) == PHI_MIN == pytest.approx(-2.0)


def test_scalar_qois_use_the_relative_squared_error_of_the_derived_value():
    """max, std, rms, mean of the recorded samples: gamma^2 = (q - q_ref)^2 / q_ref^2, from the sinusoid's known
    mean, amplitude and RMS (samples over whole periods without the repeated end point)."""
    t = periods(2 * np.pi, 4)[:-1]
    ref = run({"a.y": np.sin(2 * np.pi * t) + 1.0})
    test = run({"a.y": 1.2 * np.sin(2 * np.pi * t) + 1.0})
    assert QoI("m", "a.y", "max").gamma_squared(test, ref) == pytest.approx(0.01, rel=1e-6)  # (2.2 - 2)^2 / 4
    assert QoI("s", "a.y", "std").gamma_squared(test, ref) == pytest.approx(0.04, rel=1e-9)  # std 1.2/sqrt2 vs 1/sqrt2
    assert QoI("mean", "a.y", "mean").gamma_squared(test, ref) == pytest.approx(0.0, abs=1e-12)
    rms = math.sqrt(1 + 1.2 ** 2 / 2) / math.sqrt(1.5)
    assert QoI("r", "a.y", "rms").gamma_squared(test, ref) == pytest.approx((rms - 1) ** 2, rel=1e-9)
    assert QoI("e", "a.y", "max_abs").gamma_squared(run({"a.y": -1.1 * np.abs(ref["a.y"])}), ref) == \
        pytest.approx(0.01, rel=1e-9)
    assert scalar_gamma_squared(-3.3, -3.0) == pytest.approx(0.01)
    with pytest.raises(ValueError, match="unknown measure"):
        QoI("x", "a.y", "median")


def test_fidelity_indicator_sums_its_qois_and_flags_identical_runs():
    """Two QoIs with gamma^2 0.01 and 0.04 give phi = -1/2 log10 0.05; the reference itself is 'identical'."""
    t = periods(2 * np.pi, 2)
    r = np.sin(2 * np.pi * t)
    ref = run({"a.x": r, "a.z": r + 2})
    test = run({"a.x": 1.1 * r, "a.z": 1.2 * (r + 2)})
    indicator = FidelityIndicator("phi", (QoI("X", "a.x"), QoI("Z", "a.z")))
    value = indicator.evaluate(test, ref)
    assert value.gammas_squared == pytest.approx({"X": 0.01, "Z": 0.04})
    assert value.value == pytest.approx(-0.5 * math.log10(0.05))
    assert value.flags == ()
    same = indicator.evaluate(ref, ref)
    assert (same.value, same.flags) == (PHI_CAP, ("identical",))


def test_unstable_failed_and_unconverged_runs_are_flagged():
    """unstable: gamma^2 = GAMMA2_CAP per QoI and phi = PHI_MIN; failed: NaN (None in JSON); max_iterations
    hit: value kept, flag not_converged; a stable but huge error is floored at PHI_MIN with flag capped."""
    t = periods(2 * np.pi, 1)
    r = np.sin(2 * np.pi * t)
    ref = run({"a.x": r})
    indicator = FidelityIndicator("phi", (QoI("X", "a.x"),))
    unstable = indicator.evaluate(run({"a.x": r[:10]}, "unstable"), ref)
    assert (unstable.value, unstable.gammas_squared, unstable.flags) == (PHI_MIN, {"X": GAMMA2_CAP}, ("unstable",))
    failed = indicator.evaluate(run({"a.x": r}, "failed"), ref)
    assert math.isnan(failed.value) and failed.flags == ("failed",)
    assert failed.as_dict() == {"value": None, "gamma_squared": {"X": None}, "flags": ["failed"]}
    slow = indicator.evaluate(run({"a.x": 1.1 * r}, non_converged=(3,)), ref)
    assert slow.value == pytest.approx(1.0) and slow.flags == ("not_converged",)
    huge = indicator.evaluate(run({"a.x": 1e3 * r}), ref)
    assert (huge.value, huge.flags) == (PHI_MIN, ("capped",))


def bond_system(width: int) -> System:
    """P sends efforts f_k to N, N sends flows v_k back (no FMU needed: only names are used)."""
    system = System("bond", [Component("P", "p.fmu"), Component("N", "n.fmu")])
    for k in range(width):
        system.connect(f"P.f{k}", f"N.f{k}")
        system.connect(f"N.v{k}", f"P.v{k}")
    system.add_bond("b", [f"P.f{k}->N.f{k}" for k in range(width)], [f"N.v{k}->P.v{k}" for k in range(width)])
    return system


def test_power_mismatch_of_gains_on_both_sides_is_g_minus_h_squared_over_h_squared():
    """f_n = g f_p (sensor gain), v_p = h v_n (actuator gain): P_n = g f_p v_n, P_p = h f_p v_n, so Eq. 5.6 gives
    (g - h)^2 / h^2 whatever the signals; normalised by the receiver's power instead: (h - g)^2 / g^2."""
    t = periods(2 * np.pi, 2)
    f_p, v_n = np.sin(2 * np.pi * t) + 0.3, np.cos(3 * np.pi * t) - 0.1 * t
    g, h = 1.05, 0.97
    data = run({"P.f0": f_p, "N.f0": g * f_p, "N.v0": v_n, "P.v0": h * v_n})
    system = bond_system(1)
    sender, receiver = bond_powers(data, system, system.bonds[0])
    np.testing.assert_allclose(sender, h * f_p * v_n)
    np.testing.assert_allclose(receiver, g * f_p * v_n)
    assert power_mismatch(data, system, system.bonds[0]) == pytest.approx((g - h) ** 2 / h ** 2, rel=1e-12)
    assert power_mismatch(data, system, system.bonds[0], "N") == pytest.approx((h - g) ** 2 / g ** 2, rel=1e-12)
    with pytest.raises(ValueError, match="neither"):
        power_mismatch(data, system, system.bonds[0], "X")


def test_power_mismatch_sums_vector_components_and_vanishes_without_artefacts():
    """Two dual pairs: P = f0 v0 + f1 v1 on each side; an exact copy (emulated system) gives phi = PHI_CAP."""
    t = periods(2 * np.pi, 2)
    f0, f1, v0, v1 = np.sin(2 * np.pi * t), np.cos(2 * np.pi * t), np.cos(2 * np.pi * t), 2 + 0 * t
    system = bond_system(2)
    copy = run({"P.f0": f0, "N.f0": f0, "P.f1": f1, "N.f1": f1, "N.v0": v0, "P.v0": v0, "N.v1": v1, "P.v1": v1})
    value = PowerMismatchIndicator("phi3", system, system.bonds[0]).evaluate(copy)
    assert (value.value, value.flags, value.gammas_squared) == (PHI_CAP, ("identical",), {"b": 0.0})
    scaled = run({"P.f0": f0, "N.f0": f0, "P.f1": f1, "N.f1": 1.1 * f1, "N.v0": v0, "P.v0": v0, "N.v1": v1,
                   "P.v1": v1})
    p_p = f0 * v0 + f1 * v1
    expected = np.trapezoid((0.1 * f1 * v1) ** 2, t) / np.trapezoid(p_p ** 2, t)
    assert power_mismatch(scaled, system, system.bonds[0]) == pytest.approx(expected, rel=1e-12)
