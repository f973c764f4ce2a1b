"""Classification ICP (binary target) reproduces R's ICP and behaves on degenerate data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from icp_rl.causal.logistic_icp import classification_icp

FIXTURES = Path(__file__).parent / "fixtures" / "r_icp_more"
CASES = ["sb1", "sb2"]
RTOL = 1e-7  # the fits replicate R's glm.fit iterations; observed agreement ~1e-12
EPS = np.finfo(float).eps


def assert_matches_r(ours, theirs, n_environments: int, rtol: float = RTOL) -> None:
    """Relative agreement, except below R's cancellation floor (as in test_r_parity)."""
    ours = np.atleast_1d(np.asarray(ours, dtype=float))
    theirs = np.atleast_1d(np.asarray(theirs, dtype=float))
    floor = 4 * max(n_environments - 1, 1) * EPS
    tiny = theirs <= floor
    assert np.all(ours[tiny] <= floor), (ours[tiny], theirs[tiny])
    np.testing.assert_allclose(ours[~tiny], theirs[~tiny], rtol=rtol, atol=0)


def load_case(name: str):
    data = pd.read_csv(FIXTURES / f"{name}.csv.gz", dtype={"E": str})
    with open(FIXTURES / f"{name}.r.json") as fh:
        ref = json.load(fh)
    X = data[[c for c in data.columns if c.startswith("X")]]
    return X, data["Y"].to_numpy(), data["E"].to_numpy(), ref


@pytest.fixture(scope="module", params=CASES)
def case(request):
    X, y, env, ref = load_case(request.param)
    assert ref["classification"]
    result = classification_icp(X, y, env, alpha=ref["settings"]["alpha"], progress=False)
    return result, ref


def test_environments(case):
    result, ref = case
    assert list(result.environments.labels) == [e["label"] for e in ref["environments"]]
    assert list(result.environments.sizes) == [e["n"] for e in ref["environments"]]


def test_every_set_pvalue(case):
    result, ref = case
    K = len(ref["environments"])
    assert len(result.set_pvalues) == len(ref["tested_sets"])
    for entry in ref["tested_sets"]:
        s = frozenset(i - 1 for i in entry["indices"])
        assert_matches_r(result.set_pvalues[s], entry["pvalue"], K)
    assert_matches_r(result.set_pvalues[frozenset()], ref["empty_set_pvalue"], K)


def test_accepted_sets_estimate_and_rejection(case):
    result, ref = case
    expected = {frozenset(i - 1 for i in s["indices"]) for s in ref["accepted_sets"]}
    assert set(result.accepted_sets) == expected
    assert result.causal_names == tuple(ref["intersection"]["names"])
    assert result.model_rejected == ref["modelReject"]
    assert_matches_r(result.best_pvalue, ref["bestModel"], len(ref["environments"]))


def test_per_variable_pvalues(case):
    result, ref = case
    expected = [ref["pvalues"][n] for n in result.feature_names]
    assert_matches_r(result.pvalues, expected, len(ref["environments"]))


def test_intervals_and_maximin(case):
    result, ref = case
    lower = [c["lower"] for c in ref["conf_int"]]
    upper = [c["upper"] for c in ref["conf_int"]]
    np.testing.assert_allclose(result.conf_int[:, 0], lower, rtol=RTOL, atol=1e-12)
    np.testing.assert_allclose(result.conf_int[:, 1], upper, rtol=RTOL, atol=1e-12)
    mm = [ref["maximin_coefficients"][n] for n in result.feature_names]
    np.testing.assert_allclose(result.maximin, mm, rtol=RTOL, atol=1e-12)


def test_logistic_coefficients_and_standard_errors(case):
    result, ref = case
    for j, name in enumerate(result.feature_names):
        est, se = result.coefficients.for_variable(j)
        r = ref["coefficients_in_accepted_sets"][name]
        np.testing.assert_allclose(np.sort(est), np.sort(np.atleast_1d(r["estimate"])),
                                   rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(np.sort(se), np.sort(np.atleast_1d(r["std_error"])),
                                   rtol=RTOL, atol=1e-12)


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
