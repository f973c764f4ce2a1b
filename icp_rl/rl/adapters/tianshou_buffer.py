"""Transitions from a Tianshou ``ReplayBuffer`` (read by duck typing; no import)."""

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
    require_attrs,
    single_label,
    to_numpy,
)

__all__ = ["from_tianshou", "is_tianshou_buffer"]


def _sub_buffers(buffer: Any) -> list[Any] | None:
    subs = getattr(buffer, "buffers", None)
    if subs is None or isinstance(subs, (str, bytes)):
        return None
    try:
        subs = list(subs)
    except TypeError:
        return None
    return subs if subs and all(_is_single(b) for b in subs) else None


def _is_single(obj: Any) -> bool:
    return hasattr(obj, "__len__") and (hasattr(obj, "_index") or hasattr(obj, "maxsize")) \
        and (len(obj) == 0 or all(hasattr(obj, a) for a in ("obs", "act", "rew")))


def is_tianshou_buffer(obj: Any) -> bool:
    """Whether ``obj`` looks like a Tianshou replay buffer (plain or vector)."""
    return _sub_buffers(obj) is not None or (
        _is_single(obj) and all(hasattr(obj, a) for a in ("obs", "act", "rew")))


def _read(buf: Any, where: str, chunks: Chunks) -> tuple[int, int]:
    """Add one buffer's chronological rows to ``chunks``; returns (read, no_successor)."""
    n = len(buf)
    if n == 0:
        return 0, 0
    require_attrs(buf, ("obs", "act", "rew"), where, "a Tianshou ReplayBuffer")
    index = getattr(buf, "_index", 0)
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) \
            or not 0 <= index <= n:
        raise ValueError(f"{where}._index must be an integer in 0..{n}, got {index!r}")
    maxsize = getattr(buf, "maxsize", None)
    if isinstance(maxsize, (int, np.integer)) and not isinstance(maxsize, bool) \
            and n < maxsize and index not in (0, n):
        # Tianshou fills a ring in order: until len == maxsize the next write is at len
        raise ValueError(f"{where} is not full (len {n} < maxsize {maxsize}) but its _index "
                         f"is {index}, not {n}: a state Tianshou never reaches, and reading "
                         "it as a ring would join the newest row to the oldest")
    order = np.concatenate([np.arange(index, n), np.arange(index)])

    def get(name: str, value: Any) -> np.ndarray:
        if hasattr(value, "keys"):
            raise TypeError(f"{where}.{name} holds dict observations (a Batch), which is not "
                            "supported; flatten them into one array first")
        arr = to_numpy(value, f"{where}.{name}")
        if arr.ndim == 0 or arr.shape[0] < n:
            raise ValueError(f"{where}.{name} has {arr.shape[0] if arr.ndim else 0} rows but "
                             f"len({where}) is {n}")
        return arr[order]

    obs, act, rew = get("obs", buf.obs), get("act", buf.act), get("rew", buf.rew)
    term_raw = getattr(buf, "terminated", MISSING)
    trunc_raw = getattr(buf, "truncated", MISSING)
    done_raw = getattr(buf, "done", MISSING)
    if term_raw is MISSING and trunc_raw is MISSING and done_raw is MISSING:
        raise TypeError(f"{where} has none of terminated, truncated, done")
    done = None if done_raw is MISSING else get("done", done_raw).astype(bool).reshape(n)
    if term_raw is MISSING and trunc_raw is MISSING:
        term, trunc = done, np.zeros(n, dtype=bool)  # old Tianshou: only `done`
    else:
        term = None if term_raw is MISSING else get("terminated", term_raw).astype(bool)
        trunc = None if trunc_raw is MISSING else get("truncated", trunc_raw).astype(bool)
        if term is None:
            term = (done if done is not None else np.zeros(n, dtype=bool)) & ~trunc
        if trunc is None:
            trunc = (done if done is not None else np.zeros(n, dtype=bool)) & ~term
    term, trunc = term.reshape(n), trunc.reshape(n)
    ended = term | trunc
    ep = episodes_from_flags(ended)

    save_next = bool(getattr(buf, "_save_obs_next", True))
    nxt_raw = getattr(buf, "obs_next", MISSING) if save_next else MISSING
    if nxt_raw is not MISSING:
        nxt, keep = get("obs_next", nxt_raw), np.ones(n, dtype=bool)
    else:
        # ignore_obs_next=True: the successor is the next row unless the episode ended
        # there; the newest row's successor is not stored yet.
        keep = ~ended
        keep[-1] = False
        nxt = np.concatenate([obs[1:], obs[:1]])
    chunks.add(obs[keep], act[keep], rew[keep], nxt[keep], term[keep], trunc[keep], ep[keep],
               n_episodes=int(ep[-1]) + 1)
    return n, n - int(keep.sum())


def from_tianshou(
    buffer: Any,
    *,
    environment: Any,
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    discrete_actions: bool | None = None,
    n_actions: int | None = None,
) -> TransitionTable:
    """Transitions from a Tianshou ``ReplayBuffer`` or ``VectorReplayBuffer``.

    Reads ``obs``, ``act``, ``rew``, ``obs_next``, ``terminated`` and ``truncated`` (or only
    ``done`` in old versions: then ``terminated = done``), ``_index`` and ``len(buffer)``.
    The buffer is a ring: its ``len(buffer)`` valid rows are returned in chronological
    order, oldest first (``_index .. len - 1``, then ``0 .. _index - 1``, as
    ``buffer.sample_indices(0)``). Episodes get ids in that order (a new one after each
    terminated/truncated row). A vector buffer (one with a ``buffers`` list, one sub-buffer
    per parallel copy of the environment) is read sub-buffer by sub-buffer; all rows get
    the same ``environment`` label and each sub-buffer's episodes distinct ids.

    With ``ignore_obs_next=True`` (no ``obs_next`` stored) the successor of a row is the
    next row's ``obs``; rows that end an episode and the newest row have none and are
    dropped as ``dropped_no_successor``.

    Parameters
    ----------
    buffer : tianshou.data.ReplayBuffer or look-alike
    environment : label
    state_names, action_names, discrete_actions, n_actions
        As in [`from_arrays`][icp_rl.rl.from_arrays] (integer ``act`` of shape
        ``(n,)`` is one-hot encoded).

    Returns
    -------
    TransitionTable
        ``accounting``: ``read`` (``len`` of all buffers), ``kept``,
        ``dropped_no_successor``.

    Examples
    --------
    >>> import numpy as np
    >>> class Ring:  # maxsize 4, six steps added: the oldest is at _index = 2
    ...     obs = np.array([4.0, 5.0, 2.0, 3.0]); obs_next = obs + 1
    ...     act = np.array([0, 1, 0, 1]); rew = np.zeros(4)
    ...     terminated = np.zeros(4, bool); truncated = np.zeros(4, bool)
    ...     _index, maxsize = 2, 4
    ...     def __len__(self): return 4
    >>> t = from_tianshou(Ring(), environment="train")
    >>> t.observations[:, 0].tolist(), dict(t.accounting)
    ([2.0, 3.0, 4.0, 5.0], {'read': 4, 'kept': 4, 'dropped_no_successor': 0})
    """
    single_label(environment)
    subs = _sub_buffers(buffer)
    if subs is None:
        if not _is_single(buffer):
            raise TypeError("buffer must be a Tianshou ReplayBuffer (with obs, act, rew, "
                            f"_index and len()), got {type(buffer).__name__}")
        subs, labels = [buffer], ["buffer"]
    else:
        labels = [f"buffer.buffers[{i}]" for i in range(len(subs))]
    chunks = Chunks()
    read = no_successor = 0
    for sub, where in zip(subs, labels):
        r, d = _read(sub, where, chunks)
        read, no_successor = read + r, no_successor + d
    if read == 0:
        raise ValueError("buffer is empty (len(buffer) == 0): nothing to convert")
    kept = sum(c.shape[0] for c in chunks.obs)
    names = {"observations": "buffer.obs", "actions": "buffer.act", "rewards": "buffer.rew",
             "next_observations": "buffer.obs_next"}
    return chunks.build(environment=environment,
                        counts=accounting(read, kept, no_successor=no_successor), names=names,
                        state_names=state_names, action_names=action_names,
                        discrete_actions=discrete_actions, n_actions=n_actions)
