"""Linear MISA / select_causal_state on transitions with a known causal structure."""

from __future__ import annotations

import json

import networkx as nx
import numpy as np
import pytest

import icp_rl
from icp_rl.rl import TransitionTable


def paper_like_tables(seed=0, n=600, scales=(0.5, 1.0, 2.0), action_effect=0.0):
    """x1' = x1 + e1, x2' = x1 + e2, x3' = x3 + e3 (+ a), r = x2; soft interventions
    scale the noise of x1 and x3 per environment."""
    rng = np.random.default_rng(seed)
    tables = []
    for e, scale in enumerate(scales):
        before = rng.normal(size=(n, 3)) * scale
        noise = rng.normal(size=(n, 6))
        a = rng.normal(size=(n, 1))
        x = np.column_stack([before[:, 0] + scale * noise[:, 0],
                             before[:, 0] + noise[:, 1],
                             before[:, 2] + scale * noise[:, 2]])
        nxt = np.column_stack([x[:, 0] + scale * noise[:, 3],
                               x[:, 0] + noise[:, 4],
                               x[:, 2] + scale * noise[:, 5] + action_effect * a[:, 0]])
        tables.append(TransitionTable(x, a, x[:, 1], nxt, environment=f"train-{e}",
                                      episode=np.arange(n) // 10))
    return tables


def test_recovers_the_ancestors_of_the_reward():
    result = icp_rl.select_causal_state(paper_like_tables(), alpha=0.05)
    assert result.state_indices == (0, 1)
    assert result.state_names == ("x1", "x2")
    assert result.alpha_per_test == pytest.approx(0.05 / 3)
    assert set(result.per_target) == {"reward", "x2", "x1"}
    for res in result.per_target.values():
        assert res.alpha == pytest.approx(0.05 / 3)
    assert set(result.graph.edges) == {("x2", "reward"), ("x1", "x2")}
    assert result.graph.nodes["x1"]["selected"] and not result.graph.nodes["x3"]["selected"]
    X = np.arange(12.0).reshape(4, 3)
    np.testing.assert_array_equal(result.transform(X), X[:, :2])


def test_buffer_layouts_agree():
    tables = paper_like_tables(seed=1)
    as_list = icp_rl.select_causal_state(tables)
    as_mapping = icp_rl.select_causal_state({t.environment[0]: t for t in tables})
    one = TransitionTable.concatenate(tables)
    labels = one.environment.copy()
    as_single = icp_rl.select_causal_state(one.with_accounting(), environments=labels)
    assert as_list.state_indices == as_mapping.state_indices == as_single.state_indices
    assert as_list.environments == (0, 1, 2)
    assert as_mapping.environments == ("train-0", "train-1", "train-2")


def test_actions_are_covariates_and_never_selected():
    tables = paper_like_tables(seed=2, action_effect=3.0)
    cov = icp_rl.select_causal_state(tables, actions="covariate")
    assert cov.state_names == ("x1", "x2")
    cand = icp_rl.select_causal_state(tables, actions="candidate")
    assert "a1" in cand.graph and cand.graph.nodes["a1"]["kind"] == "action"
    assert all(name.startswith("x") for name in cand.state_names)
    ignore = icp_rl.select_causal_state(tables, actions="ignore")
    assert ignore.state_names == ("x1", "x2")


def test_thinning_keeps_every_kth_transition_per_episode():
    tables = paper_like_tables(seed=3)
    result = icp_rl.select_causal_state(tables, every=2)
    assert result.n_transitions == 900
    assert result.accounting["thinned_every"] == 2
    assert result.accounting["thinned_away"] == 900


def test_summary_json_and_plot(tmp_path):
    result = icp_rl.select_causal_state(paper_like_tables(seed=4))
    text = result.summary()
    assert "selected state: x1, x2" in text and "reward" in text
    d = json.loads(json.dumps(result.to_dict()))
    assert d["state_names"] == ["x1", "x2"]
    assert {(e["source"], e["target"]) for e in d["edges"]} == {("x2", "reward"), ("x1", "x2")}
    path = tmp_path / "graph.png"
    result.plot(path=str(path))
    assert path.stat().st_size > 1000
    assert isinstance(result.graph, nx.DiGraph)


def test_errors_name_the_problem():
    tables = paper_like_tables()
    with pytest.raises(ValueError, match="at least 2 environments"):
        icp_rl.select_causal_state(tables[:1])
    with pytest.raises(ValueError, match="actions must be one of"):
        icp_rl.select_causal_state(tables, actions="drop")
    with pytest.raises(TypeError, match="needs environments="):
        icp_rl.select_causal_state(TransitionTable.concatenate(tables).observations)
    with pytest.raises(ValueError, match="environments has 3 labels"):
        icp_rl.select_causal_state(tables[0], environments=[0, 1, 2])
    with pytest.raises(ValueError, match="alpha must lie"):
        icp_rl.select_causal_state(tables, alpha=2)


def test_no_false_ancestors_under_the_null():
    """x3 is never an ancestor of the reward: over 100 seeds it is selected at most at
    the rate alpha allows (binomial upper 99.9% bound for p = 0.05 with 100 trials is 13)."""
    wrong = 0
    for seed in range(100):
        result = icp_rl.select_causal_state(paper_like_tables(seed=100 + seed, n=200),
                                            alpha=0.05)
        wrong += 2 in result.state_indices
    assert wrong <= 13


def test_high_dimensional_state_with_preselection():
    """30 state dimensions (27 irrelevant random walks): preselection keeps ICP feasible."""
    rng = np.random.default_rng(7)
    tables = []
    for e, scale in enumerate([0.5, 1.0, 2.0]):
        base = paper_like_tables(seed=20 + e, scales=(scale,))[0]
        extra = rng.normal(size=(len(base), 27)) * scale
        obs = np.column_stack([base.observations, extra])
        nxt = np.column_stack([base.next_observations, extra + scale * rng.normal(
            size=extra.shape)])
        tables.append(TransitionTable(obs, base.actions, base.rewards, nxt, environment=e))
    result = icp_rl.select_causal_state(tables, preselection="lasso", max_preselected=6)
    assert result.state_names == ("x1", "x2")
    assert result.alpha_per_test == pytest.approx(0.05 / 30)
    assert len(result.per_target["reward"].preselected) <= 6
