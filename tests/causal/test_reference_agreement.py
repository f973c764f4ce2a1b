"""The sufficient-statistics engine agrees with per-set OLS on the rows."""

from __future__ import annotations

import numpy as np
import pytest
from reference_icp import all_set_pvalues, coefficients

import icp_rl


def make_data(seed: int, p: int = 5, K: int = 3, n_per: int = 80, unequal: bool = True):
    rng = np.random.default_rng(seed)
    sizes = rng.integers(n_per // 2, n_per * 2, size=K) if unequal else np.full(K, n_per)
    codes = np.repeat(np.arange(K), sizes)
    n = len(codes)
    X = rng.normal(size=(n, p)) + rng.normal(size=(K, p))[codes] * 0.5
    beta = np.zeros(p)
    beta[:2] = [1.0, -0.5]
    y = X @ beta + rng.normal(size=n) * (1 + 0.3 * (codes == K - 1))
    X[:, -1] += 0.4 * y
    return X, y, codes


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("test", ["approximate", "exact"])
def test_set_pvalues_match_reference(seed, test):
    X, y, codes = make_data(seed, K=2 + seed % 3)
    result = icp_rl.icp(X, y, codes, alpha=0.05, test=test)
    ref = all_set_pvalues(X, y, codes, test=test)
    assert set(result.set_pvalues) == set(ref)
    for S, p in ref.items():
        np.testing.assert_allclose(result.set_pvalues[S], p, rtol=1e-9, atol=1e-300)


@pytest.mark.parametrize("seed", range(3))
def test_coefficients_match_reference(seed):
    X, y, codes = make_data(seed)
    result = icp_rl.icp(X, y, codes, alpha=1e-6)
    assert result.accepted_sets
    for i, S in enumerate(result.coefficients.sets):
        est, se = coefficients(X, y, sorted(S))
        cols = sorted(S)
        np.testing.assert_allclose(result.coefficients.estimate[i, cols], est, rtol=1e-9)
        np.testing.assert_allclose(result.coefficients.std_error[i, cols], se, rtol=1e-9)


def test_rank_deficient_sets_match_reference_residuals():
    """Duplicate and constant columns: same residuals as lstsq, aliased columns flagged."""
    X, y, codes = make_data(0, p=3)
    X = np.column_stack([X, X[:, 0], np.full(len(y), 3.0)])  # X4 = X1, X5 constant
    result = icp_rl.icp(X, y, codes, alpha=0.05)
    ref = all_set_pvalues(X, y, codes)
    for S, p in ref.items():
        np.testing.assert_allclose(result.set_pvalues[S], p, rtol=1e-7, atol=1e-300)
    assert np.all(np.isfinite(result.pvalues))
    for i, S in enumerate(result.coefficients.sets):
        if {0, 3} <= S:
            # The later duplicate is aliased: estimate 0, unbounded standard error.
            assert result.coefficients.estimate[i, 3] == 0.0
            assert np.isinf(result.coefficients.std_error[i, 3])
        if 4 in S:
            assert np.isinf(result.coefficients.std_error[i, 4])


def test_exact_fit_is_invariant_not_nan():
    rng = np.random.default_rng(3)
    codes = np.repeat([0, 1, 2], 50)
    X = rng.normal(size=(150, 2)) + codes[:, None]
    y = 2 * X[:, 0] - X[:, 1]
    result = icp_rl.icp(X, y, codes)
    assert result.set_pvalues[frozenset({0, 1})] == 1.0
    assert result.causal_set == frozenset({0, 1})
    assert np.all(np.isfinite(result.pvalues))


def test_moments_merge_across_chunks():
    from icp_rl.causal import EnvironmentMoments, icp_from_moments

    X, y, codes = make_data(1)
    whole = EnvironmentMoments.from_arrays(X, y, codes, 3)
    parts = None
    for chunk in np.array_split(np.arange(len(y)), 7):
        m = EnvironmentMoments.from_arrays(X[chunk], y[chunk], codes[chunk], 3)
        parts = m if parts is None else parts.merge(m)
    names = [f"X{j + 1}" for j in range(X.shape[1])]
    a = icp_from_moments(whole, names, [0, 1, 2])
    b = icp_from_moments(parts, names, [0, 1, 2])
    for S, p in a.set_pvalues.items():
        np.testing.assert_allclose(b.set_pvalues[S], p, rtol=1e-10)


def test_callable_test_matches_builtin():
    from scipy import stats

    def welch_and_f(a, b):
        pt = stats.ttest_ind(a, b, equal_var=False).pvalue
        F = a.var(ddof=1) / b.var(ddof=1)
        pf = 2 * min(stats.f.cdf(F, len(a) - 1, len(b) - 1), stats.f.sf(F, len(a) - 1,
                                                                       len(b) - 1))
        return min(1.0, 2 * min(pt, pf))

    X, y, codes = make_data(2, p=3)
    a = icp_rl.icp(X, y, codes, test=welch_and_f)
    b = icp_rl.icp(X, y, codes)
    assert a.test == "callable:welch_and_f"
    for S, p in b.set_pvalues.items():
        np.testing.assert_allclose(a.set_pvalues[S], min(p, 1.0), rtol=1e-9)


def test_covariates_enter_every_fit():
    """With covariates C, set S is tested as y on [1, C, X_S]: same as the reference on
    [X, C] restricted to sets that contain every covariate."""
    X, y, codes = make_data(4, p=4)
    C, Xs = X[:, 3:], X[:, :3]
    result = icp_rl.icp(Xs, y, codes, covariates=C)
    ref = all_set_pvalues(np.column_stack([C, Xs]), y, codes)
    assert len(result.set_pvalues) == 8
    for S, p in result.set_pvalues.items():
        key = frozenset({0} | {j + 1 for j in S})
        np.testing.assert_allclose(p, ref[key], rtol=1e-9)
    for i, S in enumerate(result.coefficients.sets):
        est, se = coefficients(np.column_stack([C, Xs]), y, [0] + [j + 1 for j in sorted(S)])
        np.testing.assert_allclose(result.coefficients.estimate[i, sorted(S)], est[1:],
                                   rtol=1e-9)
        np.testing.assert_allclose(result.coefficients.std_error[i, sorted(S)], se[1:],
                                   rtol=1e-9)
    exact = icp_rl.icp(Xs, y, codes, covariates=C, test="exact")
    ref_exact = all_set_pvalues(np.column_stack([C, Xs]), y, codes, test="exact")
    for S, p in exact.set_pvalues.items():
        np.testing.assert_allclose(p, ref_exact[frozenset({0} | {j + 1 for j in S})],
                                   rtol=1e-9)
