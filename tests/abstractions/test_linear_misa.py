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
    assert result.alpha_per_test == pytest.approx(0.05 / 4)  # d + 1 possible calls
    assert set(result.per_target) == {"reward", "x2", "x1"}
    for res in result.per_target.values():
        assert res.alpha == pytest.approx(0.05 / 4)
    paper = icp_rl.select_causal_state(paper_like_tables(), alpha=0.05, bonferroni="paper")
    assert paper.alpha_per_test == pytest.approx(0.05 / 3)
    with pytest.raises(ValueError, match="bonferroni must be"):
        icp_rl.select_causal_state(paper_like_tables(), alpha=0.05, bonferroni="none")
    # the environments scale x1's noise, so the model of next x1 is rejected: the fallback
    # (environment-specific regression) takes x1 itself, and the target is unresolved
    assert set(result.graph.edges) == {("x2", "reward"), ("x1", "x2"), ("x1", "x1")}
    assert result.graph.edges["x1", "x1"]["source"] == "significant"
    assert result.graph.edges["x1", "x2"]["source"] == "icp"
    assert list(result.unresolved) == ["x1"] and not result.complete
    assert result.per_target["x1"].model_rejected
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
    assert "complete: NO - 1 unresolved target(s): x1" in text
    assert "UNRESOLVED next x1: invariant model rejected" in text
    assert "model-irrelevance check of the selected state" in text
    d = json.loads(json.dumps(result.to_dict()))
    assert d["state_names"] == ["x1", "x2"]
    assert d["complete"] is False and list(d["unresolved"]) == ["x1"]
    assert d["model_irrelevance"]["rejected"] is False
    assert {(e["source"], e["target"], e["via"]) for e in d["edges"]} == {
        ("x2", "reward", "icp"), ("x1", "x2", "icp"), ("x1", "x1", "significant")}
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
    table = TransitionTable.concatenate(tables)
    with pytest.raises(TypeError, match="cannot read a table from a ndarray; supported"):
        icp_rl.select_causal_state(table.observations)
    with pytest.raises(TypeError, match="needs environments="):
        icp_rl.select_causal_state({"observations": table.observations,
                                    "actions": table.actions, "rewards": table.rewards,
                                    "next_observations": table.next_observations})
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
    assert result.alpha_per_test == pytest.approx(0.05 / 31)
    assert len(result.per_target["reward"].preselected) <= 6


def rejected_ancestor_tables(seed=0, n=600, scales=(0.5, 1.0, 2.0)):
    """r = x1 + eta, x1' = x0 + e1, x0' = x0 + x2 + s e0, x2' = x2 + s e2, x3' = x3 + s e3:
    the environments scale the noise of x0 (and x2, x3), so the model of next x0 is
    rejected, and x2 is an ancestor only through next x0."""
    rng = np.random.default_rng(seed)
    tables = []
    for e, s in enumerate(scales):
        z = rng.normal(size=(n, 4))
        eps = rng.normal(size=(n, 5))
        x = np.column_stack([s * z[:, 0], s * (0.5 * z[:, 0] + z[:, 1]), s * z[:, 2],
                             s * z[:, 3]])
        nxt = np.column_stack([x[:, 0] + x[:, 2] + s * eps[:, 0], x[:, 0] + eps[:, 1],
                               x[:, 2] + s * eps[:, 2], x[:, 3] + s * eps[:, 3]])
        tables.append(TransitionTable(x, np.zeros((n, 0)), x[:, 1] + 0.1 * eps[:, 4], nxt,
                                      environment=e,
                                      state_names=("x0", "x1", "x2", "x3")))
    return tables


def test_a_rejected_target_does_not_drop_its_ancestors():
    tables = rejected_ancestor_tables()
    skip = icp_rl.select_causal_state(tables, on_rejected="skip")
    assert skip.state_names == ("x0", "x1")          # the old answer: x2 is lost ...
    assert "x0" in skip.unresolved and not skip.complete   # ... but no longer silently
    assert skip.model_irrelevance.rejected           # and the check on the data sees it
    assert "UNRESOLVED next x0: invariant model rejected" in skip.summary()
    default = icp_rl.select_causal_state(tables)
    assert default.on_rejected == "significant"
    assert default.state_names == ("x0", "x1", "x2")
    assert set(default.unresolved) == {"x0", "x2"}
    assert default.graph.edges["x2", "x0"]["source"] == "significant"
    assert default.fallback_pvalues["x0"]["x3"] > default.alpha_per_test / 4
    assert not default.model_irrelevance.rejected
    keep = icp_rl.select_causal_state(tables, on_rejected="keep_all")
    assert keep.state_names == ("x0", "x1", "x2", "x3")
    with pytest.raises(icp_rl.abstractions.ModelRejectedError, match="next x0"):
        icp_rl.select_causal_state(tables, on_rejected="raise")
    with pytest.raises(ValueError, match="on_rejected must be one of"):
        icp_rl.select_causal_state(tables, on_rejected="drop")


def test_the_significant_fallback_keeps_the_level():
    """x3 is no ancestor; in the rejected-ancestor family it is a candidate of two
    fallback regressions each run at alpha / (d * 4). Over 100 seeds it may enter at most
    as often as the level allows: P(Binomial(100, 0.05) > 13) < 0.001."""
    wrong = sum(3 in icp_rl.select_causal_state(rejected_ancestor_tables(seed=200 + s, n=200),
                                                check=False).state_indices
                for s in range(100))
    assert wrong <= 13


def policy_tables(seed=0, n=600, scales=(0.5, 1.0, 2.0)):
    """x1' = x1 + e1, x2' = x1 + 3 a + e2, x3' = x3 + s e3, r = x2. The environments differ
    in the initial spread of x1, the behaviour policy (sd of a) and x3's noise, never in
    the mechanisms of the reward's ancestors; the action enters next x2, a target."""
    rng = np.random.default_rng(seed)
    tables = []
    for e, s in enumerate(scales):
        z = rng.normal(size=(n, 3))
        eps = rng.normal(size=(n, 3))
        a = s * rng.normal(size=(n, 1))
        # the state one step on from (s z0, ., .) under the same policy
        x = np.column_stack([s * z[:, 0], s * z[:, 0] + 3.0 * s * z[:, 1] + rng.normal(size=n),
                             s * z[:, 2]])
        nxt = np.column_stack([x[:, 0] + eps[:, 0], x[:, 0] + 3.0 * a[:, 0] + eps[:, 1],
                               x[:, 2] + s * eps[:, 2]])
        tables.append(TransitionTable(x, a, x[:, 1], nxt, environment=e))
    return tables


def test_an_action_in_a_target_variable():
    tables = policy_tables()
    cov = icp_rl.select_causal_state(tables, actions="covariate")
    assert cov.state_names == ("x1", "x2") and cov.complete
    assert ("a1", "x2") not in cov.graph.edges
    cand = icp_rl.select_causal_state(tables, actions="candidate")
    assert cand.state_names == ("x1", "x2") and cand.complete
    assert ("a1", "x2") in cand.graph.edges           # the action is found as a parent
    assert cand.graph.nodes["a1"]["kind"] == "action"
    ignore = icp_rl.select_causal_state(tables, actions="ignore")
    # without the action, next x2 has a noise that changes with the policy: rejected
    assert "x2" in ignore.unresolved and not ignore.complete
    assert ignore.per_target["x2"].model_rejected
    assert ignore.state_names == ("x1", "x2")


def test_a_state_variable_named_reward_is_refused():
    tables = [TransitionTable(t.observations, t.actions, t.rewards, t.next_observations,
                              environment=t.environment, state_names=("x1", "reward", "x3"))
              for t in paper_like_tables()]
    with pytest.raises(ValueError, match="variable named 'reward'.*rename"):
        icp_rl.select_causal_state(tables)
    named = [TransitionTable(t.observations, t.actions, t.rewards, t.next_observations,
                             environment=t.environment, action_names=("reward",))
             for t in paper_like_tables()]
    assert icp_rl.select_causal_state(named).state_names == ("x1", "x2")
    with pytest.raises(ValueError, match="variable named 'reward'"):
        icp_rl.select_causal_state(named, actions="candidate")


def test_the_paper_faithful_preset_is_resolved_and_the_violating_one_is_flagged():
    """The faithful family intervenes only outside the reward's ancestors (start state of
    x1, noise of x3): its targets are resolved except for the rare rejection of a true
    model (per target at most gof = 0.01 nominal; dependent transitions inflate it a
    little): at most 3 of 8 seeds may be incomplete (P(Binomial(8, 0.05) > 3) < 0.001).
    The authors' family scales x1's noise: next x1 is flagged in every seed. Both give
    the state {x1, x2}."""
    pytest.importorskip("gymnasium")
    from icp_rl.rl import collect_transitions
    from icp_rl.rl.envs import paper_faithful_linear_family, paper_linear_family

    incomplete = 0
    for seed in range(8):
        for family in (paper_faithful_linear_family, paper_linear_family):
            buffers = {label: collect_transitions(env, None, 2000, seed=10 * seed + i,
                                                  environment=label)
                       for i, (label, env) in enumerate(family().items())}
            result = icp_rl.select_causal_state(buffers, progress=False, check=False)
            assert result.state_names == ("x1", "x2")
            if family is paper_linear_family:
                assert "x1" in result.unresolved and result.per_target["x1"].model_rejected
            else:
                incomplete += not result.complete
    assert incomplete <= 3
