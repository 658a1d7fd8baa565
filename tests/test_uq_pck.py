"""PC-Kriging (fmicpem.uq.pck): numpy Matern 5/2 predictor against OpenTURNS, interpolation, gain over the
PCE alone, seeds."""

import pickle

import numpy as np
import openturns as ot
import pytest

from fmicpem.uq.design import nested_lhs
from fmicpem.uq.pck import PCK, matern52

DIST = ot.JointDistribution([ot.Normal(1, 0.1), ot.Uniform(0, 2), ot.Normal(0, 1), ot.Uniform(-1, 1)])


def model(x):
    return np.exp(0.5 * x[:, 0]) * np.sin(2 * x[:, 1]) + 0.3 * x[:, 2] ** 2 + np.abs(x[:, 3])


@pytest.fixture(scope="module")
def fitted():
    d = nested_lhs(DIST, 60, seed=1)
    return PCK(DIST, seed=3).fit(d.x, model(d.x))


def test_matern52_matches_openturns():
    """The closed-form Matern 5/2 correlation equals OpenTURNS' MaternModel(nu = 2.5) with unit amplitude."""
    scale = np.array([0.3, 2.0, 0.7])
    a, b = np.random.default_rng(0).normal(size=(5, 3)), np.random.default_rng(1).normal(size=(4, 3))
    cov = ot.MaternModel(list(scale), [1.0], 2.5)
    ref = np.array([[cov(list(p), list(q))[0, 0] for q in b] for p in a])
    assert np.abs(matern52(a, b, scale) - ref).max() < 1e-12


def test_numpy_predictor_matches_openturns(fitted):
    """Mean and variance of the numpy predictor (universal Kriging with the PCE trend) agree with
    GaussianProcessRegression and GaussianProcessConditionalCovariance to 1e-10 on 2000 points, chunked."""
    x = np.asarray(DIST.getSample(2000))
    mean, std = fitted.predict(x, chunk_size=700)
    ref_mean = np.asarray(fitted.gp.getMetaModel()(x)).ravel()
    ref_var = np.asarray(ot.GaussianProcessConditionalCovariance(fitted.gp).getConditionalMarginalVariance(x)).ravel()
    assert np.abs(mean - ref_mean).max() < 1e-10
    assert np.abs(std ** 2 - ref_var).max() < 1e-10 * fitted.amplitude ** 2 + 1e-14


def test_interpolates_the_design_and_beats_the_pce(fitted):
    """At the design points the mean reproduces Y and the std vanishes; on 5000 validation points the
    PC-Kriging error is below the PCE's (|x4| is not polynomial)."""
    mean, std = fitted.predict(fitted.X)
    assert np.abs(mean - fitted.Y).max() < 1e-8 and std.max() < 1e-5 * fitted.amplitude
    x = np.asarray(DIST.getSample(5000))
    y = model(x)
    err_pck = np.mean((fitted.predict(x)[0] - y) ** 2) / y.var()
    err_pce = np.mean((fitted.pce.predict(x) - y) ** 2) / y.var()
    assert err_pck < 0.7 * err_pce
    assert fitted.n_starts == 10 and np.all(fitted.scale > 0)


def test_same_seed_same_fit():
    """Two fits with the same seed give identical hyperparameters and predictions."""
    d = nested_lhs(DIST, 30, seed=4)
    a, b = (PCK(DIST, n_starts=3, seed=9).fit(d.x, model(d.x)) for _ in range(2))
    assert np.array_equal(a.scale, b.scale) and a.amplitude == b.amplitude
    x = d.x[:5] + 0.01
    assert np.array_equal(a.predict(x)[0], b.predict(x)[0])


def test_pickle_round_trip(fitted):
    """A fitted PCK (with its PCE) survives pickle and predicts the same numbers afterwards."""
    again = pickle.loads(pickle.dumps(fitted))
    x = np.asarray(DIST.getSample(50))
    assert np.array_equal(again.predict(x)[0], fitted.predict(x)[0])
    assert np.array_equal(again.pce.predict(x), fitted.pce.predict(x))
