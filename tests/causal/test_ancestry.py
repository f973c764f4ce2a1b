"""Invariant Ancestry Search: brute-force references, levels, population truth, properties."""

from __future__ import annotations

import itertools
import json
from math import comb

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reference_icp import all_set_pvalues
from scipy import stats

import icp_rl
from icp_rl.causal import (
    EnvironmentMoments,
    invariant_ancestry_search_from_arrays,
    invariant_ancestry_search_from_moments,
)
from icp_rl.causal.scm import random_environments, random_scm
from icp_rl.causal.search.minimal import minimal_accepted_sets
from icp_rl.causal.search.sets import SetPValues, combination_chunks
from icp_rl.testing import multi_environment_data, scms

PROPERTY_SETTINGS = settings(max_examples=30, deadline=None,
                             suppress_health_check=[HealthCheck.too_slow])


# ----------------------------------------------------------------- brute-force references
def brute_force_ias(pvalues: dict, p: int, m: int, level: float, level0: float):
    """IAS straight from the definition, sets as Python bitmasks (no ranks, no chunks)."""
    if pvalues[frozenset()] > level0:
        return frozenset(), [frozenset()]
    accepted = {sum(1 << j for j in S) for S, pv in pvalues.items()
                if S and len(S) <= m and pv > level}
    minimal = []
    for a in accepted:
        strict_subsets = [b for b in accepted if b != a and a & b == b]
        if not strict_subsets:
            minimal.append(frozenset(j for j in range(p) if a >> j & 1))
    union = frozenset().union(*minimal) if minimal else frozenset()
    return union, minimal


def store_from_dict(pvalues: dict, p: int, m: int) -> SetPValues:
    idx, pv = [], []
    for s in range(m + 1):
        for chunk in combination_chunks(p, s, 10_000):
            idx.append(chunk)
            pv.append(np.array([pvalues[frozenset(r)] for r in chunk.tolist()]))
    return SetPValues(p, idx, pv)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 7), st.data())
def test_minimal_sets_match_the_definition_on_random_pvalues(p, data):
    m = data.draw(st.integers(1, p), label="m")
    level = data.draw(st.sampled_from([0.01, 0.05, 0.3]), label="level")
    # p-values on a coarse grid so that ties with the level occur.
    grid = st.sampled_from([0.0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.3, 0.5, 1.0])
    pvalues = {frozenset(S): data.draw(grid) for s in range(m + 1)
               for S in itertools.combinations(range(p), s)}
    pvalues[frozenset()] = 0.0
    found_idx, found_pv = minimal_accepted_sets(store_from_dict(pvalues, p, m), p, m, level)
    got = {frozenset(r) for a in found_idx for r in a.tolist()}
    _, expected = brute_force_ias(pvalues, p, m, level, level0=0.0)
    assert got == set(expected)
    for a, pv in zip(found_idx, found_pv):
        for row, q in zip(a.tolist(), pv):
            assert q == pvalues[frozenset(row)] and q > level


def test_icp_at_the_unadjusted_level_need_not_be_within_ias():
    """Why the subset property is stated for ICP at the per-set level: a set accepted only
    at alpha / C(m) can be minimal without containing ICP(alpha)'s estimate."""
    pvalues = {frozenset(): 1e-9, frozenset({0}): 0.02, frozenset({1}): 0.001,
               frozenset({0, 1}): 0.5}
    alpha, level = 0.05, 0.05 / 4
    union, minimal = brute_force_ias(pvalues, 2, 2, level, level)
    icp_alpha = frozenset.intersection(*[S for S, pv in pvalues.items() if pv > alpha])
    icp_level = frozenset.intersection(*[S for S, pv in pvalues.items() if pv > level])
    assert minimal == [frozenset({0})] and union == frozenset({0})
    assert icp_alpha == frozenset({0, 1}) and not icp_alpha <= union
    assert icp_level == frozenset({0}) <= union


def test_minimal_sets_need_every_set():
    pvalues = {frozenset(S): 0.5 for s in range(3) for S in itertools.combinations(range(3), s)}
    store = store_from_dict(pvalues, 3, 2)
    with pytest.raises(ValueError, match="size 3"):
        minimal_accepted_sets(store, 3, 3, 0.05)


@pytest.mark.parametrize("test", ["approximate", "exact"])
@pytest.mark.parametrize("seed", range(4))
def test_agrees_with_row_based_reference(test, seed):
    """End to end against reference_icp's per-set OLS p-values and the brute-force IAS."""
    scm = random_scm(6, 2.0, rng=seed)
    envs = random_environments(scm, 3, rng=seed)
    X, y, e = scm.sample_environments({k: 150 for k in envs}, envs, rng=seed)
    codes = pd.factorize(pd.Series(e))[0]
    for m in (2, 5):
        result = invariant_ancestry_search_from_arrays(X, y, e, test=test, max_set_size=m)
        ref = all_set_pvalues(X.to_numpy(), y, codes, test=test, max_size=m)
        for S, pv in ref.items():
            assert result.set_pvalues[S] == pytest.approx(pv, rel=1e-6, abs=1e-12)
        stable = all(abs(pv - t) > 1e-6 for pv in ref.values()
                     for t in (result.level, result.alpha0))
        if stable:
            union, minimal = brute_force_ias(ref, 5, m, result.level, result.alpha0)
            assert result.ancestors == union
            assert set(result.minimal_invariant_sets) == set(minimal)


# ----------------------------------------------------------------------- levels, Bonferroni
@pytest.mark.parametrize("p,m", [(3, None), (5, 2), (6, 0), (6, 1), (4, 9)])
def test_bonferroni_level_is_alpha_over_the_number_of_sets(p, m):
    rng = np.random.default_rng(p)
    X = rng.normal(size=(120, p))
    y = X[:, 0] + rng.normal(size=120)
    e = np.repeat([0, 1, 2], 40)
    result = invariant_ancestry_search_from_arrays(X, y, e, alpha=0.1, max_set_size=m)
    mm = p if m is None else min(m, p)
    n_sets = sum(comb(p, i) for i in range(mm + 1))
    assert result.n_sets == n_sets == result.n_sets_tested == result.correction
    assert result.level == pytest.approx(0.1 / n_sets)
    assert result.alpha0 == result.level  # the default: the empty set at the same level
    assert result.icp_result.alpha == pytest.approx(result.level)
    bound = invariant_ancestry_search_from_arrays(X, y, e, alpha=0.1, max_set_size=m,
                                                  alpha0=1e-6, max_minimal_sets=1)
    assert bound.level == pytest.approx(0.1) and bound.alpha0 == 1e-6


def test_empty_set_not_rejected_gives_empty_output():
    rng = np.random.default_rng(0)
    e = np.repeat([0, 1], 200)
    X = rng.normal(size=(400, 3)) + np.array([1.0, 0, 0]) * e[:, None]  # X1 is shifted...
    y = rng.normal(size=400)                                             # ...but not y's cause
    result = invariant_ancestry_search_from_arrays(X, y, e)
    assert result.empty_set_pvalue > result.alpha0
    assert not result.empty_set_rejected
    assert result.ancestors == frozenset()
    assert result.minimal_invariant_sets == (frozenset(),)
    assert "not rejected" in result.summary()


def test_alpha0_decides_the_empty_set():
    rng = np.random.default_rng(3)
    e = np.repeat([0, 1], 300)
    x1 = rng.normal(size=600) + 0.35 * e
    y = x1 + rng.normal(size=600)
    X = np.column_stack([x1, rng.normal(size=600)])
    loose = invariant_ancestry_search_from_arrays(X, y, e, alpha=0.05)
    p0 = loose.empty_set_pvalue
    assert loose.empty_set_rejected and 1e-12 < p0 < loose.level
    strict = invariant_ancestry_search_from_arrays(X, y, e, alpha=0.05, alpha0=p0 / 2)
    assert not strict.empty_set_rejected and strict.ancestors == frozenset()
    assert loose.ancestors == frozenset({0})


def test_alpha0_above_alpha_is_refused():
    X = np.random.default_rng(0).normal(size=(60, 2))
    with pytest.raises(ValueError, match="alpha0"):
        invariant_ancestry_search_from_arrays(X, X[:, 0], np.repeat([0, 1], 30), alpha=0.05,
                                              alpha0=0.1)


@pytest.mark.parametrize("kwargs,error,match", [
    (dict(max_set_size=-1), ValueError, "max_set_size"),
    (dict(max_set_size=1.5), TypeError, "max_set_size"),
    (dict(max_minimal_sets=0), ValueError, "max_minimal_sets"),
    (dict(max_minimal_sets=100), ValueError, "max_minimal_sets"),
    (dict(max_minimal_sets=2.0), TypeError, "max_minimal_sets"),
    (dict(alpha=1.5), ValueError, "alpha"),
    (dict(alpha0=0.0), ValueError, "alpha0"),
])
def test_bad_arguments_are_named(kwargs, error, match):
    X = np.random.default_rng(0).normal(size=(60, 2))
    with pytest.raises(error, match=match):
        invariant_ancestry_search_from_arrays(X, X[:, 0], np.repeat([0, 1], 30), **kwargs)


def test_one_dimensional_X_is_refused_clearly():
    with pytest.raises(ValueError, match="2-dimensional"):
        invariant_ancestry_search_from_arrays(np.zeros(10), np.zeros(10), np.repeat([0, 1], 5))


# ------------------------------------------------------------------ population (an oracle)
@settings(max_examples=60, deadline=None)
@given(scms(max_variables=8, min_variables=3), st.integers(0, 2**32 - 1))
def test_population_output_is_ancestral_and_contains_icp(scm, seed):
    """With an invariance oracle as p-values, IAS is within an(Y) and contains oracle ICP."""
    envs = random_environments(scm, 3, rng=seed)
    p = len(scm.predictors)
    invariant = set(scm.invariant_sets(envs))
    oracle = {frozenset(S): 1.0 if frozenset(scm.predictors[j] for j in S) in invariant
              else 0.0 for s in range(p + 1) for S in itertools.combinations(range(p), s)}
    names = lambda S: frozenset(scm.predictors[j] for j in S)  # noqa: E731
    if oracle[frozenset()] == 1.0:
        return  # IAS outputs the empty set by definition
    found_idx, _ = minimal_accepted_sets(store_from_dict(oracle, p, p), p, p, 0.5)
    minimal = [names(r) for a in found_idx for r in a.tolist()]
    union = frozenset().union(*minimal) if minimal else frozenset()
    assert union <= scm.ancestors()
    assert scm.oracle_icp(envs) <= union or not invariant
    for S in minimal:  # minimal: no strict subset invariant
        assert not any(T < S for T in invariant)
    for m in range(p + 1):  # IAS_m within IAS
        found_m, _ = minimal_accepted_sets(store_from_dict(oracle, p, m), p, m, 0.5)
        assert frozenset().union(*[names(r) for a in found_m for r in a.tolist()]) <= union


# ------------------------------------------------------------------- finite-sample level
def test_error_rate_within_binomial_bound_at_large_n():
    """P(output not within an(Y)) <= alpha asymptotically: 150 random SCMs, 10^4 rows per
    environment, one-sided binomial bound. (The guarantee needs power against every
    non-invariant set: at 300 rows per environment the same problems give ~30% errors,
    see benchmarks/ias.py; an accepted non-invariant set is then minimal.)"""
    reps, alpha, errors, nonempty = 150, 0.1, 0, 0
    for i in range(reps):
        rng = np.random.default_rng([7, i])
        scm = random_scm(6, 2.0, rng=rng)
        envs = random_environments(scm, 3, rng=rng, kinds=("shift", "do"))
        X, y, e = scm.sample_environments({k: 10_000 for k in envs}, envs, rng=rng)
        result = invariant_ancestry_search_from_arrays(X, y, e, alpha=alpha)
        found = {scm.predictors[j] for j in result.ancestors}
        errors += not found <= scm.ancestors()
        nonempty += bool(found)
    # Under the guarantee errors ~ Binomial(reps, <= alpha); fail only beyond its 0.999 quantile.
    assert errors <= stats.binom.ppf(0.999, reps, alpha), errors
    assert nonempty >= reps // 2  # not vacuous: the search finds ancestors in most problems


# ----------------------------------------------------------------------------- properties
def decisions_stable(result, margin=1e-6):
    return all(abs(pv - t) > margin * max(t, 1e-300) + 1e-12
               for pv in result.set_pvalues.values() for t in (result.level, result.alpha0))


@PROPERTY_SETTINGS
@given(multi_environment_data(max_variables=6))
def test_icp_estimate_is_within_ias(data):
    result = invariant_ancestry_search_from_arrays(data.X, data.y, data.environments)
    direct = icp_rl.icp(data.X, data.y, data.environments, alpha=result.level)
    assert direct.causal_set == result.icp_estimate
    if result.empty_set_rejected:
        assert result.icp_estimate <= result.ancestors
    for S in result.minimal_invariant_sets:
        assert S <= result.ancestors
        assert result.set_pvalues[S] > (result.level if S else result.alpha0)
        assert all(result.set_pvalues[T] <= result.level for T in result.set_pvalues
                   if T < S and T)


@PROPERTY_SETTINGS
@given(multi_environment_data(max_variables=5), st.randoms(use_true_random=False))
def test_invariant_to_row_and_column_permutation(data, rnd):
    base = invariant_ancestry_search_from_arrays(data.X, data.y, data.environments)
    n, p = data.X.shape
    rows, cols = list(range(n)), list(range(p))
    rnd.shuffle(rows)
    rnd.shuffle(cols)
    moved = invariant_ancestry_search_from_arrays(data.X.iloc[rows, cols], data.y[rows],
                                                  data.environments[rows])
    if decisions_stable(base, 1e-4):
        assert frozenset(cols[j] for j in moved.ancestors) == base.ancestors
        assert {frozenset(cols[j] for j in S) for S in moved.minimal_invariant_sets} == set(
            base.minimal_invariant_sets)
        assert moved.ancestor_names == tuple(sorted(base.ancestor_names,
                                                    key=list(moved.feature_names).index))


@PROPERTY_SETTINGS
@given(multi_environment_data(max_variables=5))
def test_invariant_to_relabelled_environments(data):
    base = invariant_ancestry_search_from_arrays(data.X, data.y, data.environments)
    labels = pd.Categorical([f"env-{e * 7}" for e in data.environments])
    moved = invariant_ancestry_search_from_arrays(data.X, data.y, labels)
    if decisions_stable(base, 1e-4):
        assert moved.ancestors == base.ancestors
        assert moved.minimal_invariant_sets == base.minimal_invariant_sets


@PROPERTY_SETTINGS
@given(multi_environment_data(max_variables=5),
       st.lists(st.floats(1e-3, 1e3), min_size=6, max_size=6), st.floats(1e-3, 1e3))
def test_invariant_to_rescaling(data, scales, y_scale):
    base = invariant_ancestry_search_from_arrays(data.X, data.y, data.environments)
    p = data.X.shape[1]
    moved = invariant_ancestry_search_from_arrays(data.X * np.asarray(scales[:p]) - 3.0,
                                                  data.y * y_scale + 5.0, data.environments)
    if decisions_stable(base, 1e-3):
        assert moved.ancestors == base.ancestors
        assert moved.minimal_invariant_sets == base.minimal_invariant_sets


# -------------------------------------------------------------------- variants and output
def _example(seed=0, n=400):
    rng = np.random.default_rng(seed)
    env = np.repeat([0, 1, 2, 3], n)
    x1 = rng.normal(size=4 * n) + 1.5 * env
    x2 = x1 + rng.normal(size=4 * n)
    y = x2 + rng.normal(size=4 * n)
    x3 = y + rng.normal(size=4 * n)
    x4 = rng.normal(size=4 * n) + env
    return pd.DataFrame({"a": x1, "b": x2, "c": x3, "d": x4}), y, env


@pytest.mark.parametrize("test", ["approximate", "exact", "robust"])
def test_every_icp_test_passes_through(test):
    X, y, env = _example(3)
    r = invariant_ancestry_search_from_arrays(X, y, env, test=test)
    assert r.test == test == r.icp_result.test
    assert {frozenset({0}), frozenset({1})} <= set(r.minimal_invariant_sets)
    assert r.icp_estimate <= r.ancestors
    if test != "exact":
        # The exact test is far less powerful against the child c here (p ~ 0.02 against
        # ~1e-20 for the others at this n): {c} is accepted at alpha / 16 and is minimal,
        # the finite-sample failure the docstring describes.
        assert r.ancestor_names == ("a", "b")


def test_from_moments_equals_arrays():
    X, y, env = _example()
    a = invariant_ancestry_search_from_arrays(X, y, env, max_set_size=3)
    mom = EnvironmentMoments.from_arrays(X.to_numpy(), y, env, 4)
    b = invariant_ancestry_search_from_moments(mom, list(X.columns), [0, 1, 2, 3],
                                               max_set_size=3)
    assert a.ancestors == b.ancestors == frozenset({0, 1})
    assert a.minimal_invariant_sets == b.minimal_invariant_sets
    assert a.level == b.level


def test_candidates_and_covariates():
    X, y, env = _example(1)
    r = invariant_ancestry_search_from_arrays(X, y, env, candidates=["b", "c", "d"])
    assert r.n_sets == 8 and r.searched == (1, 2, 3)
    assert r.ancestor_names == ("b",)
    assert all(S <= {1, 2, 3} for S in r.set_pvalues)
    cov = invariant_ancestry_search_from_arrays(X[["a", "b", "c"]], y, env, covariates=X[["d"]])
    assert cov.n_sets == 8 and cov.ancestor_names == ("a", "b")
    # Adjusting for a (which blocks the environment's path to y) makes the empty set
    # invariant: nothing is left to search for.
    blocked = invariant_ancestry_search_from_arrays(X[["b", "c", "d"]], y, env, covariates=X[["a"]])
    assert not blocked.empty_set_rejected and blocked.ancestors == frozenset()


def test_any_number_of_environments_and_output_formats():
    X, y, env = _example(2)
    r = invariant_ancestry_search_from_arrays(X, y, env)
    assert len(r.environments) == 4
    assert r.ancestor_names == ("a", "b")
    assert r.minimal_invariant_sets == (frozenset({0}), frozenset({1}))
    assert r.icp_estimate == frozenset()  # ICP finds nothing: two minimal sets
    d = json.loads(json.dumps(r.to_dict()))
    assert d["ancestor_names"] == ["a", "b"] and len(d["set_pvalues"]) == 16
    assert [s["set"] for s in d["minimal_invariant_sets"]] == [[0], [1]]
    frame = r.to_frame()
    assert frame["ancestor"].tolist() == [True, True, False, False]
    assert frame["minimal_sets"].tolist() == [1, 1, 0, 0]
    text = r.summary()
    assert "alpha / 16" in text and "{a}" in text and "{b}" in text
    assert r.minimal_pvalues.tolist() == [r.set_pvalues[S] for S in r.minimal_invariant_sets]
    with pytest.raises(ValueError):
        r.minimal_pvalues[0] = 0.0
