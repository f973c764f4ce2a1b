"""Transitions from a d3rlpy ``MDPDataset`` / ``ReplayBuffer`` (read by duck typing; no import).

d3rlpy (2.x) keeps a dataset as ``dataset.episodes``, each an ``Episode`` with
``observations`` (T, ...), ``actions`` (T, ...), ``rewards`` (T, 1) and one ``terminated``
flag (True when the episode ended by termination, False for a timeout), and describes the
action space in ``dataset.dataset_info`` (``action_space``: ``ActionSpace.CONTINUOUS`` or
``DISCRETE``; ``action_size``: the number of discrete actions).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from ..transitions import TransitionTable
from ._common import require_attrs, single_label, to_numpy
from .arrays import from_arrays

__all__ = ["from_d3rlpy", "is_d3rlpy_source"]

_EPISODE_ATTRS = ("observations", "actions", "rewards", "terminated")


def _is_episode(obj: Any) -> bool:
    return all(hasattr(obj, a) for a in _EPISODE_ATTRS)


def is_d3rlpy_source(obj: Any) -> bool:
    """Whether ``obj`` looks like a d3rlpy dataset (``episodes`` of d3rlpy Episodes)."""
    if _is_episode(obj):
        return True
    episodes = getattr(obj, "episodes", None)
    if episodes is None or isinstance(obj, Mapping):
        return False
    try:
        first = next(iter(episodes), None)
    except TypeError:
        return False
    return (first is None and hasattr(obj, "dataset_info")) or _is_episode(first)


def _discrete(dataset: Any) -> tuple[bool | None, int | None]:
    info = getattr(dataset, "dataset_info", None)
    space = getattr(info, "action_space", None)
    if space is None:
        return None, None
    name = getattr(space, "name", str(space)).upper()
    if name.endswith("DISCRETE"):
        size = getattr(info, "action_size", None)
        return True, None if size is None else int(size)
    if name.endswith("CONTINUOUS"):
        return False, None
    return None, None


def from_d3rlpy(
    dataset: Any,
    *,
    environment: Any,
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    discrete_actions: bool | None = None,
    n_actions: int | None = None,
) -> TransitionTable:
    """Transitions from a d3rlpy ``MDPDataset`` (or ``ReplayBuffer``, or its episodes).

    A d3rlpy episode of T steps stores T observations, not the observation after the last
    step. So step t < T - 1 becomes the transition ``(observations[t], actions[t],
    rewards[t], observations[t + 1])``, and each episode's last step, which has no
    recorded successor, is dropped and counted as ``dropped_no_successor`` (d3rlpy itself
    samples it, for a terminated episode, with a zero next observation). The kept
    transitions are therefore not terminal; ``episode`` numbers the episodes in order.
    Discrete actions (``dataset_info.action_space`` is ``DISCRETE``, with
    ``action_size`` actions) are one-hot encoded; tuple observations are not supported.

    Parameters
    ----------
    dataset : d3rlpy MDPDataset, ReplayBuffer, Episode, or iterable of Episodes
    environment : label
        The ICP environment the dataset was collected in.
    state_names, action_names, discrete_actions, n_actions
        As in [`from_arrays`][icp_rl.rl.from_arrays];
        ``discrete_actions`` and ``n_actions`` default to the dataset's ``dataset_info``.

    Returns
    -------
    TransitionTable
        ``accounting``: ``read`` (steps), ``kept`` and ``dropped_no_successor`` (one per
        episode).

    Examples
    --------
    >>> import numpy as np
    >>> from types import SimpleNamespace
    >>> ep = SimpleNamespace(observations=np.arange(4.0)[:, None], actions=np.zeros((4, 1)),
    ...                      rewards=np.ones((4, 1)), terminated=True)
    >>> t = from_d3rlpy(SimpleNamespace(episodes=[ep]), environment="expert")
    >>> t.next_observations[:, 0].tolist(), dict(t.accounting)
    ([1.0, 2.0, 3.0], {'read': 4, 'kept': 3, 'dropped_no_successor': 1})
    """
    single_label(environment)
    if _is_episode(dataset):
        episodes: Iterable[Any] = [dataset]
    elif getattr(dataset, "episodes", None) is not None and not isinstance(dataset, Mapping):
        episodes = dataset.episodes
    elif isinstance(dataset, Iterable) and not isinstance(dataset, (str, bytes, Mapping)):
        episodes = dataset
    else:
        raise TypeError("dataset must be a d3rlpy MDPDataset / ReplayBuffer (with .episodes), "
                        f"an Episode or an iterable of Episodes, got {type(dataset).__name__}")
    if discrete_actions is None and n_actions is None:
        discrete_actions, n_actions = _discrete(dataset)
    obs, act, rew, eps, ends = [], [], [], [], []
    for i, ep in enumerate(episodes):
        where = f"episode {i}"
        require_attrs(ep, _EPISODE_ATTRS, where, "a d3rlpy Episode")
        if isinstance(ep.observations, (list, tuple, Mapping)):
            raise TypeError(f"{where} has tuple (or dict) observations, which are not "
                            "supported; flatten them into one array first")
        o = to_numpy(ep.observations, f"{where} observations")
        r = to_numpy(ep.rewards, f"{where} rewards").reshape(-1)
        a = to_numpy(ep.actions, f"{where} actions")
        steps = r.shape[0]
        for name, arr in (("observations", o), ("actions", a)):
            if arr.ndim == 0 or arr.shape[0] != steps:
                raise ValueError(f"{where} has {arr.shape[0] if arr.ndim else 0} {name} for "
                                 f"{steps} rewards; d3rlpy episodes hold one per step")
        if steps == 0:
            continue
        obs.append(o.reshape(steps, -1))
        act.append(a.reshape(steps, -1) if a.ndim > 1 else a)
        rew.append(r)
        eps.append(np.full(steps, i))
        end = np.zeros(steps, dtype=bool)
        end[-1] = True
        ends.append((end & bool(ep.terminated), end & (not bool(ep.terminated))))
    if not obs:
        raise ValueError("the d3rlpy dataset holds no steps")
    if len({o.shape[1] for o in obs}) > 1 or len({a.shape[1:] for a in act}) > 1:
        raise ValueError("the d3rlpy episodes have observations or actions of different sizes")
    return from_arrays(
        np.concatenate(obs), np.concatenate(act), np.concatenate(rew),
        environment=environment, episode=np.concatenate(eps),
        terminals=np.concatenate([t for t, _ in ends]),
        timeouts=np.concatenate([t for _, t in ends]),
        state_names=state_names, action_names=action_names,
        discrete_actions=discrete_actions, n_actions=n_actions)
