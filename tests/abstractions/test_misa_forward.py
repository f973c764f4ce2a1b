"""The check-driven forward step of select_causal_state (issue 11): when the
model-irrelevance check flags a target and the leave-one-out fallback adds nothing, the
excluded variable that the check's own test finds most predictive given the selected
state is added, at a Bonferroni level, until the check accepts or nothing is significant."""

import numpy as np
import pytest

import icp_rl
from icp_rl.abstractions._misa_design import _Design, _forward_pvalues
from icp_rl.causal.invariance.regression import environment_coefficient_test
from icp_rl.rl import TransitionTable

SEEDS = range(5)


def masked_parent_tables(seed=0, n=600, scales=(0.5, 1.0, 2.0), copy=False):
    """r = x1 + 0.5 x2* + eta, x2 = x2* + 0.05 u (x2 observed with small noise), x3 an
    independent variable and x4 = x2 + x3 + 0.01 v: x2 is (almost) a linear function of x3
    and x4, so its coefficient given every other candidate is not identified and the
    leave-one-out fallback cannot find it. The environments scale x1 only, so ICP accepts
    {x1} for the reward (its estimate misses x2). With ``copy``: x5 = c_e x2* (c_e = 0.5,
    1, 2), a clean environment-scaled copy of the weak parent (the paper's spurious
    variable). Next values: x1' = 0.5 x1 + e, the others pure noise."""
    rng = np.random.default_rng(seed)
    tables = []
    for e, s in enumerate(scales):
        x1 = s * rng.normal(size=n)
        x2_clean = rng.normal(size=n)
        x2 = x2_clean + 0.05 * rng.normal(size=n)
        x3 = rng.normal(size=n)
        x4 = x2 + x3 + 0.01 * rng.normal(size=n)
        columns = [x1, x2, x3, x4] + ([(0.5, 1.0, 2.0)[e] * x2_clean] if copy else [])
        x = np.column_stack(columns)
        nxt = rng.normal(size=x.shape)
        nxt[:, 0] += 0.5 * x1
        tables.append(TransitionTable(x, np.zeros((n, 0)), x1 + 0.5 * x2_clean
                                      + rng.normal(size=n), nxt, environment=e))
    return tables


def test_the_forward_step_recovers_a_parent_the_leave_one_out_fallback_misses():
    accepted = 0
    for seed in SEEDS:
        tables = masked_parent_tables(seed)
        assert icp_rl.model_irrelevance_test(tables, [0]).rejected   # {x1} is not enough
        result = icp_rl.select_causal_state(tables)
        # the leave-one-out fallback of the flagged reward finds x1 only, so the loop as
        # it was stopped here with the check rejecting {x1}
        loo = result.fallback_pvalues["reward"]
        level = result.alpha_per_test / 4
        assert [v for v, p in loo.items() if p <= level] == ["x1"]
        assert result.state_names == ("x1", "x2")
        assert result.graph.edges["x2", "reward"]["source"] == "forward"
        step = result.fallback_pvalues["reward [forward 1]"]
        assert set(step) == {"x2", "x3", "x4"} and min(step, key=step.get) == "x2"
        assert "forward step 1" in result.unresolved["reward"]
        assert "took x2" in result.unresolved["reward"]
        assert not result.complete
        accepted += not result.model_irrelevance.rejected
    # a true abstraction is rejected with probability <= 0.05: P(Bin(5, 0.05) >= 3) < 0.002
    assert accepted >= 3
    skip = icp_rl.select_causal_state(masked_parent_tables(0), on_rejected="skip")
    assert skip.state_names == ("x1",)                  # no fallback, no forward step
    assert not any("forward" in k for k in skip.fallback_pvalues)


def test_the_forward_step_does_not_admit_an_environment_scaled_copy():
    for seed in SEEDS:
        tables = masked_parent_tables(seed, copy=True)
        result = icp_rl.select_causal_state(tables)
        assert "x5" not in result.state_names
        assert result.state_names == ("x1", "x2")
        # within each environment the copy is the clean x2*: a test with
        # environment-specific coefficients finds it given x1 as strongly as x2, so a
        # forward step on such fits could take it; the check's pooled test (one
        # coefficient for every environment) prefers x2, after which the copy adds
        # nothing it can use
        X = np.concatenate([t.observations for t in tables])
        r = np.concatenate([t.rewards for t in tables])
        env = np.concatenate([t.environment for t in tables])
        for j in (1, 4):
            assert environment_coefficient_test(X[:, [j]], r, env,
                                                covariates=X[:, [0]])[0] < 1e-10
        step = result.fallback_pvalues["reward [forward 1]"]
        assert step["x2"] < step["x5"]


def test_nonlinear_forward_pvalues_use_the_checks_prediction_gain_test():
    pytest.importorskip("sklearn")
    from icp_rl.abstractions.linear_misa import as_environment_table, default_nonlinear_regressor

    rng = np.random.default_rng(0)
    tables = []
    for e, s in enumerate((0.5, 1.0, 2.0)):
        x = rng.uniform(-2, 2, size=(200, 3)) * [s, 1, 1]
        r = np.sin(x[:, 0]) + 0.5 * np.tanh(2 * x[:, 1])   # deterministic
        tables.append(TransitionTable(x, np.zeros((200, 0)), r, x, environment=e))
    design = _Design.from_data(as_environment_table(tables))
    pv = _forward_pvalues(design, design.reward, [0], [1, 2],
                          default_nonlinear_regressor(0))
    assert pv[0] < 1e-6 and pv[1] > 0.05
    linear = _forward_pvalues(design, design.reward, [0], [1, 2])
    assert linear[0] < 1e-6 and linear[1] > 1e-3
