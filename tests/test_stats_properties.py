"""Invariants of the rank tests over many small data sets (hypothesis), against brute force."""

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import rankdata

from analysis.stats.friedman import doubled_ranks, exact_p
from analysis.stats.signed_rank import batch_p, wilcoxon_signed_rank

small_ratings = st.lists(st.integers(1, 5), min_size=2, max_size=9)


@settings(max_examples=60, deadline=None)
@given(small_ratings, st.randoms(use_true_random=False))
def test_signed_rank_p_is_the_share_of_sign_patterns_at_least_as_extreme(a, rnd):
    b = [rnd.randint(1, 5) for _ in a]
    d = np.subtract(a, b).astype(float)
    res = wilcoxon_signed_rank(a, b)
    nz = d[d != 0]
    assert res.n == nz.size
    if nz.size == 0:
        assert res.p == 1.0
        return
    ranks = rankdata(np.abs(nz))  # midranks
    mu = ranks.sum() / 2
    obs = abs(ranks[nz > 0].sum() - mu)
    extreme = sum(abs(ranks[list(s)].sum() - mu) >= obs - 1e-9
                  for r in range(nz.size + 1) for s in itertools.combinations(range(nz.size), r))
    assert np.isclose(res.p, extreme / 2 ** nz.size)
    swapped = wilcoxon_signed_rank(b, a)
    assert np.isclose(swapped.p, res.p) and swapped.w_plus == nz.size * (nz.size + 1) / 2 - res.w_plus
    assert np.isclose(swapped.rank_biserial, -res.rank_biserial)


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 5), st.lists(st.integers(1, 4), min_size=6, max_size=15))
def test_friedman_exact_p_equals_enumeration_of_arrangements(n, flat):
    k = 3
    x = np.resize(np.array(flat, float), (n, k))
    r2 = doubled_ranks(x)
    t_obs = int((r2.sum(0) ** 2).sum())
    rows = [sorted(set(itertools.permutations(r))) for r in r2.tolist()]
    p = 0.0
    for combo in itertools.product(*rows):
        sums = np.sum(combo, axis=0)
        if (sums ** 2).sum() >= t_obs:
            p += np.prod([1.0 / len(r) for r in rows])
    assert np.isclose(exact_p(r2, t_obs), p)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-5, 5, allow_nan=False, allow_infinity=False), min_size=1, max_size=30))
def test_p_values_are_probabilities_for_every_method(d):
    for method in ("auto", "exact", "normal", "r"):
        _, p, labels = batch_p(np.array([d]), method)
        assert 0.0 <= p[0] <= 1.0 and labels[0] in ("exact", "permutation", "normal")
