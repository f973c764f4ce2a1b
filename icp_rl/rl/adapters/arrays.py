"""Transitions from plain arrays and from D4RL-style dataset mappings."""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from ..transitions import TransitionTable
from ._common import (
    accounting,
    encode_actions,
    flag_array,
    numeric_array,
    rows_environment,
    to_numpy,
)

__all__ = ["from_arrays", "from_d4rl"]

D4RL_KEYS = ("observations", "actions", "rewards", "next_observations", "terminals", "timeouts")

_DEFAULT_NAMES = {
    "observations": "observations", "actions": "actions", "rewards": "rewards",
    "next_observations": "next_observations", "terminated": "terminals",
    "truncated": "timeouts", "episode": "episode", "environment": "environment",
}


def _row_arrays(nm: Mapping[str, str], observations: Any, actions: Any, rewards: Any,
                next_observations: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray | None]:
    """Observations ``(n, d)``, raw actions, rewards ``(n,)`` and next observations (or
    None), checked for shape; errors use the argument names in ``nm``."""
    obs = numeric_array(nm["observations"], observations)
    if obs.ndim == 1:
        obs = obs[:, None]
    if obs.ndim != 2:
        raise ValueError(f"{nm['observations']} must have shape (n, d), got {obs.shape}; "
                         "flatten image observations or use a feature extractor first")
    n = obs.shape[0]

    def rows(key: str, value: Any) -> np.ndarray:
        arr = numeric_array(nm[key], value)
        if arr.ndim == 0 or arr.shape[0] != n:
            raise ValueError(f"{nm[key]} has {arr.shape[0] if arr.ndim else 0} rows but "
                             f"{nm['observations']} has {n}")
        return arr

    act_raw = rows("actions", actions)
    rew = rows("rewards", rewards)
    if rew.ndim == 2 and rew.shape[1] == 1:
        rew = rew[:, 0]
    if rew.ndim != 1:
        raise ValueError(f"{nm['rewards']} must have shape ({n},), got {rew.shape}")
    nxt = None
    if next_observations is not None:
        nxt = rows("next_observations", next_observations)
        nxt = nxt[:, None] if nxt.ndim == 1 else nxt
        if nxt.shape != obs.shape:
            raise ValueError(f"{nm['next_observations']} has shape {nxt.shape} but "
                             f"{nm['observations']} has {obs.shape}")
    return obs, act_raw, rew, nxt


def _given_episodes(episode: Any, name: str, n: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Episode ids given per row: (the ids, their codes 0..k-1, the ids the table keeps)."""
    ep = to_numpy(episode, name)
    if ep.shape != (n,):
        raise ValueError(f"{name} has shape {ep.shape} but there are {n} rows")
    if pd.isna(pd.Series(ep, dtype=object)).any():
        raise ValueError(f"{name} contains missing ids; give every row one")
    if ep.dtype.kind == "f" and np.all(ep == np.round(ep)):
        ep = ep.astype(np.int64)
    ep_codes = pd.factorize(np.asarray(ep, dtype=object))[0].astype(np.int64)
    return ep, ep_codes, ep.astype(np.int64) if ep.dtype.kind in "iu" else ep_codes


def _episodes_from_rows(done: np.ndarray, env_codes: np.ndarray, obs: np.ndarray,
                        nxt: np.ndarray | None) -> np.ndarray:
    """Episode codes without ids: a new episode after a flagged row, where the environment
    changes, and (with next observations) where a row does not continue the last one."""
    n = obs.shape[0]
    start = np.ones(n, dtype=bool)
    start[1:] = done[:-1] | (env_codes[1:] != env_codes[:-1])
    if nxt is not None:
        start[1:] |= np.any(nxt[:-1] != obs[1:], axis=1)
    return np.cumsum(start) - 1 if n else np.zeros(0, dtype=np.int64)


def _check_flags_end_episodes(clash_at: np.ndarray, order: np.ndarray, term: np.ndarray,
                              ep: np.ndarray, nm: Mapping[str, str]) -> None:
    """ValueError where a terminated/truncated flag ends an episode that goes on."""
    clash = np.flatnonzero(clash_at)
    if clash.size:
        row, after = int(order[clash[0]]), int(order[clash[0] + 1])
        flag = nm["terminated"] if term[row] else nm["truncated"]
        raise ValueError(
            f"{flag} marks row {row} as the end of an episode, but {nm['episode']} "
            f"{ep.tolist()[row]!r} continues at row {after}; fix the flags or the episode ids"
        )


def _successor_pairs(order: np.ndarray, same_next: np.ndarray, done_sorted: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Rows with a successor in their episode (not flagged) and that successor, by row."""
    pos = np.flatnonzero(same_next & ~done_sorted)
    src, dst = order[pos], order[pos + 1]
    by_row = np.argsort(src, kind="stable")
    return src[by_row], dst[by_row]


def assemble_rows(
    *,
    observations: Any,
    actions: Any,
    rewards: Any,
    next_observations: Any = None,
    terminated: Any = None,
    truncated: Any = None,
    episode: Any = None,
    environment: Any,
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    discrete_actions: bool | None = None,
    n_actions: int | None = None,
    names: Mapping[str, str] | None = None,
) -> TransitionTable:
    """Row-wise arrays to a TransitionTable (the engine of ``from_arrays``, ``from_d4rl``
    and ``from_dataframe``); ``names`` maps each field to the argument name used in errors.
    """
    nm = {**_DEFAULT_NAMES, **(names or {})}
    obs, act_raw, rew, nxt = _row_arrays(nm, observations, actions, rewards, next_observations)
    n = obs.shape[0]
    term = flag_array(nm["terminated"], terminated, n)
    trunc = flag_array(nm["truncated"], truncated, n)
    env_rows = rows_environment(environment, n, nm["environment"])
    act, _ = encode_actions(act_raw, name=nm["actions"], discrete_actions=discrete_actions,
                            n_actions=n_actions)
    done = term | trunc
    env_codes = np.zeros(n, dtype=np.int64) if env_rows is None \
        else pd.factorize(np.asarray(env_rows, dtype=object))[0].astype(np.int64)
    if episode is not None:
        ep, ep_codes, ep_out = _given_episodes(episode, nm["episode"], n)
    else:
        ep_codes = ep_out = _episodes_from_rows(done, env_codes, obs, nxt)

    # Rows grouped by (environment, episode), chronological (row order) within a group.
    key = env_codes * (int(ep_codes.max()) + 1 if n else 1) + ep_codes
    order = np.argsort(key, kind="stable")
    same_next = np.zeros(n, dtype=bool)
    same_next[:-1] = key[order][1:] == key[order][:-1]
    done_sorted = done[order]
    if episode is not None:
        _check_flags_end_episodes(done_sorted & same_next, order, term, ep, nm)
    if nxt is None:
        src, dst = _successor_pairs(order, same_next, done_sorted)
        counts = accounting(n, src.size, no_successor=n - src.size)
        return TransitionTable(
            obs[src], act[src], rew[src], obs[dst],
            environment if env_rows is None else env_rows[src], ep_out[src],
            None, None, state_names, action_names, counts,
        )
    return TransitionTable(obs, act, rew, nxt, environment if env_rows is None else env_rows,
                           ep_out, term, trunc,
                           state_names, action_names, accounting(n, n))


def from_arrays(
    observations: Any,
    actions: Any,
    rewards: Any,
    next_observations: Any = None,
    *,
    environment: Any,
    terminals: Any = None,
    timeouts: Any = None,
    episode: Any = None,
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    discrete_actions: bool | None = None,
    n_actions: int | None = None,
) -> TransitionTable:
    """Transitions from row-aligned arrays, with or without explicit next observations.

    Parameters
    ----------
    observations : array-like of shape (n, d)
    actions : array-like of shape (n,) or (n, a)
        One-hot encoded when ``discrete_actions=True``, or when ``discrete_actions`` is
        None and the actions are integers with one component per row (shape ``(n,)`` or
        ``(n, 1)``); ``n_actions`` categories (default ``max + 1``).
    rewards : array-like of shape (n,)
    next_observations : array-like of shape (n, d), optional
        Without it, row ``i``'s successor is the next row of the same episode (and
        environment); each episode's last row has none and is dropped, counted as
        ``dropped_no_successor``. The kept transitions are not terminal.
    environment : label or array-like of shape (n,)
        The ICP environment of every row (one label, or one per row).
    terminals, timeouts : array-like of shape (n,), optional
        Terminated / truncated flags (bool or 0/1); a set flag ends the episode.
    episode : array-like of shape (n,), optional
        Episode id per row; rows of an episode need not be contiguous (interleaved
        parallel streams are fine). Without it, a new episode starts after each terminal
        or timeout row, where the environment label changes, and (given
        ``next_observations``) wherever ``next_observations[i] != observations[i + 1]``.
    state_names, action_names : sequence of str, optional
    discrete_actions : bool, optional
    n_actions : int, optional

    Returns
    -------
    TransitionTable
        ``accounting`` holds ``read`` (rows), ``kept`` and, without next observations,
        ``dropped_no_successor``.

    Examples
    --------
    >>> import numpy as np
    >>> obs = np.arange(5.0)[:, None]
    >>> t = from_arrays(obs, np.array([0, 1, 1, 0, 1]), np.ones(5),
    ...                 terminals=[0, 0, 1, 0, 0], environment="train")
    >>> t.next_observations[:, 0].tolist(), t.episode.tolist(), dict(t.accounting)
    ([1.0, 2.0, 4.0], [0, 0, 1], {'read': 5, 'kept': 3, 'dropped_no_successor': 2})
    >>> t.actions.tolist()[:2]
    [[1.0, 0.0], [0.0, 1.0]]
    """
    return assemble_rows(
        observations=observations, actions=actions, rewards=rewards,
        next_observations=next_observations, terminated=terminals, truncated=timeouts,
        episode=episode, environment=environment, state_names=state_names,
        action_names=action_names, discrete_actions=discrete_actions, n_actions=n_actions,
    )


def from_d4rl(
    mapping: Mapping[str, Any],
    *,
    environment: Any,
    state_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    discrete_actions: bool | None = None,
    n_actions: int | None = None,
) -> TransitionTable:
    """Transitions from a D4RL-style mapping of arrays (``env.get_dataset()``, an HDF5 file).

    Reads ``observations``, ``actions``, ``rewards`` (required), and ``next_observations``,
    ``terminals``, ``timeouts`` (optional); other keys (``infos/...``) are ignored. The rules
    of [`from_arrays`][icp_rl.rl.from_arrays] apply: without ``next_observations``
    transitions pair consecutive rows within an episode (boundaries after
    ``terminals``/``timeouts``) and the last row of each episode is dropped as
    ``dropped_no_successor``.

    Parameters
    ----------
    mapping : mapping of str to array-like
        Also any object with ``keys()`` and ``__getitem__`` (e.g. ``h5py.File``).
    environment : label or array-like of shape (n,)
    state_names, action_names, discrete_actions, n_actions
        As in [`from_arrays`][icp_rl.rl.from_arrays].

    Warns
    -----
    UserWarning
        With neither ``next_observations`` nor ``timeouts`` (old D4RL datasets), episodes
        that end by time limit cannot be told apart and consecutive episodes are chained.

    Examples
    --------
    >>> import numpy as np
    >>> data = {"observations": np.arange(6.0).reshape(3, 2),
    ...         "actions": np.zeros((3, 1)), "rewards": np.ones(3),
    ...         "terminals": np.array([False, False, True]),
    ...         "timeouts": np.array([False, False, False])}
    >>> t = from_d4rl(data, environment="medium")
    >>> len(t), dict(t.accounting)
    (2, {'read': 3, 'kept': 2, 'dropped_no_successor': 1})
    """
    if not (hasattr(mapping, "keys") and hasattr(mapping, "__getitem__")):
        raise TypeError(f"mapping must be a mapping of arrays with D4RL keys {D4RL_KEYS}, "
                        f"got {type(mapping).__name__}")
    keys = set(mapping.keys())
    missing = [k for k in ("observations", "actions", "rewards") if k not in keys]
    if missing:
        raise ValueError(f"mapping is missing the D4RL key(s) {missing}; it has "
                         f"{sorted(map(str, keys))}")

    def get(key: str) -> Any:
        return to_numpy(mapping[key], f"mapping[{key!r}]") if key in keys else None

    if "next_observations" not in keys and "timeouts" not in keys:
        warnings.warn(
            "mapping has neither 'next_observations' nor 'timeouts': only 'terminals' end "
            "episodes, so episodes ended by a time limit are chained to the next one; pass "
            "episode ids through from_arrays(..., episode=...) if you have them",
            UserWarning, stacklevel=2,
        )
    names = {k: f"mapping[{k!r}]" for k in ("observations", "actions", "rewards",
                                            "next_observations")}
    names.update(terminated="mapping['terminals']", truncated="mapping['timeouts']")
    return assemble_rows(
        observations=get("observations"), actions=get("actions"), rewards=get("rewards"),
        next_observations=get("next_observations"), terminated=get("terminals"),
        truncated=get("timeouts"), environment=environment, state_names=state_names,
        action_names=action_names, discrete_actions=discrete_actions, n_actions=n_actions,
        names=names,
    )
