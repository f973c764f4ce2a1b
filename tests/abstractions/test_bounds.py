"""The paper's theory as diagnostics: W1, finite block MDPs, exact and estimated bounds.

Every fast path is checked against a plain reference: W1 against a brute-force assignment
(equal-weight samples) and scipy's 1-d distance, Q-values against iterated Bellman backups,
J_R/J_D against loops over every observation and action.
"""

from __future__ import annotations

import itertools

import networkx as nx
import numpy as np
import pytest
from scipy.stats import wasserstein_distance

from icp_rl.abstractions import CausalStateResult
from icp_rl.abstractions.bounds import (
    abstract_model,
    embed,
    exact_bounds,
    generalization_report,
    lipschitz_constant,
    sliced_wasserstein1,
    wasserstein1,
)
from icp_rl.abstractions.bounds.wasserstein import transport_plan
from icp_rl.rl import TransitionTable
from icp_rl.rl.envs.finite import Emission, FiniteBlockMDP

TRAIN = ["train1", "train2"]
ABSTRACTIONS = {"causal": [0, 1], "missing": [0], "causal+spurious": [0, 1, 2],
                "spurious instead": [0, 2], "missing the reward's parent": [1]}


def brute_force_w1(x: np.ndarray, y: np.ndarray) -> float:
    """Equal-weight samples of the same size: W1 is the best assignment (Birkhoff)."""
    return min(np.mean(np.linalg.norm(x - y[list(p)], axis=1))
               for p in itertools.permutations(range(len(y))))


# ------------------------------------------------------------------- W1
@pytest.mark.parametrize("seed", range(5))
def test_w1_lp_matches_brute_force_assignment(seed):
    rng = np.random.default_rng(seed)
    x, y = rng.normal(size=(5, 2)), rng.normal(size=(5, 2)) + rng.normal(size=2)
    assert wasserstein1(x, y, method="lp") == pytest.approx(brute_force_w1(x, y), abs=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_w1_lp_matches_scipy_in_one_dimension_with_weights(seed):
    rng = np.random.default_rng(seed)
    x, y = rng.normal(size=7), rng.normal(size=4) * 2
    a, b = rng.uniform(0.1, 1, 7), rng.uniform(0.1, 1, 4)
    pad = lambda v: np.column_stack([v, np.zeros(len(v))])  # noqa: E731  2-d: forces the LP
    assert wasserstein1(pad(x), pad(y), a, b, method="lp") == \
        pytest.approx(wasserstein_distance(x, y, a, b), abs=1e-9)


def test_pot_agrees_with_the_lp():
    pytest.importorskip("ot")
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(9, 3)), rng.normal(size=(6, 3))
    a, b = rng.uniform(size=9), rng.uniform(size=6)
    assert wasserstein1(x, y, a, b, method="pot") == \
        pytest.approx(wasserstein1(x, y, a, b, method="lp"), abs=1e-9)


def test_transport_plan_is_a_coupling_with_the_optimal_cost():
    rng = np.random.default_rng(2)
    x, y = rng.normal(size=(6, 2)), rng.normal(size=(4, 2))
    a, b = rng.uniform(size=6), rng.uniform(size=4)
    plan = transport_plan(x, y, a, b)
    np.testing.assert_allclose(plan.sum(1), a / a.sum(), atol=1e-9)
    np.testing.assert_allclose(plan.sum(0), b / b.sum(), atol=1e-9)
    cost = (plan * np.linalg.norm(x[:, None] - y[None], axis=2)).sum()
    assert cost == pytest.approx(wasserstein1(x, y, a, b), abs=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_sliced_w1_is_a_lower_bound_and_exact_in_one_dimension(seed):
    rng = np.random.default_rng(seed)
    x, y = rng.normal(size=(30, 3)), rng.normal(size=(20, 3)) + 0.5
    assert sliced_wasserstein1(x, y, seed=seed) <= wasserstein1(x, y) + 1e-9
    assert sliced_wasserstein1(x[:, :1], y[:, :1]) == \
        pytest.approx(wasserstein_distance(x[:, 0], y[:, 0]), abs=1e-12)


def test_w1_rejects_bad_input():
    with pytest.raises(ValueError, match="NaN"):
        wasserstein1([[np.nan]], [[0.0]])
    with pytest.raises(ValueError, match="same dimension"):
        wasserstein1(np.zeros((2, 2)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="weights"):
        wasserstein1([[0.0], [1.0]], [[0.0]], a=[1.0, -1.0])
    with pytest.raises(ValueError, match="method"):
        wasserstein1([[0.0]], [[1.0]], method="magic")


def test_lipschitz_constant_against_a_loop():
    rng = np.random.default_rng(3)
    p, v = rng.normal(size=(8, 2)), rng.normal(size=8)
    ref = max(abs(v[i] - v[j]) / np.linalg.norm(p[i] - p[j])
              for i in range(8) for j in range(8) if i != j)
    assert lipschitz_constant(p, v) == pytest.approx(ref)
    assert lipschitz_constant(np.zeros((2, 1)), np.array([0.0, 1.0])) == np.inf


# ------------------------------------------------------- finite block MDP
def small_mdp(seed: int = 0, **kw) -> FiniteBlockMDP:
    return FiniteBlockMDP.random_factored(n_variables=2, n_noise=1, seed=seed, **kw)


def q_by_iteration(mdp, env, policy, sweeps=400):
    """Plain reference: Bellman backups, loops over observations and actions."""
    P, r = mdp.observation_transition(env), mdp.observation_reward(env)
    m, n_a = r.shape
    Q = np.zeros((m, n_a))
    for _ in range(sweeps):
        V = [sum(policy[j, b] * Q[j, b] for b in range(n_a)) for j in range(m)]
        Q = np.array([[r[i, a] + mdp.gamma * sum(P[a, i, j] * V[j] for j in range(m))
                       for a in range(n_a)] for i in range(m)])
    return Q


@pytest.mark.parametrize("seed", range(2))
def test_q_values_match_bellman_iteration(seed):
    mdp = small_mdp(seed, gamma=0.8)
    m = len(mdp.observations("test"))
    policy = np.random.default_rng(seed).dirichlet(np.ones(mdp.n_actions), size=m)
    np.testing.assert_allclose(mdp.q_values("test", policy),
                               q_by_iteration(mdp, "test", policy), atol=1e-9)


def test_one_state_value_is_the_geometric_sum():
    mdp = FiniteBlockMDP(np.ones((1, 1, 1)), np.array([[2.0]]),
                         {"e": Emission(np.zeros((1, 1)), np.array([0]), np.ones(1))},
                         gamma=0.75)
    assert mdp.q_values("e")[0, 0] == pytest.approx(2.0 / (1 - 0.75))


def test_stationary_distribution_is_invariant():
    mdp = FiniteBlockMDP.random_factored(seed=4)
    d = mdp.stationary_distribution()
    P_pi = mdp.transition.mean(axis=0)
    np.testing.assert_allclose(d @ P_pi, d, atol=1e-12)
    em = mdp.emissions["train1"]
    assert mdp.observation_distribution("train1").sum() == pytest.approx(1.0)
    assert len(em.observations) == mdp.n_states * 2 * 2  # states x noise x spurious values


def test_sample_follows_the_mdp():
    mdp = small_mdp(5)
    table = mdp.sample("train2", 300, seed=0)
    np.testing.assert_array_equal(table.observations[1:], table.next_observations[:-1])
    X = mdp.observations("train2")
    idx = [int(np.flatnonzero((X == row).all(1))[0]) for row in table.observations]
    r = mdp.observation_reward("train2")[idx, table.actions.argmax(1)]
    np.testing.assert_allclose(table.rewards, r)
    assert set(table.observations[:, 2]) <= {0.0, 2.0}   # spurious = factor 2 x s_k


def test_block_assumption_and_probabilities_are_checked():
    P, R = np.full((1, 2, 2), 0.5), np.zeros((2, 1))
    shared = Emission(np.array([[0.0], [0.0]]), np.array([0, 1]), np.ones(2))
    with pytest.raises(ValueError, match="block assumption"):
        FiniteBlockMDP(P, R, {"e": shared})
    bad = Emission(np.array([[0.0], [1.0]]), np.array([0, 1]), np.array([1.0, 0.5]))
    with pytest.raises(ValueError, match="sum to 1"):
        FiniteBlockMDP(P, R, {"e": bad})
    with pytest.raises(ValueError, match="gamma"):
        FiniteBlockMDP(P, R, {"e": Emission(np.array([[0.0], [1.0]]), np.array([0, 1]),
                                            np.ones(2))}, gamma=1.0)
    with pytest.raises(ValueError, match="noise"):
        FiniteBlockMDP.random_factored(noise=0.5)


# ------------------------------------------------------------ exact bounds
def test_causal_abstraction_recovers_the_latent_mdp():
    mdp = small_mdp(6)
    model = abstract_model(mdp, [0, 1], TRAIN)
    # one noise vector: embeddings <-> latent states
    assert len(model.embeddings) == mdp.n_states
    Z = embed([0, 1], mdp.observations("train1"))
    states = mdp.emissions["train1"].states
    s_of = np.array([states[np.flatnonzero((Z == z).all(1))[0]] for z in model.embeddings])
    np.testing.assert_allclose(model.transition, mdp.transition[:, s_of][:, :, s_of],
                               atol=1e-12)
    np.testing.assert_allclose(model.reward, mdp.reward[s_of], atol=1e-12)


def loop_j_r_j_d(mdp, model, phi, env):
    """Plain reference of J_R^inf and J_D^inf: every observation and action."""
    X = mdp.observations(env)
    Z = embed(phi, X)
    em = mdp.emissions[env]
    j_r = j_d = 0.0
    for i in range(len(X)):
        k = int(np.argmin(np.linalg.norm(model.embeddings - Z[i], axis=1)))
        for a in range(mdp.n_actions):
            j_r = max(j_r, abs(mdp.reward[em.states[i], a] - model.reward[k, a]))
            w_true = mdp.transition[a, em.states[i], em.states] * em.probabilities
            keep = w_true > 0
            keep_m = model.transition[a, k] > 0
            j_d = max(j_d, wasserstein1(model.embeddings[keep_m], Z[keep],
                                        model.transition[a, k][keep_m], w_true[keep]))
    return j_r, j_d


@pytest.mark.parametrize("name", list(ABSTRACTIONS))
def test_exact_bounds_hold_and_match_loops(name):
    mdp = small_mdp(7)
    phi = ABSTRACTIONS[name]
    model = abstract_model(mdp, phi, TRAIN)
    rng = np.random.default_rng(0)
    for policy in (None, rng.dirichlet(np.ones(2), size=len(model.embeddings))):
        b = exact_bounds(mdp, phi, TRAIN, "test", policy=policy, method="auto", model=model)
        assert b.value_bound_holds, b.summary()
        assert b.model_error <= b.model_error_coupled_bound + 1e-9, b.summary()
        assert b.model_error <= b.model_error_bound + 1e-9, b.summary()
    j_r, j_d = loop_j_r_j_d(mdp, model, phi, "test")
    assert b.j_r == pytest.approx(j_r, abs=1e-9)
    assert b.j_d == pytest.approx(j_d, abs=1e-7)
    if name == "causal":
        assert b.value_error < 1e-9 and b.j_r < 1e-9 and b.j_d < 1e-9
        assert b.w1 < 1e-9 and np.isfinite(b.lipschitz_dynamics)
    if name == "missing":
        assert b.value_error > 1e-3 and b.lipschitz_dynamics == np.inf
    if "spurious" in name:
        assert b.unseen_mass > 0 and b.w1 > 0 and b.j_d > 0
    if name == "missing the reward's parent":   # the reward reads s1
        assert b.j_r > 1e-3 and b.value_error > 1e-3


def test_value_error_is_the_brute_force_gap():
    mdp = small_mdp(8)
    phi = [0, 2]
    model = abstract_model(mdp, phi, TRAIN)
    b = exact_bounds(mdp, phi, TRAIN, "test", method="auto", model=model)
    Qbar, _ = model.values()
    nn = model.nearest(embed(phi, mdp.observations("test")))
    policy = np.full((len(nn), 2), 0.5)
    gap = np.abs(q_by_iteration(mdp, "test", policy) - Qbar[nn]).max()
    assert b.value_error == pytest.approx(gap, abs=1e-9)


def test_exact_bounds_reject_unknown_environments():
    mdp = small_mdp()
    with pytest.raises(KeyError, match="unknown"):
        exact_bounds(mdp, [0], ["nope"], "test")
    with pytest.raises(ValueError, match="policy"):
        exact_bounds(mdp, [0], TRAIN, "test", policy=np.ones((1, 2)))
    with pytest.raises(TypeError, match="phi"):
        exact_bounds(mdp, [0.5], TRAIN, "test")


# -------------------------------------------------------- estimated bounds
def linear_envs(seed=0, n=500):
    """x1 causal (r = 2 x1, x1' = 0.5 x1 + a); x2 = factor * x1 + shift (spurious)."""
    rng = np.random.default_rng(seed)
    out = {}
    for label, factor, shift in (("train1", 1.0, 0.0), ("train2", 2.0, 0.0),
                                 ("test", 3.0, 3.0)):
        x1 = rng.normal(size=n)
        a = rng.normal(size=(n, 1))
        nxt1 = 0.5 * x1 + a[:, 0]
        obs = np.column_stack([x1, factor * x1 + shift])
        nxt = np.column_stack([nxt1, factor * nxt1 + shift])
        out[label] = TransitionTable(obs, a, 2 * x1, nxt, environment=label)
    return out


def test_estimated_report_separates_causal_from_spurious():
    envs = linear_envs()
    train = {k: envs[k] for k in TRAIN}
    causal = generalization_report([0], train, envs)
    for row in causal.environments:
        assert row.j_r_max < 1e-8 and row.j_d_max < 1e-8
    assert causal.dynamics_lipschitz == pytest.approx(0.5, abs=1e-8)
    spur = generalization_report([1], train, envs)
    # pooled factors 1x and 2x already fit imperfectly; the 3x shift is much worse
    assert spur["test"].j_r_mean > 3 * max(spur["train1"].j_r_mean, spur["train2"].j_r_mean)
    # W1 of the causal embedding across environments: two samples of N(0, 1); the
    # expected empirical W1 is about 0.08 for n = 500, so 0.3 is several times that
    assert causal["test"].w1 < 0.3
    assert spur["test"].w1 > 2.5
    d = spur.to_dict()
    assert d["environments"][2]["environment"] == "test" and "delta" in d
    assert "test" in spur.summary()


def test_estimated_w1_matches_a_shift_and_the_exact_methods_agree():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(400, 1))
    t0 = TransitionTable(x, np.zeros((400, 0)), x[:, 0], x, environment="a")
    t1 = TransitionTable(x + 1.5, np.zeros((400, 0)), x[:, 0], x + 1.5, environment="b")
    for method in ("lp", "sliced"):
        rep = generalization_report([0], t0, t1, w1_method=method)
        assert rep["b"].w1 == pytest.approx(1.5, abs=1e-9)  # same points, shifted


def test_estimated_report_with_a_given_model_and_value_bound():
    envs = linear_envs(2)
    rep = generalization_report([0], envs["train1"], envs["test"],
                                dynamics=lambda z, a: 0.5 * z + a,
                                reward=lambda z, a, z2: 2 * z[:, 0], gamma=0.9,
                                value_lipschitz=1.0)
    assert rep["test"].j_d_max < 1e-12 and rep["test"].value_bound < 1e-10
    assert rep.dynamics_lipschitz == pytest.approx(0.5, rel=1e-6)
    with pytest.raises(ValueError, match="both gamma and value_lipschitz"):
        generalization_report([0], envs["train1"], envs["test"], gamma=0.9)
    with pytest.raises(TypeError, match="heldout"):
        generalization_report([0], envs["train1"], np.zeros((3, 2)))


def test_causal_state_result_reports_on_its_selection():
    envs = linear_envs(3)
    result = CausalStateResult(
        state_indices=(0,), state_names=("x1",), graph=nx.DiGraph(), per_target={},
        alpha=0.05, alpha_per_test=0.025, all_state_names=("x1", "x2"), action_names=("a1",),
        actions="covariate", environments=tuple(TRAIN), n_transitions=1000)
    rep = result.generalization_report([envs["train1"], envs["train2"]], envs["test"])
    direct = generalization_report([0], [envs["train1"], envs["train2"]], envs["test"])
    assert rep.to_dict() == direct.to_dict()


def test_neural_misa_report_agrees_with_its_evaluate():
    pytest.importorskip("torch")
    from icp_rl.abstractions.neural import MISAConfig, NeuralMISA

    envs = linear_envs(4, n=200)
    train = TransitionTable.concatenate([envs["train1"], envs["train2"]])
    cfg = MISAConfig(z_dim=2, h_dim=2, hidden_sizes=(16,), dynamics_hidden=(16,),
                     classifier_hidden=(8,), batch_size=32, layer_norm=False)
    model = NeuralMISA(2, 1, 2, cfg)
    with pytest.raises(ValueError, match="not fitted"):
        model.generalization_report(train, envs["test"])
    model.fit(train, 30, seed=0, progress=False)
    rep = model.generalization_report(train, envs["test"], max_w1_samples=100)
    ev = model.evaluate(envs["test"])
    z = model.encode(envs["test"].observations)
    z2 = model.encode(envs["test"].next_observations)
    # J_D is the Euclidean latent error, evaluate's "latent" its mean square per dimension
    assert rep["test"].j_d_mean ** 2 <= cfg.z_dim * ev["latent"] * (1 + 1e-5)
    assert rep["test"].j_r_mean ** 2 <= ev["reward"] * (1 + 1e-5)
    assert rep["test"].j_d_max > 0 and np.isfinite(rep["test"].w1)
    assert z.shape == z2.shape == (200, 2)


def test_exact_bounds_by_lp_and_by_pot_agree():
    pytest.importorskip("ot")
    mdp = small_mdp(9)
    lp = exact_bounds(mdp, [0], TRAIN, "test", method="lp").to_dict()
    pot = exact_bounds(mdp, [0], TRAIN, "test", method="pot").to_dict()
    # the coupled bound follows one optimal coupling, and optimal couplings need not be
    # unique (here many observations share an embedding): both are valid bounds
    assert min(lp["model_error_coupled_bound"], pot["model_error_coupled_bound"]) >= \
        lp["model_error"] - 1e-9
    for key, value in lp.items():
        if isinstance(value, float) and key != "model_error_coupled_bound":
            assert pot[key] == pytest.approx(value, abs=1e-8), key
