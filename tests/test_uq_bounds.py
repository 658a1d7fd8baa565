"""RQ3 bounds (fmicpem.uq.bounds) and Step 4 assessment (fmicpem.uq.assess) on surrogates with known
admissible regions."""

import numpy as np
import pytest
from scipy.stats import norm

from fmicpem.uq.assess import assess
from fmicpem.uq.bounds import FidelityBounds
from fmicpem.uq.limit_state import LimitState


class Surrogate:
    """phi = f(theta) with a constant std, as a PCK-like predictor (and a PCE-like one through .pce)."""

    def __init__(self, f, std=0.05):
        self.f, self.std = f, std

    def predict(self, X):
        X = np.atleast_2d(X)
        return self.f(X), np.full(len(X), self.std)


A = np.array([0.5, 2.0, 1.0])
NOMINAL = np.array([0.1, 0.05, 0.0])
RANGES = np.array([[0.0, 1.0], [0.0, 0.5], [-1.0, 1.0]])
LINEAR = Surrogate(lambda X: 1.0 - X @ A)
ADM = LimitState(0.7)


def test_linear_fidelity_intervals():
    """phi = 1 - a . theta: theta_i is admissible below (1 - phi_adm - sum_{j != i} a_j theta0_j) / a_i, the
    root found to 1e-9; the scan records mean, std and probability on the grid."""
    for iv in FidelityBounds(LINEAR, ADM, NOMINAL, RANGES).intervals():
        i = iv.index
        others = A @ NOMINAL - A[i] * NOMINAL[i]
        edge = (1 - 0.7 - others) / A[i]
        expected = [(RANGES[i, 0], edge)] if edge < RANGES[i, 1] else [tuple(RANGES[i])]
        assert len(iv.intervals) == 1
        assert iv.intervals[0] == pytest.approx(expected[0], abs=1e-9), i
        assert iv.probability.shape == iv.grid.shape == iv.mean.shape == iv.std.shape


def test_two_sided_interval_and_failure_above():
    """phi = 1 - (theta_0 - 0.5)^2 with phi_adm = 0.96: admissible for |theta_0 - 0.5| < 0.2; with failure
    'above' the admissible set is the complement (two intervals)."""
    quad = Surrogate(lambda X: 1.0 - (X[:, 0] - 0.5) ** 2)
    below = FidelityBounds(quad, LimitState(0.96), NOMINAL, RANGES).intervals()[0].intervals
    assert below == [pytest.approx((0.3, 0.7), abs=1e-9)]
    above = FidelityBounds(quad, LimitState(0.96, "above"), NOMINAL, RANGES).intervals()[0].intervals
    assert above == [pytest.approx((0.0, 0.3), abs=1e-9), pytest.approx((0.7, 1.0), abs=1e-9)]


def test_two_d_map_matches_the_half_plane():
    """The (0, 1) map, others nominal, marks admissible exactly where 1 - a0 t0 - a1 t1 > 0.7 (grid arrays
    indexed [j, i]) and its probability is Phi((mu - phi_adm) / sigma)."""
    m = FidelityBounds(LINEAR, ADM, NOMINAL, RANGES).map(0, 1, n=41)
    T0, T1 = np.meshgrid(m.xi, m.xj)
    phi = 1 - A[0] * T0 - A[1] * T1 - A[2] * NOMINAL[2]
    clear = np.abs(phi - 0.7) > 1e-12  # grid points on the line itself depend on rounding
    assert m.admissible.shape == (41, 41) and clear.sum() > 1500
    assert np.array_equal(m.admissible[clear], (phi > 0.7)[clear])
    assert np.allclose(m.probability, norm.cdf((phi - 0.7) / 0.05))


def test_check_one_theta():
    """check() returns (admissible, P[phi >= phi_adm] = Phi((mu - phi_adm) / sigma), mu, sigma)."""
    bounds = FidelityBounds(LINEAR, ADM, NOMINAL, RANGES)
    admissible, probability, mu, sigma = bounds.check([0.2, 0.05, 0.0])
    assert admissible and mu == pytest.approx(0.8) and sigma == 0.05
    assert probability == pytest.approx(norm.cdf(0.1 / 0.05))
    assert not bounds.check([0.2, 0.2, 0.0]).admissible


def test_assess_predicts_with_both_surrogates():
    """assess() gives the PCE value, the PCK mean and std and P[admissible] for each theta row."""
    pce = type("PCE", (), {"predict": lambda self, X: 1.0 - np.atleast_2d(X) @ A + 0.01})()
    out = assess(np.array([[0.2, 0.05, 0.0], [0.0, 0.0, 0.5]]), pce=pce, pck=LINEAR, limit_state=ADM)
    assert out.pce == pytest.approx([0.81, 0.51])
    assert out.pck_mean == pytest.approx([0.8, 0.5]) and out.pck_std == pytest.approx([0.05, 0.05])
    assert out.probability == pytest.approx(norm.cdf([2.0, -4.0]))
    assert assess([0.0, 0.0, 0.0], pce=pce).pck_mean is None
    with pytest.raises(ValueError):
        assess([0.0, 0.0, 0.0])


def test_limit_state_sides():
    """The margin is phi - phi_adm for failure below and phi_adm - phi above; a zero std gives a step."""
    assert LimitState(0.7).margin(0.9) == pytest.approx(0.2)
    assert LimitState(0.7, "above").margin(0.9) == pytest.approx(-0.2)
    assert list(LimitState(0.7).probability_admissible(np.array([0.6, 0.8]), np.zeros(2))) == [0.0, 1.0]
    with pytest.raises(ValueError):
        LimitState(0.7, "left")
