"""select_causal_state(model="nonlinear") and the prediction-gain test on deterministic
transitions, where residual-distribution tests reject every set."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.ensemble import RandomForestRegressor
from sklearn.linear_model import LinearRegression

import icp_rl
from icp_rl.causal import nonlinear_icp
from icp_rl.rl import TransitionTable


def deterministic_env_data(seed, n=300):
    """y = x1 + sin(2 x1) exactly; x1's distribution shifts between environments; x2 is an
    effect of y whose mechanism the environments change (so {x2} is not invariant)."""
    rng = np.random.default_rng(seed)
    env = np.repeat([0, 1, 2], n)
    x1 = rng.normal(size=3 * n) * (0.5 + 0.5 * env) + 0.6 * env
    y = x1 + np.sin(2 * x1)
    x2 = y * (1 + env) + 0.1 * rng.normal(size=3 * n)
    return np.column_stack([x1, x2]), y, env


def test_prediction_gain_accepts_the_exact_parent_where_residual_tests_reject_it():
    X, y, env = deterministic_env_data(0)
    forest = RandomForestRegressor(n_estimators=30, min_samples_leaf=5)
    residual = nonlinear_icp(X, y, env, test="residual_distribution", n_folds=2,
                             regressor=forest)
    assert residual.set_pvalues[frozenset({0})] < 0.01   # approximation error differs
    gain = nonlinear_icp(X, y, env, test="prediction_gain", n_folds=2, regressor=forest)
    assert gain.set_pvalues[frozenset({0})] > 0.05
    assert gain.set_pvalues[frozenset()] < 1e-3 and gain.set_pvalues[frozenset({1})] < 1e-6
    assert gain.causal_names == ("X1",)


@pytest.mark.slow
def test_prediction_gain_false_rejection_rate_of_the_parent():
    """The exact parent {x1} over 30 seeds at level 0.05: at most 5 rejections
    (P(Binomial(30, 0.05) > 5) < 0.01; the tolerance makes the test conservative)."""
    forest = RandomForestRegressor(n_estimators=30, min_samples_leaf=5)
    rejected = 0
    for seed in range(30):
        X, y, env = deterministic_env_data(100 + seed, n=150)
        p = nonlinear_icp(X[:, :1], y, env, test="prediction_gain", n_folds=2,
                          regressor=forest, seed=seed).set_pvalues[frozenset({0})]
        rejected += p <= 0.05
    assert rejected <= 5


def pendulum_like_tables(seed=0, n=400):
    """A deterministic controlled system: th' = th + 0.1 w', w' = w + 0.1 (a - sin th),
    r = -(th^2 + 0.1 w^2); z an irrelevant AR process; id the environment index. The
    environments differ in the behaviour policy (action scale) and the start spread."""
    rng = np.random.default_rng(seed)
    tables = []
    for e, s in enumerate((0.5, 1.0, 2.0)):
        th = rng.uniform(-1, 1, size=n) * s
        w = rng.uniform(-1, 1, size=n) * s
        z = rng.normal(size=n)
        a = rng.uniform(-1, 1, size=(n, 1)) * s
        w2 = w + 0.1 * (a[:, 0] - np.sin(th))
        th2 = th + 0.1 * w2
        obs = np.column_stack([th, w, z, np.full(n, float(e))])
        nxt = np.column_stack([th2, w2, 0.9 * z + rng.normal(size=n), np.full(n, float(e))])
        tables.append(TransitionTable(obs, a, -(th ** 2 + 0.1 * w ** 2), nxt, environment=e,
                                      state_names=("theta", "omega", "z", "id")))
    return tables


def test_nonlinear_misa_on_a_deterministic_system():
    result = icp_rl.select_causal_state(pendulum_like_tables(), model="nonlinear")
    assert result.model == "nonlinear"
    assert set(result.state_names) == {"theta", "omega"}
    assert any("id is constant within every environment" in n for n in result.notes)
    assert result.graph.nodes["id"]["excluded"]
    assert not result.model_irrelevance.rejected
    assert result.model_irrelevance.model == "RandomForestRegressor"
    assert "model: nonlinear" in result.summary()


def test_model_argument():
    tables = pendulum_like_tables(n=150)
    result = icp_rl.select_causal_state(tables, model=LinearRegression(), check=False,
                                        max_set_size=2)
    assert result.model == "LinearRegression()"
    with pytest.raises(ValueError, match="model must be one of"):
        icp_rl.select_causal_state(tables, model="forest")
    with pytest.raises(TypeError, match="regressor must be"):
        icp_rl.select_causal_state(tables, model=object())


def test_nonlinear_result_frame_and_json():
    import json

    result = icp_rl.select_causal_state(pendulum_like_tables(n=150), model="nonlinear",
                                        on_rejected="keep_all")
    frame = result.summary_frame()
    assert {"pvalue", "causal", "unresolved", "selected"} <= set(frame.columns)
    assert set(frame.index.get_level_values("target")) == set(result.per_target)
    text = json.dumps(result.to_dict(), allow_nan=False)   # strict JSON, keep_all included
    assert json.loads(text)["model"] == "nonlinear"


def with_noise_columns(tables, k, seed=0):
    """Append ``k`` irrelevant i.i.d. columns (next values independent) to every table."""
    rng = np.random.default_rng(seed)
    out = []
    for t in tables:
        n = len(t)
        out.append(TransitionTable(
            np.column_stack([t.observations, rng.normal(size=(n, k))]), t.actions, t.rewards,
            np.column_stack([t.next_observations, rng.normal(size=(n, k))]),
            environment=t.environment, state_names=t.state_names + tuple(
                f"noise{i}" for i in range(k))))
    return out


def test_unbounded_large_nonlinear_search_is_refused_before_any_fit():
    """9 searched candidates (id is left out) = 512 sets per target > 2^8: refused, with
    the ways out named; tiny data, so without the guard the search would finish and the
    test would fail rather than hang."""
    tables = with_noise_columns(pendulum_like_tables(n=20), 6)
    with pytest.raises(ValueError, match=r"512 sets per target.*preselection='random_forest'"):
        icp_rl.select_causal_state(tables, model="nonlinear", check=False, progress=False)


def test_preselection_model_mismatch_names_the_argument():
    tables = pendulum_like_tables(n=30)
    with pytest.raises(ValueError, match="preselection 'lasso' is not available with a "
                                         "nonlinear model; valid: \\['random_forest'\\]"):
        icp_rl.select_causal_state(tables, model="nonlinear", preselection="lasso")
    with pytest.raises(ValueError, match="'random_forest' is not available with "
                                         "model='linear'"):
        icp_rl.select_causal_state(tables, preselection="random_forest")


def test_random_forest_preselection_bounds_every_target_search():
    """With preselection each target searches at most 2^3 sets of its top-3 variables,
    and the causal state of the pendulum-like system is still found among 9 candidates."""
    tables = with_noise_columns(pendulum_like_tables(n=300), 6)
    result = icp_rl.select_causal_state(tables, model="nonlinear", progress=False,
                                        preselection="random_forest", max_preselected=3)
    assert set(result.state_names) == {"theta", "omega"}
    for r in result.per_target.values():
        assert r.preselected is not None and len(r.preselected) == 3
        assert r.n_sets_tested <= 2**3
    assert not result.model_irrelevance.rejected
