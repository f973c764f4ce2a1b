"""icp_rl.model_irrelevance_test against a brute-force reference, and its level and power."""

from __future__ import annotations

import json

import numpy as np
import pytest
import statsmodels.api as sm
from scipy import stats

import icp_rl
from icp_rl.rl import TransitionTable


def tables(seed=0, n=300, scales=(0.5, 1.0, 2.0)):
    """x1' = 0.8 x1 + e1, x2' = x1 + a + e2, x3 = x1 + noise (a correlate, no parent),
    r = x2 + 0.5 a + eta: phi = {x1, x2} is a model-irrelevance abstraction."""
    rng = np.random.default_rng(seed)
    out = []
    for e, s in enumerate(scales):
        x1, x2 = s * rng.normal(size=n), rng.normal(size=n)
        x3 = x1 + 0.5 * rng.normal(size=n)
        a = rng.normal(size=(n, 1))
        x = np.column_stack([x1, x2, x3])
        nxt = np.column_stack([0.8 * x1 + rng.normal(size=n), x1 + a[:, 0] + rng.normal(size=n),
                               rng.normal(size=n) + 0.5 * rng.normal(size=n)])
        r = x2 + 0.5 * a[:, 0] + 0.3 * rng.normal(size=n)
        out.append(TransitionTable(x, a, r, nxt, environment=f"e{e}"))
    return out


def brute_force(tabs, keep, actions=True):
    """statsmodels OLS on rows with one dummy per environment, per target."""
    one = TransitionTable.concatenate(tabs)
    env = np.asarray(one.environment)
    D = (env[:, None] == np.unique(env)[None, :]).astype(float)
    drop = [j for j in range(one.state_dim) if j not in keep]
    base = [D, one.observations[:, keep]] + ([one.actions] if actions else [])
    restricted = np.column_stack(base)
    full = np.column_stack(base + [one.observations[:, drop]])
    pvalues = {}
    for label, y in [("reward", one.rewards)] + [
            (f"next x{j + 1}", one.next_observations[:, j]) for j in keep]:
        F, p, df = sm.OLS(y, full).fit().compare_f_test(sm.OLS(y, restricted).fit())
        pvalues[label] = p
    return pvalues, min(1.0, len(pvalues) * min(pvalues.values()))


@pytest.mark.parametrize("keep", [[0, 1], [0], [1], [1, 2]])
def test_matches_brute_force_reference(keep):
    tabs = tables()
    got = icp_rl.model_irrelevance_test(tabs, keep)
    want, combined = brute_force(tabs, keep)
    assert set(got.pvalues) == set(want)
    for k, p in want.items():
        assert got.pvalues[k] == pytest.approx(p, rel=1e-6, abs=1e-300)
    assert got.pvalue == pytest.approx(combined, rel=1e-6, abs=1e-300)
    ignored = icp_rl.model_irrelevance_test(tabs, keep, actions="ignore")
    assert ignored.pvalue == pytest.approx(brute_force(tabs, keep, actions=False)[1],
                                           rel=1e-6, abs=1e-300)


def test_a_state_missing_a_parent_is_rejected_and_names_work():
    tabs = tables()
    missing_reward_parent = icp_rl.model_irrelevance_test(tabs, ["x1"])
    assert missing_reward_parent.rejected and missing_reward_parent.pvalues["reward"] < 1e-10
    missing_dynamics_parent = icp_rl.model_irrelevance_test(tabs, ["x2"])
    assert missing_dynamics_parent.rejected
    assert missing_dynamics_parent.pvalues["next x2"] < 1e-10
    good = icp_rl.model_irrelevance_test(tabs, ["x1", "x2"])
    assert not good.rejected
    text = good.summary()
    assert "excluded: x3" in text and "next x2" in text and "not rejected" in text
    assert json.loads(json.dumps(good.to_dict()))["excluded_names"] == ["x3"]
    everything = icp_rl.model_irrelevance_test(tabs, [0, 1, 2])
    assert everything.pvalue == 1.0


def test_level_of_the_causal_state():
    """The causal state {x1, x2}, with a correlate x3 excluded: over 200 seeds the test
    rejects at most as often as its level allows (99.9% binomial quantile)."""
    rejected = sum(icp_rl.model_irrelevance_test(tables(seed=50 + s, n=100), [0, 1]).rejected
                   for s in range(200))
    assert rejected <= stats.binom.ppf(0.999, 200, 0.05)


def test_bad_input_is_named():
    tabs = tables()
    with pytest.raises(ValueError, match="not a state variable"):
        icp_rl.model_irrelevance_test(tabs, ["speed"])
    with pytest.raises(ValueError, match="outside 0..2"):
        icp_rl.model_irrelevance_test(tabs, [3])
    with pytest.raises(ValueError, match="repeats"):
        icp_rl.model_irrelevance_test(tabs, [0, 0])
    with pytest.raises(TypeError, match="state_indices must be a sequence"):
        icp_rl.model_irrelevance_test(tabs, "x1")
    with pytest.raises(ValueError, match="actions must be one of"):
        icp_rl.model_irrelevance_test(tabs, [0], actions="candidate")


def test_nonlinear_variant():
    """A nonlinear dependence on an excluded variable that the linear F-test misses
    (x2 is drawn antithetically, so x2 and x2 ** 2 are uncorrelated in the sample too)."""
    rng = np.random.default_rng(3)
    tabs = []
    for e in range(2):
        u = rng.uniform(-2, 2, size=200)
        x = np.column_stack([rng.uniform(-2, 2, size=400), np.r_[u, -u]])
        nxt = np.column_stack([x[:, 0] + 0.1 * rng.normal(size=400),
                               rng.normal(size=400)])
        r = x[:, 0] + x[:, 1] ** 2 + 0.1 * rng.normal(size=400)   # x2 matters, not linearly
        tabs.append(TransitionTable(x, np.zeros((400, 0)), r, nxt, environment=e))
    assert not icp_rl.model_irrelevance_test(tabs, [0]).rejected
    nonlinear = icp_rl.model_irrelevance_test(tabs, [0], model="nonlinear")
    assert nonlinear.rejected and nonlinear.model == "RandomForestRegressor"
    assert not icp_rl.model_irrelevance_test(tabs, [0, 1], model="nonlinear").rejected
    with pytest.raises(ValueError, match="model must be"):
        icp_rl.model_irrelevance_test(tabs, [0], model="forest")
