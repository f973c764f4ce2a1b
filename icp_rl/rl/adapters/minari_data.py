"""Transitions from a Minari dataset or its episodes (read by duck typing; no import)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from ..transitions import TransitionTable
from ._common import Chunks, accounting, require_attrs, rows2d, single_label, to_numpy

__all__ = ["from_minari", "is_minari_source"]

_EPISODE_ATTRS = ("observations", "actions", "rewards", "terminations", "truncations")


def _is_episode(obj: Any) -> bool:
    return all(hasattr(obj, a) for a in _EPISODE_ATTRS)


def is_minari_source(obj: Any) -> bool:
    """Whether ``obj`` is a Minari dataset (``iterate_episodes``), an ``EpisodeData`` or a
    list/tuple of them."""
    if hasattr(obj, "iterate_episodes") or _is_episode(obj):
        return True
    return isinstance(obj, (list, tuple)) and bool(obj) and all(_is_episode(e) for e in obj)


def from_minari(
    dataset_or_episodes: Any,
    *,
    environment: Any,
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    discrete_actions: bool | None = None,
    n_actions: int | None = None,
) -> TransitionTable:
    """Transitions from a Minari ``MinariDataset`` or from its ``EpisodeData`` objects.

    Each episode holds ``observations`` of shape ``(T + 1, ...)`` (the first is the reset
    observation), ``actions`` ``(T, ...)``, ``rewards``, ``terminations`` and
    ``truncations`` ``(T,)`` and an ``id``; its ``T`` steps are the transitions
    ``(observations[t], actions[t], rewards[t], observations[t + 1])``, all kept. The
    episode ``id`` becomes the episode id (episodes without one are numbered in order).
    Actions from a ``Discrete`` action space (the dataset's ``action_space``) are one-hot
    encoded, as are integer actions of shape ``(T,)`` (see
    [`from_arrays`][icp_rl.rl.from_arrays]). Dict observations are not supported.

    Parameters
    ----------
    dataset_or_episodes : MinariDataset, EpisodeData, or iterable of EpisodeData
        A dataset is read through ``iterate_episodes()``.
    environment : label
    state_names, action_names, discrete_actions, n_actions
        As in [`from_arrays`][icp_rl.rl.from_arrays].

    Returns
    -------
    TransitionTable
        ``accounting``: ``read`` (steps) and ``kept`` (equal).

    Examples
    --------
    >>> import numpy as np
    >>> from types import SimpleNamespace
    >>> ep = SimpleNamespace(id=7, observations=np.arange(4.0)[:, None],
    ...     actions=np.array([0, 1, 0]), rewards=np.ones(3),
    ...     terminations=np.array([False, False, True]), truncations=np.zeros(3, bool))
    >>> t = from_minari([ep], environment="expert")
    >>> t.next_observations[:, 0].tolist(), t.episode.tolist(), dict(t.accounting)
    ([1.0, 2.0, 3.0], [7, 7, 7], {'read': 3, 'kept': 3})
    """
    single_label(environment)
    src = dataset_or_episodes
    space = getattr(src, "action_space", None)
    if hasattr(src, "iterate_episodes"):
        episodes: Iterable[Any] = src.iterate_episodes()
    elif _is_episode(src):
        episodes = [src]
    elif isinstance(src, Iterable) and not isinstance(src, (str, bytes, Mapping)):
        episodes = src
    else:
        raise TypeError("dataset_or_episodes must be a MinariDataset, an EpisodeData or an "
                        f"iterable of EpisodeData, got {type(src).__name__}")
    chunks = Chunks()
    seen: dict[int, int] = {}
    read = 0
    for i, ep in enumerate(episodes):
        where = f"episode {i}"
        require_attrs(ep, _EPISODE_ATTRS, where, "a Minari EpisodeData")
        if isinstance(ep.observations, Mapping) or isinstance(ep.actions, Mapping):
            raise TypeError(f"{where} has dict observations or actions, which are not "
                            "supported; flatten them first")
        obs = to_numpy(ep.observations, f"{where} observations")
        rew = to_numpy(ep.rewards, f"{where} rewards").reshape(-1)
        steps = rew.shape[0]
        if obs.ndim == 0 or obs.shape[0] != steps + 1:
            raise ValueError(f"{where} has {obs.shape[0] if obs.ndim else 0} observations for "
                             f"{steps} rewards; Minari episodes hold T + 1 observations")
        act = to_numpy(ep.actions, f"{where} actions")
        flags = {k: to_numpy(getattr(ep, k), f"{where} {k}").reshape(-1).astype(bool)
                 for k in ("terminations", "truncations")}
        for name, arr in [("actions", act), *flags.items()]:
            if arr.ndim == 0 or arr.shape[0] != steps:
                raise ValueError(f"{where} has {arr.shape[0] if arr.ndim else 0} {name} for "
                                 f"{steps} rewards")
        raw_id = getattr(ep, "id", None)
        ep_id = i if raw_id is None else int(raw_id)
        if ep_id in seen:
            raise ValueError(f"episode id {ep_id} occurs twice (episodes {seen[ep_id]} and {i}); "
                             "convert the datasets separately and concatenate the tables")
        seen[ep_id] = i
        read += steps
        chunks.add(obs[:-1], rows2d(act) if act.ndim > 1 else act, rew, obs[1:],
                   flags["terminations"], flags["truncations"],
                   np.full(steps, ep_id, dtype=np.int64))
    if not seen:
        raise ValueError("dataset_or_episodes holds no episodes")
    names = {"observations": "episode observations", "actions": "episode actions",
             "rewards": "episode rewards", "next_observations": "episode observations"}
    return chunks.build(environment=environment, counts=accounting(read, read), names=names,
                        state_names=state_names, action_names=action_names,
                        discrete_actions=discrete_actions, n_actions=n_actions,
                        action_space=space)
