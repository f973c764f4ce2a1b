"""Within-episode dependence: the level of ICP on the true set, and what thinning costs.

Transitions of one episode are dependent, but in a (block) MDP the true set's residuals are
the i.i.d. innovations of the Markov chain (reward noise, dynamics noise), independent of
the current state and of the past. The t/F tests on that set keep their level even with long
episodes of random walks; thinning (``every=k``) only throws rows away, and so power.
Numbers quoted in docs/rl.md come from these runs (print them with ``pytest -s``).
"""

from __future__ import annotations

import numpy as np
import pytest

import icp_rl

pytest.importorskip("gymnasium")
from icp_rl.rl.envs import paper_linear_family  # noqa: E402

R = 300          # replicates
ALPHA = 0.05
Z = 3.29         # two-sided 99.9% normal quantile


def simulate(T: int, rng: np.random.Generator):
    """R replicates of one T-step episode per training environment of the paper's MDP.

    Uses each environment's own parameters (LinearBlockMDP.step's equations), vectorised
    over replicates: returns X (R, 3T, d), reward (R, 3T), next state (R, 3T, d), labels.
    """
    Xs, rs, Ns = [], [], []
    envs = paper_linear_family(max_episode_steps=None)
    for env in envs.values():
        d = env.n_state
        x = env.init_mean + env.init_scale * rng.standard_normal((R, d))
        X, N, r = np.empty((R, T, d)), np.empty((R, T, d)), np.empty((R, T))
        for t in range(T):
            X[:, t] = x
            r[:, t] = (x @ env.reward_weights + env.reward_offset
                       + env.reward_noise_scale * rng.standard_normal(R))
            x = (x @ env.transition_matrix.T + env.offset + env.noise_mean
                 + env.noise_sd * rng.standard_normal((R, d)))
            N[:, t] = x
        Xs.append(X), rs.append(r), Ns.append(N)
    labels = np.repeat(np.arange(len(envs)), T)
    return (np.concatenate(Xs, axis=1), np.concatenate(rs, axis=1),
            np.concatenate(Ns, axis=1), labels)


def rejection_rates(T: int, every: int, seed: int) -> dict[str, float]:
    X, r, N, labels = simulate(T, np.random.default_rng(seed))
    # keep every k-th step of each episode (each environment's block is one episode)
    keep = np.concatenate([np.flatnonzero(labels == e)[::every] for e in np.unique(labels)])
    counts = {"r on {x2} (true)": 0, "x2' on {x1} (true)": 0, "r on {x1} (not invariant)": 0}
    for i in range(R):
        res = icp_rl.icp(X[i, keep], r[i, keep], labels[keep], alpha=ALPHA)
        counts["r on {x2} (true)"] += res.set_pvalues[frozenset({1})] <= ALPHA
        counts["r on {x1} (not invariant)"] += res.set_pvalues[frozenset({0})] <= ALPHA
        res = icp_rl.icp(X[i, keep], N[i, keep, 1], labels[keep], alpha=ALPHA)
        counts["x2' on {x1} (true)"] += res.set_pvalues[frozenset({0})] <= ALPHA
    return {k: v / R for k, v in counts.items()}


def test_true_sets_keep_their_level_under_within_episode_dependence():
    """One 500-step episode per environment (x1, x3 are random walks): still nominal."""
    rates = rejection_rates(T=500, every=1, seed=0)
    print("\nrejection rates, 500-step episodes:", rates)
    sd = np.sqrt(ALPHA * (1 - ALPHA) / R)
    for name in ("r on {x2} (true)", "x2' on {x1} (true)"):
        assert ALPHA - Z * sd < rates[name] < ALPHA + Z * sd, (name, rates[name])
    assert rates["r on {x1} (not invariant)"] > 0.9


def test_thinning_costs_power_and_buys_no_level():
    full, thinned = rejection_rates(100, 1, seed=1), rejection_rates(100, 5, seed=2)
    print("\nevery=1:", full, "\nevery=5:", thinned)
    sd = np.sqrt(ALPHA * (1 - ALPHA) / R)
    for name in ("r on {x2} (true)", "x2' on {x1} (true)"):
        for rates in (full, thinned):
            assert rates[name] < ALPHA + Z * sd, (name, rates[name])
    p1, p5 = full["r on {x1} (not invariant)"], thinned["r on {x1} (not invariant)"]
    assert p1 - p5 > Z * np.sqrt((p1 * (1 - p1) + p5 * (1 - p5)) / R)
