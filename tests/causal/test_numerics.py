"""Hostile numerics: the engine gives the answer of a plain row-based QR fit (reference_icp).

Near-collinear columns (condition numbers to 1e8), offsets to 1e13, scales 1e-160..1e155,
near-exact fits, 5-row next to 100k-row environments, many tiny environments.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reference_icp import all_set_pvalues

import icp_rl
from icp_rl.causal import icp_from_moments
from icp_rl.causal.moments import EnvironmentMoments

ALPHA = 0.05


def assert_matches_reference(X, y, env, test="approximate", rtol=1e-6, margin=1e-6):
    """Same p-value for every set (relative rtol) and the same accepted sets."""
    result = icp_rl.icp(X, y, env, alpha=ALPHA, test=test)
    ref = all_set_pvalues(X, y, env, test=test)
    assert set(result.set_pvalues) == set(ref)
    for S, p in ref.items():
        q = result.set_pvalues[S]
        assert abs(q - p) <= rtol * max(p, q) + 1e-300, (sorted(S), q, p)
    if all(abs(p - ALPHA) > margin for p in ref.values()):
        assert set(result.accepted_sets) == {S for S, p in ref.items() if p > ALPHA}
    return result, ref


def collinear(cond: float, seed: int = 0, n: int = 300):
    """x2 = x1 + z / cond with y = x1 + z + noise: {x1, x2} is invariant (z is shifted)."""
    rng = np.random.default_rng(seed)
    env = np.repeat([0, 1, 2], n)
    z = rng.normal(size=3 * n) + env
    x1 = rng.normal(size=3 * n)
    x2 = x1 + z / cond
    y = x1 + z + 0.5 * rng.normal(size=3 * n)
    x3 = y + rng.normal(size=3 * n) + (env == 2)
    return np.column_stack([x1, x2, x3]), y, env


@pytest.mark.parametrize("cond", [1e2, 1e4, 1e6, 1e8])
@pytest.mark.parametrize("test", ["approximate", "exact"])
def test_near_collinear_columns_match_reference(cond, test):
    X, y, env = collinear(cond)
    result, ref = assert_matches_reference(X, y, env, test=test)
    if cond <= 1e6:
        # R's lm keeps x2 (1 - R^2 ~ 1e-12 > 1e-14) and accepts {x1, x2}.
        assert frozenset({0, 1}) in set(result.accepted_sets)
        assert not result.model_rejected


def test_collinear_refit_is_reported_and_moments_alone_say_so():
    X, y, env = collinear(1e6)
    from_rows = icp_rl.icp(X, y, env)
    assert any("refitted by QR" in note for note in from_rows.notes)
    moments = EnvironmentMoments.from_arrays(X, y, env, 3)
    alone = icp_from_moments(moments, ("X1", "X2", "X3"), (0, 1, 2))
    assert any("ill-conditioned" in note and "pass rows=" in note for note in alone.notes)
    with_rows = icp_from_moments(moments, ("X1", "X2", "X3"), (0, 1, 2), rows=(X, y, env))
    assert dict(with_rows.set_pvalues) == dict(from_rows.set_pvalues)


@pytest.mark.parametrize("offset", [1e6, 1e11, 1e13])
def test_large_offsets_are_not_constant(offset):
    X, y, env = collinear(1e2)
    X = X.copy()
    X[:, 0] += offset
    assert_matches_reference(X, y, env)
    assert_matches_reference(X, y + offset, env)


def test_near_exact_fit_is_not_called_exact():
    rng = np.random.default_rng(3)
    env = np.repeat([0, 1, 2], 200)
    x1 = rng.normal(size=600) + env
    y = x1 + 1e-6 * rng.normal(size=600)
    x2 = y + rng.normal(size=600) + (env == 1)
    result, _ = assert_matches_reference(np.column_stack([x1, x2]), y, env)
    assert result.set_pvalues[frozenset({1})] < 1e-6
    assert 0.0 < result.set_pvalues[frozenset({0})] < 1.0


def test_exact_fit_at_rounding_level_gets_pvalue_one():
    rng = np.random.default_rng(4)
    env = np.repeat([0, 1], 50)
    x1 = rng.normal(size=100) + env
    y = 3.0 * x1 - 2.0
    result = icp_rl.icp(x1.reshape(-1, 1), y, env)
    assert result.set_pvalues[frozenset({0})] == 1.0


@pytest.mark.parametrize("scale", [1e-160, 1e-100, 1e-12, 1e100, 1e155])
@pytest.mark.parametrize("which", ["X", "y", "one column"])
def test_extreme_scales_give_the_unscaled_answer(scale, which):
    X, y, env = collinear(1e2)
    base = icp_rl.icp(X, y, env)
    if which == "X":
        X = X * scale
    elif which == "y":
        y = y * scale
    else:
        X = X.copy()
        X[:, 2] *= scale
    result = icp_rl.icp(X, y, env)  # RuntimeWarnings are errors in this suite
    assert set(result.accepted_sets) == set(base.accepted_sets)
    for S, p in base.set_pvalues.items():
        assert result.set_pvalues[S] == pytest.approx(p, rel=1e-6, abs=1e-300)
    np.testing.assert_allclose(result.pvalues, base.pvalues, rtol=1e-6)


@pytest.mark.parametrize("scale", [1e-160, 1e155])
def test_binary_target_is_scale_free(scale):
    rng = np.random.default_rng(0)
    env = np.repeat([0, 1, 2], 300)
    x1 = rng.normal(size=900) + env
    y = (x1 + rng.logistic(size=900) > 1).astype(float)
    x2 = y + rng.normal(size=900) + (env == 2)
    X = np.column_stack([x1, x2])
    base = icp_rl.icp(X, y, env)
    result = icp_rl.icp(X * scale, y, env)
    for S, p in base.set_pvalues.items():
        assert result.set_pvalues[S] == pytest.approx(p, rel=1e-6, abs=1e-300)
    assert result.causal_set == base.causal_set


@pytest.mark.parametrize(("sx", "sy"), [(1.0, 1e-12), (1e-160, 1.0), (1.0, 1e155),
                                        (1e-100, 1e100)])
def test_hidden_icp_is_scale_free(sx, sy):
    rng = np.random.default_rng(0)
    env = np.repeat([0, 1, 2], 1000)
    h = rng.normal(size=3000)
    x = h[:, None] + rng.normal(size=(3000, 2)) * (1 + env[:, None])
    y = 0.5 * x[:, 0] + 2 * h + rng.normal(size=3000)
    base = icp_rl.hidden_icp(x, y, env)
    result = icp_rl.hidden_icp(x * sx, y * sy, env)
    np.testing.assert_allclose(result.pvalues, base.pvalues, rtol=1e-9)
    np.testing.assert_allclose(result.conf_int / (sy / sx), base.conf_int, rtol=1e-9)
    assert result.causal_set == base.causal_set


def test_tiny_environment_next_to_a_huge_one():
    rng = np.random.default_rng(5)
    sizes = [5, 100_000, 40]
    env = np.repeat([0, 1, 2], sizes)
    n = len(env)
    x1 = rng.normal(size=n) + np.array([2.0, 0.0, -1.0])[env]
    y = x1 + rng.normal(size=n)
    x2 = y + rng.normal(size=n) + 3 * (env == 2)
    X = np.column_stack([x1 * 1e8 + 1e12, x2])
    assert_matches_reference(X, y, env)


def test_many_small_environments_use_memory_linear_in_K():
    rng = np.random.default_rng(6)
    K, p = 1000, 6
    env = np.repeat(np.arange(K), 5)
    X = rng.normal(size=(5 * K, p))
    y = X[:, 0] + rng.normal(size=5 * K)
    tracemalloc.start()
    icp_rl.icp(X, y, env)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # O(K p^2) state is ~0.4 MB here; the former O(B K^2) temporaries were gigabytes.
    assert peak < 150e6, peak


def test_many_small_environments_match_reference():
    rng = np.random.default_rng(7)
    K = 60
    env = np.repeat(np.arange(K), 5)
    X = rng.normal(size=(5 * K, 3))
    y = X[:, 0] + rng.normal(size=5 * K)
    assert_matches_reference(X, y, env)
    assert_matches_reference(X, y, env, test="exact")


# --------------------------------------------------------------- property tests
@st.composite
def hostile_problems(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    p = draw(st.integers(2, 4))
    K = draw(st.integers(2, 3))
    rng = np.random.default_rng(seed)
    sizes = [draw(st.sampled_from([5, 30, 400, 2000])) for _ in range(K)]
    sizes[0] = max(sizes[0], 30)  # at least one environment with room for a fit
    env = np.repeat(np.arange(K), sizes)
    n = len(env)
    X = rng.normal(size=(n, p)) + rng.normal(size=(K, p))[env]
    beta = rng.normal(size=p) * (rng.random(p) < 0.6)
    noise = {"gauss": rng.normal(size=n), "t3": rng.standard_t(3, size=n),
             "lognormal": rng.lognormal(size=n) - np.exp(0.5)}[draw(
                 st.sampled_from(["gauss", "t3", "lognormal"]))]
    y = X @ beta + noise * draw(st.sampled_from([1.0, 1e-3, 1e-7]))
    if draw(st.booleans()):  # near-collinear pair
        i, j = draw(st.permutations(range(p)))[:2]
        X[:, j] = X[:, i] + rng.normal(size=n) * 10.0 ** -draw(st.integers(1, 7))
    if draw(st.booleans()):  # a child of y
        X[:, -1] = y + rng.normal(size=n) + (env == K - 1)
    X = X * 10.0 ** np.array([draw(st.integers(-150, 150)) for _ in range(p)])
    X = X + 10.0 ** draw(st.integers(0, 11)) * X.std(axis=0) * draw(st.booleans())
    y = y * 10.0 ** draw(st.integers(-150, 150))
    return X, y, env


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(hostile_problems())
def test_hostile_problems_match_the_row_reference(problem):
    X, y, env = problem
    assert_matches_reference(X, y, env, rtol=1e-5)


def test_linear_misa_refits_ill_conditioned_sets_from_an_in_memory_table():
    """select_causal_state works from one-pass moments, but an in-memory table's rows are
    used (without a copy up front) to refit the sets whose Gram fit lost digits."""
    from icp_rl.rl import TransitionTable

    rng = np.random.default_rng(0)
    n = 3000
    env = np.repeat([0, 1, 2], 1000)
    x1 = rng.normal(size=n) + env
    z = rng.normal(size=n) + env
    obs = np.column_stack([x1, x1 + 1e-6 * z, rng.normal(size=n)])
    reward = x1 + z + 0.1 * rng.normal(size=n)
    table = TransitionTable(obs, np.zeros((n, 0)), reward,
                            obs + 0.1 * rng.normal(size=(n, 3)), environment=env)
    state = icp_rl.select_causal_state(table, alpha=0.05)
    assert state.state_names == ("x1", "x2")
    direct = icp_rl.icp(obs, reward, env)
    assert direct.causal_names == ("X1", "X2")
    assert any("refitted by QR" in note for note in state.per_target["reward"].notes)


@pytest.mark.parametrize("scale", [1.0, 3e-5, 7e40, 1e-160, 1e155])
def test_moments_of_unscaled_and_row_scaled_chunks_agree(monkeypatch, scale):
    """Chunks whose cross products are in range skip dividing the rows by powers of two
    (the products are scaled afterwards); both ways give the same moments, and
    out-of-range data (1e-160, 1e155) takes the row-scaled way."""
    from icp_rl.causal import moments as mod

    rng = np.random.default_rng(3)
    X = scale * (rng.normal(size=(40_000, 4)) + 1e6)
    y = scale * rng.standard_t(3, size=40_000)
    fast = mod.Moments.from_columns(X, y)
    calls = []
    original = mod._unscaled_block
    monkeypatch.setattr(mod, "_unscaled_block",
                        lambda *a: calls.append(original(*a)) or None)
    slow = mod.Moments.from_columns(X, y)
    assert all(c is None for c in calls) == (scale in (1e-160, 1e155))
    # compared at one power-of-two scale (raw moments of 1e155 data overflow)
    np.testing.assert_allclose(fast.rescaled(slow.scale).comoment, slow.comoment, rtol=1e-14,
                               atol=0)
    assert np.isfinite(slow.comoment).all() and slow.comoment[0, 0] > 0
    np.testing.assert_allclose(fast.mean, slow.mean, rtol=1e-15, atol=0)
