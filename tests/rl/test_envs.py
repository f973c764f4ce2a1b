"""Block-MDP environments: linear preset dynamics, interventions, wrappers and families.

Statistical checks use fixed seeds and tolerances of Z standard errors of the statistic, so a
correct implementation fails one of them with probability below about 1e-4 for a fresh seed.
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from icp_rl.rl.envs import (  # noqa: E402
    PAPER_TRAIN_NOISE_MULTIPLIERS,
    LinearBlockMDP,
    SpuriousCorrelationWrapper,
    cartpole_family,
    mountain_car_family,
    paper_linear_config,
    paper_linear_family,
    paper_linear_test_env,
    pendulum_family,
)

Z = 4.0
TRUE_A = np.array([[1.0, 0, 0], [1.0, 0, 0], [0, 0, 1.0]])


def rollout(env, n_steps, seed, actions=None):
    """(x, a, r, x') arrays from consecutive episodes, the first reset with ``seed``."""
    xs, acts, rs, nxt = [], [], [], []
    obs, _ = env.reset(seed=seed)
    for t in range(n_steps):
        a = None if actions is None else actions[t]
        new, r, term, trunc, _ = env.step(a)
        xs.append(obs)
        acts.append(a)
        rs.append(r)
        nxt.append(new)
        obs = env.reset()[0] if term or trunc else new
    return np.array(xs), acts, np.array(rs), np.array(nxt)


def ols(x, y):
    """Coefficients (with intercept last), their standard errors and the residuals."""
    design = np.column_stack([x, np.ones(len(x))])
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    resid = y - design @ coef
    sigma2 = resid @ resid / (len(y) - design.shape[1])
    se = np.sqrt(sigma2 * np.diag(np.linalg.inv(design.T @ design)))
    return coef, se, resid


def assert_sd(sample, sd):
    """Sample sd within Z standard errors of ``sd`` (SE of log variance ~ sqrt(2/(n-1)))."""
    log_ratio = np.log(np.var(sample, ddof=1) / sd**2)
    assert abs(log_ratio) < Z * np.sqrt(2 / (len(sample) - 1)), (np.std(sample), sd)


def strict_check_env(env):
    """``check_env`` raising on any warning except the benign ones about spaces and wrappers."""
    benign = re.compile(
        r"infinity|different from the unwrapped|render modes|symmetric and normalized"
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    bad = [str(w.message) for w in caught if not benign.search(str(w.message))]
    assert not bad, bad


# ----------------------------------------------------------------- linear preset


def test_preset_structure_is_the_documented_equations():
    envs = paper_linear_family()
    assert sorted(envs) == sorted(PAPER_TRAIN_NOISE_MULTIPLIERS)
    for env in envs.values():
        assert env.state_names == ("x1", "x2", "x3")
        np.testing.assert_array_equal(env.transition_matrix, TRUE_A)
        np.testing.assert_array_equal(env.reward_weights, [0, 1, 0])
        assert env.action_dim == 0 and env.max_episode_steps == 10
    assert set(envs["train_0"].edges) == {("x1", "x1"), ("x1", "x2"), ("x3", "x3")}
    # without noise the equations hold exactly
    env = LinearBlockMDP(paper_linear_config(noise_scale=0.0, reward_noise_scale=0.0))
    x, _, r, nxt = rollout(env, 50, seed=3)
    np.testing.assert_array_equal(nxt, x @ TRUE_A.T)
    np.testing.assert_array_equal(r, x[:, 1])


@pytest.mark.parametrize("label", sorted(PAPER_TRAIN_NOISE_MULTIPLIERS))
def test_preset_regression_recovers_coefficients_and_noise(label):
    env = paper_linear_family()[label]
    x, _, r, nxt = rollout(env, 4000, seed=11)
    for j in range(3):
        coef, se, resid = ols(x, nxt[:, j])
        truth = np.append(TRUE_A[j], 0.0)
        assert np.all(np.abs(coef - truth) < Z * se), (label, j, coef, se)
        assert_sd(resid, env.noise_sd[j])
    coef, se, resid = ols(x, r)
    assert np.all(np.abs(coef - [0, 1, 0, 0]) < Z * se), coef
    assert_sd(resid, 0.1)


def test_truncation_after_max_episode_steps():
    env = paper_linear_family(max_episode_steps=4)["train_0"]
    env.reset(seed=0)
    flags = [env.step(None)[3] for _ in range(4)]
    assert flags == [False, False, False, True]


def test_hard_intervention_sets_value_exactly():
    env = paper_linear_test_env(7.5)
    x, _, _, nxt = rollout(env, 300, seed=2)
    assert np.all(x[:, 2] == 7.5) and np.all(nxt[:, 2] == 7.5)
    # the other mechanisms are untouched: x2' - x1 is the base noise
    assert_sd(nxt[:, 1] - x[:, 0], env.noise_sd[1])
    assert np.all(np.diff(np.array([env.step(None)[0][2] for _ in range(3)])) == 0)


def test_stochastic_hard_intervention_draws_mean_and_sd():
    env = paper_linear_test_env(-2.0, sd=0.5, max_episode_steps=None)
    _, _, _, nxt = rollout(env, 3000, seed=5)
    values = nxt[:, 2]
    assert abs(values.mean() + 2.0) < Z * 0.5 / np.sqrt(len(values))
    assert_sd(values, 0.5)
    assert env.label == "do(x3=N(-2.0,0.5))"


def test_soft_intervention_scales_and_shifts_noise():
    base = paper_linear_config(max_episode_steps=None)
    ref = LinearBlockMDP(base, label="ref")
    soft = LinearBlockMDP(base, label="soft", noise_multipliers={"x1": 3.0},
                          noise_shift=[0.0, 0.0, 1.5])
    # same seed: the same standard-normal draws, scaled exactly
    (x0, _), (y0, _) = ref.reset(seed=9), soft.reset(seed=9)
    np.testing.assert_array_equal(x0, y0)
    d_ref, d_soft = ref.step(None)[0] - x0, soft.step(None)[0] - y0
    np.testing.assert_allclose(d_soft[0], 3.0 * d_ref[0], rtol=1e-12)
    # variance ratio and mean shift over many steps, different seeds
    xr, _, _, nr = rollout(ref, 3000, seed=1)
    xs, _, _, ns = rollout(soft, 3000, seed=2)
    e_ref, e_soft = nr[:, 0] - xr[:, 0], ns[:, 0] - xs[:, 0]
    log_ratio = np.log(np.var(e_soft, ddof=1) / np.var(e_ref, ddof=1))
    assert abs(log_ratio - np.log(9.0)) < Z * np.sqrt(2 / 2999 + 2 / 2999)
    shift = ns[:, 2] - xs[:, 2]
    assert abs(shift.mean() - 1.5) < Z * soft.noise_sd[2] / np.sqrt(len(shift))
    assert_sd(shift, soft.noise_sd[2])


def test_seeding_is_reproducible():
    env = paper_linear_family()["train_2"]
    a = rollout(env, 40, seed=123)
    b = rollout(env, 40, seed=123)
    c = rollout(env, 40, seed=124)
    np.testing.assert_array_equal(a[3], b[3])
    np.testing.assert_array_equal(a[2], b[2])
    assert not np.array_equal(a[3], c[3])


def test_controlled_system_with_edges_and_names():
    env = LinearBlockMDP(
        transition={("p", "p"): 0.9, ("p", "q"): -0.5}, state_names=("p", "q"),
        action_matrix=[[1.0], [0.0]], reward_weights={"q": 2.0}, reward_action_weights=[-1.0],
        noise_scale=0.0, max_episode_steps=20, label=("ctl", 1),
    )
    obs, info = env.reset(seed=0)
    nxt, r, _, _, info = env.step(np.array([0.5]))
    np.testing.assert_allclose(nxt, [0.9 * obs[0] + 0.5, -0.5 * obs[0]])
    assert r == pytest.approx(2.0 * obs[1] - 0.5)
    assert info == {"environment": ("ctl", 1), "step": 1}
    with pytest.raises(ValueError, match="action"):
        env.step(None)
    with pytest.raises(RuntimeError, match="reset"):
        LinearBlockMDP(transition=np.eye(2)).step(None)
    with pytest.raises(KeyError):
        LinearBlockMDP(transition={("a", "b"): 1.0}, state_names=("a", "c"))


def test_check_env_linear():
    strict_check_env(paper_linear_family()["train_1"])
    strict_check_env(paper_linear_test_env(3.0))
    strict_check_env(LinearBlockMDP(transition=0.5 * np.eye(2), action_dim=2,
                                    action_matrix=np.eye(2)))


# ----------------------------------------------------------------- spurious wrapper


def pendulum_clean_obs(env):
    theta, theta_dot = env.unwrapped.state
    return np.array([np.cos(theta), np.sin(theta), theta_dot], dtype=np.float32)


def test_spurious_dimension_is_factor_times_source_plus_noise():
    env = SpuriousCorrelationWrapper(gym.make("Pendulum-v1"), source_dim=-1, factor=2.0,
                                     noise_sd=0.01, include_env_id=True, env_id=1, n_env_ids=2)
    assert env.observation_space.shape == (6,)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    spurious, noise = [], []
    for _ in range(400):
        obs, *_ = env.step(rng.uniform(-2, 2, size=1).astype(np.float32))
        clean = pendulum_clean_obs(env)
        assert obs in env.observation_space
        spurious.append(obs[3] - np.float32(2.0 * clean[2]))
        noise.append(obs[:3] - clean)
        np.testing.assert_array_equal(obs[4:], [0.0, 1.0])
    np.testing.assert_array_equal(spurious, 0.0)  # no noise on the spurious copy
    noise = np.array(noise)
    assert abs(noise.mean()) < Z * 0.01 / np.sqrt(noise.size)
    for j in range(3):
        assert_sd(noise[:, j], 0.01)


def test_spurious_noise_and_bounds():
    inner = paper_linear_test_env(1.0)
    env = SpuriousCorrelationWrapper(inner, source_dim=2, factor=-3.0, spurious_noise_sd=0.2,
                                     include_env_id=True, env_id=4)
    assert env.state_names == ("x1", "x2", "x3", "x3*-3.0", "env_id")
    _, _, _, nxt = rollout(env, 2000, seed=1)
    extra = nxt[:, 3:]
    assert np.all(extra[:, 1] == 4.0)
    assert abs(extra[:, 0].mean() + 3.0) < Z * 0.2 / np.sqrt(len(extra))
    assert_sd(extra[:, 0], 0.2)
    box = SpuriousCorrelationWrapper(gym.make("Pendulum-v1"), source_dim=[0, 2],
                                     factor=-2.0).observation_space
    np.testing.assert_array_equal(box.low, [-1, -1, -8, -2, -16])
    np.testing.assert_array_equal(box.high, [1, 1, 8, 2, 16])
    noisy = SpuriousCorrelationWrapper(gym.make("Pendulum-v1"), source_dim=2, factor=1.0,
                                       noise_sd=0.1).observation_space
    assert np.all(np.isinf(noisy.high[:3])) and noisy.high[3] == 8.0
    with pytest.raises(IndexError):
        SpuriousCorrelationWrapper(inner, source_dim=3, factor=1.0)


def test_spurious_dimension_differs_across_environments():
    actions = np.random.default_rng(4).uniform(-2, 2, size=(30, 1)).astype(np.float32)
    trajectories = {}
    for i, factor in enumerate((1.0, 2.0, 3.0)):
        env = SpuriousCorrelationWrapper(gym.make("Pendulum-v1"), source_dim=-1, factor=factor,
                                         include_env_id=True, env_id=i, n_env_ids=3)
        obs = [env.reset(seed=7)[0]] + [env.step(a)[0] for a in actions]
        trajectories[factor] = np.array(obs)
    t1, t2, t3 = trajectories.values()
    np.testing.assert_array_equal(t1[:, :3], t2[:, :3])  # same latent trajectory
    np.testing.assert_allclose(t2[:, 3], 2 * t1[:, 3], rtol=1e-6)
    np.testing.assert_allclose(t3[:, 3], 3 * t1[:, 3], rtol=1e-6)
    assert not np.allclose(t1[:, 3], t2[:, 3])
    assert [tuple(t[0, 4:]) for t in (t1, t2, t3)] == [(1, 0, 0), (0, 1, 0), (0, 0, 1)]


def test_check_env_wrapped():
    pendulum = SpuriousCorrelationWrapper(gym.make("Pendulum-v1"), source_dim=-1, factor=2.0,
                                          noise_sd=0.01, include_env_id=True, env_id=0,
                                          n_env_ids=2, seed=3)
    strict_check_env(pendulum)
    strict_check_env(SpuriousCorrelationWrapper(paper_linear_family()["train_0"], source_dim=0,
                                                factor=1.5, noise_sd=0.1))


# ----------------------------------------------------------------- families


def trajectory(env, seed, actions):
    obs = [env.reset(seed=seed)[0]]
    for a in actions:
        obs.append(env.step(a)[0])
    return np.array(obs)


def test_pendulum_family_changes_gravity():
    envs = pendulum_family()
    assert sorted(envs) == ["g=10.0", "g=12.0", "g=8.0"]
    actions = np.random.default_rng(0).uniform(-2, 2, size=(20, 1)).astype(np.float32)
    runs = {label: trajectory(env, 5, actions) for label, env in envs.items()}
    np.testing.assert_array_equal(runs["g=8.0"][0], runs["g=12.0"][0])  # same start
    assert not np.allclose(runs["g=8.0"], runs["g=12.0"])
    assert not np.allclose(runs["g=8.0"], runs["g=10.0"])
    again = trajectory(pendulum_family((8.0,))["g=8.0"], 5, actions)
    np.testing.assert_array_equal(again, runs["g=8.0"])
    assert envs["g=12.0"].unwrapped.g == 12.0
    assert envs["g=8.0"].get_wrapper_attr("state_names")[2] == "theta_dot"
    with pytest.raises(ValueError, match="repeated"):
        pendulum_family((9.0, 9.0))


def test_cartpole_family_sets_and_derives_parameters():
    envs = cartpole_family(pole_lengths=(0.5, 1.0), masses=(0.1, 0.3))
    assert len(envs) == 4
    env = envs["length=1.0,masspole=0.3,masscart=1.0"].unwrapped
    assert (env.length, env.masspole, env.masscart) == (1.0, 0.3, 1.0)
    assert env.total_mass == pytest.approx(1.3)
    assert env.polemass_length == pytest.approx(0.3)
    # one step of the documented equations with the new parameters
    env.reset(seed=0)
    x, x_dot, theta, theta_dot = env.state
    obs, *_ = env.step(1)
    sin, cos = np.sin(theta), np.cos(theta)
    temp = (env.force_mag + 0.3 * theta_dot**2 * sin) / 1.3
    theta_acc = (env.gravity * sin - cos * temp) / (1.0 * (4 / 3 - 0.3 * cos**2 / 1.3))
    assert obs[3] == pytest.approx(theta_dot + env.tau * theta_acc, rel=1e-5)
    actions = [0, 1, 1, 0, 1, 0, 0, 1]
    short = trajectory(envs["length=0.5,masspole=0.1,masscart=1.0"], 1, actions)
    long = trajectory(envs["length=1.0,masspole=0.1,masscart=1.0"], 1, actions)
    assert not np.allclose(short, long)
    np.testing.assert_array_equal(short[0], long[0])


def test_mountain_car_family_changes_gravity():
    envs = mountain_car_family()
    assert [e.unwrapped.gravity for e in envs.values()] == [0.002, 0.0025, 0.003]
    actions = [2] * 10
    a, _, c = (trajectory(env, 0, actions) for env in envs.values())
    assert not np.allclose(a, c)


def test_linear_misa_rejects_the_pendulum_reward_model():
    """What docs/rl.md and pendulum_family say: the reward is quadratic in the angle."""
    import icp_rl
    from icp_rl.rl import collect_transitions
    from icp_rl.rl.envs import pendulum_family

    tables = {label: collect_transitions(env, None, 3000, seed=i, environment=label)
              for i, (label, env) in enumerate(pendulum_family().items())}
    result = icp_rl.select_causal_state(tables, alpha=0.05, on_rejected="skip")
    assert result.per_target["reward"].model_rejected and result.state_indices == ()
    assert "reward" in result.unresolved and not result.complete   # said, not silent
    assert result.model_irrelevance.rejected
