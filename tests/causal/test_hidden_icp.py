"""hidden_icp reproduces R's hiddenICP and survives hidden confounding."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest
import r_fixtures

import icp_rl
from icp_rl.causal.hidden_icp import HiddenICPResult, hidden_icp

RTOL = 1e-6


def load_case(name: str):
    return r_fixtures.load_case("r_icp_more", name)


@pytest.mark.parametrize("name", ["sh1", "sh2"])
def test_r_parity(name):
    X, y, env, ref = load_case(name)
    res = hidden_icp(X, y, env, alpha=ref["alpha"])
    assert list(res.feature_names) == ref["variables"]
    np.testing.assert_allclose(res.pvalues, ref["pvalues"], rtol=RTOL, atol=0)
    np.testing.assert_allclose(res.conf_int[:, 0], ref["conf_int_lower"], rtol=RTOL, atol=0)
    np.testing.assert_allclose(res.conf_int[:, 1], ref["conf_int_upper"], rtol=RTOL, atol=0)
    np.testing.assert_allclose(res.maximin, ref["maximin"], rtol=RTOL, atol=1e-12)
    np.testing.assert_allclose(res.betahat, ref["betahat"], rtol=RTOL, atol=0)


def simulate_confounded(seed: int, m: int = 1500):
    """X1 -> Y with a hidden H -> X1, X2, Y; the environments shift X1 and X2 only."""
    rng = np.random.default_rng(seed)
    env = np.repeat([0, 1, 2], m)
    n = len(env)
    h = rng.normal(size=n)
    x1 = h + rng.normal(size=n) * (1 + env) + 0.5 * env
    x2 = 0.8 * x1 - h + rng.normal(size=n) * np.where(env == 1, 2.0, 1.0)
    y = 1.0 * x1 + 2.0 * h + rng.normal(size=n)
    return np.column_stack([x1, x2]), y, env


def test_known_answer_hidden_confounder():
    X, y, env = simulate_confounded(0)
    plain = icp_rl.icp(X, y, env, alpha=0.1)
    fooled = plain.model_rejected or not (plain.conf_int[0, 0] <= 1.0 <= plain.conf_int[0, 1])
    assert fooled
    res = hidden_icp(X, y, env, alpha=0.1)
    assert res.conf_int[0, 0] < 1.0 < res.conf_int[0, 1]
    assert res.conf_int[1, 0] < 0.0 < res.conf_int[1, 1]
    assert res.causal_set == frozenset({0}) and res.causal_names == ("X1",)
    assert res.maximin[0] > 0 and res.maximin[1] == 0
    assert abs(res.betahat[0] - 1.0) < 0.2


def test_two_environments_single_comparison_is_symmetric():
    X, y, env = simulate_confounded(1, m=800)
    keep = env < 2
    a = hidden_icp(X[keep], y[keep], env[keep])
    b = hidden_icp(X[keep][::-1], y[keep][::-1], env[keep][::-1])  # other env first
    np.testing.assert_allclose(a.betahat, b.betahat, rtol=1e-9)
    np.testing.assert_allclose(a.conf_int, b.conf_int, rtol=1e-9)
    np.testing.assert_allclose(a.pvalues, b.pvalues, rtol=1e-9)
    assert len(a.environments) == 2


def test_intercept_option():
    X, y, env = simulate_confounded(2, m=800)
    res = hidden_icp(X, y + 3.0, env, intercept=True)
    assert res.intercept and res.conf_int.shape == (2, 2) and len(res.pvalues) == 2
    assert res.conf_int[0, 0] < 1.0 < res.conf_int[0, 1]


def test_result_object():
    X, y, env = simulate_confounded(0, m=300)
    res = hidden_icp(pd.DataFrame(X, columns=["a", "b"]), y, env)
    assert isinstance(res, HiddenICPResult)
    assert res.feature_names == ("a", "b")
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.alpha = 0.5  # type: ignore[misc]
    with pytest.raises(ValueError):
        res.pvalues[0] = 0.0
    d = json.loads(json.dumps(res.to_dict()))
    assert d["method"] == "hiddenICP" and set(d["conf_int"]) == {"a", "b"}
    text = res.summary()
    assert "hiddenICP" in text and "a" in text and str(res) == text
    assert np.all(res.conf_int[:, 0] <= res.conf_int[:, 1])


def test_bad_input():
    X, y, env = simulate_confounded(0, m=50)
    with pytest.raises(ValueError, match="singular"):
        hidden_icp(np.column_stack([X, X[:, 0]]), y, env)
    with pytest.raises(ValueError, match="more rows than predictors"):
        hidden_icp(np.eye(6)[:, :6], np.arange(6.0), [0, 0, 0, 1, 1, 1])
    with pytest.raises(ValueError, match="at least 2"):
        hidden_icp(X, y, np.zeros(len(y)))
    with pytest.raises(ValueError, match="rows"):
        hidden_icp(X, y[:-1], env)
    with pytest.raises(ValueError, match="alpha"):
        hidden_icp(X, y, env, alpha=0.0)
    Xn = X.copy()
    Xn[3, 1] = np.inf
    with pytest.raises(ValueError, match="NaN or infinite"):
        hidden_icp(Xn, y, env)
