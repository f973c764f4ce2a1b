"""SAC variants of the paper's RL experiment: the IRM penalty against autograd, replay
environment indices, and short training runs of each agent (SB3 SAC underneath)."""

from __future__ import annotations

import numpy as np
import pytest

th = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
gym = pytest.importorskip("gymnasium")

from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from icp_rl.rl.agents import IRMSAC, MISASAC, LinearEncoder, irm_penalty  # noqa: E402
from icp_rl.rl.envs import SpuriousCorrelationWrapper  # noqa: E402


def test_irm_penalty_is_the_squared_gradient_of_the_dummy_scale():
    g = th.Generator().manual_seed(0)
    q, y = th.randn(40, 1, generator=g), th.randn(40, 1, generator=g)
    env = th.randint(0, 3, (40,), generator=g)
    ref = 0.0
    for e in range(3):
        w = th.ones((), requires_grad=True)
        rows = env == e
        (grad,) = th.autograd.grad(((w * q[rows] - y[rows]) ** 2).mean(), w)
        ref += float(grad) ** 2
    assert float(irm_penalty(q, y, env)) == pytest.approx(ref, rel=1e-5)


def vec_env():
    return DummyVecEnv([
        (lambda f=f, i=i: SpuriousCorrelationWrapper(
            gym.make("Pendulum-v1"), source_dim=-1, factor=f, include_env_id=True,
            env_id=i, n_env_ids=3, noise_sd=0.1, seed=i))
        for i, f in enumerate((1.0, 2.0))])


@pytest.mark.parametrize("cls", [IRMSAC, MISASAC])
def test_agents_train_and_use_both_environments(cls):
    th.set_num_threads(1)
    kw = dict(policy_kwargs=dict(net_arch=[16], features_extractor_class=LinearEncoder,
                                 features_extractor_kwargs=dict(features_dim=8)),
              learning_starts=40, batch_size=32, seed=0, verbose=0)
    model = cls("MlpPolicy", vec_env(), **kw)
    before = [p.detach().clone() for p in model.actor.features_extractor.parameters()]
    model.learn(120)
    env_idx = model.replay_buffer.last_env_indices
    assert set(np.unique(env_idx)) == {0, 1}
    after = list(model.actor.features_extractor.parameters())
    assert any(not th.equal(b, a) for b, a in zip(before, after))
    if cls is MISASAC:
        assert model.actor.features_extractor is model.critic.features_extractor
        assert model.heads.classifier[0].weight.grad is not None


class _Float64Observations(gym.ObservationWrapper):
    """Pendulum with a float64 Box, as dm_control tasks come through shimmy."""

    def __init__(self, env):
        super().__init__(env)
        space = env.observation_space
        self.observation_space = gym.spaces.Box(space.low.astype(np.float64),
                                                space.high.astype(np.float64),
                                                dtype=np.float64)

    def observation(self, observation):
        return np.asarray(observation, dtype=np.float64)


def test_misa_agent_trains_on_float64_observations():
    th.set_num_threads(1)
    venv = DummyVecEnv([
        (lambda f=f, i=i: SpuriousCorrelationWrapper(
            _Float64Observations(gym.make("Pendulum-v1")), source_dim=-1, factor=f,
            noise_sd=0.1, seed=i))
        for i, f in enumerate((1.0, 2.0))])
    assert venv.observation_space.dtype == np.float64
    kw = dict(policy_kwargs=dict(net_arch=[16], features_extractor_class=LinearEncoder,
                                 features_extractor_kwargs=dict(features_dim=8)),
              learning_starts=20, batch_size=16, seed=0, verbose=0)
    model = MISASAC("MlpPolicy", venv, **kw)
    model.learn(60)  # the auxiliary heads used to fail on float64 rows (dtype mismatch)
    assert model.heads.classifier[0].weight.grad is not None
