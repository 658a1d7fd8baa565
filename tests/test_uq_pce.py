"""Sparse PCE (fmicpem.uq.pce): Ishigami Sobol' indices and moments, numpy predictor, moment check,
convergence on nested prefixes."""

from math import comb

import numpy as np
import openturns as ot
import pytest

from fmicpem.uq.design import nested_lhs
from fmicpem.uq import pce
from fmicpem.uq.pce import SparsePCE, check_moments, hyperbolic_size, pce_convergence

A, B = 7.0, 0.1
DIST = ot.JointDistribution([ot.Uniform(-np.pi, np.pi)] * 3)


def ishigami(x):
    return np.sin(x[:, 0]) + A * np.sin(x[:, 1]) ** 2 + B * x[:, 2] ** 4 * np.sin(x[:, 0])


def ishigami_analytic():
    """Mean, variance, first-order, total and the (1, 3) second-order Sobol' indices (Ishigami & Homma)."""
    v1 = 0.5 * (1 + B * np.pi ** 4 / 5) ** 2
    v2 = A ** 2 / 8
    v13 = B ** 2 * np.pi ** 8 * (1 / 18 - 1 / 50)
    v = v1 + v2 + v13
    return A / 2, v, np.array([v1, v2, 0]) / v, np.array([v1 + v13, v2, v13]) / v, v13 / v


@pytest.fixture(scope="module")
def design():
    d = nested_lhs(DIST, 25, levels=3, seed=2)
    return d, ishigami(d.x)


@pytest.fixture(scope="module")
def fitted(design):
    d, y = design
    return SparsePCE(DIST, degrees=range(1, 16)).fit(d.x, y)


def test_ishigami_sobol_indices_from_200_lhs_points(fitted):
    """First-order and total Sobol' indices within 0.02 of the analytic values, S_13 within 0.02 and the
    other second-order indices ~ 0, with 200 LHS points."""
    _, _, s, st, s13 = ishigami_analytic()
    assert fitted.n == 200
    assert np.abs(fitted.first_order - s).max() < 0.02
    assert np.abs(fitted.total_order - st).max() < 0.02
    assert fitted.second_order[0, 2] == pytest.approx(s13, abs=0.02)
    assert abs(fitted.second_order[0, 1]) < 0.01 and abs(fitted.second_order[1, 2]) < 0.01
    assert np.allclose(fitted.second_order, fitted.second_order.T, equal_nan=True)


def test_ishigami_moments_and_loo(fitted):
    """E = a_0 (2.19) and Var = sum a^2 (2.21) within 1 % of the analytic moments; small LOO error; the
    chosen degree has the smallest LOO error of those tried."""
    mean, var, *_ = ishigami_analytic()
    assert fitted.mean == pytest.approx(mean, rel=0.01)
    assert fitted.variance == pytest.approx(var, rel=0.01)
    assert fitted.loo_error < 1e-3
    assert fitted.loo_error == min(fitted.degree_loo.values()) == fitted.degree_loo[fitted.degree]
    assert fitted.moments.consistent


def test_numpy_prediction_matches_openturns(fitted):
    """The numpy evaluation of the selected basis reproduces OpenTURNS' metamodel to 1e-10, also across
    chunk boundaries, on mixed Normal / Uniform / LogNormal inputs too."""
    x = np.asarray(DIST.getSample(1000))
    ref = np.asarray(fitted.result.getMetaModel()(x)).ravel()
    assert np.abs(fitted.predict(x, chunk_size=333) - ref).max() < 1e-10
    mixed = ot.JointDistribution([ot.Normal(1, 0.1), ot.Uniform(0, 2), ot.LogNormal(0, 0.3)])
    X = np.asarray(mixed.getSample(80))
    r = SparsePCE(mixed, degrees=range(1, 5)).fit(X, np.exp(X[:, 0]) * X[:, 1] + X[:, 2] ** 2)
    Xt = np.asarray(mixed.getSample(500))
    assert np.abs(r.predict(Xt) - np.asarray(r.result.getMetaModel()(Xt)).ravel()).max() < 1e-10


def test_moment_check_flags_disagreement(design):
    """Moments consistent with the sample pass; a mean off by 10 standard errors or a variance off by half
    is flagged, with a message naming the moment."""
    _, y = design
    se = y.std(ddof=1) / np.sqrt(len(y))
    assert check_moments(y, y.mean() + se, y.var(ddof=1)).consistent
    bad = check_moments(y, y.mean() + 10 * se, y.var(ddof=1))
    assert not bad.consistent and "mean" in bad.message and "variance" not in bad.message
    worse = check_moments(y, y.mean(), 0.5 * y.var(ddof=1))
    assert not worse.consistent and "variance" in worse.message


def test_convergence_on_nested_prefixes(design):
    """One PCE per nested size with a table of N, LOO, moments and indices; the LOO error falls from the
    smallest to the largest size and the largest size gets the indices right."""
    d, y = design
    conv = pce_convergence(SparsePCE(DIST, degrees=range(1, 16)), d.x, y, d.sizes)
    table = conv.table()
    assert list(table["N"]) == [25, 50, 100, 200]
    assert {"loo_error", "mean", "std", "S_X0", "ST_X2", "moments_ok"} <= set(table.columns)
    assert table["loo_error"].iloc[-1] < table["loo_error"].iloc[0] / 100
    assert table["ST_X2"].iloc[-1] == pytest.approx(ishigami_analytic()[3][2], abs=0.02)
    with pytest.raises(ValueError, match="exceeds"):
        pce_convergence(SparsePCE(DIST), d.x, y, [400])


def test_hyperbolic_truncation_set_size():
    """|A_q^{M,p}| (2.12) counts q-norms <= p: 1481 terms for M = 12, q = 0.75, p = 6 (thesis Sec. 5.1.1),
    C(M + p, p) for q = 1, and OpenTURNS' hyperbolic enumeration lists exactly these terms first."""
    assert hyperbolic_size(12, 6, 0.75) == 1481
    assert hyperbolic_size(4, 5, 1.0) == comb(9, 5)
    enum = ot.HyperbolicAnisotropicEnumerateFunction(3, 0.5)
    n = hyperbolic_size(3, 6, 0.5)
    qnorm = [sum(a ** 0.5 for a in enum(i)) ** 2 for i in range(n + 1)]
    assert max(qnorm[:n]) <= 6 + 1e-9 < qnorm[n]


DECOMPOSITION_KEY = "LeastSquaresMetaModelSelection-DecompositionMethod"


def test_cholesky_selection_equals_the_svd_one_and_leaves_the_resource_map_as_it_was(design, fitted, monkeypatch):
    """LARS's LOO through the Cholesky factor (LARS_DECOMPOSITION) picks the same degree and basis, with the
    same LOO error and coefficients to rounding, as through OpenTURNS' default SVD; the user's ResourceMap
    setting is restored after the fit."""
    assert pce.LARS_DECOMPOSITION == "Cholesky"
    assert ot.ResourceMap.GetAsString(DECOMPOSITION_KEY) == "SVD"
    d, y = design
    monkeypatch.setattr(pce, "LARS_DECOMPOSITION", "SVD")
    reference = SparsePCE(DIST, degrees=range(1, 16)).fit(d.x, y)
    assert fitted.degree == reference.degree
    assert np.array_equal(fitted.basis.multi_indices, reference.basis.multi_indices)
    assert fitted.loo_error == pytest.approx(reference.loo_error, rel=1e-8)
    assert np.allclose(fitted.coefficients, reference.coefficients, rtol=0, atol=1e-10)
    assert ot.ResourceMap.GetAsString(DECOMPOSITION_KEY) == "SVD"


def test_repeated_points_fall_back_to_svd(monkeypatch):
    """Ten points repeated six times make the Gram matrix singular: Cholesky raises there, and the fit is the
    one SVD gives."""
    x = np.repeat(np.random.default_rng(1).uniform(-np.pi, np.pi, (10, 3)), 6, axis=0)
    y = ishigami(x)
    fitter = SparsePCE(DIST, degrees=range(1, 6))
    with pytest.raises(RuntimeError, match="NotSymmetricDefinitePositive"):
        fitter._lars(x, y, 5, "Cholesky")
    fitted = fitter.fit(x, y)
    monkeypatch.setattr(pce, "LARS_DECOMPOSITION", "SVD")
    reference = fitter.fit(x, y)
    assert fitted.degree == reference.degree
    assert np.array_equal(fitted.coefficients, reference.coefficients)
    assert ot.ResourceMap.GetAsString(DECOMPOSITION_KEY) == "SVD"
