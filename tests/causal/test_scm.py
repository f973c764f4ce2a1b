"""Tests that the SCM simulator does what it says and that its causal truth is right.

Statistical checks use fixed seeds and 5-sigma bounds derived from the sampling
distribution of the statistic (mean, variance, OLS coefficient).
"""

from __future__ import annotations

import itertools

import networkx as nx
import numpy as np
import pandas as pd
import pytest
from scipy import stats

from icp_rl.causal.scm import (
    NOISE_KINDS,
    NONLINEARITIES,
    SCM,
    Intervention,
    LinearSCM,
    intervened_variables,
    random_environments,
    random_interventions,
    random_scm,
)

Z = 5.0  # number of standard errors allowed in statistical checks
KURTOSIS = {"gaussian": 3.0, "laplace": 6.0, "uniform": 1.8, "t": 9.0,  # t with df = 5
            "lognormal": float(np.exp(4) + 2 * np.exp(3) + 3 * np.exp(2) - 3)}  # sigma = 1


def mean_bound(sd: float, n: int) -> float:
    return Z * sd / np.sqrt(n)


def var_bound(var: float, n: int, kurtosis: float = 3.0) -> float:
    """5 sd of the sample variance: Var(s^2) ~ (mu4 - sigma^4) / n."""
    return Z * var * np.sqrt((kurtosis - 1.0) / n)


def ols(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, int]:
    """OLS with intercept: coefficients, standard errors, residual variance, df."""
    A = np.column_stack([np.ones(len(y)), X])
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    resid = y - A @ coef
    df = len(y) - A.shape[1]
    s2 = float(resid @ resid / df)
    se = np.sqrt(np.diag(s2 * np.linalg.inv(A.T @ A)))
    return coef, se, s2, df


def max_invariance_z(X: pd.DataFrame, y: np.ndarray, env: np.ndarray, S) -> float:
    """Largest z-statistic of a between-environment difference of the regression of
    y on X_S (intercept, coefficients, log residual variance)."""
    fits = [ols(X.loc[env == e, sorted(S)].to_numpy(), y[env == e]) for e in np.unique(env)]
    z = 0.0
    for (c1, se1, s1, d1), (c2, se2, s2, d2) in itertools.combinations(fits, 2):
        z = max(z, float(np.max(np.abs(c1 - c2) / np.sqrt(se1**2 + se2**2))))
        z = max(z, abs(np.log(s1 / s2)) / np.sqrt(2 / d1 + 2 / d2))
    return z


@pytest.fixture
def chain() -> SCM:
    # X0 -> X1 -> Y -> X2, X0 -> Y
    return SCM.from_weights({("X0", "X1"): 0.8, ("X1", "Y"): 1.5, ("X0", "Y"): -0.7,
                             ("Y", "X2"): 1.2}, target="Y", variables=["X0", "X1", "X2"],
                            noise_scale={"X0": 1.0, "X1": 0.7, "Y": 0.5, "X2": 0.9},
                            intercept={"X1": 0.3, "Y": -1.0})


# ---------------------------------------------------------------------------- validation
@pytest.mark.parametrize("make, exc, match", [
    (lambda: SCM(nx.DiGraph([("A", "B"), ("B", "A")]), "A"), ValueError, "acyclic"),
    (lambda: SCM(nx.DiGraph([("A", "B")]), "C"), ValueError, "target"),
    (lambda: SCM([("A", "B")], "A"), TypeError, "graph"),
    (lambda: SCM(nx.DiGraph([(1, 2)]), 1), TypeError, "str"),
    (lambda: SCM(nx.DiGraph([("A", "B")]), "B", noise="cauchy"), ValueError, "noise"),
    (lambda: SCM(nx.DiGraph([("A", "B")]), "B", noise_scale=0.0), ValueError, "noise_scale"),
    (lambda: SCM(nx.DiGraph([("A", "B")]), "B", noise_scale={"Z": 1.0}), ValueError, "Z"),
    (lambda: SCM(nx.DiGraph([("A", "B")]), "B", weights={("B", "A"): 1}), ValueError, "weights"),
    (lambda: SCM(nx.DiGraph([("A", "B")]), "B", nonlinearity="exp"), ValueError,
     "nonlinearity"),
    (lambda: SCM(nx.DiGraph([("A", "B")]), "B", t_df=2), ValueError, "t_df"),
    (lambda: Intervention("cut", "A"), ValueError, "kind"),
    (lambda: Intervention("do", "A"), ValueError, "value or distribution"),
    (lambda: Intervention("do", "A", value=1.0, distribution=("gaussian", 0, 1)), ValueError,
     "exactly one"),
    (lambda: Intervention("do", "A", distribution=("cauchy", 0, 1)), ValueError, "distribution"),
    (lambda: Intervention("noise", "A", scale=0.0), ValueError, "scale"),
    (lambda: Intervention("shift", "A", scale=2.0), ValueError, "scale"),
    (lambda: Intervention("shift", [], shift=1.0), ValueError, "variables"),
    (lambda: Intervention("shift", "A", shift="1"), TypeError, "shift"),
    (lambda: random_scm(1, 1.0, rng=0), ValueError, "n_variables"),
    (lambda: random_scm(4, -1.0, rng=0), ValueError, "expected_degree"),
    (lambda: random_scm(4, 1.0, n_parents_of_target=2, n_children_of_target=2), ValueError,
     "exceeds"),
    (lambda: random_scm(4, 1.0, weight_range=(0.0, 1.0)), ValueError, "weight_range"),
    (lambda: random_scm(4, 1.0, rng="seed"), TypeError, "rng"),
])
def test_invalid_arguments_raise_clear_errors(make, exc, match):
    with pytest.raises(exc, match=match):
        make()


def test_sample_validation(chain):
    with pytest.raises(ValueError, match="n must be >= 1"):
        chain.sample(0)
    with pytest.raises(TypeError, match="n must be an int"):
        chain.sample(2.5)
    with pytest.raises(ValueError, match="unknown variable 'Q'"):
        chain.sample(5, [Intervention("shift", "Q", shift=1.0)])
    with pytest.raises(TypeError, match="Intervention"):
        chain.sample(5, ["X0"])
    with pytest.raises(ValueError, match="cannot be combined"):
        chain.sample(5, [Intervention("do", "X0", value=1.0),
                         Intervention("shift", "X0", shift=1.0)])
    with pytest.raises(ValueError, match="labels not in sizes"):
        chain.sample_environments({0: 5}, {1: []})
    with pytest.raises(ValueError, match="sizes"):
        chain.sample_environments({0: 0})
    with pytest.raises(ValueError, match="predictor"):
        chain.is_invariant({"Y"}, [])
    with pytest.raises(ValueError, match="unknown variables"):
        chain.is_invariant({"X0"}, ["Q"])


# ------------------------------------------------------------------------------ sampling
def test_sample_columns_order_and_reproducibility(chain):
    df = chain.sample(50, rng=3)
    assert list(df.columns) == ["X0", "X1", "X2", "Y"]
    assert df.shape == (50, 4) and np.isfinite(df.to_numpy()).all()
    pd.testing.assert_frame_equal(df, chain.sample(50, rng=np.random.default_rng(3)))
    assert not df.equals(chain.sample(50, rng=4))
    assert LinearSCM is SCM and chain.is_linear


def test_sample_environments_shapes_and_labels(chain):
    ivs = {"b": [Intervention("shift", "X2", shift=2.0)]}
    X, y, env = chain.sample_environments({"a": 30, "b": 20}, ivs, rng=0)
    assert list(X.columns) == list(chain.predictors) == ["X0", "X1", "X2"]
    assert X.shape == (50, 3) and y.shape == (50,) and env.shape == (50,)
    assert env[:30].tolist() == ["a"] * 30 and env[30:].tolist() == ["b"] * 20
    assert list(X.index) == list(range(50))
    _, _, env = chain.sample_environments({0: 2, "b": 1, (1, 2): 1}, rng=0)
    assert env.tolist() == [0, 0, "b", (1, 2)]
    assert chain.sample_environments({3: 2, 5: 1}, rng=0)[2].tolist() == [3, 3, 5]


def test_do_value_sets_variable_exactly_and_propagates(chain):
    n = 20_000
    df = chain.sample(n, [Intervention("do", "X1", value=2.5)], rng=1)
    assert (df["X1"] == 2.5).all()
    # E[Y] = -1 + 1.5 * 2.5 - 0.7 * E[X0]; Var(Y) = 0.7^2 * 1 + 0.5^2
    sd_y = np.sqrt(0.7**2 + 0.5**2)
    assert abs(df["Y"].mean() - (-1.0 + 1.5 * 2.5)) < mean_bound(sd_y, n)


@pytest.mark.parametrize("distribution, mean, sd, frozen", [
    (("uniform", 1.0, 2.0), 1.0, 2.0, stats.uniform(1 - 2 * np.sqrt(3), 4 * np.sqrt(3))),
    (("laplace", -2.0, 0.5), -2.0, 0.5, stats.laplace(-2.0, 0.5 / np.sqrt(2))),
    (stats.norm(3.0, 1.5), 3.0, 1.5, stats.norm(3.0, 1.5)),
    (lambda rng, size: rng.exponential(2.0, size), 2.0, 2.0, stats.expon(scale=2.0)),
])
def test_do_distribution_is_exactly_the_given_one(chain, distribution, mean, sd, frozen):
    n = 20_000
    df = chain.sample(n, [Intervention("do", "X1", distribution=distribution)], rng=2)
    x = df["X1"].to_numpy()
    assert abs(x.mean() - mean) < mean_bound(sd, n)
    assert abs(x.var(ddof=1) - sd**2) < var_bound(sd**2, n, frozen.stats(moments="k") + 3)
    assert stats.kstest(x, frozen.cdf).pvalue > 1e-4
    # cut from its parent: independent of X0
    assert abs(np.corrcoef(x, df["X0"])[0, 1]) < Z / np.sqrt(n)


def test_shift_moves_mean_by_shift_and_propagates(chain):
    n = 20_000
    obs = chain.sample(n, rng=3)
    sh = chain.sample(n, [Intervention("shift", "X1", shift=1.7)], rng=4)
    for var, expected in [("X1", 1.7), ("Y", 1.5 * 1.7), ("X2", 1.2 * 1.5 * 1.7), ("X0", 0.0)]:
        diff = sh[var].mean() - obs[var].mean()
        sd = np.sqrt((sh[var].var() + obs[var].var()) / n)
        assert abs(diff - expected) < Z * sd, var
    assert abs(sh["X1"].var() / obs["X1"].var() - 1) < 2 * var_bound(1.0, n)


def test_noise_intervention_scales_noise_variance(chain):
    n = 20_000
    root = chain.sample(n, [Intervention("noise", "X0", scale=2.5)], rng=5)["X0"]
    assert abs(root.var() - 2.5**2) < var_bound(2.5**2, n)
    assert abs(root.mean()) < mean_bound(2.5, n)
    df = chain.sample(n, [Intervention("noise", ["X1", "Y"], scale=0.4)], rng=6)
    resid_x1 = df["X1"] - 0.3 - 0.8 * df["X0"]
    resid_y = df["Y"] + 1.0 - 1.5 * df["X1"] + 0.7 * df["X0"]
    for resid, sd in [(resid_x1, 0.4 * 0.7), (resid_y, 0.4 * 0.5)]:
        assert abs(resid.var() - sd**2) < var_bound(sd**2, n)
    # two noise interventions multiply, shift and noise combine
    both = chain.sample(n, [Intervention("noise", "X0", scale=2.0),
                            Intervention("noise", "X0", scale=1.5),
                            Intervention("shift", "X0", shift=-1.0)], rng=7)["X0"]
    assert abs(both.var() - 9.0) < var_bound(9.0, n)
    assert abs(both.mean() + 1.0) < mean_bound(3.0, n)


@pytest.mark.parametrize("kind", NOISE_KINDS)
def test_noise_families_have_requested_sd(kind):
    n, sd = 40_000, 1.7
    scm = SCM.from_weights({("A", "Y"): 1.0}, target="Y", noise={"A": kind}, noise_scale=sd)
    x = scm.sample(n, rng=8)["A"].to_numpy()
    assert abs(x.mean()) < mean_bound(sd, n)
    assert abs(x.var(ddof=1) - sd**2) < var_bound(sd**2, n, KURTOSIS[kind])
    excess = stats.kurtosis(x)
    assert (excess < -1.0) if kind == "uniform" else (excess > 1.0) if kind != "gaussian" \
        else abs(excess) < 0.2


@pytest.mark.parametrize("name", sorted(NONLINEARITIES))
def test_nonlinear_mechanism_is_additive_noise(name):
    n = 20_000
    scm = SCM.from_weights({("A", "Y"): 1.3, ("B", "Y"): -0.6}, target="Y",
                           nonlinearity={"Y": name}, intercept={"Y": 0.5}, noise_scale={"Y": 0.3})
    assert scm.is_linear == (name == "identity")
    df = scm.sample(n, rng=9)
    f = NONLINEARITIES[name]
    resid = df["Y"] - 0.5 - 1.3 * f(df["A"].to_numpy()) + 0.6 * f(df["B"].to_numpy())
    assert abs(resid.mean()) < mean_bound(0.3, n)
    assert abs(resid.var() - 0.09) < var_bound(0.09, n)


# ------------------------------------------------------------------------- causal truth
def test_graph_queries_on_hand_built_graph():
    g = nx.DiGraph([("A", "B"), ("B", "Y"), ("Y", "C"), ("D", "C"), ("Y", "E"), ("E", "F")])
    scm = SCM(g, "Y")
    assert scm.parents() == {"B"} and scm.ancestors() == {"A", "B"}
    assert scm.children() == {"C", "E"} and scm.descendants() == {"C", "E", "F"}
    assert scm.markov_blanket() == {"B", "C", "D", "E"}
    assert scm.predictors == ("A", "B", "C", "D", "E", "F")
    assert scm.feature_indices(scm.markov_blanket()) == [1, 2, 3, 4]
    assert scm.feature_names([0, 5]) == {"A", "F"}
    with pytest.raises(ValueError, match="predictors"):
        scm.feature_indices(["Y"])
    with pytest.raises(ValueError, match="indices"):
        scm.feature_names([6])


@pytest.mark.parametrize("seed", range(4))
def test_parents_are_invariant_by_regression(seed):
    n = 3_000
    scm = random_scm(6, 2.0, n_parents_of_target=2, n_children_of_target=1, rng=seed)
    ivs = random_environments(scm, 3, n_variables=2, rng=seed)
    assert scm.is_invariant(scm.parents(), ivs)
    X, y, env = scm.sample_environments(dict.fromkeys(ivs, n), ivs, rng=seed)
    parents = sorted(scm.parents())
    fits = [ols(X.loc[env == e, parents].to_numpy(), y[env == e]) for e in ivs]
    true = np.array([scm.intercept["Y"]] + [scm.weights[(p, "Y")] for p in parents])
    sd_y = scm.noise_scale["Y"]
    for coef, se, s2, df in fits:
        assert np.all(np.abs(coef - true) < Z * se)
        assert abs(s2 - sd_y**2) < var_bound(sd_y**2, df)
    assert max_invariance_z(X, y, env, parents) < Z


def test_sets_with_intervened_child_or_ancestor_are_not_invariant():
    # A -> Y -> C: intervening on C breaks any set with C; on A breaks {C} but not {A, C}
    scm = SCM.from_weights({("A", "Y"): 1.0, ("Y", "C"): 1.5}, target="Y", variables=["A", "C"])
    on_child = {1: [Intervention("shift", "C", shift=3.0)]}
    on_ancestor = {1: [Intervention("shift", "A", shift=3.0)]}
    assert scm.is_invariant({"A"}, on_child) and scm.is_invariant(set(), on_child)
    assert not scm.is_invariant({"C"}, on_child) and not scm.is_invariant({"A", "C"}, on_child)
    assert scm.is_invariant({"A"}, on_ancestor) and scm.is_invariant({"A", "C"}, on_ancestor)
    assert not scm.is_invariant({"C"}, on_ancestor) and not scm.is_invariant(set(), on_ancestor)
    # column indices work as well as names
    assert scm.is_invariant([0], on_ancestor) and not scm.is_invariant([1], on_ancestor)
    for ivs in (on_child, on_ancestor):
        X, y, env = scm.sample_environments({0: 5_000, 1: 5_000}, ivs, rng=10)
        for S in [set(), {"A"}, {"C"}, {"A", "C"}]:
            z = max_invariance_z(X, y, env, S)
            assert (z < Z) if scm.is_invariant(S, ivs) else (z > 2 * Z), (ivs, S, z)


def test_criterion_matches_regression_on_all_subsets():
    # A -> B, A -> Y, B -> Y, Y -> C, D -> C, C -> E; strong interventions, linear Gaussian
    scm = SCM.from_weights({("A", "B"): 1.0, ("A", "Y"): 0.8, ("B", "Y"): -1.2, ("Y", "C"): 1.0,
                            ("D", "C"): 1.0, ("C", "E"): 0.9}, target="Y",
                           variables=["A", "B", "C", "D", "E"])
    ivs = {0: [], 1: [Intervention("shift", "A", shift=2.0), Intervention("noise", "D", scale=3.)],
           2: [Intervention("shift", "E", shift=2.0)]}
    assert intervened_variables(ivs) == {"A", "D", "E"}
    X, y, env = scm.sample_environments(dict.fromkeys(ivs, 8_000), ivs, rng=11)
    invariant = set(scm.invariant_sets(ivs))
    assert frozenset({"A", "B"}) in invariant and scm.oracle_icp(ivs) <= scm.parents()
    for r in range(len(scm.predictors) + 1):
        for S in itertools.combinations(scm.predictors, r):
            z = max_invariance_z(X, y, env, S)
            assert (z < Z) if frozenset(S) in invariant else (z > 2 * Z), (S, z)


def test_invariant_sets_edge_cases(chain):
    assert len(chain.invariant_sets({0: [], 1: []})) == 2 ** len(chain.predictors)
    assert chain.invariant_sets({1: [Intervention("shift", "Y", shift=1.0)]}) == []
    assert chain.oracle_icp({1: [Intervention("shift", "Y", shift=1.0)]}) == frozenset()
    # an intervention on every predictor identifies the parents
    all_ivs = [Intervention("shift", v, shift=1.0) for v in chain.predictors]
    assert chain.oracle_icp(all_ivs) == chain.parents() == {"X0", "X1"}
    assert all(len(s) <= 1 for s in chain.invariant_sets(all_ivs, max_size=1))


@pytest.mark.parametrize("seed", range(10))
def test_parents_always_invariant_for_random_scms(seed):
    scm = random_scm(7, 2.5, rng=seed)
    ivs = random_environments(scm, 4, rng=seed)
    sets = scm.invariant_sets(ivs)
    assert frozenset(scm.parents()) in sets
    assert scm.oracle_icp(ivs) <= scm.parents()
    assert all(scm.is_invariant(s, ivs) for s in sets)


# ---------------------------------------------------------------------- random models
@pytest.mark.parametrize("n", [2, 3, 5, 10])
def test_random_scm_is_acyclic_with_target_structure(n):
    for seed in range(20):
        scm = random_scm(n, 1.5, rng=seed)
        g = scm.graph
        assert nx.is_directed_acyclic_graph(g) and g.number_of_nodes() == n
        assert scm.target == "Y" and scm.predictors == tuple(f"X{i}" for i in range(n - 1))
        assert len(scm.parents()) >= 1 and (len(scm.children()) >= 1 or n == 2)
        assert all(0.5 <= abs(w) <= 2.0 for w in scm.weights.values())
        assert scm.is_linear


def test_random_scm_exact_counts_options_and_seeding():
    for seed in range(20):
        scm = random_scm(8, 2.0, n_parents_of_target=3, n_children_of_target=2,
                         weight_range=(1.0, 1.5), rng=seed)
        assert len(scm.parents()) == 3 and len(scm.children()) == 2
        assert all(1.0 <= abs(w) <= 1.5 for w in scm.weights.values())
    assert random_scm(4, 1.0, n_parents_of_target=0, n_children_of_target=0, rng=0).parents() \
        == set()
    nl = random_scm(6, 2.0, nonlinear=True, noise="mixed", rng=1)
    assert not nl.is_linear and set(nl.noise.values()) <= set(NOISE_KINDS)
    assert np.isfinite(nl.sample(100, rng=0).to_numpy()).all()
    a, b = random_scm(6, 2.0, rng=5), random_scm(6, 2.0, rng=5)
    assert a.weights == b.weights and set(a.graph.edges) == set(b.graph.edges)
    dense = random_scm(6, 100.0, rng=0)  # probability capped at 1: complete DAG
    assert dense.graph.number_of_edges() == 15


def test_random_interventions_never_touch_target_unless_allowed():
    scm = random_scm(6, 2.0, rng=0)
    seen = set()
    for seed in range(50):
        ivs = random_interventions(scm, rng=seed)
        assert 1 <= len(ivs) <= 2 and all(scm.target not in iv.variables for iv in ivs)
        seen.update(iv.kind for iv in ivs)
        allowed = random_interventions(scm, n_variables=6, allow_target=True, rng=seed)
        assert intervened_variables(allowed) == set(scm.variables)
    assert seen == {"do", "shift", "noise"}
    chosen = random_interventions(scm, ["X1", "X3"], kinds=["shift"], rng=1)
    assert [iv.variables for iv in chosen] == [("X1",), ("X3",)]
    assert all(iv.kind == "shift" and 1.0 <= abs(iv.shift) <= 3.0 for iv in chosen)
    with pytest.raises(ValueError, match="allow_target"):
        random_interventions(scm, ["Y"])
    with pytest.raises(ValueError, match="exceeds"):
        random_interventions(scm, n_variables=6)
    with pytest.raises(ValueError, match="kinds"):
        random_interventions(scm, kinds=["cut"])
    envs = random_environments(scm, 3, observational=False, rng=2)
    assert sorted(envs) == [0, 1, 2] and all(envs.values())
