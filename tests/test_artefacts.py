"""Tests of fmicpem.artefacts: elementary artefact blocks and chains (thesis Table 3.1, Example 13, Algorithm 1)."""

from __future__ import annotations

import math
import os
import platform
import subprocess
import sys

import numpy as np
import pytest

from fmicpem.artefacts import PARAMETERS, ArtefactChain, ArtefactError, ArtefactSpec, make_artefact

S = ArtefactSpec


def run(specs, x, dt, seed=0, connection="ship.f->rig.f"):
    """Feed the samples x (shape (n+1,) or (n+1, m)) through a fresh chain, one step each; return outputs."""
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    chain = ArtefactChain.from_specs(specs)
    chain.reset(dt, len(x) - 1, seed, connection)
    return np.array([chain.step(k, xk) for k, xk in enumerate(x)]), chain


def sine_fit(t, y, omega):
    """Amplitude and phase of the best fit y ~ A sin(omega t + phase)."""
    basis = np.column_stack((np.sin(omega * t), np.cos(omega * t)))
    (a, b), *_ = np.linalg.lstsq(basis, y, rcond=None)
    return np.hypot(a, b), np.arctan2(b, a)


# ---------------------------------------------------------------------------------------------- pointwise


def test_empty_chain_is_fifo_identity_and_returns_new_arrays():
    """An empty chain returns its input unchanged, as a new array that does not alias the caller's input."""
    chain = ArtefactChain()
    chain.reset(0.1, 3, 0, "c")
    x = np.array([1.0, -2.0])
    y = chain.step(0, x)
    assert np.array_equal(y, x) and not np.shares_memory(x, y)
    x[0] = 5.0
    assert y[0] == 1.0


def test_gain_and_bias_scalar_and_per_component():
    """gain and bias act componentwise; a scalar parameter applies to every component."""
    x = np.random.default_rng(1).normal(size=(6, 3))
    y, _ = run([S("gain", {"factor": [1.0, 2.0, -3.0]}), S("bias", {"value": 0.5})], x, 0.1)
    assert np.array_equal(y, x * np.array([1.0, 2.0, -3.0]) + 0.5)
    y, _ = run([S("gain", {"factor": 2.0}), S("bias", {"value": [0.0, 1.0, 2.0]})], x, 0.1)
    assert np.array_equal(y, 2.0 * x + np.array([0.0, 1.0, 2.0]))


def test_quantisation_exact():
    """Quantisation rounds to the nearest multiple of the resolution, per component."""
    x = np.array([[0.26, -0.26, 0.14], [1.04, -0.049, 0.0]])
    y, _ = run([S("quantisation", {"resolution": [0.1, 0.1, 0.5]})], x, 0.1)
    np.testing.assert_allclose(y, [[0.3, -0.3, 0.0], [1.0, 0.0, 0.0]], rtol=0, atol=1e-15)
    x = np.random.default_rng(2).normal(size=1000)
    y, _ = run([S("quantisation", {"resolution": 0.03})], x, 0.1)
    n = y[:, 0] / 0.03
    assert np.allclose(n, np.round(n), rtol=0, atol=1e-9)
    assert np.all(np.abs(y[:, 0] - x) <= 0.015 + 1e-12)


def test_saturation_exact():
    """Saturation clips to [lower, upper]; each bound may be omitted or given per component."""
    x = np.linspace(-3, 3, 13)
    assert np.array_equal(run([S("saturation", {"lower": -1, "upper": 2})], x, 0.1)[0][:, 0], np.clip(x, -1, 2))
    assert np.array_equal(run([S("saturation", {"lower": -1})], x, 0.1)[0][:, 0], np.maximum(x, -1))
    assert np.array_equal(run([S("saturation", {"upper": 0.5})], x, 0.1)[0][:, 0], np.minimum(x, 0.5))
    xv = np.column_stack((x, x))
    y, _ = run([S("saturation", {"lower": [-1, -2], "upper": 1})], xv, 0.1)
    assert np.array_equal(y, np.column_stack((np.clip(x, -1, 1), np.clip(x, -2, 1))))


# ----------------------------------------------------------------------------------- delay, ZOH, signal loss


@pytest.mark.parametrize("steps", [1, 3, 17])
def test_delay_integer_multiple_is_shifted_sinusoid(steps):
    """A delay of an integer number of steps reproduces sin(w(t - D)) exactly, and x_0 before t = D."""
    dt, w = 0.01, 2.3
    t = np.arange(400) * dt
    x = np.sin(w * t + 0.7)
    y = run([S("delay", {"duration": steps * dt})], x, dt)[0][:, 0]
    np.testing.assert_allclose(y[steps:], np.sin(w * (t[steps:] - steps * dt) + 0.7), rtol=0, atol=1e-12)
    assert np.all(y[:steps] == x[0])


@pytest.mark.parametrize("duration, steps", [(0.07, 7), (0.29, 29)])
def test_delay_snaps_round_off_ratio_to_grid(duration, steps):
    """A duration that is a multiple of dt up to round-off (0.07/0.01 = 7.000000000000001,
    0.29/0.01 = 28.999999999999996) is an exact shift by that number of steps."""
    x = np.random.default_rng(3).normal(size=80)
    y = run([S("delay", {"duration": duration})], x, 0.01)[0][:, 0]
    assert np.array_equal(y[steps:], x[:-steps])


@pytest.mark.parametrize("ratio", [0.3, 2.4, 7.75])
def test_delay_non_integer_multiple(ratio):
    """A non-integer delay interpolates the samples linearly (exact), within (w dt)^2/8 of sin(w(t - D))."""
    dt, w = 0.01, 3.0
    t = np.arange(600) * dt
    x = np.sin(w * t + 0.7)
    delay = ratio * dt
    y = run([S("delay", {"duration": delay})], x, dt)[0][:, 0]
    np.testing.assert_allclose(y, np.interp(t - delay, t, x), rtol=0, atol=1e-12)  # np.interp holds x_0 for t < 0
    late = t >= delay
    assert np.max(np.abs(y[late] - np.sin(w * (t[late] - delay) + 0.7))) <= (w * dt) ** 2 / 8 + 1e-12
    assert np.all(y[~late] == x[0])


def test_delay_longer_than_run_holds_first_sample():
    """A delay longer than the run outputs the first sample throughout."""
    x = np.arange(20.0)
    assert np.all(run([S("delay", {"duration": 5.0})], x, 0.1)[0] == 0.0)


@pytest.mark.parametrize("ratio", [1.0, 3.0, 2.5, 0.4])
def test_zoh_exact(ratio):
    """ZOH outputs the (interpolated) input at the latest sampling instant j*period <= t_k."""
    dt = 0.01
    period = ratio * dt
    t = np.arange(200) * dt
    x = np.random.default_rng(4).normal(size=200)
    y = run([S("zoh", {"period": period})], x, dt)[0][:, 0]
    instants = np.arange(0, t[-1] + period, period)
    latest = instants[np.searchsorted(instants, t + 1e-12, side="right") - 1]
    np.testing.assert_allclose(y, np.interp(latest, t, x), rtol=0, atol=1e-12)
    if ratio == 3.0:
        assert np.array_equal(y, x[3 * (np.arange(200) // 3)])


@pytest.mark.parametrize("period, steps", [(0.07, 7), (0.29, 29)])
def test_zoh_round_off_period_samples_on_grid(period, steps):
    """A period that is a multiple of dt up to round-off samples exactly every `steps` grid points."""
    x = np.random.default_rng(8).normal(size=300)
    y = run([S("zoh", {"period": period})], x, 0.01)[0][:, 0]
    assert np.array_equal(y, x[steps * (np.arange(300) // steps)])


def test_signal_loss_events_statistics_and_held_values():
    """Signal loss: start frequency ~ probability among eligible steps, held steps ~ Geometric(1 - e^{-rate dt}),
    the output equals the last pre-loss output during each loss and the input otherwise, for all components."""
    dt, p, rate, n = 0.01, 0.02, 2.0, 200_000
    x = np.column_stack((np.arange(n + 1.0), -np.arange(n + 1.0)))
    y, chain = run([S("signal_loss", {"probability": p, "rate": rate})], x, dt, seed=11)
    events = chain.blocks[0].events
    starts = np.array([e[0] for e in events])
    lengths = np.array([e[1] for e in events])
    assert starts[0] >= 1 and np.all(starts[1:] >= starts[:-1] + lengths[:-1])  # no start inside a loss
    held = np.zeros(n + 1, bool)
    for s, length in events:
        held[s:s + length] = True
        assert np.all(y[s:s + length] == y[s - 1])
    assert np.array_equal(y[~held], x[~held])
    assert np.all(y[held] != x[held])
    eligible = n - np.sum(lengths - 1)
    assert abs(len(events) / eligible - p) < 5 * np.sqrt(p * (1 - p) / eligible)
    q = -np.expm1(-rate * dt)
    full = lengths[:-1]  # the last loss may be cut by the end of the run
    assert abs(full.mean() - 1 / q) < 5 * np.sqrt(1 - q) / q / np.sqrt(full.size)
    assert abs(full.mean() * dt - 1 / rate) < 0.1 / rate  # mean duration 1/rate (up to dt/2 discretisation)


def test_signal_loss_never_with_zero_probability():
    """probability = 0 gives no loss: the output equals the input."""
    x = np.random.default_rng(5).normal(size=500)
    y, chain = run([S("signal_loss", {"probability": 0.0, "rate": 1.0})], x, 0.01)
    assert chain.blocks[0].events == () and np.array_equal(y[:, 0], x)


# ------------------------------------------------------------------------------------------------ dynamics


def ramp_first(t, tau):
    """Unit-ramp response of 1/(tau s + 1) from rest."""
    return np.where(t > 0, t - tau * (1 - np.exp(-np.maximum(t, 0) / tau)), 0.0)


def ramp_second(t, wn, zeta):
    """Unit-ramp response of wn^2/(s^2 + 2 zeta wn s + wn^2) from rest (poles p1 != p2 unless zeta = 1)."""
    tp = np.maximum(t, 0.0)
    if zeta == 1.0:
        return np.where(t > 0, tp - 2 / wn + np.exp(-wn * tp) * (tp + 2 / wn), 0.0)
    p1, p2 = np.roots([1.0, 2 * zeta * wn, wn * wn]).astype(complex)
    r = tp + (p2 * np.expm1(p1 * tp) / p1 - p1 * np.expm1(p2 * tp) / p2) / (p1 - p2)
    return np.where(t > 0, r.real, 0.0)


def onset_step(ramp, t, dt):
    """Response to the input 0 at t = 0 and 1 from t = dt on, linear in between (as the grid samples imply)."""
    return (ramp(t) - ramp(t - dt)) / dt


@pytest.mark.parametrize("tau_steps", [0.2, 1.0, 7.0])
def test_first_order_ramp_and_step_match_analytic(tau_steps):
    """First order: ramp and step responses equal the continuous-time solutions at the grid points."""
    dt = 0.01
    tau = tau_steps * dt
    t = np.arange(300) * dt
    spec = [S("first_order", {"time_constant": tau})]
    np.testing.assert_allclose(run(spec, t, dt)[0][:, 0], ramp_first(t, tau), rtol=0, atol=1e-12)
    step = (t > 0).astype(float)
    expected = onset_step(lambda s: ramp_first(s, tau), t, dt)
    np.testing.assert_allclose(run(spec, step, dt)[0][:, 0], expected, rtol=0, atol=1e-12)
    assert abs(expected[-1] - 1) < 1e-9  # and it settles at unit DC gain


def test_first_order_zero_time_constant_is_identity():
    """time_constant = 0 passes the signal through."""
    x = np.random.default_rng(6).normal(size=(50, 2))
    np.testing.assert_allclose(run([S("first_order", {"time_constant": 0.0})], x, 0.01)[0], x, rtol=0, atol=1e-15)


@pytest.mark.parametrize("zeta", [0.0, 0.3, 1.0, 2.0])
def test_second_order_ramp_and_step_match_analytic(zeta):
    """Second order: ramp and step responses equal the continuous-time solutions at the grid points."""
    dt, wn = 0.01, 12.0
    t = np.arange(400) * dt
    spec = [S("second_order", {"natural_frequency": wn, "damping_ratio": zeta})]
    np.testing.assert_allclose(run(spec, t, dt)[0][:, 0], ramp_second(t, wn, zeta), rtol=0, atol=1e-10)
    step = (t > 0).astype(float)
    expected = onset_step(lambda s: ramp_second(s, wn, zeta), t, dt)
    np.testing.assert_allclose(run(spec, step, dt)[0][:, 0], expected, rtol=0, atol=1e-10)


@pytest.mark.parametrize(
    "spec, transfer",
    [
        (S("first_order", {"time_constant": 0.2}), lambda s: 1 / (0.2 * s + 1)),
        (S("second_order", {"natural_frequency": 6.0, "damping_ratio": 0.2}), lambda s: 36 / (s * s + 2.4 * s + 36)),
    ],
)
def test_dynamics_sine_steady_state_matches_transfer_function(spec, transfer):
    """Steady-state amplitude and phase of the response to a sine equal |G(jw)| and arg G(jw)."""
    dt, w = 0.001, 5.0
    t = np.arange(20_001) * dt
    y = run([spec], np.sin(w * t), dt)[0][:, 0]
    late = t > 10.0  # transients decayed (slowest: e^{-1.2 t})
    amplitude, phase = sine_fit(t[late], y[late], w)
    g = transfer(1j * w)
    assert abs(amplitude / abs(g) - 1) < 1e-4  # linear interpolation of the samples: (w dt)^2/12 = 2e-6
    assert abs(phase - np.angle(g)) < 1e-4


def test_dynamics_start_in_equilibrium_and_act_per_component():
    """Dynamic blocks start in equilibrium with x_0 and process each component independently (bitwise)."""
    x = np.random.default_rng(7).normal(size=(80, 2)) + 3.0
    x[:5] = x[0]
    for spec in (S("first_order", {"time_constant": 0.05}),
                 S("second_order", {"natural_frequency": 20.0, "damping_ratio": 0.5})):
        y = run([spec], x, 0.01)[0]
        np.testing.assert_allclose(y[:5], np.repeat(x[:1], 5, axis=0), rtol=1e-13)
        for c in range(2):
            assert np.array_equal(y[:, c], run([spec], x[:, c], 0.01)[0][:, 0])


# ----------------------------------------------------------------------------------------------- randomness


def test_noise_sample_statistics():
    """White noise: zero mean, per-component variance, no correlation between components or steps."""
    n, variance = 40_000, np.array([0.5, 2.0])
    y = run([S("noise", {"variance": variance.tolist()})], np.zeros((n, 2)), 0.01)[0]
    assert np.all(np.abs(y.mean(axis=0)) < 5 * np.sqrt(variance / n))
    assert np.all(np.abs(y.var(axis=0) / variance - 1) < 5 * np.sqrt(2 / (n - 1)))
    z = y / np.sqrt(variance)
    assert abs(np.mean(z[:, 0] * z[:, 1])) < 5 / np.sqrt(n)
    assert np.all(np.abs(np.mean(z[1:] * z[:-1], axis=0)) < 5 / np.sqrt(n))


def test_drift_variance_and_lag1_autocorrelation():
    """Drift: stationary from the first step with variance std^2, lag-1 autocorrelation e^{-rate dt}."""
    width, n, dt, rate, std = 2000, 200, 0.05, 2.0, 0.3
    chain = ArtefactChain.from_specs([S("drift", {"rate": rate, "std": std})])
    chain.reset(dt, n, 3, "c", width=width)
    d = np.array([chain.step(k, np.zeros(width)) for k in range(n + 1)])
    phi = np.exp(-rate * dt)
    assert abs(d[0].var() / std**2 - 1) < 5 * np.sqrt(2 / width)
    total = d.size
    assert abs(np.mean(d**2) / std**2 - 1) < 5 * np.sqrt(2 / total * (1 + phi**2) / (1 - phi**2))
    r1 = np.sum(d[1:] * d[:-1]) / np.sum(d[:-1] ** 2)
    assert abs(r1 - phi) < 5 * np.sqrt((1 - phi**2) / total)


MIXED = [
    S("gain", {"factor": [1.01, 0.98]}),
    S("noise", {"variance": 0.04}),
    S("delay", {"duration": 0.013}),
    S("signal_loss", {"probability": 0.05, "rate": 8.0}),
    S("zoh", {"period": 0.025}),
    S("first_order", {"time_constant": 0.03}),
    S("second_order", {"natural_frequency": 30.0, "damping_ratio": 0.4}),
    S("drift", {"rate": 0.5, "std": 0.1}),
    S("quantisation", {"resolution": 0.001}),
]
MIXED_INPUT = np.column_stack((np.sin(np.arange(301) * 0.05), np.cos(np.arange(301) * 0.07)))


def test_same_seed_same_outputs_and_realisations_depend_on_seed_connection_index():
    """Outputs are bitwise identical for the same seed and connection, and differ when the seed, the
    connection name or the position of the random block in the chain changes."""
    y1 = run(MIXED, MIXED_INPUT, 0.01, seed=5, connection="a.f->b.f")[0]
    assert np.array_equal(y1, run(MIXED, MIXED_INPUT, 0.01, seed=5, connection="a.f->b.f")[0])
    assert not np.allclose(y1, run(MIXED, MIXED_INPUT, 0.01, seed=6, connection="a.f->b.f")[0])
    assert not np.allclose(y1, run(MIXED, MIXED_INPUT, 0.01, seed=5, connection="a.v->b.v")[0])
    zeros = np.zeros(100)
    first = run([S("noise", {"variance": 1.0})], zeros, 0.01)[0]
    second = run([S("gain", {"factor": 1.0}), S("noise", {"variance": 1.0})], zeros, 0.01)[0]
    assert not np.allclose(first, second)


def test_outputs_do_not_depend_on_process_hash_seed():
    """A fresh interpreter with another PYTHONHASHSEED produces bitwise-identical outputs (stable hash)."""
    code = (
        "import numpy as np, sys; sys.path.insert(0, sys.argv[1]); from tests.test_artefacts import run, MIXED, "
        "MIXED_INPUT; sys.stdout.write(run(MIXED, MIXED_INPUT, 0.01, seed=5, connection='a.f->b.f')[0].tobytes().hex())"
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONHASHSEED="12345")
    out = subprocess.run([sys.executable, "-c", code, root], capture_output=True, text=True, env=env, check=True)
    expected = run(MIXED, MIXED_INPUT, 0.01, seed=5, connection="a.f->b.f")[0]
    assert out.stdout == expected.tobytes().hex()


# ------------------------------------------------------------------- run length and CPU independence

RANDOM = {
    "noise": [S("noise", {"variance": [0.5, 2.0]})],
    "drift": [S("drift", {"rate": 2.0, "std": [0.3, 1.0]})],
    "signal_loss": [S("signal_loss", {"probability": 0.05, "rate": 8.0})],
    "mixed": MIXED,
}
assert {spec.kind for specs in RANDOM.values() for spec in specs} >= {"noise", "drift", "signal_loss"}


@pytest.mark.parametrize("kind", sorted(RANDOM))
@pytest.mark.parametrize("n_short, n_long", [(150, 300), (150, 1237), (0, 40)])
def test_a_run_is_a_prefix_of_a_longer_run_with_the_same_seed(kind, n_short, n_long):
    """The realisation at step k does not depend on n_steps (duration T): with the same seed, connection and
    inputs, a run of n_short steps gives bitwise the first n_short + 1 outputs of a run of n_long steps, for
    every random kind; the signal-loss events are the same (the last one cut at the end of the shorter run)."""
    x = np.random.default_rng(12).normal(size=(n_long + 1, 2))
    short, chain_short = run(RANDOM[kind], x[:n_short + 1], 0.01, seed=4)
    long, chain_long = run(RANDOM[kind], x, 0.01, seed=4)
    assert np.array_equal(short, long[:n_short + 1])
    for a, b in zip(chain_short.blocks, chain_long.blocks):
        if a.kind == "signal_loss":
            assert a.events == tuple((s, min(n, n_short + 1 - s)) for s, n in b.events if s <= n_short)
            assert len(b.events) > 5 or n_short == 0


def reference_delay(x, ratio):
    """Pure-Python delay by ratio*dt: y_k = x_0 for k <= ratio, else (1 - w) x_i + w x_{i+1}, p = k - ratio."""
    y = []
    for k in range(len(x)):
        p = max(k - ratio, 0.0)
        i = math.floor(p)
        w = p - i
        y.append([(1.0 - w) * a + w * b for a, b in zip(x[i], x[i + 1])] if w else list(x[i]))
    return y


def reference_linear(block, x, dt):
    """Pure-Python filter of base.LinearBlock in its documented order from the block's discretisation:
    y_k = C.xi_k + (D + C.G2) u_k, xi_{k+1} = Phi xi_k + ((G1 - G2) + Phi.G2) u_k, xi_0 = (x_eq - G2) u_0."""
    phi, g1, g2, c, d, x_eq = block.discretise(dt)
    n = len(g1)

    def dot(u, v):
        acc = u[0] * v[0]
        for j in range(1, n):
            acc = acc + u[j] * v[j]
        return acc

    out = []
    for comp in range(len(x[0])):
        u = [row[comp] for row in x]
        xi = [(x_eq[r] - g2[r]) * u[0] for r in range(n)]
        y = []
        for uk in u:
            y.append(dot(c, xi) + (d + dot(c, g2)) * uk)
            xi = [dot(phi[r], xi) + ((g1[r] - g2[r]) + dot(phi[r], g2)) * uk for r in range(n)]
        out.append(y)
    return [list(row) for row in zip(*out)]


@pytest.mark.parametrize("spec", [S("delay", {"duration": 0.013}), S("delay", {"duration": 0.0047}),
                                  S("first_order", {"time_constant": 0.03}),
                                  S("second_order", {"natural_frequency": 30.0, "damping_ratio": 0.4}),
                                  S("second_order", {"natural_frequency": 300.0, "damping_ratio": 2.0})])
def test_delay_and_filters_are_bitwise_a_pure_python_reference(spec):
    """No BLAS in the per-step arithmetic: delay interpolation and first/second-order filters equal, bitwise, a
    pure-Python implementation of their documented evaluation order (np.dot or @ through OpenBLAS round
    differently with some CPU kernels, e.g. the AVX-512 one)."""
    dt = 0.01
    x = np.random.default_rng(13).normal(size=(60, 3)).tolist()
    y, chain = run([spec], x, dt)
    if spec.kind == "delay":
        expected = reference_delay(x, spec.params["duration"] / dt)
    else:
        expected = reference_linear(chain.blocks[0], x, dt)
    assert y.tolist() == expected


def test_coefficients_are_plain_floats_from_the_pure_python_expm():
    """Filter and drift coefficients come from the pure-Python base.expm (libm's exp/expm1 and scipy's expm may
    differ in the last bits between platforms and CPU kernels): plain floats, within a few eps of the closed
    forms, and expm agrees with scipy.linalg.expm to a few eps (normwise) on the matrices foh builds."""
    from scipy.linalg import expm as scipy_expm

    from fmicpem.artefacts.base import expm, foh

    tau, dt = 0.03, 0.01
    phi, g1, g2 = foh([[-1 / tau]], [1 / tau], dt)
    assert all(type(v) is float for v in (phi[0][0], g1[0], g2[0]))
    e = math.exp(-dt / tau)
    assert abs(phi[0][0] - e) <= 4 * math.ulp(e) and abs(g1[0] + math.expm1(-dt / tau)) <= 4 * math.ulp(g1[0])
    assert abs(g2[0] - (1 - tau / dt * g1[0])) <= 1e-15
    for x in (1e-9, 1e-4, 0.05, 1.0):
        (ex, f), _ = expm([[-x, 1.0], [0.0, 0.0]])
        assert abs(ex - math.exp(-x)) <= 4 * math.ulp(ex) and abs(x * f + math.expm1(-x)) <= 4 * math.ulp(x * f)
    for wn, zeta, step in ((30.0, 0.4, 1e-3), (300.0, 1.0, 1e-2), (5000.0, 0.7, 1e-3), (0.3, 0.0, 1e-2)):
        a = [[0.0, wn * step, 0.0, 0.0], [-wn * step, -2 * zeta * wn * step, wn * step, 0.0],
             [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]]
        ours, ref = np.array(expm(a)), scipy_expm(np.array(a))
        assert np.max(np.abs(ours - ref)) <= 16 * np.finfo(float).eps * np.max(np.abs(ref)), (wn, zeta, step)


@pytest.mark.skipif(platform.machine().lower() not in ("x86_64", "amd64"), reason="OpenBLAS x86-64 kernel names")
def test_outputs_do_not_depend_on_the_openblas_kernel():
    """A fresh interpreter forced onto OpenBLAS's oldest x86-64 kernel (Prescott: SSE3, no FMA) computes the same
    bytes as this one (whatever kernel this CPU selects: Haswell, SkylakeX, ...). The chain is MIXED without
    its final quantisation, which would hide differences in the last bits."""
    code = (
        "import numpy as np, sys; sys.path.insert(0, sys.argv[1]); from tests.test_artefacts import run, MIXED, "
        "MIXED_INPUT; sys.stdout.write(run(MIXED[:-1], MIXED_INPUT, 0.01, seed=5)[0].tobytes().hex())"
    )
    assert MIXED[-1].kind == "quantisation"
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, OPENBLAS_CORETYPE="Prescott")
    out = subprocess.run([sys.executable, "-c", code, root], capture_output=True, text=True, env=env, check=True)
    assert out.stdout == run(MIXED[:-1], MIXED_INPUT, 0.01, seed=5)[0].tobytes().hex()


# ---------------------------------------------------------------------------------------- master protocol


def test_iterations_with_state_restore_are_bitwise_reproducible():
    """Iterating each step with other inputs and restoring the state (or not) before the final input gives
    bitwise the outputs of a single pass: no random number is re-drawn, nothing depends on the iteration."""
    reference = run(MIXED, MIXED_INPUT, 0.01, seed=2)[0]
    rng = np.random.default_rng(0)
    chain = ArtefactChain.from_specs(MIXED)
    chain.reset(0.01, len(MIXED_INPUT) - 1, 2, "ship.f->rig.f")
    for k, xk in enumerate(MIXED_INPUT):
        s = chain.get_state()
        trial = xk + rng.normal(size=2)
        for _ in range(3):
            chain.set_state(s)
            first = chain.step(k, trial)
            chain.set_state(s)
            assert np.array_equal(chain.step(k, trial), first)
        if k % 2:
            chain.step(k, xk + 1.0)  # a repeat without set_state is allowed too
        chain.set_state(s)
        assert np.array_equal(chain.step(k, xk), reference[k])


def test_rewinding_several_steps_reproduces_outputs():
    """Restoring an older state and replaying the same inputs reproduces the outputs bitwise."""
    chain = ArtefactChain.from_specs(MIXED)
    chain.reset(0.01, 300, 9, "c")
    out = [chain.step(k, MIXED_INPUT[k]) for k in range(21)]
    s = chain.get_state()
    out += [chain.step(k, MIXED_INPUT[k]) for k in range(21, 60)]
    chain.set_state(s)
    replay = [chain.step(k, MIXED_INPUT[k]) for k in range(21, 60)]
    assert np.array_equal(np.array(out[21:]), np.array(replay))


def test_protocol_errors():
    """Misuse raises ArtefactError: step before reset, skipped or out-of-range index, wrong shape, restoring
    a later state, per-component parameter of the wrong length (at reset with width, or at step 0)."""
    chain = ArtefactChain.from_specs([S("gain", {"factor": [1.0, 2.0]})])
    with pytest.raises(ArtefactError, match="reset"):
        chain.step(0, np.ones(2))
    chain.reset(0.1, 2, 0, "c")
    with pytest.raises(ArtefactError, match="out of order"):
        chain.step(1, np.ones(2))
    with pytest.raises(ArtefactError, match="factor has 2 components"):
        chain.step(0, np.ones(3))
    chain.step(0, np.ones(2))
    with pytest.raises(ArtefactError, match="shape"):
        chain.step(1, np.ones(3))
    with pytest.raises(ArtefactError, match="out of order"):
        chain.step(2, np.ones(2))
    with pytest.raises(ArtefactError, match="restore"):
        chain.set_state(1)
    chain.step(1, np.ones(2))
    chain.step(2, np.ones(2))
    with pytest.raises(ArtefactError, match="out of order"):
        chain.step(3, np.ones(2))
    with pytest.raises(ArtefactError, match="factor"):
        chain.reset(0.1, 2, 0, "c", width=3)
    with pytest.raises(ArtefactError, match="dt"):
        chain.reset(0.0, 2, 0, "c")


# --------------------------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "kind, params, words",
    [
        ("signal_loss", {"probability": 1.5, "rate": 1.0}, ["signal_loss", "probability", "[0, 1)", "1.5"]),
        ("signal_loss", {"probability": 1.0, "rate": 1.0}, ["probability", "1.0"]),
        ("signal_loss", {"probability": 0.1, "rate": 0.0}, ["rate", "> 0"]),
        ("noise", {"variance": -1.0}, ["noise", "variance", "-1.0"]),
        ("noise", {"variance": [1.0, -2.0]}, ["variance", "-2.0"]),
        ("delay", {"duration": -0.1}, ["delay", "duration", "-0.1"]),
        ("first_order", {"time_constant": -1.0}, ["first_order", "time_constant"]),
        ("second_order", {"natural_frequency": 0.0, "damping_ratio": 0.5}, ["natural_frequency"]),
        ("second_order", {"natural_frequency": 1.0, "damping_ratio": -0.1}, ["damping_ratio"]),
        ("zoh", {"period": 0.0}, ["zoh", "period"]),
        ("quantisation", {"resolution": 0.0}, ["quantisation", "resolution"]),
        ("drift", {"rate": -1.0, "std": 1.0}, ["drift", "rate"]),
        ("drift", {"rate": 1.0, "std": -1.0}, ["drift", "std"]),
        ("saturation", {"lower": 1.0, "upper": 0.0}, ["saturation", "lower", "upper"]),
        ("gain", {"factor": float("nan")}, ["gain", "factor", "finite", "nan"]),
        ("bias", {"value": float("inf")}, ["bias", "value", "finite"]),
        ("delay", {"duration": "0.1"}, ["delay", "duration", "number"]),
        ("delay", {"duration": [0.1, 0.2]}, ["delay", "duration", "number"]),
        ("delay", {}, ["delay", "missing", "duration"]),
        ("delay", {"duration": 0.1, "durration": 0.1}, ["delay", "unknown parameter", "durration"]),
        ("lag", {"duration": 0.1}, ["unknown artefact kind", "lag"]),
    ],
)
def test_validation_errors_name_kind_parameter_and_value(kind, params, words):
    """Invalid specifications raise a one-line ArtefactError (a ValueError) naming kind, parameter and value."""
    with pytest.raises(ArtefactError) as info:
        make_artefact(S(kind, params))
    assert isinstance(info.value, ValueError)
    message = str(info.value)
    assert "\n" not in message and all(word in message for word in words), message


def test_every_kind_builds_and_runs():
    """Every kind of PARAMETERS is implemented, accepts its documented parameters and runs on a vector signal."""
    valid = {"gain": {"factor": 2.0}, "bias": {"value": 1.0}, "noise": {"variance": 1.0}, "delay": {"duration": 0.1},
             "signal_loss": {"probability": 0.1, "rate": 1.0}, "quantisation": {"resolution": 0.1},
             "zoh": {"period": 0.1}, "saturation": {}, "first_order": {"time_constant": 0.1},
             "second_order": {"natural_frequency": 1.0, "damping_ratio": 0.7}, "drift": {"rate": 1.0, "std": 1.0},
                 "hold": {"starts": [0.1], "durations": [0.05]}, "profile": {"times": [0.0, 1.0], "values": [0.0, 1.0]}}
    assert set(valid) == set(PARAMETERS)
    for kind, params in valid.items():
        assert make_artefact(S(kind, params)).kind == kind
        y = run([S(kind, params)], np.ones((10, 3)), 0.05)[0]
        assert y.shape == (10, 3) and np.all(np.isfinite(y))


def test_hold_replays_the_events_of_a_signal_loss_realisation():
    """A ``hold`` with the events a ``signal_loss`` drew (converted to seconds) gives the same output bitwise,
    and it rejects events that are not one duration per start."""
    dt, n = 5e-3, 4000
    x = np.sin(np.arange(n + 1) * dt * 3.0)
    loss = ArtefactChain.from_specs([ArtefactSpec("signal_loss", {"probability": 0.01, "rate": 10.0})])
    loss.reset(dt, n, 7, "c")
    lost = np.array([loss.step(k, np.array([v]))[0] for k, v in enumerate(x)])
    events = loss.blocks[0].events
    assert len(events) > 10
    hold = ArtefactChain.from_specs([ArtefactSpec("hold", {"starts": [k * dt for k, _ in events],
                                                          "durations": [(m - 0.5) * dt for _, m in events]})])
    hold.reset(dt, n, 0, "c")
    held = np.array([hold.step(k, np.array([v]))[0] for k, v in enumerate(x)])
    assert np.array_equal(held, lost)
    with pytest.raises(ArtefactError, match="durations"):
        make_artefact(ArtefactSpec("hold", {"starts": [0.1, 0.2], "durations": [0.05]}))


def test_profile_adds_the_interpolated_offset():
    chain = ArtefactChain.from_specs([ArtefactSpec("profile", {"times": [0.1, 0.3], "values": [1.0, 3.0]})])
    chain.reset(0.1, 5, 0, "c")
    out = [chain.step(k, np.array([10.0, 20.0])) for k in range(6)]
    assert np.allclose([o[0] for o in out], [11, 11, 12, 13, 13, 13]) and np.allclose(out[2], [12, 22])


def test_a_profile_with_one_column_per_component_offsets_each_component_by_its_own():
    """Two columns: component 0 gets 1 -> 3, component 1 gets -1 -> 0, each linear between t = 0.1 and 0.3."""
    spec = ArtefactSpec("profile", {"times": [0.1, 0.3], "values": [[1.0, -1.0], [3.0, 0.0]]})
    chain = ArtefactChain.from_specs([spec])
    chain.reset(0.1, 5, 0, "c", width=2)
    out = np.array([chain.step(k, np.array([10.0, 20.0])) for k in range(6)])
    assert np.allclose(out[:, 0], [11, 11, 12, 13, 13, 13]) and np.allclose(out[:, 1], [19, 19, 19.5, 20, 20, 20])
    with pytest.raises(ArtefactError, match="values has 2 components but the signal has 3"):
        ArtefactChain.from_specs([spec]).reset(0.1, 5, 0, "c", width=3)


SERIES = {"gain": {"factor": [1.03, 0.97]}, "bias": {"value": [0.2, -0.1]}, "noise": {"variance": [0.5, 2.0]},
          "delay": {"duration": 0.0137}, "signal_loss": {"probability": 0.05, "rate": 8.0},
          "quantisation": {"resolution": [0.3, 0.05]}, "zoh": {"period": 0.023},
          "saturation": {"lower": -1.0, "upper": [0.8, 1.5]}, "first_order": {"time_constant": 0.03},
          "second_order": {"natural_frequency": 30.0, "damping_ratio": 0.4}, "drift": {"rate": 2.0, "std": [0.3, 1.0]},
          "hold": {"starts": [0.05, 0.4], "durations": [0.03, 0.2]},
          "profile": {"times": [0.0, 2.0], "values": [0.0, 1.0]}}


@pytest.mark.parametrize("specs", [[S(kind, params)] for kind, params in SERIES.items()] + [MIXED],
                         ids=[*SERIES, "mixed"])
def test_a_whole_run_at_once_is_bitwise_the_stepped_run(specs):
    """ArtefactChain.run (each block's vectorised series, used by the diagnosis's offline replays) gives bitwise
    the outputs of step() called row by row, for every kind, on a two-component signal with the same seed."""
    assert set(SERIES) == set(PARAMETERS)
    x = np.random.default_rng(3).normal(size=(601, 2))
    stepped, _ = run(specs, x, 0.01, seed=5)
    chain = ArtefactChain.from_specs(specs)
    chain.reset(0.01, 600, 5, "ship.f->rig.f", width=2)
    assert np.array_equal(chain.run(x), stepped)
    assert chain.get_state() == 600
    with pytest.raises(ArtefactError, match="fresh reset"):
        chain.run(x)
