"""Transitions from TorchRL data: a TensorDict (or look-alike) or a replay buffer.

Read by duck typing; neither torch nor torchrl is imported.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..transitions import TransitionTable
from ._common import (
    MISSING,
    Chunks,
    accounting,
    episodes_from_flags,
    rows2d,
    single_label,
    to_numpy,
)

__all__ = ["from_torchrl", "is_torchrl_buffer", "is_torchrl_data"]

Key = str | tuple[str, ...]


def _lookup(src: Any, key: Key) -> Any:
    """``src[key]``; a tuple key is also looked up level by level (nested mappings)."""
    try:
        return src[key]
    except (KeyError, TypeError, IndexError, ValueError):
        pass
    if isinstance(key, tuple):
        cur = src
        for part in key:
            try:
                cur = cur[part]
            except (KeyError, TypeError, IndexError, ValueError):
                return MISSING
        return cur
    return MISSING


def is_torchrl_data(obj: Any) -> bool:
    """Whether ``obj`` is mapping-like with TorchRL's keys (``observation`` and
    ``("next", "observation")``)."""
    if isinstance(obj, (np.ndarray, str, bytes)) or not hasattr(obj, "__getitem__"):
        return False
    return _lookup(obj, "observation") is not MISSING \
        and _lookup(obj, ("next", "observation")) is not MISSING


def is_torchrl_buffer(obj: Any) -> bool:
    """Whether ``obj`` looks like a TorchRL replay buffer (``_storage`` with ``_writer``
    or ``_sampler``) or a TorchRL tensor storage (``_storage`` and ``max_size``)."""
    storage = getattr(obj, "_storage", None)
    if storage is None:
        return False
    if hasattr(obj, "_writer") or hasattr(obj, "_sampler"):
        return hasattr(storage, "max_size") and hasattr(storage, "__len__")
    return hasattr(obj, "max_size") and hasattr(obj, "__len__")


def _storage_data(buffer: Any) -> tuple[Any, np.ndarray]:
    """(data, chronological row order) of a TorchRL replay buffer or storage."""
    if hasattr(buffer, "_writer") or hasattr(buffer, "_sampler"):
        storage, writer = buffer._storage, getattr(buffer, "_writer", None)
    else:
        storage, writer = buffer, None
    data = getattr(storage, "_storage", None)
    if data is None:
        raise ValueError("buffer's storage is empty (storage._storage is None): nothing to "
                         "convert")
    if isinstance(data, list):
        raise TypeError("buffer uses a ListStorage, which is not supported; use a "
                        "LazyTensorStorage / LazyMemmapStorage, or pass buffer[:] instead")
    n = int(getattr(storage, "_len_along_dim0", len(storage)))
    max_size = int(getattr(storage, "max_size", n))
    cursor = getattr(writer, "_cursor", None)
    if cursor is not None and n == max_size and n:
        cursor = int(to_numpy(cursor, "buffer._writer._cursor").reshape(-1)[0]) % n
        order = (np.arange(n) + cursor) % n
    else:
        order = np.arange(n)
    return data, order


def _batch_ndim(src: Any, reward: np.ndarray) -> int:
    size = getattr(src, "batch_size", None)
    if size is not None:
        return len(tuple(size))
    return reward.ndim - 1 if reward.ndim >= 2 and reward.shape[-1] == 1 else reward.ndim


def _torchrl_source(src: Any) -> tuple[Any, np.ndarray | None, bool]:
    """(data, chronological row order or None, whether it is a buffer) of ``src``."""
    if is_torchrl_buffer(src):
        data, order = _storage_data(src)
        return data, order, True
    if is_torchrl_data(src):
        return src, None, False
    raise TypeError(
        "tensordict_or_buffer must be a TensorDict (or mapping) with keys 'observation' "
        "and ('next', 'observation'), or a TorchRL replay buffer, got "
        f"{type(src).__name__}"
    )


class _Steps:
    """The arrays of TorchRL data as per-copy time streams.

    The batch dimensions are those of ``("next", "reward")``: ``[*parallel_copies, time]``
    with time at ``time_dim`` (the first dimension of a buffer's storage). A stream is
    ``(copies, time, features)``, or ``(copies, time)`` for one value per step.
    """

    def __init__(self, data: Any, order: np.ndarray | None, buffered: bool,
                 time_dim: int | None) -> None:
        self.data, self.order = data, order
        reward = self.get(("next", "reward"), "reward")
        nb = _batch_ndim(data, reward)
        if nb < 1:
            raise ValueError("tensordict_or_buffer has no batch dimension; it must hold a "
                             "batch of steps")
        t_axis = 0 if buffered else (nb - 1 if time_dim is None else time_dim)
        if not -nb <= t_axis < nb:
            raise ValueError(f"time_dim={time_dim} is out of range for {nb} batch "
                             "dimension(s)")
        self.reward, self.nb, self.t_axis = reward, nb, t_axis % nb
        self.batch = reward.shape[:nb]

    def get(self, key: Key, fallback: Key | None = None,
            required: bool = True) -> np.ndarray | None:
        """``data[key]`` (else ``data[fallback]``) as an array in row order; None if
        missing and not ``required``."""
        value = _lookup(self.data, key)
        if value is MISSING and fallback is not None:
            value = _lookup(self.data, fallback)
        if value is MISSING:
            if required:
                raise ValueError(f"tensordict_or_buffer has no key {key!r}")
            return None
        arr = to_numpy(value, f"tensordict_or_buffer[{key!r}]")
        return arr if self.order is None else arr[self.order]

    def streams(self, arr: np.ndarray | None, key: Key, flat: bool) -> np.ndarray | None:
        """(copies, time, features) or (copies, time) for flags."""
        if arr is None:
            return None
        nb = self.nb
        if arr.shape[:nb] != self.batch:
            raise ValueError(f"tensordict_or_buffer[{key!r}] has batch shape {arr.shape[:nb]} "
                             f"but ('next', 'reward') has {self.batch}")
        arr = np.moveaxis(arr, self.t_axis, nb - 1)
        arr = arr.reshape(-1, arr.shape[nb - 1], *arr.shape[nb:])
        arr = rows2d(arr, 2)
        if flat and arr.shape[2] != 1:
            raise ValueError(f"tensordict_or_buffer[{key!r}] must hold one value per step, got "
                             f"{arr.shape[2]}")
        return arr[..., 0] if flat else arr

    def stream(self, key: Key, fallback: Key | None = None, *, flat: bool = False,
               required: bool = True) -> np.ndarray | None:
        """The streams of ``data[key]`` (``fallback`` and ``required`` as in ``get``)."""
        return self.streams(self.get(key, fallback, required=required), key, flat)


def _done_flags(rew: np.ndarray, done: np.ndarray | None, term: np.ndarray | None,
                trunc: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(done, terminated, truncated), each derived from the others where missing."""
    zeros = np.zeros(rew.shape, dtype=bool)
    done = zeros if done is None else done.astype(bool)
    trunc = None if trunc is None else trunc.astype(bool)
    term = done & ~(zeros if trunc is None else trunc) if term is None else term.astype(bool)
    trunc = done & ~term if trunc is None else trunc
    return done, term, trunc


def from_torchrl(
    tensordict_or_buffer: Any,
    *,
    environment: Any,
    time_dim: int | None = None,
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    discrete_actions: bool | None = None,
    n_actions: int | None = None,
) -> TransitionTable:
    """Transitions from TorchRL's layout: a TensorDict, a look-alike mapping, or a buffer.

    Keys read: ``"observation"``, ``"action"``, ``("next", "observation")``,
    ``("next", "reward")``, ``("next", "done")``, ``("next", "terminated")``,
    ``("next", "truncated")`` and, if present, ``("collector", "traj_ids")``. Keys may be
    tuples or nested ``"next"`` mappings; values may be numpy arrays or tensors (anything
    with ``.cpu()`` / ``.numpy()``). ``reward`` and ``done`` at the root are used when the
    ``"next"`` ones are missing (old TorchRL). Without ``terminated``, ``terminated =
    done & ~truncated``; without ``truncated``, ``truncated = done & ~terminated``.

    The leading batch dimensions (``batch_size``, or inferred from the reward's trailing
    singleton) are ``[*parallel_copies, time]`` as a collector returns them: ``time_dim``
    (default: the last batch dimension) is time and the other batch dimensions are parallel
    copies of one environment. Every row is a transition: TorchRL keeps the final
    observation of an episode in ``("next", "observation")`` and has no autoreset dummy
    steps. Episode ids are ``("collector", "traj_ids")`` when present, else counted per
    copy (a new episode after each ``done``).

    A replay buffer is read through ``buffer._storage._storage`` (the stored TensorDict),
    ``len(buffer._storage)`` valid rows and ``buffer._writer._cursor``: a full buffer is a
    ring and is returned oldest first, starting at the cursor. The storage's first
    dimension is time there (``time_dim`` is ignored). Rows extended from several copies
    chained along that dimension are still valid transitions, but without ``traj_ids``
    their episode ids may run across copies. A ``TensorStorage`` may be passed directly.

    Parameters
    ----------
    tensordict_or_buffer : TensorDict, mapping, or torchrl ReplayBuffer / TensorStorage
    environment : label
    time_dim : int, optional
    state_names, action_names, discrete_actions, n_actions
        As in [`from_arrays`][icp_rl.rl.from_arrays] (categorical actions are
        one-hot encoded; one-hot actions stay as they are).

    Returns
    -------
    TransitionTable
        ``accounting``: ``read`` and ``kept`` (equal).

    Examples
    --------
    >>> import numpy as np
    >>> obs = np.arange(6.0).reshape(3, 2)
    >>> td = {"observation": obs, "action": np.array([0, 1, 1]),
    ...       "next": {"observation": obs + 2, "reward": np.ones((3, 1)),
    ...                "done": np.array([[False], [False], [True]])}}
    >>> t = from_torchrl(td, environment="train")
    >>> t.terminated.tolist(), t.action_dim, dict(t.accounting)
    ([False, False, True], 2, {'read': 3, 'kept': 3})
    """
    single_label(environment)
    steps = _Steps(*_torchrl_source(tensordict_or_buffer), time_dim)
    obs = steps.stream("observation")
    act = steps.stream("action")
    nxt = steps.stream(("next", "observation"))
    rew = steps.streams(steps.reward, ("next", "reward"), True)
    done = steps.stream(("next", "done"), "done", flat=True, required=False)
    term = steps.stream(("next", "terminated"), flat=True, required=False)
    trunc = steps.stream(("next", "truncated"), flat=True, required=False)
    traj = steps.stream(("collector", "traj_ids"), flat=True, required=False)
    done, term, trunc = _done_flags(rew, done, term, trunc)

    chunks = Chunks()
    for e in range(obs.shape[0]):
        ended = term[e] | trunc[e] | done[e]
        if traj is not None:
            chunks.add(obs[e], act[e], rew[e], nxt[e], term[e], trunc[e],
                       traj[e].astype(np.int64))
        else:
            ep = episodes_from_flags(ended)
            chunks.add(obs[e], act[e], rew[e], nxt[e], term[e], trunc[e], ep,
                       n_episodes=int(ep[-1]) + 1 if ep.size else 0)
    n = int(np.prod(steps.batch))
    names = {"observations": "observation", "actions": "action",
             "rewards": "('next', 'reward')", "next_observations": "('next', 'observation')"}
    names = {k: f"tensordict_or_buffer[{v}]" for k, v in names.items()}
    return chunks.build(environment=environment, counts=accounting(n, n), names=names,
                        state_names=state_names, action_names=action_names,
                        discrete_actions=discrete_actions, n_actions=n_actions)
