"""Soft Actor-Critic variants of the paper's RL experiment (Sec. 6.4, App. C.2), built on
Stable-Baselines3's SAC (not a new SAC).

* ``EnvIndexReplayBuffer``: SB3's replay buffer that also returns, for each sampled
  transition, the index of the vectorised environment it came from (training
  environments are the sub-environments of one ``DummyVecEnv``).
* ``LinearEncoder``: the paper's encoder, one linear layer to a 50-d representation,
  used as the features extractor of every agent so that the networks have the same sizes.
* ``IRMSAC``: SAC whose critic loss adds the IRMv1 penalty (Arjovsky et al. 2019)
  over the training environments: for each environment ``e`` and critic, the squared
  gradient with respect to a dummy scale ``w`` (at ``w = 1``) of the environment's mean
  squared TD error ``mean((w Q - y)^2)``, i.e. ``(mean(2 (Q - y) Q))^2``.
* ``MISASAC``: SAC with an encoder shared by actor and critic, trained (besides the
  actor loss, as SB3 does with a shared features extractor) by the MISA auxiliary losses
  of Algorithm 2 on replay batches: ``J_D`` (a decoder predicts the next observation from
  ``f_s(z, a)`` and the environment-specific ``f_eta^e(psi_e(x), a)``), ``alpha_R J_R``
  (reward from ``(z, a, z')``), an L1 penalty on ``z`` and ``-alpha_C H(C(z))`` against
  an environment classifier ``C`` trained by cross-entropy.

Needs ``torch`` and ``stable-baselines3`` (``pip install icp_rl[rl,neural] stable-baselines3``).
The SAC update of ``IRMSAC`` follows ``stable_baselines3.SAC.train`` (MIT licence).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.utils import polyak_update
from torch import nn

__all__ = ["EnvIndexReplayBuffer", "LinearEncoder", "IRMSAC", "MISASAC", "irm_penalty"]


class EnvIndexReplayBuffer(ReplayBuffer):
    """A ``ReplayBuffer`` whose last sample's environment indices are kept in
    ``last_env_indices`` (one per row, the sub-environment of the vectorised env)."""

    last_env_indices: np.ndarray | None = None

    def _get_samples(self, batch_inds: np.ndarray, env: Any = None) -> ReplayBufferSamples:
        if self.optimize_memory_usage:
            raise ValueError("EnvIndexReplayBuffer needs optimize_memory_usage=False")
        # the global numpy RNG, as SB3 samples (seeded by SAC(seed=...))
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))  # noqa: NPY002
        self.last_env_indices = env_indices
        data = (
            self._normalize_obs(self.observations[batch_inds, env_indices, :], env),
            self.actions[batch_inds, env_indices, :],
            self._normalize_obs(self.next_observations[batch_inds, env_indices, :], env),
            (self.dones[batch_inds, env_indices]
             * (1 - self.timeouts[batch_inds, env_indices])).reshape(-1, 1),
            self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env),
        )
        return ReplayBufferSamples(*tuple(map(self.to_torch, data)))


class LinearEncoder(BaseFeaturesExtractor):
    """``x -> W x + b`` to ``features_dim`` (the paper: 50) dimensions."""

    def __init__(self, observation_space: gym.spaces.Box, features_dim: int = 50) -> None:
        super().__init__(observation_space, features_dim)
        self.linear = nn.Linear(int(np.prod(observation_space.shape)), features_dim)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.linear(observations.flatten(1))


def irm_penalty(q: th.Tensor, target: th.Tensor, env_indices: th.Tensor) -> th.Tensor:
    """Sum over environments of ``(d/dw mean((w q - target)^2) at w = 1)^2``.

    Examples
    --------
    >>> q = th.tensor([[1.0], [2.0]]); y = th.tensor([[0.0], [2.0]])
    >>> float(irm_penalty(q, y, th.tensor([0, 1])))   # env 0: (2*1*1)^2, env 1: 0
    4.0
    """
    total = q.new_zeros(())
    for e in th.unique(env_indices):
        rows = env_indices == e
        grad_w = (2 * (q[rows] - target[rows]) * q[rows]).mean()
        total = total + grad_w ** 2
    return total


class IRMSAC(SAC):
    """SB3 SAC with the IRMv1 penalty ``irm_weight * irm_penalty`` added to the critic loss
    (computed per critic over the environments of each replay batch)."""

    def __init__(self, *args: Any, irm_weight: float = 1e-3, **kwargs: Any) -> None:
        kwargs.setdefault("replay_buffer_class", EnvIndexReplayBuffer)
        self.irm_weight = float(irm_weight)
        super().__init__(*args, **kwargs)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers += [self.ent_coef_optimizer]
        self._update_learning_rate(optimizers)
        critic_losses, penalties = [], []
        for gradient_step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            env_idx = th.as_tensor(self.replay_buffer.last_env_indices, device=self.device)
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
                ent_coef_loss = -(self.log_ent_coef
                                  * (log_prob + self.target_entropy).detach()).mean()
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.backward()
                self.ent_coef_optimizer.step()
            else:
                ent_coef = self.ent_coef_tensor
            with th.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
                next_q = th.cat(self.critic_target(data.next_observations, next_actions), dim=1)
                next_q, _ = th.min(next_q, dim=1, keepdim=True)
                next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1)
                target_q = data.rewards + (1 - data.dones) * self.gamma * next_q
            current_q = self.critic(data.observations, data.actions)
            td = 0.5 * sum(F.mse_loss(q, target_q) for q in current_q)
            penalty = sum(irm_penalty(q, target_q, env_idx) for q in current_q)
            critic_loss = td + self.irm_weight * penalty
            critic_losses.append(float(td.detach()))
            penalties.append(float(penalty.detach()))
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()
            q_pi = th.cat(self.critic(data.observations, actions_pi), dim=1)
            min_q_pi, _ = th.min(q_pi, dim=1, keepdim=True)
            actor_loss = (ent_coef * log_prob - min_q_pi).mean()
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            if gradient_step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(),
                              self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        self._n_updates += gradient_steps
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        self.logger.record("train/irm_penalty", np.mean(penalties))


def _mlp(inp: int, hidden: tuple[int, ...], out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(inp, h), nn.ReLU()]
        inp = h
    layers.append(nn.Linear(inp, out))
    return nn.Sequential(*layers)


class _MISAHeads(nn.Module):
    def __init__(self, obs_dim: int, action_dim: int, z_dim: int, h_dim: int,
                 n_envs: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.f_s = _mlp(z_dim + action_dim, hidden, z_dim)
        self.psi = nn.ModuleList(nn.Linear(obs_dim, h_dim) for _ in range(n_envs))
        self.f_eta = nn.ModuleList(_mlp(h_dim + action_dim, hidden, h_dim)
                                   for _ in range(n_envs))
        self.decoder = _mlp(z_dim + h_dim, hidden, obs_dim)
        self.reward = _mlp(2 * z_dim + action_dim, hidden, 1)
        self.classifier = _mlp(z_dim, hidden, n_envs)


class MISASAC(SAC):
    """SB3 SAC with a shared encoder trained by the MISA auxiliary losses.

    Parameters
    ----------
    policy, env, *args, **kwargs
        As for ``stable_baselines3.SAC`` (``share_features_extractor`` is forced on).
    aux_hidden : tuple of int
        Hidden layers of ``f_s``, ``f_eta^e``, decoder, reward model and classifier (the
        paper: two layers of 200).
    h_dim : int
        Size of the environment-specific latent ``psi_e(x)``.
    alpha_R, alpha_C, l1_weight : float
        Weights of ``J_R``, of the classifier entropy and of the L1 penalty on ``z``
        (the paper: 1e-5).
    aux_lr : float
        Adam learning rate of the auxiliary step (encoder and heads; classifier too).
    """

    def __init__(self, policy: Any, env: Any, *args: Any, aux_hidden: tuple[int, ...] = (64, 64),
                 h_dim: int = 8, alpha_R: float = 1.0, alpha_C: float = 0.1,
                 l1_weight: float = 1e-5, aux_lr: float = 3e-4, **kwargs: Any) -> None:
        kwargs.setdefault("replay_buffer_class", EnvIndexReplayBuffer)
        pk = dict(kwargs.pop("policy_kwargs", None) or {})
        pk["share_features_extractor"] = True
        kwargs["policy_kwargs"] = pk
        self.aux_hidden, self.h_dim = tuple(aux_hidden), int(h_dim)
        self.alpha_R, self.alpha_C = float(alpha_R), float(alpha_C)
        self.l1_weight, self.aux_lr = float(l1_weight), float(aux_lr)
        super().__init__(policy, env, *args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        obs_dim = int(np.prod(self.observation_space.shape))
        act_dim = int(np.prod(self.action_space.shape))
        encoder = self.actor.features_extractor
        self.heads = _MISAHeads(obs_dim, act_dim, encoder.features_dim, self.h_dim,
                                self.n_envs, self.aux_hidden).to(self.device)
        shared = list(encoder.parameters()) + [
            p for name, p in self.heads.named_parameters() if not name.startswith("classifier")]
        self.aux_optimizer = th.optim.Adam(shared, lr=self.aux_lr)
        self.classifier_optimizer = th.optim.Adam(self.heads.classifier.parameters(),
                                                  lr=self.aux_lr)

    def _aux_step(self, batch_size: int) -> dict[str, float]:
        data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
        env_idx = th.as_tensor(self.replay_buffer.last_env_indices, device=self.device)
        heads, encoder = self.heads, self.actor.features_extractor
        # the replay buffer keeps the observation space's dtype (float64 for dm_control
        # through shimmy); SB3 casts to float32 in preprocess_obs, these heads read raw rows
        x, x2 = data.observations.float(), data.next_observations.float()
        a, r = data.actions, data.rewards
        z, z2 = encoder(x), encoder(x2)
        h_pred = th.zeros(len(x), self.h_dim, device=self.device)
        for e in th.unique(env_idx).tolist():
            rows = env_idx == e
            h = heads.psi[e](x[rows])
            h_pred[rows] = heads.f_eta[e](th.cat([h, a[rows]], dim=1))
        z_pred = heads.f_s(th.cat([z, a], dim=1))
        j_d = F.mse_loss(heads.decoder(th.cat([z_pred, h_pred], dim=1)), x2)
        j_r = F.mse_loss(heads.reward(th.cat([z, a, z2], dim=1)), r)
        logp = F.log_softmax(heads.classifier(z), dim=1)
        entropy = -(logp.exp() * logp).sum(1).mean()
        l1 = z.abs().mean()
        loss = j_d + self.alpha_R * j_r + self.l1_weight * l1 - self.alpha_C * entropy
        self.aux_optimizer.zero_grad()
        loss.backward()
        self.aux_optimizer.step()
        ce = F.cross_entropy(heads.classifier(z.detach()), env_idx)
        self.classifier_optimizer.zero_grad()
        ce.backward()
        self.classifier_optimizer.step()
        return {"j_d": float(j_d.detach()), "j_r": float(j_r.detach()),
                "entropy": float(entropy.detach()),
                "classifier": float(ce.detach())}

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        super().train(gradient_steps, batch_size)
        logs = [self._aux_step(batch_size) for _ in range(gradient_steps)]
        for key in logs[0]:
            self.logger.record(f"misa/{key}", np.mean([d[key] for d in logs]))
