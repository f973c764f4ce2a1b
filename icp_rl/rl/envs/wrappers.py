"""Observation wrappers that add spurious, environment-specific dimensions.

[`SpuriousCorrelationWrapper`][icp_rl.rl.envs.SpuriousCorrelationWrapper] builds the
relaxed block MDP of the paper's reinforcement learning experiment (Section 6.4 and Appendix C.2):
the observation is the true state plus Gaussian noise, followed by ``factor * state[source_dim]``
with an environment-specific ``factor`` (1x and 2x for training, 3x for testing in the paper) and
optionally an environment id. The spurious copy is taken from the noise-free state, so within one
environment it predicts better than the noisy causal dimension, while its relation to the state
changes across environments.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["SpuriousCorrelationWrapper"]


def _inner_state_names(env: gym.Env, n: int) -> tuple[str, ...] | None:
    try:
        names = env.get_wrapper_attr("state_names")
    except AttributeError:
        return None
    if names is None or len(names) != n:
        return None
    return tuple(str(name) for name in names)


class SpuriousCorrelationWrapper(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Append ``factor * obs[source_dim]`` (and an environment id) to a Box observation.

    Parameters
    ----------
    env : gymnasium.Env
        Environment with a 1-d ``Box`` observation space.
    source_dim : int or sequence of int
        Dimension(s) of the original observation to copy (negative indices allowed; the paper
        uses the last one).
    factor : float
        Environment-specific multiplier of the spurious copy.
    include_env_id : bool
        Append an environment id: one-hot of length ``n_env_ids`` when ``n_env_ids`` is given,
        else the scalar ``env_id``.
    env_id : int, optional
        Required when ``include_env_id``.
    n_env_ids : int, optional
        Number of environments of the family, for the one-hot id.
    noise_sd : float
        Sd of the Gaussian noise added to the original dimensions (the paper: ``N(0, 0.01)``).
    spurious_noise_sd : float
        Sd of the Gaussian noise added to the spurious copy (default none, as in the paper).
    seed : int, optional
        Seed of the wrapper's noise generator; ``reset(seed=s)`` reseeds it from ``s``.

    Attributes
    ----------
    state_names : tuple of str
        Inner names (``state_names`` of the wrapped env, else ``obs0..``), then
        ``"<name>*<factor>"`` per spurious copy, then ``"env_id"`` or ``"env_id=<i>"``.
    spurious_dims, env_id_dims : tuple of int
        Positions of the added dimensions in the new observation.

    Examples
    --------
    >>> import gymnasium as gym
    >>> env = SpuriousCorrelationWrapper(gym.make("Pendulum-v1"), source_dim=-1, factor=2.0,
    ...                                  include_env_id=True, env_id=1, n_env_ids=2)
    >>> obs, _ = env.reset(seed=0)
    >>> obs.shape, bool(obs[3] == 2 * obs[2]), obs[4:].tolist()
    ((6,), True, [0.0, 1.0])
    >>> env.state_names
    ('obs0', 'obs1', 'obs2', 'obs2*2.0', 'env_id=0', 'env_id=1')
    """

    def __init__(
        self,
        env: gym.Env,
        *,
        source_dim: int | Sequence[int],
        factor: float,
        include_env_id: bool = False,
        env_id: int | None = None,
        n_env_ids: int | None = None,
        noise_sd: float = 0.0,
        spurious_noise_sd: float = 0.0,
        seed: int | None = None,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, source_dim=source_dim, factor=factor, include_env_id=include_env_id,
            env_id=env_id, n_env_ids=n_env_ids, noise_sd=noise_sd,
            spurious_noise_sd=spurious_noise_sd, seed=seed,
        )
        gym.ObservationWrapper.__init__(self, env)
        space = env.observation_space
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise TypeError(f"need a 1-d Box observation space, got {space}")
        n = space.shape[0]
        dims = [source_dim] if np.ndim(source_dim) == 0 else list(source_dim)  # type: ignore[arg-type]
        if not dims or any(not -n <= int(d) < n for d in dims):
            raise IndexError(f"source_dim {source_dim!r} out of range for {n} dimensions")
        self.source_dims = tuple(int(d) % n for d in dims)
        self.factor = float(factor)
        for name, sd in (("noise_sd", noise_sd), ("spurious_noise_sd", spurious_noise_sd)):
            if not (np.isfinite(sd) and sd >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {sd}")
        if not np.isfinite(self.factor):
            raise ValueError(f"factor must be finite, got {factor}")
        self.noise_sd, self.spurious_noise_sd = float(noise_sd), float(spurious_noise_sd)
        self.include_env_id, self.env_id, self.n_env_ids = include_env_id, env_id, n_env_ids
        if include_env_id:
            if env_id is None:
                raise ValueError("include_env_id needs env_id")
            if n_env_ids is not None and not 0 <= env_id < n_env_ids:
                raise ValueError(f"env_id must lie in [0, {n_env_ids}), got {env_id}")
        self._id_part = self._env_id_part()
        self._rng = np.random.default_rng(seed)
        floating = np.issubdtype(space.dtype, np.floating)
        self._dtype = space.dtype if floating else np.dtype(np.float64)
        self.observation_space = self._make_space(space)
        k = len(self.source_dims)
        self.spurious_dims = tuple(range(n, n + k))
        self.env_id_dims = tuple(range(n + k, n + k + len(self._id_part)))
        inner = _inner_state_names(env, n) or tuple(f"obs{i}" for i in range(n))
        spurious = tuple(f"{inner[d]}*{self.factor}" for d in self.source_dims)
        if not include_env_id:
            ids: tuple[str, ...] = ()
        elif n_env_ids is None:
            ids = ("env_id",)
        else:
            ids = tuple(f"env_id={i}" for i in range(n_env_ids))
        self.state_names = inner + spurious + ids

    def _env_id_part(self) -> np.ndarray:
        if not self.include_env_id:
            return np.zeros(0)
        if self.n_env_ids is None:
            return np.array([float(self.env_id)])  # type: ignore[arg-type]
        return np.eye(self.n_env_ids)[self.env_id]

    def _make_space(self, space: spaces.Box) -> spaces.Box:
        low, high = space.low.astype(np.float64), space.high.astype(np.float64)
        if self.noise_sd > 0:
            low, high = np.full_like(low, -np.inf), np.full_like(high, np.inf)
        src_low, src_high = space.low[list(self.source_dims)], space.high[list(self.source_dims)]
        if self.spurious_noise_sd > 0:
            s_low, s_high = np.full(len(src_low), -np.inf), np.full(len(src_low), np.inf)
        elif self.factor == 0:
            s_low = s_high = np.zeros(len(src_low))
        else:
            ends = np.stack([self.factor * src_low, self.factor * src_high]).astype(np.float64)
            s_low, s_high = ends.min(axis=0), ends.max(axis=0)
        new_low = np.concatenate([low, s_low, self._id_part])
        new_high = np.concatenate([high, s_high, self._id_part])
        if self.include_env_id and self.n_env_ids is not None:
            new_low[len(new_low) - self.n_env_ids :] = 0.0
            new_high[len(new_high) - self.n_env_ids :] = 1.0
        dtype = self._dtype
        return spaces.Box(new_low.astype(dtype), new_high.astype(dtype), dtype=dtype)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the inner env; a ``seed`` also reseeds the wrapper's noise."""
        if seed is not None:
            self._rng = np.random.default_rng([int(seed), 0x5EED])
        return super().reset(seed=seed, options=options)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        """The noisy original dimensions, the spurious copies, then the env id."""
        obs = np.asarray(observation, dtype=np.float64)
        spurious = self.factor * obs[list(self.source_dims)]
        if self.spurious_noise_sd > 0:
            spurious = spurious + self.spurious_noise_sd * self._rng.standard_normal(len(spurious))
        if self.noise_sd > 0:
            obs = obs + self.noise_sd * self._rng.standard_normal(obs.shape)
        return np.concatenate([obs, spurious, self._id_part]).astype(self._dtype)
