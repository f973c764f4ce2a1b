"""Collect transitions by running a policy in a gymnasium ``Env`` or ``VectorEnv``."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..transitions import TransitionTable
from ._common import Chunks, accounting, single_label

__all__ = ["collect_transitions", "is_gym_env"]

Policy = Callable[[Any], Any]


def _gymnasium() -> Any:
    try:
        import gymnasium
    except ImportError as exc:  # pragma: no cover - gymnasium is installed in the dev env
        raise ImportError(
            "collect_transitions needs gymnasium, an optional extra: pip install icp_rl[rl]"
        ) from exc
    return gymnasium


def is_gym_env(obj: Any) -> bool:
    """Whether ``obj`` looks like a gymnasium ``Env`` or ``VectorEnv``."""
    return all(hasattr(obj, a) for a in ("step", "reset", "action_space", "observation_space"))


def _is_vector(env: Any) -> bool:
    gym = _gymnasium()
    vector_env = getattr(getattr(gym, "vector", None), "VectorEnv", None)
    if vector_env is not None and isinstance(env, vector_env):
        return True
    return hasattr(env, "num_envs") and hasattr(env, "single_action_space")


def _flattener(space: Any) -> Callable[[Any], np.ndarray]:
    """Value -> 1-D float array: Box reshaped, other spaces via ``spaces.flatten`` (one-hot
    for Discrete and MultiDiscrete, concatenation for Dict and Tuple)."""
    spaces = _gymnasium().spaces
    if isinstance(space, spaces.Box):
        return lambda x: np.asarray(x, dtype=np.float64).reshape(-1)
    return lambda x: np.asarray(spaces.flatten(space, x), dtype=np.float64).reshape(-1)


def _autoreset_mode(env: Any) -> str:
    vector = _gymnasium().vector
    modes = getattr(vector, "AutoresetMode", None)
    if modes is None:  # gymnasium < 1.0 resets in the same step ("final_observation")
        return "same_step"
    mode = (getattr(env, "metadata", None) or {}).get("autoreset_mode")
    mode = getattr(env, "autoreset_mode", None) if mode is None else mode
    mode = modes.NEXT_STEP if mode is None else modes(mode)
    return {modes.NEXT_STEP: "next_step", modes.SAME_STEP: "same_step",
            modes.DISABLED: "disabled"}[mode]


def collect_transitions(
    env: Any,
    policy: Policy | None,
    n_steps: int,
    *,
    seed: int | None,
    environment: Any,
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
) -> TransitionTable:
    """Run ``policy`` for ``n_steps`` calls of ``env.step`` and tabulate the transitions.

    Observations and actions are flattened with their space: ``Box`` values are reshaped,
    ``Discrete`` (and ``MultiDiscrete``) values are one-hot encoded, ``Dict`` / ``Tuple``
    values concatenated (``gymnasium.spaces.flatten``). Episodes get distinct ids, numbered
    in the order they start. ``env`` is reset with ``seed`` at the start, and the action
    space is seeded with it, so a run is reproducible; later resets are unseeded.

    For a ``VectorEnv`` (e.g. ``gymnasium.vector.SyncVectorEnv``) the sub-environments are
    parallel copies of one environment: all rows get the same ``environment`` label, and
    the table lists sub-environment 0's transitions in order, then sub-environment 1's,
    and so on. Autoreset modes (gymnasium 1.x):

    * ``NEXT_STEP`` (the default): the step after an episode ends only resets that
      sub-environment (its action is ignored); it is not a transition, and is dropped and
      counted as ``dropped_autoreset``.
    * ``SAME_STEP``: the final observation is taken from ``info["final_obs"]``.
    * ``DISABLED``: finished sub-environments are reset with ``options={"reset_mask": ...}``.

    Parameters
    ----------
    env : gymnasium.Env or gymnasium.vector.VectorEnv
    policy : callable or None
        ``policy(obs) -> action`` (for a vector env: batched observations to batched
        actions); None samples ``env.action_space`` (seeded).
    n_steps : int
        Number of ``env.step`` calls (a vector env makes ``num_envs`` steps per call).
    seed : int or None
    environment : label
        The ICP environment label of every transition.
    state_names, action_names : sequence of str, optional
        Default state names: the environment's own ``state_names`` attribute (on the env,
        any wrapper or the unwrapped env, as set by the environment families and
        [`SpuriousCorrelationWrapper`][icp_rl.rl.envs.SpuriousCorrelationWrapper])
        when it has one name per observation dimension, else ``x1, x2, ...``.

    Returns
    -------
    TransitionTable
        ``accounting``: ``read`` (sub-environment steps: ``n_steps * num_envs``), ``kept``
        and, for vector envs, ``dropped_autoreset``.

    Examples
    --------
    >>> import gymnasium as gym
    >>> t = collect_transitions(gym.make("CartPole-v1"), None, 50, seed=0, environment="g=9.8")
    >>> t.state_dim, t.action_dim, dict(t.accounting)
    (4, 2, {'read': 50, 'kept': 50})
    """
    gym = _gymnasium()
    single_label(environment)
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")
    if policy is not None and not callable(policy):
        raise TypeError(f"policy must be a callable obs -> action or None, got "
                        f"{type(policy).__name__}")
    if not is_gym_env(env):
        raise TypeError(f"env must be a gymnasium Env or VectorEnv, got {type(env).__name__}")
    chunks = Chunks()
    if _is_vector(env):
        dropped = _collect_vector(gym, env, policy, int(n_steps), seed, chunks)
        m = int(env.num_envs)
        kept = sum(c.shape[0] for c in chunks.obs)
        counts = accounting(n_steps * m, kept, autoreset=dropped)
    else:
        _collect_single(env, policy, int(n_steps), seed, chunks)
        counts = accounting(n_steps, n_steps)
    if state_names is None:
        state_names = _env_state_names(gym, env)
    return chunks.build(environment=environment, counts=counts, state_names=state_names,
                        action_names=action_names, discrete_actions=False)


def _env_state_names(gym: Any, env: Any) -> tuple[str, ...] | None:
    """The ``state_names`` an environment (or a wrapper of it) declares, if they fit."""
    try:
        if _is_vector(env):
            names = env.get_attr("state_names")[0]
            space = env.single_observation_space
        else:
            names = env.get_wrapper_attr("state_names")
            space = env.observation_space
        dim = gym.spaces.flatdim(space)
    except (AttributeError, IndexError, TypeError, ValueError, NotImplementedError):
        return None
    if isinstance(names, str) or not hasattr(names, "__len__") or len(names) != dim:
        return None
    return tuple(str(n) for n in names)


def _collect_single(env: Any, policy: Policy | None, n_steps: int, seed: int | None,
                    chunks: Chunks) -> None:
    fo, fa = _flattener(env.observation_space), _flattener(env.action_space)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    rows: list[tuple] = []
    ep = 0
    for _ in range(n_steps):
        action = env.action_space.sample() if policy is None else policy(obs)
        nxt, reward, terminated, truncated, _ = env.step(action)
        rows.append((fo(obs), fa(action), float(reward), fo(nxt), bool(terminated),
                     bool(truncated), ep))
        if terminated or truncated:
            obs, _ = env.reset()
            ep += 1
        else:
            obs = nxt
    _add_rows(chunks, rows)


def _add_rows(chunks: Chunks, rows: list[tuple]) -> None:
    o, a, r, x, te, tr, ep = zip(*rows)
    chunks.add(np.stack(o), np.stack(a), np.array(r), np.stack(x), np.array(te),
               np.array(tr), np.array(ep, dtype=np.int64))


def _collect_vector(gym: Any, env: Any, policy: Policy | None, n_steps: int,
                    seed: int | None, chunks: Chunks) -> int:
    iterate = gym.vector.utils.iterate
    m = int(env.num_envs)
    fo, fa = _flattener(env.single_observation_space), _flattener(env.single_action_space)
    mode = _autoreset_mode(env)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    ep = np.arange(m)
    next_id = m
    pending = np.zeros(m, dtype=bool)
    rows: list[list[tuple]] = [[] for _ in range(m)]
    dropped = 0
    for _ in range(n_steps):
        action = env.action_space.sample() if policy is None else policy(obs)
        nxt, reward, terminated, truncated, info = env.step(action)
        terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
        done = terminated | truncated
        final = info.get("final_obs", info.get("final_observation")) if done.any() else None
        olds, acts, news = (list(iterate(sp, v)) for sp, v in [
            (env.observation_space, obs), (env.action_space, action),
            (env.observation_space, nxt)])
        for i in range(m):
            if mode == "next_step" and pending[i]:
                dropped += 1  # a reset step: no transition; a new episode starts here
                ep[i], next_id = next_id, next_id + 1
                continue
            succ = final[i] if mode == "same_step" and done[i] else news[i]
            rows[i].append((fo(olds[i]), fa(acts[i]), float(reward[i]), fo(succ),
                            bool(terminated[i]), bool(truncated[i]), int(ep[i])))
            if done[i] and mode != "next_step":
                ep[i], next_id = next_id, next_id + 1
        if mode == "next_step":
            pending = done
        if mode == "disabled" and done.any():
            nxt, _ = env.reset(options={"reset_mask": done})
        obs = nxt
    for stream in rows:
        if stream:
            _add_rows(chunks, stream)
    return dropped
