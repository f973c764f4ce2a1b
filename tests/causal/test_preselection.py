"""Many variables: candidates=, lasso / stability / boosting preselection."""

from __future__ import annotations

import numpy as np
import pytest

import icp_rl
from icp_rl.causal.preselection import preselect


def wide_problem(seed=0, n=3000, p=60):
    rng = np.random.default_rng(seed)
    env = np.arange(n) % 3
    X = rng.normal(size=(n, p))
    X[:, :3] += env[:, None] * np.array([0.8, -0.5, 0.6])
    y = X[:, 0] - X[:, 1] + 0.5 * X[:, 2] + rng.normal(size=n)
    X[:, 5] = y + rng.normal(size=n) + 1.5 * (env == 2)  # an intervened child of y
    return X, y, env


@pytest.mark.parametrize("method", ["lasso", "stability", "boosting"])
def test_preselection_keeps_the_parents_and_finds_them(method):
    X, y, env = wide_problem()
    result = icp_rl.icp(X, y, env, preselection=method, max_preselected=8)
    assert result.preselected is not None and len(result.preselected) <= 8
    assert {0, 1, 2} <= set(result.preselected)
    assert result.causal_set == frozenset({0, 1, 2})
    outside = [j for j in range(X.shape[1]) if j not in result.preselected]
    assert np.all(result.pvalues[outside] == 1)
    assert np.all(result.conf_int[outside] == 0)
    assert "candidates searched" in result.summary()
    assert result.to_dict()["preselected"] == list(result.preselected)


def test_preselected_run_equals_candidates_run():
    X, y, env = wide_problem(1)
    pre = icp_rl.icp(X, y, env, preselection="lasso", max_preselected=6)
    cand = icp_rl.icp(X, y, env, candidates=list(pre.preselected))
    assert pre.causal_set == cand.causal_set
    for S, p in cand.set_pvalues.items():
        assert pre.set_pvalues[S] == p
    sub = icp_rl.icp(X[:, list(pre.preselected)], y, env)
    for S, p in sub.set_pvalues.items():
        mapped = frozenset(pre.preselected[j] for j in S)
        np.testing.assert_allclose(pre.set_pvalues[mapped], p, rtol=1e-9)


def test_candidates_by_name_and_errors():
    import pandas as pd

    X, y, env = wide_problem(2, p=10)
    df = pd.DataFrame(X, columns=[f"v{j}" for j in range(10)])
    result = icp_rl.icp(df, y, env, candidates=["v0", "v1", "v2", "v5"])
    assert result.causal_names == ("v0", "v1", "v2")
    with pytest.raises(ValueError, match="unknown column 'nope'"):
        icp_rl.icp(df, y, env, candidates=["nope"])
    with pytest.raises(ValueError, match="index 12 is outside"):
        icp_rl.icp(X, y, env, candidates=[12])
    with pytest.raises(ValueError, match="unknown preselection 'ridge'"):
        icp_rl.icp(X, y, env, preselection="ridge", max_preselected=3)


def test_boosting_matches_a_plain_loop():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(400, 12))
    y = X[:, 2] - 0.5 * X[:, 9] + rng.normal(size=400)
    Xc, yc = X - X.mean(0), y - y.mean()
    # plain componentwise L2 boosting on the rows
    beta = np.zeros(12)
    chosen = []
    for _ in range(100):
        r = yc - Xc @ beta
        fits = Xc.T @ r / (Xc ** 2).sum(0)
        j = int(np.argmax(fits ** 2 * (Xc ** 2).sum(0)))
        beta[j] += 0.1 * fits[j]
        chosen.append(j)
    counts = np.bincount(chosen, minlength=12)
    expected = sorted(np.lexsort((np.arange(12), -counts))[:3][counts[np.lexsort(
        (np.arange(12), -counts))[:3]] > 0].tolist())
    assert preselect("boosting", Xc.T @ Xc, Xc.T @ yc, 400, 3) == expected
