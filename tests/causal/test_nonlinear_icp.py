"""Nonlinear ICP: known answers on nonlinear SCMs, level under the null, defining sets,
preselection, user tests and bad input. Small forests and n = 300 per environment keep the
whole module at a few seconds per test on two cores."""

from __future__ import annotations

import dataclasses
import itertools
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from sklearn.ensemble import RandomForestRegressor
from sklearn.linear_model import LinearRegression

from icp_rl.causal.invariance.nonlinear import ks_pvalue, residual_distribution_pvalue
from icp_rl.causal.nonlinear_icp import MAX_NONLINEAR_SETS, NonlinearICPResult, nonlinear_icp
from icp_rl.causal.scm import SCM, Intervention
from icp_rl.causal.search.minimal import minimal_hitting_sets


def small_forest() -> RandomForestRegressor:
    return RandomForestRegressor(n_estimators=30, min_samples_leaf=5)


def two_parent_data(seed: int, n: int = 300):
    """y = tanh(x1) + x2^2 / (1 + x2^2) + noise; x1 shifted in environment 1, x2 in 2;
    x3 = y + noise, an effect shifted in environments 1 and 2."""
    rng = np.random.default_rng(seed)
    env = np.repeat([0, 1, 2], n)
    x1 = rng.normal(size=3 * n) + 2.0 * (env == 1)
    x2 = rng.normal(size=3 * n) + 2.0 * (env == 2)
    y = np.tanh(x1) + x2**2 / (1 + x2**2) + 0.4 * rng.normal(size=3 * n)
    x3 = y + 0.5 * rng.normal(size=3 * n) + 1.5 * (env >= 1)
    return np.column_stack([x1, x2, x3]), y, env


@pytest.mark.parametrize("test", ["residual_distribution", "ks", "target_prediction"])
def test_known_answer_two_nonlinear_parents(test):
    X, y, env = two_parent_data(seed=0)
    folds = {} if test == "target_prediction" else {"n_folds": 3}
    result = nonlinear_icp(X, y, env, test=test, regressor=small_forest(), **folds)
    assert result.causal_set <= {0, 1}
    assert 2 not in result.causal_set  # the effect is excluded
    assert result.causal_set == {0, 1}  # and both parents are found at n = 300
    assert result.causal_names == ("X1", "X2")
    assert result.set_pvalues[frozenset({0, 1})] > 0.05
    assert result.set_pvalues[frozenset()] <= 0.05
    assert result.defining_sets == ()
    assert result.preselected is None
    assert result.test == test
    assert result.pvalues[0] <= 0.05 and result.pvalues[1] <= 0.05
    assert json.loads(json.dumps(result.to_dict()))["causal_names"] == ["X1", "X2"]
    assert "X1, X2" in result.summary()


def test_null_level_binomial_bound():
    """Y = tanh(X1) + noise with X1 shifted and an unshifted child X2: every set holding
    the parent X1 is invariant, so each replicate's estimate lies within {X1} with
    probability >= 1 - alpha. Over R independent replicates the count of estimates outside
    {X1} is then stochastically below Binomial(R, alpha); we allow its 99.9% quantile,
    binom.ppf(0.999, 30, 0.05) = 6 of 30, so a valid level fails this test with
    probability < 0.001. (200 replicates of this design gave 3 such estimates, 1.5%.)"""
    alpha, R = 0.05, 30
    bound = int(stats.binom.ppf(0.999, R, alpha))
    assert bound == 6
    scm = SCM.from_weights({("X1", "Y"): 1.0, ("Y", "X2"): 1.0}, target="Y",
                           nonlinearity={"Y": "tanh"},
                           noise_scale={"X1": 1.0, "Y": 0.3, "X2": 0.5})
    parents = frozenset(scm.feature_indices(scm.parents()))
    interventions = {1: [Intervention("shift", "X1", shift=2.0)]}
    assert scm.is_invariant({"X1"}, interventions)
    assert scm.is_invariant({"X1", "X2"}, interventions)
    outside = 0
    for rep in range(R):
        X, y, env = scm.sample_environments({0: 300, 1: 300}, interventions, rng=1000 + rep)
        forest = RandomForestRegressor(n_estimators=20, min_samples_leaf=10)
        result = nonlinear_icp(X, y, env, regressor=forest, n_folds=3, seed=rep)
        outside += not (result.causal_set <= parents)
    assert outside <= bound, f"{outside} of {R} estimates not within the parents"


def interchangeable_data(seed: int = 0, n: int = 300):
    """x2 is a near copy of the parent x1: {x1} and {x2} are both accepted."""
    rng = np.random.default_rng(seed)
    env = np.repeat([0, 1], n)
    x1 = rng.normal(size=2 * n) + 2.0 * env
    x2 = x1 + 0.02 * rng.normal(size=2 * n)
    y = np.tanh(x1) + 0.3 * rng.normal(size=2 * n)
    x3 = y + 0.3 * rng.normal(size=2 * n) + 1.0 * env
    return np.column_stack([x1, x2, x3]), y, env


def test_defining_sets_two_interchangeable_candidates():
    X, y, env = interchangeable_data()
    result = nonlinear_icp(X, y, env, regressor=small_forest(), n_folds=3)
    assert result.causal_set == frozenset()
    assert list(result.accepted_sets) == [frozenset({0}), frozenset({1})]
    assert result.defining_sets == (frozenset({0, 1}),)
    assert result.defining_names == (("X1", "X2"),)
    assert result.defining_sets_complete
    # The supersets of the accepted sets cannot change the defining sets: skipped.
    assert not result.complete and result.n_sets_tested == 4
    assert "{X1, X2}" in result.summary()
    full = nonlinear_icp(X, y, env, regressor=small_forest(), n_folds=3, stop_if_empty=False)
    assert full.complete and full.n_sets_tested == 8
    assert full.defining_sets == (frozenset({0, 1}),)
    assert full.set_pvalues[frozenset({0})] == result.set_pvalues[frozenset({0})]


def test_minimal_hitting_sets_known_answers_and_cap():
    assert minimal_hitting_sets([]) == ((), True)
    assert minimal_hitting_sets([set(), {1}]) == ((), True)
    assert minimal_hitting_sets([{0, 1}, {0, 1, 2}]) == (
        (frozenset({0}), frozenset({1})), True)
    pairs = [{2 * i, 2 * i + 1} for i in range(10)]  # 2^10 minimal hitting sets of size 10
    found, complete = minimal_hitting_sets(pairs, max_candidates=1000)
    assert not complete and found == ()
    found, complete = minimal_hitting_sets(pairs[:4])
    assert complete and len(found) == 16 and all(len(h) == 4 for h in found)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.frozensets(st.integers(0, 5), min_size=1, max_size=4),
                min_size=1, max_size=5))
def test_minimal_hitting_sets_match_brute_force(sets):
    universe = sorted(set().union(*sets))
    hitting = [frozenset(c) for k in range(len(universe) + 1)
               for c in itertools.combinations(universe, k)
               if all(set(c) & s for s in sets)]
    minimal = {h for h in hitting if not any(o < h for o in hitting)}
    found, complete = minimal_hitting_sets(sets)
    assert complete and set(found) == minimal and len(found) == len(minimal)


def test_preselection_keeps_true_parents_p12():
    rng = np.random.default_rng(0)
    n = 300
    env = np.repeat([0, 1, 2], n)
    X = rng.normal(size=(3 * n, 12))
    X[:, 0] += 2.0 * (env == 1)
    X[:, 1] += 2.0 * (env == 2)
    y = np.tanh(X[:, 0]) + X[:, 1] ** 2 / (1 + X[:, 1] ** 2) + 0.4 * rng.normal(size=3 * n)
    X[:, 5] = y + 0.5 * rng.normal(size=3 * n) + 1.5 * (env >= 1)  # an effect
    result = nonlinear_icp(X, y, env, preselection="random_forest", max_preselected=4,
                           max_set_size=2, regressor=small_forest(), n_folds=3)
    assert result.preselected is not None and len(result.preselected) == 4
    assert {0, 1} <= set(result.preselected)
    assert result.causal_set == {0, 1}
    others = [j for j in range(12) if j not in result.preselected]
    assert np.all(result.pvalues[others] == 1.0)
    assert all(s <= set(result.preselected) for s in result.set_pvalues)
    assert "not preselected" in result.summary()
    assert result.to_dict()["preselected"] == list(result.preselected)


def linear_data(seed: int = 1, n: int = 60):
    rng = np.random.default_rng(seed)
    env = np.repeat(["a", "b", "c"], n)
    x1 = rng.normal(size=3 * n) + 1.5 * (env == "b")
    y = x1 + 0.5 * rng.normal(size=3 * n)
    x2 = y + rng.normal(size=3 * n) + 2.0 * (env == "c")
    return np.column_stack([x1, x2]), y, env


def test_callable_test_gets_residuals_and_codes():
    X, y, env = linear_data()
    seen = []

    def anova(residuals, environments):
        seen.append((residuals.shape, environments.dtype.kind, set(environments.tolist())))
        return stats.f_oneway(*[residuals[environments == k] for k in range(3)]).pvalue

    result = nonlinear_icp(X, y, env, test=anova, regressor=LinearRegression(),
                           stop_if_empty=False)
    assert result.test == "callable:anova"
    assert seen == [((180,), "i", {0, 1, 2})] * 4
    assert result.causal_set == {0}
    assert result.environments.labels == ("a", "b", "c")


def test_callable_edge_cases():
    X, y, env = linear_data()
    always = nonlinear_icp(X, y, env, test=lambda r, e: 1.0, regressor=LinearRegression())
    # The empty set and {X1} are accepted: nothing can change the (empty) estimate.
    assert always.causal_set == frozenset() and always.n_sets_tested == 2
    assert not always.complete and always.defining_sets == ()
    never = nonlinear_icp(X, y, env, test=lambda r, e: 0.0, regressor=LinearRegression())
    assert never.model_rejected and np.all(never.pvalues == 1.0)
    assert "NO SET ACCEPTED" in never.summary()
    with pytest.raises(ValueError, match=r"returned 2\.0; a p-value must lie in \[0, 1\]"):
        nonlinear_icp(X, y, env, test=lambda r, e: 2.0, regressor=LinearRegression())
    with pytest.raises(TypeError, match="must return a p-value"):
        nonlinear_icp(X, y, env, test=lambda r, e: "high", regressor=LinearRegression())


def test_result_is_frozen_and_reproducible():
    X, y, env = linear_data()
    a = nonlinear_icp(X, y, env, regressor=small_forest(), n_folds=3, seed=4)
    b = nonlinear_icp(X, y, env, regressor=small_forest(), n_folds=3, seed=4)
    assert dict(a.set_pvalues) == dict(b.set_pvalues)
    assert isinstance(a, NonlinearICPResult)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.alpha = 0.1  # type: ignore[misc]
    with pytest.raises(ValueError):
        a.pvalues[0] = 0.5
    assert "random_state=4" not in a.regressor  # the user's estimator, as passed


def test_progress_bar(capsys, monkeypatch):
    import io
    import sys

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    X, y, env = linear_data()
    nonlinear_icp(X, y, env, regressor=LinearRegression(), progress=True)
    assert capsys.readouterr().err == ""  # not a terminal: no carriage-return litter
    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    nonlinear_icp(X, y, env, regressor=LinearRegression(), progress=True)
    assert "nonlinear ICP" in terminal.getvalue()


def test_residual_tests_one_vs_rest():
    rng = np.random.default_rng(0)
    r = rng.normal(size=300)
    two = np.repeat([0, 1], 150)
    three = np.repeat([0, 1, 2], 100)
    assert residual_distribution_pvalue(r, two) > 0.05
    assert residual_distribution_pvalue(r + 1.0 * (three == 2), three) < 1e-4
    assert residual_distribution_pvalue(r * (1 + 2 * (three == 1)), three) < 1e-4
    assert ks_pvalue(r, three) > 0.05
    assert ks_pvalue(r + 1.0 * (two == 1), two) < 1e-4
    p_one = stats.ks_2samp(r[three == 0], r[three != 0]).pvalue
    assert ks_pvalue(r, three) <= min(1.0, 3 * p_one)


@pytest.fixture
def data():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(60, 3))
    y = X[:, 0] + rng.normal(size=60)
    env = np.repeat([0, 1, 2], 20)
    return X, y, env


@pytest.mark.parametrize(("kwargs", "exc", "match"), [
    ({"alpha": 1.5}, ValueError, "alpha must lie strictly between 0 and 1"),
    ({"alpha": "0.05"}, TypeError, "alpha must be a real number"),
    ({"test": "normal"}, ValueError, "unknown test 'normal'"),
    ({"test": 3}, TypeError, "test must be one of"),
    ({"n_folds": 1}, ValueError, "n_folds must be >= 2"),
    ({"n_folds": 2.5}, TypeError, "n_folds must be an integer"),
    ({"n_folds": 61}, ValueError, "n_folds = 61 exceeds the 60 rows"),
    ({"seed": -1}, ValueError, "seed must be >= 0"),
    ({"max_preselected": 0}, ValueError, "max_preselected must be >= 1"),
    ({"preselection": "lasso"}, ValueError, "preselection 'lasso' is not available with "
                                            "nonlinear ICP"),
    ({"regressor": "forest"}, TypeError, "regressor must be a scikit-learn style"),
    ({"regressor": LinearRegression}, TypeError, r"pass LinearRegression\(\)"),
    ({"max_set_size": -1}, ValueError, "max_set_size must be >= 0"),
    ({"max_set_size": 1.0}, TypeError, "max_set_size must be an integer"),
])
def test_bad_arguments(data, kwargs, exc, match):
    X, y, env = data
    with pytest.raises(exc, match=match):
        nonlinear_icp(X, y, env, **kwargs)


def test_bad_data_same_messages_as_linear_icp(data):
    X, y, env = data
    Xn = X.copy()
    Xn[[1, 5], 1] = np.nan
    with pytest.raises(ValueError, match=r"X contains NaN.*X2 \(2 value"):
        nonlinear_icp(Xn, y, env)
    with pytest.raises(ValueError, match="X has 60 rows but y has 59"):
        nonlinear_icp(X, y[:-1], env)
    with pytest.raises(ValueError, match="environments has 59 labels"):
        nonlinear_icp(X, y, env[:-1])
    with pytest.raises(ValueError, match="at least 2 environments"):
        nonlinear_icp(X, y, np.zeros(60))
    tiny = env.copy()
    tiny[:2] = 9
    with pytest.raises(ValueError, match=r"at least 3 rows.*9 \(2 rows\)"):
        nonlinear_icp(X, y, tiny)
    with pytest.raises(ValueError, match="y is constant"):
        nonlinear_icp(X, np.ones(60), env)
    with pytest.raises(ValueError, match="X must be 2-D"):
        nonlinear_icp(X[:, 0], y, env)


def test_too_many_sets_and_too_few_held_out_rows(data):
    X, y, env = data
    wide = np.random.default_rng(0).normal(size=(60, 15))
    assert 2**15 > MAX_NONLINEAR_SETS
    with pytest.raises(ValueError, match="pass max_set_size .* or preselection"):
        nonlinear_icp(wide, y, env)
    with pytest.raises(ValueError, match="holds out 12 rows.*pass max_set_size <= 8"):
        nonlinear_icp(wide[:, :12], y, env, test="target_prediction", max_set_size=10)


@pytest.mark.parametrize("test", ["residual_distribution", "ks", "target_prediction"])
def test_pvalues_do_not_depend_on_row_or_environment_order(test):
    """Folds, splits and forests are drawn on a canonical row order (issue: p-values moved
    under a row permutation while the estimates stayed)."""
    from icp_rl import nonlinear_icp

    rng = np.random.default_rng(5)
    env = np.repeat(["a", "b", "c"], 100)
    x1 = rng.normal(size=300) + 2 * (env == "b")
    y = np.tanh(x1) + 0.3 * rng.normal(size=300)
    x2 = y + 0.3 * rng.normal(size=300) + (env == "c")
    X = np.column_stack([x1, x2, rng.normal(size=300)])
    kw = dict(test=test, stop_if_empty=False, max_set_size=2)
    if test != "target_prediction":
        kw["n_folds"] = 3
    base = nonlinear_icp(X, y, env, **kw)
    perm = rng.permutation(300)  # also changes which environment appears first
    moved = nonlinear_icp(X[perm], y[perm], env[perm], **kw)
    assert moved.environments.labels != base.environments.labels
    assert dict(moved.set_pvalues.items()) == dict(base.set_pvalues.items())
    np.testing.assert_array_equal(moved.pvalues, base.pvalues)
    pre = dict(kw, preselection="random_forest", max_preselected=2)
    assert nonlinear_icp(X[perm], y[perm], env[perm], **pre).preselected == \
        nonlinear_icp(X, y, env, **pre).preselected


def test_n_folds_is_refused_where_it_would_be_ignored():
    X, y, env = linear_data()
    with pytest.raises(ValueError, match="n_folds applies to the residual tests"):
        nonlinear_icp(X, y, env, test="target_prediction", n_folds=3)
