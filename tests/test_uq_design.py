"""Nested Latin hypercubes (fmicpem.uq.design): Latin property of every nested prefix, marginals, seeds."""

import numpy as np
import openturns as ot
import pytest

from fmicpem.uq.design import extend, nested_lhs, quantile_ranges, space_filling, to_physical

DIST = ot.JointDistribution([ot.Normal(1.0, 0.015), ot.Uniform(0.0, 0.05), ot.LogNormal(0.0, 0.5),
                             ot.Normal(0.0, 3.0), ot.Uniform(0.1, 0.5)])


def test_every_nested_prefix_is_a_latin_hypercube():
    """For sizes 10 x 2^k (k = 0..4), the first N points have exactly one point in each of the N
    equiprobable strata of every dimension, read back through each marginal's own CDF."""
    design = nested_lhs(DIST, 10, levels=4, seed=3)
    assert design.sizes == (10, 20, 40, 80, 160)
    for n in design.sizes:
        x = design.prefix(n)
        for j in range(DIST.getDimension()):
            cdf = np.asarray(DIST.getMarginal(j).computeCDF(x[:, [j]])).ravel()
            assert np.array_equal(np.sort(np.floor(cdf * n).astype(int)), np.arange(n)), (n, j)


def test_points_follow_their_own_marginal():
    """The k-th smallest value of column j lies between the marginal j quantiles k/N and (k+1)/N (so a
    column mapped through another marginal, or a design not stratified, fails)."""
    design = nested_lhs(DIST, 16, levels=2, seed=0)
    n = len(design.x)
    for j in range(DIST.getDimension()):
        edges = np.asarray(DIST.getMarginal(j).computeQuantile(np.clip(np.arange(n + 1) / n, 1e-300, 1 - 1e-16)))
        xs = np.sort(design.x[:, j])
        assert np.all(xs >= edges[:-1].ravel() - 1e-12) and np.all(xs <= edges[1:].ravel() + 1e-12), j


def test_same_seed_same_design_and_levels_equal_extensions():
    """Same seed: identical arrays; other seed: different; levels=3 equals three extend() calls, and an
    extension keeps the first points unchanged."""
    a, b = nested_lhs(DIST, 8, levels=3, seed=11), nested_lhs(DIST, 8, levels=3, seed=11)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)
    assert not np.allclose(a.x, nested_lhs(DIST, 8, levels=3, seed=12).x)
    stepwise = extend(extend(extend(nested_lhs(DIST, 8, seed=11))))
    assert np.array_equal(stepwise.x, a.x)
    assert np.array_equal(extend(a).x[:64], a.x)


def test_best_candidate_is_at_least_as_space_filling_as_the_first():
    """Keeping the best of 20 candidates gives a PhiP (lower is better) no worse than the first candidate
    alone, and strictly better for this seed; the maximin criterion also works."""
    best = space_filling(nested_lhs(DIST, 30, seed=5, candidates=20).u)
    first = space_filling(nested_lhs(DIST, 30, seed=5, candidates=1).u)
    assert best < first
    assert space_filling(nested_lhs(DIST, 30, seed=5, criterion="maximin").u, "maximin") < 0


def test_bad_input_is_refused():
    """Dependent inputs, a non-nested prefix size and an unknown criterion are errors."""
    dependent = ot.JointDistribution([ot.Normal()] * 2, ot.NormalCopula(ot.CorrelationMatrix(2, [1, 0.5, 0.5, 1])))
    with pytest.raises(ValueError, match="independent"):
        nested_lhs(dependent, 4)
    with pytest.raises(ValueError, match="nested size"):
        nested_lhs(DIST, 4, levels=1).prefix(6)
    with pytest.raises(ValueError, match="criterion"):
        nested_lhs(DIST, 4, criterion="best")


def test_quantile_ranges_and_mapping():
    """Ranges are the marginal quantiles (Uniform: its bounds at p = 0); u = 0.5 maps to the medians."""
    r = quantile_ranges(DIST, 0.0)
    assert r[1] == pytest.approx([0.0, 0.05]) and r[4] == pytest.approx([0.1, 0.5])
    assert to_physical(np.full((1, 5), 0.5), DIST)[0] == pytest.approx([1.0, 0.025, 1.0, 0.0, 0.3])
