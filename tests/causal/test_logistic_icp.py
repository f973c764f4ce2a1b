"""Classification ICP (binary target) reproduces R's ICP and behaves on degenerate data."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import r_fixtures
from scipy import stats

from icp_rl.causal.engines.logistic import classification_icp

CASES = ["sb1", "sb2"]
RTOL = 1e-7  # the fits replicate R's glm.fit iterations; observed agreement ~1e-12


def load_case(name: str):
    return r_fixtures.load_case("r_icp_more", name)


@pytest.fixture(scope="module", params=CASES)
def case(request):
    X, y, env, ref = load_case(request.param)
    assert ref["classification"]
    result = classification_icp(X, y, env, alpha=ref["settings"]["alpha"], progress=False)
    return result, ref


def test_environments(case):
    r_fixtures.check_environments(*case)


def test_every_set_pvalue(case):
    r_fixtures.check_set_pvalues(*case, RTOL)


def test_accepted_sets_estimate_and_rejection(case):
    r_fixtures.check_decisions(*case, RTOL)


def test_intervals_and_maximin(case):
    r_fixtures.check_intervals(*case, RTOL)


def test_logistic_coefficients_and_standard_errors(case):
    r_fixtures.check_coefficients(*case, RTOL)


def test_result_serialises(case):
    result, _ = case
    text = json.dumps(result.to_dict())
    assert "logistic:approximate" in text
    assert "log-odds" in result.notes[0]


def simulate_scm(seed: int, m: int = 800):
    """Logistic SCM: X1 -> Y -> X2, X3 irrelevant; X1, X2, X3 intervened on."""
    rng = np.random.default_rng(seed)
    env = np.repeat([0, 1, 2], m)
    n = len(env)
    x1 = rng.normal(size=n) + 0.8 * env
    x3 = rng.normal(size=n) * (1 + 0.5 * env)
    y = (rng.random(n) < 1 / (1 + np.exp(-(1.5 * x1 - 1.0)))).astype(int)
    x2 = 1.5 * y + rng.normal(size=n) + 0.7 * (env == 2)
    return np.column_stack([x1, x2, x3]), y, env


@pytest.mark.parametrize("seed", [0, 1])
def test_known_answer_logistic_scm(seed):
    X, y, env = simulate_scm(seed)
    result = classification_icp(X, y, env, alpha=0.05)
    assert result.causal_set == frozenset({0})
    assert not result.model_rejected
    lo, hi = result.conf_int[0]
    assert lo < 1.5 < hi and lo > 0
    assert result.maximin[0] > 0
    assert result.pvalues[0] < 0.05 and result.pvalues[1] > 0.05


def test_label_coding_strings_and_categorical():
    X, y, env = simulate_scm(0, m=200)
    base = classification_icp(X, y, env)
    words = classification_icp(X, np.where(y == 1, "yes", "no"), env)
    assert words.causal_set == base.causal_set
    np.testing.assert_allclose(words.conf_int, base.conf_int)
    assert "'yes'" in words.notes[0]
    # a categorical keeps its level order: "no" second flips the signs
    cat = pd.Categorical(np.where(y == 1, "yes", "no"), categories=["yes", "no"])
    flipped = classification_icp(X, cat, env)
    np.testing.assert_allclose(flipped.conf_int, -base.conf_int[:, ::-1], atol=1e-12)
    shifted = classification_icp(X, 2 * y + 5.0, env)  # any two numbers: larger = 1
    np.testing.assert_allclose(shifted.conf_int, base.conf_int)


def test_bootstrap_is_seeded_and_close_to_approximate():
    X, y, env, _ = load_case("sb2")
    a = classification_icp(X, y, env, alpha=0.1)
    b1 = classification_icp(X, y, env, alpha=0.1, test="bootstrap", seed=3)
    b2 = classification_icp(X, y, env, alpha=0.1, test="bootstrap", seed=3)
    b3 = classification_icp(X, y, env, alpha=0.1, test="bootstrap", seed=4, n_bootstrap=200)
    assert dict(b1.set_pvalues) == dict(b2.set_pvalues)
    assert dict(b1.set_pvalues) != dict(b3.set_pvalues)
    for s, p in a.set_pvalues.items():
        assert abs(b1.set_pvalues[s] - p) < 0.05
    assert b1.test == "logistic:bootstrap"


def test_callable_test_matches_welch():
    X, y, env = simulate_scm(2, m=150)

    def welch(a, b):
        return stats.ttest_ind(a, b, equal_var=False).pvalue

    a = classification_icp(X, y, env, test="normal")
    c = classification_icp(X, y, env, test=welch)
    for s, p in a.set_pvalues.items():
        np.testing.assert_allclose(c.set_pvalues[s], p, rtol=1e-9)


def test_complete_separation_gives_pvalue_one_and_infinite_se():
    rng = np.random.default_rng(5)
    X, y, env = simulate_scm(5, m=150)
    X[:, 2] = y + 0.01 * rng.normal(size=len(y))  # separates the classes
    result = classification_icp(X, y, env)
    for s, p in result.set_pvalues.items():
        if 2 in s:
            assert p == 1.0
    assert any("separate the classes" in note for note in result.notes)
    est, se = result.coefficients.for_variable(2)
    assert len(se) and np.all(np.isinf(se)) and np.all(np.isfinite(est))
    assert np.isneginf(result.conf_int[2, 0]) and np.isposinf(result.conf_int[2, 1])
    assert not np.isnan(result.pvalues).any() and not np.isnan(result.maximin).any()
    json.dumps(result.to_dict())


def test_quasi_separation_stays_finite():
    X, y, env = simulate_scm(6, m=200)
    flag = (np.random.default_rng(6).random(len(y)) < 0.3).astype(float)
    yq = np.where(flag == 1, 1, y)  # flag = 1 implies y = 1
    result = classification_icp(np.column_stack([X[:, 0], flag]), yq, env)
    assert np.all(np.isfinite(list(result.set_pvalues.values())))
    assert np.all(np.isfinite(result.conf_int))
    assert result.causal_names == ("X1",)


def test_rank_deficiency_aliases_columns():
    X, y, env = simulate_scm(7, m=200)
    Xd = np.column_stack([X[:, 0], X[:, 1], 2 * X[:, 0] + 1, np.ones(len(y))])
    result = classification_icp(Xd, y, env)
    # X3 duplicates X1 and X4 is constant: adding them leaves the fit unchanged
    for s, p in result.set_pvalues.items():
        base = frozenset(s - {3})
        if 2 in base and 0 in base:
            base = base - {2}
        np.testing.assert_allclose(p, result.set_pvalues[base], rtol=1e-9)
    coef = result.coefficients
    for i, s in enumerate(coef.sets):
        if 3 in s:
            assert coef.estimate[i, 3] == 0 and np.isinf(coef.std_error[i, 3])
        if {0, 2} <= s:
            assert coef.estimate[i, 2] == 0 and np.isinf(coef.std_error[i, 2])
    assert not np.isnan(result.conf_int).any()


def test_options_max_set_size_and_stop_if_empty():
    X, y, env = simulate_scm(0, m=200)
    small = classification_icp(X, y, env, max_set_size=1)
    assert len(small.set_pvalues) == 4 and small.max_set_size == 1
    stopped = classification_icp(X, y, env, stop_if_empty=True, gof=0.01)
    assert stopped.gof == 0.01
    strict = classification_icp(X, y, env, gof=0.999)
    assert strict.model_rejected and strict.conf_int is None
    assert np.all(strict.pvalues == 1)


def test_bad_input():
    X, y, env = simulate_scm(0, m=50)
    with pytest.raises(ValueError, match=r"icp_rl\.icp"):
        classification_icp(X, np.arange(len(y)) % 3, env)
    with pytest.raises(ValueError, match="exactly 2 distinct"):
        classification_icp(X, np.array(["a", "b", "c"] * 50), env)
    with pytest.raises(ValueError, match="constant"):
        classification_icp(X, np.ones(len(y)), env)
    with pytest.raises(ValueError, match="unknown test"):
        classification_icp(X, y, env, test="exact")
    with pytest.raises(ValueError, match="n_bootstrap"):
        classification_icp(X, y, env, test="bootstrap", n_bootstrap=1)
    with pytest.raises(ValueError, match="missing"):
        classification_icp(X, np.array(["a", None] * 75, dtype=object), env)
    Xn = X.copy()
    Xn[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        classification_icp(Xn, y, env)
    with pytest.raises(ValueError, match="at least 2"):
        classification_icp(X, y, np.zeros(len(y)))
    with pytest.raises(ValueError, match="alpha"):
        classification_icp(X, y, env, alpha=1.5)
    with pytest.raises(ValueError, match="rows"):
        classification_icp(X, y[:-1], env)


def test_icp_dispatches_binary_targets_to_logistic_icp():
    import icp_rl

    rng = np.random.default_rng(11)
    env = np.repeat([0, 1, 2], 400)
    x1 = rng.normal(size=1200) + 0.8 * env
    y = (rng.random(1200) < 1 / (1 + np.exp(-1.5 * x1))).astype(int)
    x2 = y + rng.normal(size=1200) + (env == 2)
    X = np.column_stack([x1, x2])
    via_icp = icp_rl.icp(X, y, env)
    direct = icp_rl.causal.classification_icp(X, y, env)
    assert via_icp.test.startswith("logistic")
    assert dict(via_icp.set_pvalues) == dict(direct.set_pvalues)
    linear = icp_rl.icp(X, y, env, family="gaussian")
    assert linear.test == "approximate"
    with pytest.raises(ValueError, match="family must be"):
        icp_rl.icp(X, y, env, family="poisson")
