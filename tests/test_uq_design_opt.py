"""Optimal control-system design (fmicpem.uq.design_opt, thesis Eq. 3.12) on problems with known optima."""

import numpy as np
import pytest

from fmicpem.uq.design_opt import optimal_design
from fmicpem.uq.limit_state import LimitState

A = np.array([1.0, 4.0, 0.5])


class Linear:
    """phi = 1 - a . theta, returned as mean (PCE-like) or (mean, std) (PCK-like)."""

    def __init__(self, with_std, std=0.0):
        self.with_std, self.std = with_std, std

    def predict(self, X):
        mean = 1.0 - np.atleast_2d(X) @ A
        return (mean, np.full(len(mean), self.std)) if self.with_std else mean


def cost(theta):
    """Cost of tight tolerances: sum of 1 / theta_i over the controlled components 0 and 1."""
    return 1 / theta[0] + 1 / theta[1]


def test_known_optimum_of_tolerance_cost():
    """min 1/t0 + 1/t1 s.t. a0 t0 + a1 t1 + a2 t2_nominal <= 1 - phi_adm (w2 = 0): the optimum is
    t_i = c / (sqrt(a_i) (sqrt(a0) + sqrt(a1))), c = 1 - phi_adm - a2 t2, with the constraint active."""
    nominal = np.array([0.05, 0.05, 0.1])
    out = optimal_design(Linear(False), Linear(True), LimitState(0.7), nominal, {0: (0.001, 0.5), 1: (0.001, 0.5)},
                         cost, w1=1.0, w2=0.0, n_starts=5, seed=0)
    c = 1 - 0.7 - A[2] * nominal[2]
    expected = c / (np.sqrt(A[:2]) * np.sqrt(A[:2]).sum())
    assert out.feasible and out.n_feasible >= 1
    assert out.theta[:2] == pytest.approx(expected, rel=1e-4)
    assert out.theta[2] == nominal[2]
    assert out.constraint == pytest.approx(0.0, abs=1e-7)
    assert out.cost == pytest.approx(cost(expected), rel=1e-6) and out.phi_pck_mean == pytest.approx(0.7, abs=1e-7)


def test_sigma_margin_and_infeasible_problem():
    """A safety margin of k sigma moves the active constraint to phi = phi_adm + k sigma; an unreachable
    phi_adm is reported as infeasible."""
    nominal = np.zeros(3)
    bounds = {0: (0.001, 0.5), 1: (0.001, 0.5)}
    out = optimal_design(Linear(False), Linear(True, std=0.02), LimitState(0.7), nominal, bounds, cost, w2=0.0,
                         k_sigma=2.0, n_starts=4)
    assert out.feasible and out.phi_pck_mean == pytest.approx(0.74, abs=1e-6)
    bad = optimal_design(Linear(False), Linear(True), LimitState(1.5), nominal, bounds, cost, n_starts=3)
    assert not bad.feasible and bad.n_feasible == 0 and bad.constraint < 0
