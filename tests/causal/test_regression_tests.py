"""The moment-based regression tests against plain row-based references."""

from __future__ import annotations

import numpy as np
import pytest
import statsmodels.api as sm
from scipy import stats

from icp_rl.causal.invariance.regression import (
    environment_coefficient_pvalues,
    environment_coefficient_test,
    nested_f_test,
    nested_f_test_from_moments,
)
from icp_rl.causal.moments import EnvironmentMoments


def reference_coefficient_pvalues(X, y, env):
    """Per environment: statsmodels OLS with intercept, two-sided t-test of each column;
    each p-value to a chi-square(1) quantile, summed over environments."""
    p = X.shape[1]
    chi2, df = np.zeros(p), np.zeros(p, dtype=int)
    for e in np.unique(env):
        rows = env == e
        fit = sm.OLS(y[rows], sm.add_constant(X[rows], has_constant="add")).fit()
        for j in range(p):
            chi2[j] += stats.chi2.isf(fit.pvalues[j + 1], 1)
            df[j] += 1
    return stats.chi2.sf(chi2, df)


def hetero_data(seed, n=150, offset=0.0):
    rng = np.random.default_rng(seed)
    env = np.repeat([0, 1, 2], n)
    scale = np.array([0.5, 1.0, 3.0])[env]
    X = rng.normal(size=(3 * n, 3)) * scale[:, None] + offset
    y = (1.0 + env) * (X[:, 0] - offset) + scale * rng.normal(size=3 * n) + offset
    return X, y, env


@pytest.mark.parametrize("offset", [0.0, 1e6])
def test_coefficient_test_matches_per_environment_ols(offset):
    X, y, env = hetero_data(0, offset=offset)
    got = environment_coefficient_test(X, y, env)
    want = reference_coefficient_pvalues(X, y, env)
    np.testing.assert_allclose(got, want, rtol=1e-5 if offset else 1e-8, atol=1e-300)
    assert got[0] < 1e-10


def test_coefficient_test_hostile_columns():
    X, y, env = hetero_data(1)
    dup = np.column_stack([X, X[:, 1]])             # aliased with column 1 everywhere
    p = environment_coefficient_test(dup, y, env)
    assert p[1] == 1.0 and p[3] == 1.0              # not estimable: no evidence
    const = X.copy()
    const[env == 0, 2] = 7.0                        # constant in environment 0 only
    got = environment_coefficient_test(const, y, env)
    rows = env != 0
    np.testing.assert_allclose(got[2], reference_coefficient_pvalues(
        const[rows], y[rows], env[rows])[2], rtol=1e-8)
    exact = environment_coefficient_test(X, 2.0 * X[:, 0], env)   # a deterministic target
    assert exact[0] == 0.0 and exact[1] == 1.0 and exact[2] == 1.0
    cov = environment_coefficient_test(X[:, 1:], y, env, covariates=X[:, :1])
    np.testing.assert_allclose(cov, reference_coefficient_pvalues(X, y, env)[1:], rtol=1e-8)


def test_coefficient_test_level_with_heteroscedastic_environments():
    """Columns 1 and 2 have coefficient 0 everywhere while noise sd and the coefficient of
    column 0 change across environments; 200 seeds x 2 columns at level 0.05: the count
    of rejections stays below the 99.9% binomial quantile (33 of 400)."""
    rejections = 0
    for seed in range(200):
        X, y, env = hetero_data(100 + seed, n=60)
        rejections += int(np.sum(environment_coefficient_test(X, y, env)[1:] <= 0.05))
    assert rejections <= stats.binom.ppf(0.999, 400, 0.05)


def reference_f(A, B, y, env):
    """statsmodels: OLS with environment dummies, restricted vs full, compare_f_test."""
    D = (env[:, None] == np.unique(env)[None, :]).astype(float)
    full = sm.OLS(y, np.column_stack([D, A, B])).fit()
    restricted = sm.OLS(y, np.column_stack([D, A])).fit()
    F, p, df = full.compare_f_test(restricted)
    return F, p, df, full.df_resid


@pytest.mark.parametrize("offset", [0.0, 1e6])
def test_nested_f_matches_statsmodels(offset):
    rng = np.random.default_rng(3)
    env = np.repeat([0, 1, 2], 100)
    A = rng.normal(size=(300, 2)) + offset
    B = rng.normal(size=(300, 2)) + 0.3 * (A[:, :1] - offset)
    y = A[:, 0] - offset + 0.2 * B[:, 1] + env + rng.normal(size=300)
    got = nested_f_test(A, B, y, env)
    # the reference on centred columns: an offset is absorbed by the environment intercepts
    F, p, df, df2 = reference_f(A - offset, B, y, env)
    assert got.df1 == df and got.df2 == df2
    np.testing.assert_allclose([got.F, got.pvalue], [F, p], rtol=1e-6)


def test_nested_f_hostile_columns():
    rng = np.random.default_rng(4)
    env = np.repeat([0, 1], 150)
    A = rng.normal(size=(300, 1))
    b = rng.normal(size=300)
    y = A[:, 0] + 0.3 * b + rng.normal(size=300)
    B = np.column_stack([b, b, env.astype(float), np.full(300, 5.0)])  # duplicate, env id
    got = nested_f_test(A, B, y, env)
    F, p, df, df2 = reference_f(A, b[:, None], y, env)
    assert got.df1 == 1 == df and got.df2 == df2
    np.testing.assert_allclose([got.F, got.pvalue], [F, p], rtol=1e-6)
    nothing = nested_f_test(A, env.astype(float), y, env)   # the env id adds no rank
    assert nothing.df1 == 0 and nothing.pvalue == 1.0
    exact = nested_f_test(A, b, A[:, 0] + b, env)            # B explains the rest exactly
    assert exact.pvalue == 0.0
    done = nested_f_test(A, b, 3.0 * A[:, 0], env)           # nothing left to explain
    assert done.pvalue == 1.0


def test_moment_and_row_front_ends_agree_across_chunks():
    rng = np.random.default_rng(5)
    env = np.repeat([0, 1, 2], 200)
    X = rng.normal(size=(600, 3))
    y = X @ [1.0, 0.0, 0.5] + rng.normal(size=600)
    whole = EnvironmentMoments.from_arrays(X, y, env, 3)
    parts = EnvironmentMoments.from_arrays(X[::2], y[::2], env[::2], 3).merge(
        EnvironmentMoments.from_arrays(X[1::2], y[1::2], env[1::2], 3))
    np.testing.assert_allclose(environment_coefficient_pvalues(parts),
                               environment_coefficient_pvalues(whole), rtol=1e-8)
    a = nested_f_test_from_moments(parts, [0], [1, 2])
    b = nested_f_test(X[:, :1], X[:, 1:], y, env)
    np.testing.assert_allclose([a.F, a.pvalue], [b.F, b.pvalue], rtol=1e-8)


def test_nested_f_reports_sums_of_squares_in_data_units():
    rng = np.random.default_rng(6)
    env = np.repeat([0, 1], 100)
    a = rng.normal(size=200) * np.where(env == 0, 1.0, 1000.0)   # very different scales
    y = 1e3 * (a + rng.normal(size=200))
    got = nested_f_test(np.zeros((200, 0)), a, y, env)
    D = (env[:, None] == [0, 1]).astype(float)
    rss_kept = np.sum((y - D @ np.linalg.lstsq(D, y, rcond=None)[0]) ** 2)
    full = np.column_stack([D, a])
    rss_full = np.sum((y - full @ np.linalg.lstsq(full, y, rcond=None)[0]) ** 2)
    np.testing.assert_allclose([got.rss_kept, got.rss_full], [rss_kept, rss_full], rtol=1e-8)
