"""AK-MCS (fmicpem.uq.akmcs): P_f against crude Monte Carlo on thesis Example 12 and on the four-branch
function, batch selection, budget stop, seeds, RQ2 verdict."""

from dataclasses import asdict, replace

import numpy as np
import openturns as ot
import pytest

from fmicpem.uq.akmcs import AKMCS, clopper_pearson, select_batch
from fmicpem.uq.design import nested_lhs
from fmicpem.uq.limit_state import LimitState
from fmicpem.uq.pce import SparsePCE
from fmicpem.uq.pck import PCK

DIST = ot.JointDistribution([ot.Normal()] * 2)
FITTER = PCK(DIST, pce=SparsePCE(DIST, degrees=range(1, 6)), n_starts=5)


def example_12(x):
    """Thesis Example 12 (Schoebi et al. 2016); failure M <= 0, P_f = 1.0707e-4 for x ~ N(0, I2)."""
    return 20 - (x[:, 0] - x[:, 1]) ** 2 - 8 * (x[:, 0] + x[:, 1] - 4) ** 3


def four_branch(x):
    """Four-branch series system (Echard et al. 2011, k = 6); the min() kinks defeat a polynomial trend."""
    a, b = x[:, 0], x[:, 1]
    return np.min([3 + 0.1 * (a - b) ** 2 - (a + b) / np.sqrt(2), 3 + 0.1 * (a - b) ** 2 + (a + b) / np.sqrt(2),
                   (a - b) + 6 / np.sqrt(2), (b - a) + 6 / np.sqrt(2)], axis=0)


def crude_mc(f, n_chunks, seed=123, chunk=1_000_000):
    """Crude Monte Carlo P[f <= 0] with n_chunks x 1e6 standard normal points."""
    gen = np.random.default_rng(seed)
    return sum(np.count_nonzero(f(gen.standard_normal((chunk, 2))) <= 0) for _ in range(n_chunks)) / (n_chunks * chunk)


def run(f, calls, limit=LimitState(0.0), **kw):
    design = nested_lhs(DIST, 16, seed=0)

    def evaluate(x):
        calls.append(x.shape)
        return f(x)

    options = dict(batch_size=8, pck=FITTER, seed=1, budget=200) | kw
    return AKMCS(DIST, limit, **options).run(design.x, f(design.x), evaluate)


def test_example_12_pf_within_its_confidence_interval():
    """Example 12: the crude-MC reference (1e7 points, computed here) and the quadrature value 1.0707e-4 lie
    in the AK-MCS 95 % CI; converged with few evaluations (the cubic trend fits M exactly)."""
    calls = []
    result = run(example_12, calls, cov_target=0.1)
    reference = crude_mc(example_12, 10)
    assert result.converged and result.reason == "converged"
    assert result.ci[0] <= reference <= result.ci[1]
    assert result.ci[0] <= 1.0707e-4 <= result.ci[1]
    assert result.history[-1].cov <= 0.1 and result.history[-1].n_mc >= 900_000
    assert len(result.Y) <= 40


def test_four_branch_pf_within_its_confidence_interval():
    """Four-branch: the PCE trend cannot fit (LOO > 1e-3 at every step), the enrichment converges (the stop
    rule met on stop_steps = 2 consecutive steps, the default) within 200 evaluations, called in batches of 8,
    and the crude-MC reference lies in the 95 % CI; the history records bounds that close on P_f."""
    calls = []
    result = run(four_branch, calls, stop_steps=2)
    reference = crude_mc(four_branch, 2)
    assert result.converged and result.history[-1].streak == 2
    assert result.ci[0] <= reference <= result.ci[1]
    assert all(s == (8, 2) for s in calls) and len(result.Y) == 16 + 8 * len(calls)
    table = result.table()
    assert (table["pce_loo"] > 1e-3).all()
    first, last = result.history[0], result.history[-1]
    assert last.pf_upper - last.pf_lower <= 0.05 * last.pf < first.pf_upper - first.pf_lower
    assert all(h.pf_lower <= h.pf <= h.pf_upper for h in result.history)
    assert result.pck.X.shape == result.X.shape


def test_one_step_meeting_the_stop_rule_does_not_stop_when_two_are_asked():
    """stop_steps = 1 stops at the first step meeting the rule; with stop_steps = 2 the same seed gives the
    same steps up to that one, which then adds a batch instead of stopping, and the run ends on the second of
    two consecutive steps meeting the rule."""
    one, two = (run(four_branch, [], stop_steps=k) for k in (1, 2))
    s = len(one.history) - 1
    assert one.converged and one.history[-1].streak == 1 and one.history[-1].n_added == 0
    assert two.converged and len(two.history) >= s + 2 and two.history[-1].streak == 2
    assert [asdict(h) for h in one.history[:s]] == [asdict(h) for h in two.history[:s]]
    assert replace(two.history[s], n_added=0, selection="") == one.history[-1]
    assert two.history[s].streak == 1 and two.history[s].n_added == 8
    assert all(h.streak == 0 or h.bounds_converged for h in two.history)
    with pytest.raises(ValueError, match="stop_steps must be >= 1"):
        AKMCS(DIST, LimitState(0.0), stop_steps=0)


def test_budget_stop_and_seed_determinism():
    """With a budget of 8 and batches of 5 the run stops after 5 + 3 evaluations, not converged; the same
    seed repeats the run exactly, and OpenTURNS' global random generator is left as it was."""
    ot.RandomGenerator.SetSeed(42)
    a, b = (run(four_branch, [], batch_size=5, budget=8, n_mc_initial=20_000, chunk_size=20_000)
            for _ in range(2))
    after = np.asarray(ot.Normal().getSample(3))
    ot.RandomGenerator.SetSeed(42)
    assert np.array_equal(after, np.asarray(ot.Normal().getSample(3)))
    assert not a.converged and a.reason == "budget spent" and len(a.Y) == 16 + 8
    assert [h.n_added for h in a.history] == [5, 3, 0]
    assert np.array_equal(a.X, b.X) and a.pf == b.pf and a.seed == 1


def test_batch_from_clusters_of_the_margin():
    """More margin points than K: one point per k-means cluster, the one of largest P_m (two separate
    blobs, K = 2: one point from each, each its blob's maximum)."""
    gen = np.random.default_rng(0)
    points = np.vstack([gen.normal(0, 0.1, (50, 2)), gen.normal(5, 0.1, (50, 2))])
    pm = gen.uniform(0.1, 0.4, 100)
    idx, note = select_batch(points, pm, np.ones(100, bool), 2, np.random.default_rng(1), np.ones(2))
    assert sorted(idx) == [int(np.argmax(pm[:50])), 50 + int(np.argmax(pm[50:]))]
    assert "k-means" in note


def test_batch_when_fewer_than_k_points_in_the_margin():
    """Fewer than K margin points: all of them are taken and the rest filled by the largest P_m outside the
    margin, and the note says so."""
    pm = np.array([0.3, 0.01, 0.2, 0.02, 0.04, 0.03])
    in_margin = np.array([True, False, True, False, False, False])
    idx, note = select_batch(np.arange(12.0).reshape(6, 2), pm, in_margin, 4, np.random.default_rng(0), np.ones(2))
    assert list(idx) == [0, 2, 4, 5]
    assert note.startswith("only 2 margin points")


def test_verdict_and_clopper_pearson():
    """RQ2 verdict from the CI: robust below eps_adm, not robust above, undecided when it straddles;
    Clopper-Pearson bounds contain the proportion and reach 0 / 1 at the ends."""
    result = run(example_12, [], cov_target=0.2, n_mc_initial=200_000, chunk_size=100_000)
    lo, hi = result.ci
    assert result.verdict(10 * hi).robust is True
    assert result.verdict(lo / 10).robust is False
    assert result.verdict(result.pf).robust is None and "undecided" in result.verdict(result.pf).message
    assert clopper_pearson(0, 100)[0] == 0 and clopper_pearson(100, 100)[1] == 1
    low, high = clopper_pearson(10, 1000)
    assert low < 0.01 < high
    assert pytest.approx(0.0049, abs=2e-4) == low


def test_failure_above_mirrors_failure_below():
    """Failure 'above' on -M (phi >= 0 fails) gives the P_f of failure 'below' on M (phi <= 0 fails)."""
    below = run(example_12, [], cov_target=0.2, n_mc_initial=200_000)
    above = run(lambda x: -example_12(x), [], limit=LimitState(0.0, "above"), cov_target=0.2, n_mc_initial=200_000)
    assert above.converged and above.pf == pytest.approx(below.pf, rel=0.02) and above.pf > 0
