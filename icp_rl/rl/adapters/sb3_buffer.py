"""Transitions from a Stable-Baselines3 ``ReplayBuffer`` (read by duck typing; no import)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..transitions import TransitionTable
from ._common import (
    Chunks,
    accounting,
    episodes_from_flags,
    require_attrs,
    rows2d,
    single_label,
    to_numpy,
)

__all__ = ["from_sb3_replay_buffer", "is_sb3_buffer"]

_ATTRS = ("observations", "actions", "rewards", "dones", "pos", "full")


def is_sb3_buffer(obj: Any) -> bool:
    """Whether ``obj`` looks like a Stable-Baselines3 replay buffer."""
    return all(hasattr(obj, a) for a in _ATTRS)


def from_sb3_replay_buffer(
    buffer: Any,
    *,
    environment: Any,
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    discrete_actions: bool | None = None,
    n_actions: int | None = None,
) -> TransitionTable:
    """Transitions from a Stable-Baselines3 ``ReplayBuffer``.

    Reads the arrays ``observations``, ``actions``, ``rewards``, ``dones``, ``timeouts``
    and ``next_observations`` (each of shape ``(buffer_size, n_envs, ...)``), ``pos``,
    ``full``, ``optimize_memory_usage`` and ``action_space``. The valid rows are
    ``[:pos]``, or all rows in ring order starting at ``pos`` when ``full``.
    The ``n_envs`` axis holds parallel copies of one environment: every row gets the same
    ``environment`` label, each copy's episodes get their own ids (a new episode after
    each ``done``), and the table lists copy 0's rows in chronological order, then copy
    1's, and so on. ``terminated = dones & ~timeouts`` and ``truncated = dones & timeouts``
    (``timeouts`` is only filled with ``handle_timeout_termination=True``). Observations
    and actions are flattened per row; actions from a ``Discrete`` action space are
    one-hot encoded (see [`from_arrays`][icp_rl.rl.from_arrays] for the rule).

    With ``optimize_memory_usage=True`` (no ``next_observations``) the next observation of
    row ``i`` is ``observations[(i + 1) % buffer_size]``, as in SB3. Two kinds of rows then
    have no valid successor and are dropped: when ``full``, the oldest row (index ``pos``),
    whose observation was overwritten by the newest row's next observation
    (``dropped_overwritten``; SB3 never samples it either); and every ``done`` row but the
    newest, whose slot ``i + 1`` now holds the first observation of the next episode
    rather than the final one (``dropped_no_successor``). The newest row (``pos - 1``)
    keeps its successor, which SB3 wrote to ``observations[pos]``.

    Parameters
    ----------
    buffer : stable_baselines3.common.buffers.ReplayBuffer or look-alike
        A ``DictReplayBuffer`` is not supported (flatten the observations first).
    environment : label
        The ICP environment the buffer was collected in.
    state_names, action_names, discrete_actions, n_actions
        As in [`from_arrays`][icp_rl.rl.from_arrays].

    Returns
    -------
    TransitionTable
        ``accounting``: ``read`` (valid rows times ``n_envs``), ``kept`` and, with
        ``optimize_memory_usage``, ``dropped_overwritten`` and ``dropped_no_successor``.

    Examples
    --------
    >>> import numpy as np
    >>> from types import SimpleNamespace
    >>> obs = np.arange(4.0).reshape(4, 1, 1)          # buffer_size=4, n_envs=1, d=1
    >>> buf = SimpleNamespace(observations=obs, next_observations=obs + 1,
    ...     actions=np.zeros((4, 1, 1)), rewards=np.ones((4, 1)), dones=np.zeros((4, 1)),
    ...     timeouts=np.zeros((4, 1)), pos=3, full=False)
    >>> t = from_sb3_replay_buffer(buf, environment="train")
    >>> t.observations[:, 0].tolist(), dict(t.accounting)
    ([0.0, 1.0, 2.0], {'read': 3, 'kept': 3})
    """
    require_attrs(buffer, _ATTRS, "buffer", "a Stable-Baselines3 ReplayBuffer")
    single_label(environment)
    if isinstance(buffer.observations, Mapping):
        raise TypeError("buffer holds dict observations (a DictReplayBuffer), which is not "
                        "supported; flatten the observations into one array first")
    obs = to_numpy(buffer.observations, "buffer.observations")
    if obs.ndim < 2:
        raise ValueError("buffer.observations must have shape (buffer_size, n_envs, ...), "
                         f"got {obs.shape}")
    size, n_envs = obs.shape[:2]

    def field(name: str, value: Any) -> np.ndarray:
        arr = to_numpy(value, f"buffer.{name}")
        if arr.shape[:2] != (size, n_envs):
            raise ValueError(f"buffer.{name} has shape {arr.shape}; expected it to start with "
                             f"(buffer_size, n_envs) = {(size, n_envs)}")
        return arr

    act = field("actions", buffer.actions)
    rew = field("rewards", buffer.rewards)
    dones = field("dones", buffer.dones).astype(bool)
    timeouts_raw = getattr(buffer, "timeouts", None)
    timeouts = np.zeros((size, n_envs), dtype=bool) if timeouts_raw is None \
        else field("timeouts", timeouts_raw).astype(bool)
    nxt_raw = getattr(buffer, "next_observations", None)
    optimize = bool(getattr(buffer, "optimize_memory_usage", False)) or nxt_raw is None
    nxt_all = None if optimize else field("next_observations", nxt_raw)
    if nxt_all is not None and nxt_all.shape != obs.shape:
        raise ValueError(f"buffer.next_observations has shape {nxt_all.shape} but "
                         f"buffer.observations has {obs.shape}")

    pos, full = buffer.pos, buffer.full
    if not isinstance(full, (bool, np.bool_)):
        raise TypeError(f"buffer.full must be a bool, got {type(full).__name__} {full!r}")
    full = bool(full)
    if isinstance(pos, bool) or not isinstance(pos, (int, np.integer)) or not 0 <= pos < size:
        hint = (" (a buffer that has just been filled has pos=0 and full=True: SB3 wraps pos "
                "when it reaches buffer_size, and reading it as pos=buffer_size, full=False "
                "would pair the last row with the first)") if pos == size and not full else ""
        raise ValueError(f"buffer.pos must be an integer in 0..{size - 1} for buffer_size "
                         f"{size}, got {pos!r}{hint}")
    rows = (np.arange(size) + pos) % size if full else np.arange(pos)
    m = rows.size

    chunks = Chunks()
    overwritten = no_successor = 0
    for e in range(n_envs):
        o = rows2d(obs[rows, e])
        nx = obs[(rows + 1) % size, e] if optimize else nxt_all[rows, e]
        d, to = dones[rows, e], timeouts[rows, e]
        ep = episodes_from_flags(d)
        keep = np.ones(m, dtype=bool)
        if optimize and m:
            if full:
                keep[0] = False
                overwritten += 1
            stale = d & keep
            stale[-1] = False
            keep &= ~stale
            no_successor += int(stale.sum())
        a = rows2d(act[rows, e])
        chunks.add(o[keep], a[keep], rew[rows, e][keep], rows2d(nx)[keep],
                   (d & ~to)[keep], (d & to)[keep], ep[keep],
                   n_episodes=int(ep[-1]) + 1 if m else 0)
    kept = sum(c.shape[0] for c in chunks.obs)
    dropped = {"overwritten": overwritten, "no_successor": no_successor} if optimize else {}
    counts = accounting(m * n_envs, kept, **dropped)
    names = {k: f"buffer.{k}" for k in ("observations", "actions", "rewards",
                                        "next_observations")}
    if optimize:
        names["next_observations"] = "buffer.observations"
    return chunks.build(environment=environment, counts=counts, names=names,
                        state_names=state_names, action_names=action_names,
                        discrete_actions=discrete_actions, n_actions=n_actions,
                        action_space=getattr(buffer, "action_space", None))
