"""test='robust': Welch t-test of means and Brown-Forsythe test of spreads."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import icp_rl
from icp_rl.causal.invariance.robust import brown_forsythe_pvalues, robust_pvalues


def test_brown_forsythe_matches_scipy_levene_median():
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.standard_t(3, size=(1, 40))
        b = rng.lognormal(size=(1, 70)) * rng.uniform(0.5, 2)
        ref = stats.levene(a[0], b[0], center="median").pvalue
        assert brown_forsythe_pvalues(a, b)[0] == pytest.approx(ref, rel=1e-10)


def test_robust_pvalues_match_a_per_environment_loop():
    rng = np.random.default_rng(1)
    codes = np.repeat([0, 1, 2], [30, 50, 40])
    r = rng.laplace(size=(3, 120))
    r[2] *= 1 + (codes == 1)
    got = robust_pvalues(r, codes, 3)
    for b in range(3):
        pk = []
        for k in range(3):
            a, o = r[b, codes == k], r[b, codes != k]
            pt = stats.ttest_ind(a, o, equal_var=False).pvalue
            pl = stats.levene(a, o, center="median").pvalue
            pk.append(2 * min(pt, pl))
        assert got[b] == pytest.approx(min(1.0, 2 * min(pk)), rel=1e-9)


def _invariant_set_rejections(noise: str, test: str, n_rep: int) -> int:
    rejected = 0
    for seed in range(n_rep):
        rng = np.random.default_rng(seed)
        env = np.repeat([0, 1, 2], 300)
        e = {"t3": rng.standard_t(3, size=900),
             "lognormal": rng.lognormal(size=900) - np.exp(0.5)}[noise]
        x1 = rng.normal(size=900) + env
        y = 2 * x1 + e
        x2 = y + rng.normal(size=900) + 2 * (env == 2)
        result = icp_rl.icp(np.column_stack([x1, x2]), y, env, test=test)
        rejected += result.set_pvalues[frozenset({0})] <= 0.05
    return rejected


@pytest.mark.parametrize("noise", ["t3", "lognormal"])
def test_robust_test_holds_its_level_where_the_f_test_does_not(noise):
    """The invariant set {x1} with heavy-tailed / skewed noise, 150 replicates.

    The combination (K - 1) min_k 2 min(p_t, p_BF) over 2K tests has level at most
    alpha K / (K - 1) = 0.075 for K = 3; the bound is its binomial 99.9% quantile.
    """
    n_rep = 150
    bound = stats.binom.ppf(0.999, n_rep, 0.075)
    assert _invariant_set_rejections(noise, "robust", n_rep) <= bound
    assert _invariant_set_rejections(noise, "approximate", 40) > stats.binom.ppf(0.999, 40, 0.075)


def test_robust_test_detects_a_spread_change():
    rng = np.random.default_rng(2)
    env = np.repeat([0, 1, 2], 300)
    x1 = rng.normal(size=900)
    y = x1 + rng.laplace(size=900) * (1 + 2 * (env == 1))
    result = icp_rl.icp(x1.reshape(-1, 1), y, env, test="robust")
    assert result.set_pvalues[frozenset({0})] < 1e-6


def test_heavy_tail_note_points_to_the_robust_test():
    rng = np.random.default_rng(3)
    env = np.repeat([0, 1, 2], 300)
    x1 = rng.normal(size=900) + env
    heavy = icp_rl.icp(x1.reshape(-1, 1), 2 * x1 + rng.standard_t(3, size=900), env)
    assert any("test='robust'" in note for note in heavy.notes)
    normal = icp_rl.icp(x1.reshape(-1, 1), 2 * x1 + rng.normal(size=900), env)
    assert not any("test='robust'" in note for note in normal.notes)
