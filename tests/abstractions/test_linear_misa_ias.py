"""select_causal_state(method="ias"): ancestors by Invariant Ancestry Search, Bonferroni
accounting over the searches."""

from __future__ import annotations

import json
from math import comb

import numpy as np
import pytest

import icp_rl
from icp_rl.causal import IASResult
from icp_rl.rl import TransitionTable


def paper_like_tables(seed=0, n=600, action=False):
    """x1' = x1 + e, x2' = x1 + e, x3' = x3 + e, r = x2; environments scale x1 and x3."""
    rng = np.random.default_rng(seed)
    tables = []
    for e, scale in enumerate([0.5, 1.0, 2.0]):
        before = rng.normal(size=(n, 3)) * scale
        noise = rng.normal(size=(n, 6))
        x = np.column_stack([before[:, 0] + scale * noise[:, 0], before[:, 0] + noise[:, 1],
                             before[:, 2] + scale * noise[:, 2]])
        a = rng.normal(size=(n, 1)) if action else np.zeros((n, 0))
        nxt = np.column_stack([x[:, 0] + scale * noise[:, 3], x[:, 0] + noise[:, 4],
                               x[:, 2] + scale * noise[:, 5]])
        if action:
            nxt[:, 1] += a[:, 0]
        tables.append(TransitionTable(x, a, x[:, 1], nxt, environment=e))
    return tables


def test_ias_selects_the_reward_ancestors():
    result = icp_rl.select_causal_state(paper_like_tables(), alpha=0.05, method="ias")
    assert result.state_names == ("x1", "x2")
    assert result.method == "ias"
    assert all(isinstance(r, IASResult) for r in result.per_target.values())
    assert result.per_target["reward"].ancestor_names == ("x2",)
    assert result.per_target["x2"].ancestor_names == ("x1",)
    assert result.graph.has_edge("x2", "reward") and result.graph.has_edge("x1", "x2")
    d = json.loads(json.dumps(result.to_dict()))
    assert d["method"] == "ias" and d["state_names"] == ["x1", "x2"]
    assert "invariant ancestry search" in result.summary()
    frame = result.summary_frame()
    assert frame.loc[("reward", "x2"), "ancestor"] and not frame.loc[("reward", "x3"), "ancestor"]


def test_moments_path_agrees_with_the_rows():
    """select_causal_state searches from per-environment moments; IAS on the rows of the
    same transitions gives the same p-values and sets."""
    tables = paper_like_tables(2)
    result = icp_rl.select_causal_state(tables, method="ias", max_set_size=2)
    X = np.concatenate([t.observations for t in tables])
    r = np.concatenate([t.rewards for t in tables])
    env = np.concatenate([t.environment for t in tables])
    direct = icp_rl.invariant_ancestry_search(X, r, env, alpha=result.alpha_per_test,
                                              max_set_size=2)
    reward = result.per_target["reward"]
    assert reward.minimal_invariant_sets == direct.minimal_invariant_sets
    assert reward.level == pytest.approx(direct.level)
    for S, pv in direct.set_pvalues.items():
        assert reward.set_pvalues[S] == pytest.approx(pv, rel=1e-6, abs=1e-12)


@pytest.mark.parametrize("actions,max_set_size", [("covariate", None), ("candidate", 2),
                                                  ("ignore", 1)])
def test_bonferroni_accounting(actions, max_set_size):
    """At most d + 1 searches, each at alpha / (d + 1), each set at that / C(m): the levels
    of the searches that ran add up to at most alpha."""
    alpha, d = 0.1, 3
    result = icp_rl.select_causal_state(paper_like_tables(1, action=True), alpha=alpha,
                                        method="ias", actions=actions,
                                        max_set_size=max_set_size)
    assert result.alpha_per_test == pytest.approx(alpha / (d + 1))
    assert 1 <= len(result.per_target) <= d + 1
    p = d + (actions == "candidate")
    m = p if max_set_size is None else max_set_size
    n_sets = sum(comb(p, i) for i in range(m + 1))
    for res in result.per_target.values():
        assert res.alpha == pytest.approx(alpha / (d + 1))
        assert res.n_sets == n_sets == res.n_sets_tested
        assert res.level == pytest.approx(alpha / ((d + 1) * n_sets))
        assert res.alpha0 == pytest.approx(res.level)
    assert sum(res.alpha for res in result.per_target.values()) <= alpha + 1e-15
    # A possible action ancestor is searched over but never becomes part of the state.
    assert set(result.state_names) <= {"x1", "x2", "x3"}


def test_ias_finds_ancestors_that_icp_cannot_separate():
    """Within one step x2 = x1 + noise (an observation that mixes state variables): {x1}
    and {x2} both make the reward invariant, so ICP's intersection is empty while IAS
    returns both."""
    rng = np.random.default_rng(5)
    tables = []
    for e in range(3):
        n = 800
        x1 = rng.normal(size=n) + 1.5 * e
        x2 = x1 + rng.normal(size=n)
        x3 = rng.normal(size=n) * (1 + e)
        x = np.column_stack([x1, x2, x3])
        nxt = x + rng.normal(size=(n, 3))
        tables.append(TransitionTable(x, np.zeros((n, 0)), x2 + rng.normal(size=n), nxt,
                                      environment=e))
    icp_state = icp_rl.select_causal_state(tables, method="icp", on_rejected="skip")
    ias_state = icp_rl.select_causal_state(tables, method="ias")
    assert icp_state.state_names == ()
    assert "reward" in icp_state.unresolved       # ICP: not identified
    assert ias_state.state_names == ("x1", "x2")
    assert "reward" not in ias_state.unresolved
    reward = ias_state.per_target["reward"]
    assert reward.minimal_invariant_sets == (frozenset({0}), frozenset({1}))


def test_method_is_validated():
    tables = paper_like_tables(n=100)
    with pytest.raises(ValueError, match="method"):
        icp_rl.select_causal_state(tables, method="lingam")
    with pytest.raises(ValueError, match="preselection"):
        icp_rl.select_causal_state(tables, method="ias", preselection="lasso")
    with pytest.raises(ValueError, match="linear"):
        icp_rl.select_causal_state(tables, method="ias", model="nonlinear")
