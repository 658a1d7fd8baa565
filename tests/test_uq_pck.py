"""PC-Kriging (fmicpem.uq.pck): numpy Matern 5/2 predictor against OpenTURNS, interpolation, gain over the
PCE alone, seeds, the starts on a process pool."""

import pickle

import numpy as np
import openturns as ot
import pytest

from fmicpem.execution.backends import spawned_pool
from fmicpem.uq.design import nested_lhs
from fmicpem.uq.pck import NO_SUCCESS, PCK, matern52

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


class Recording:
    """An executor passing its tasks on to ``pool`` and keeping their futures."""

    def __init__(self, pool):
        self.pool, self.futures = pool, []

    def submit(self, fn, *args):
        self.futures.append(self.pool.submit(fn, *args))
        return self.futures[-1]


def test_starts_on_a_process_pool_give_bitwise_the_same_fit():
    """Same seed, same fit for every worker count: a PCK on 80 points of the 4-D function with 6 BOBYQA starts
    (5 LHS and an extra start_scale), fitted in one ot.MultiStart (executor None) and with one task per start
    on a 2-process pool, has bitwise the same optimal log-likelihood, length scales, amplitude, trend
    coefficients and predicted mean and std on 500 points. The starts reach different optima, so the pick of
    the best one is exercised, and the pool's fit is the best of its tasks."""
    d = nested_lhs(DIST, 80, seed=2)
    x, y = d.x, model(d.x)
    fitter, extra = PCK(DIST, n_starts=5, seed=11), 0.5 * (x.max(axis=0) - x.min(axis=0))
    alone = fitter.fit(x, y, start_scale=extra)
    with spawned_pool(2) as pool:
        recording = Recording(pool)
        pooled = fitter.fit(x, y, pce_result=alone.pce, start_scale=extra, executor=recording)
    optima = [f.result()[0] for f in recording.futures]
    assert len(optima) == 6 and len(set(optima)) > 1 and pooled.log_likelihood == max(optima)
    assert pooled.log_likelihood == alone.log_likelihood and pooled.amplitude == alone.amplitude
    assert np.array_equal(pooled.scale, alone.scale) and np.array_equal(pooled.beta, alone.beta)
    test = np.asarray(DIST.getSample(500))
    for a, b in zip(pooled.predict(test), alone.predict(test)):
        assert np.array_equal(a, b)


def test_a_failed_local_search_is_told_by_multistarts_message():
    """A start whose local search fails makes a one-start ot.MultiStart raise a RuntimeError naming
    NO_SUCCESS, which a pool task reads as "this start failed" (MultiStart skips such starts)."""
    class Failing(ot.OpenTURNSPythonFunction):
        def __init__(self):
            super().__init__(1, 1)

        def _exec(self, x):
            raise ValueError("no value here")

    problem = ot.OptimizationProblem(ot.Function(Failing()))
    problem.setBounds(ot.Interval([-1.0], [1.0]))
    with pytest.raises(RuntimeError, match=NO_SUCCESS):
        ot.MultiStart(ot.NLopt(problem, "LN_BOBYQA"), [[0.5]]).run()
