"""Property-based tests of the ICP engine on random SCMs (icp_rl.testing strategies)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import icp_rl
from icp_rl.testing import multi_environment_data

PROPERTY_SETTINGS = settings(max_examples=30, deadline=None,
                             suppress_health_check=[HealthCheck.too_slow])
RTOL = 1e-6


def same_pvalues(a, b, mapping=None):
    mapping = mapping or (lambda S: S)
    for S, p in a.set_pvalues.items():
        q = b.set_pvalues[mapping(S)]
        assert abs(p - q) <= RTOL * max(p, q) + 1e-12, (S, p, q)


def decisions_stable(result, alpha, margin=1e-5):
    """Accepted sets can only be compared when no p-value sits at the threshold."""
    return all(abs(p - alpha) > margin for p in result.set_pvalues.values())


@PROPERTY_SETTINGS
@given(multi_environment_data(max_variables=6))
def test_estimate_is_subset_of_every_accepted_set(data):
    result = icp_rl.icp(data.X, data.y, data.environments)
    for S in result.accepted_sets:
        assert result.causal_set <= S
    assert all(0.0 <= p <= 1.0 for p in result.set_pvalues.values())
    assert np.all((result.pvalues >= 0) & (result.pvalues <= 1))
    assert frozenset() in result.set_pvalues
    if result.accepted_sets:
        assert result.causal_set == frozenset.intersection(*result.accepted_sets)
    else:
        assert result.causal_set == frozenset()


@PROPERTY_SETTINGS
@given(multi_environment_data(max_variables=5), st.randoms(use_true_random=False))
def test_invariant_to_row_and_column_permutation(data, rnd):
    base = icp_rl.icp(data.X, data.y, data.environments)
    n, p = data.X.shape
    rows = list(range(n))
    rnd.shuffle(rows)
    cols = list(range(p))
    rnd.shuffle(cols)
    X2 = data.X.iloc[rows, cols]
    permuted = icp_rl.icp(X2, data.y[rows], data.environments[rows])
    # Column j of X2 is column cols[j] of X.
    inverse = {c: j for j, c in enumerate(cols)}
    same_pvalues(base, permuted, lambda S: frozenset(inverse[j] for j in S))
    if decisions_stable(base, 0.05):
        assert {frozenset(cols[j] for j in S) for S in permuted.accepted_sets} == set(
            base.accepted_sets)


@PROPERTY_SETTINGS
@given(multi_environment_data(max_variables=5))
def test_invariant_to_relabelled_environments(data):
    base = icp_rl.icp(data.X, data.y, data.environments)
    labels = pd.Categorical([f"env-{e * 7}" for e in data.environments])
    relabelled = icp_rl.icp(data.X, data.y, labels)
    same_pvalues(base, relabelled)
    assert relabelled.causal_set == base.causal_set or not decisions_stable(base, 0.05)


@PROPERTY_SETTINGS
@given(multi_environment_data(max_variables=5),
       st.lists(st.floats(1e-3, 1e3), min_size=6, max_size=6),
       st.floats(1e-3, 1e3))
def test_invariant_to_rescaling_and_offsets(data, scales, y_scale):
    base = icp_rl.icp(data.X, data.y, data.environments)
    p = data.X.shape[1]
    X2 = data.X * np.asarray(scales[:p]) + 1e6
    y2 = data.y * y_scale + 1e6
    moved = icp_rl.icp(X2, y2, data.environments)
    # Adding 1e6 leaves ~1e-10 relative precision in the data itself.
    for S, p_base in base.set_pvalues.items():
        q = moved.set_pvalues[S]
        assert abs(p_base - q) <= 1e-4 * max(p_base, q) + 1e-9, (S, p_base, q)
    if decisions_stable(base, 0.05, margin=1e-3):
        assert set(moved.accepted_sets) == set(base.accepted_sets)


@PROPERTY_SETTINGS
@given(multi_environment_data(max_variables=6), st.floats(0.001, 0.5), st.floats(0.001, 0.5))
def test_raising_alpha_never_adds_accepted_sets(data, a1, a2):
    low, high = sorted((a1, a2))
    r_low = icp_rl.icp(data.X, data.y, data.environments, alpha=low)
    r_high = icp_rl.icp(data.X, data.y, data.environments, alpha=high)
    assert set(r_high.accepted_sets) <= set(r_low.accepted_sets)


@PROPERTY_SETTINGS
@given(multi_environment_data(max_variables=6, min_rows=60))
def test_screening_never_changes_pvalues(data):
    """The fast path (screened tails) equals the exhaustive evaluation of all 2K tails, on
    the numpy engine (bitwise; the compiled screening sums the rest moments in another
    order: tests/causal/test_kernels.py compares it at 1e-9)."""
    from icp_rl.causal import _kernels

    disabled = _kernels._DISABLED
    _kernels._DISABLED = True  # a function-scoped monkeypatch does not suit @given
    try:
        _screened_equals_exhaustive(data)
    finally:
        _kernels._DISABLED = disabled


def _screened_equals_exhaustive(data):
    from icp_rl.causal.engines._gram import LinearEngine
    from icp_rl.causal.invariance.linear import approximate_pvalues
    from icp_rl.causal.moments import EnvironmentMoments
    from icp_rl.causal.search.sets import combination_chunks

    codes = pd.factorize(pd.Series(data.environments))[0]
    K = codes.max() + 1
    engine = LinearEngine(EnvironmentMoments.from_arrays(data.X.to_numpy(), data.y, codes, K))
    p = data.X.shape[1]
    for s in range(p + 1):
        for idx in combination_chunks(p, s, 1000):
            fit = engine.pooled_fit(idx)
            means, ss = engine.residual_moments(idx, fit.beta)
            exact = engine.exact_fits(idx, fit)
            fast = approximate_pvalues(means, ss, engine.sizes, exact, screen=True)
            slow = approximate_pvalues(means, ss, engine.sizes, exact, screen=False)
            np.testing.assert_array_equal(fast, slow)


def test_screening_on_large_environments(monkeypatch):
    """Large n (df far above the screening threshold) and strongly non-invariant sets."""
    import functools

    import icp_rl.causal.engines.linear as icp_module
    from icp_rl.causal import _kernels
    from icp_rl.causal.invariance.linear import approximate_pvalues
    from icp_rl.causal.scm import random_environments, random_scm

    monkeypatch.setattr(_kernels, "_DISABLED", True)  # bitwise: the numpy engine (see above)
    for seed in range(5):
        scm = random_scm(8, 2.0, rng=seed)
        envs = random_environments(scm, 4, rng=seed)
        X, y, e = scm.sample_environments({k: 5000 + 1000 * k for k in envs}, envs, rng=seed)
        fast = icp_rl.icp(X, y, e)
        with monkeypatch.context() as m:
            m.setattr(icp_module, "approximate_pvalues",
                      functools.partial(approximate_pvalues, screen=False))
            slow = icp_rl.icp(X, y, e)
        assert len(fast.set_pvalues) == 128
        for S, p in fast.set_pvalues.items():
            assert p == slow.set_pvalues[S], (seed, S, p, slow.set_pvalues[S])


@pytest.mark.parametrize("array_level_max", [1 << 23, 0])  # built by arrays / by itertools
def test_combination_chunks_enumerate_every_set_once_in_order(monkeypatch, array_level_max):
    import itertools

    from icp_rl.causal.search import sets as _subsets

    monkeypatch.setattr(_subsets, "_ARRAY_LEVEL_MAX", array_level_max)
    for p in (1, 5, 9):
        for s in range(p + 1):
            got = np.concatenate(list(_subsets.combination_chunks(p, s, 7)))
            want = np.array(list(itertools.combinations(range(p), s)), dtype=np.int8)
            assert got.dtype == np.int8
            np.testing.assert_array_equal(got, want.reshape(len(want), s))


@pytest.mark.parametrize("p", [1, 6, 63, 70])  # bit masks up to 63 columns, a matrix above
def test_max_excluding_is_the_largest_pvalue_of_the_sets_without_each_variable(p):
    from icp_rl.causal.search.sets import SetPValues

    rng = np.random.default_rng(p)
    idx = [np.zeros((1, 0), dtype=np.int8)]  # the empty set, then random sets of sizes 1-3
    for s in range(1, min(p, 3) + 1):
        sets = {tuple(sorted(rng.choice(p, size=s, replace=False))) for _ in range(40)}
        idx.append(np.array(sorted(sets), dtype=np.int8))
    pv = [rng.uniform(size=len(a)) for a in idx]
    store = SetPValues(p, idx, pv)
    want = np.zeros(p)
    for a, v in zip(idx, pv):
        for row, value in zip(a.tolist(), v):
            for j in range(p):
                if j not in row:
                    want[j] = max(want[j], value)
    np.testing.assert_array_equal(store.max_excluding(), want)
