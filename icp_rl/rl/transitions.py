"""One table of environment-tagged transitions, the common input of the RL tools."""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
import pandas as pd

__all__ = ["TransitionTable", "one_hot_actions"]


def _float_2d(name: str, value: object, n: int | None) -> np.ndarray:
    arr = np.asarray(value)
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"{name} must be numeric, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(
            f"{name} must have shape (n, dim), got {arr.shape}; flatten image observations "
            "or use a feature extractor first"
        )
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} rows but observations has {n}")
    bad = ~np.isfinite(arr)
    if bad.any():
        cols = np.flatnonzero(bad.any(axis=0)).tolist()
        raise ValueError(
            f"{name} contains {int(bad.sum())} NaN or infinite value(s) in column(s) {cols}; "
            "drop or repair those transitions"
        )
    return arr


def _flags(name: str, value: object, n: int) -> np.ndarray:
    if value is None:
        return np.zeros(n, dtype=bool)
    arr = np.asarray(value).reshape(-1)
    if arr.shape[0] != n:
        raise ValueError(f"{name} has {arr.shape[0]} entries but there are {n} transitions")
    if arr.dtype.kind == "f" and not np.isin(arr, (0.0, 1.0)).all():
        raise ValueError(f"{name} must hold booleans (or 0/1), got other values")
    return arr.astype(bool)


@dataclass(frozen=True)
class TransitionTable:
    """Transitions ``(x, a, r, x')`` with their environment label and episode.

    Parameters
    ----------
    observations, next_observations : array-like of shape (n, d)
    actions : array-like of shape (n, a) or (n,)
        Numeric actions; one-hot encode discrete actions (see ``one_hot_actions``).
    rewards : array-like of shape (n,)
    environment : array-like of shape (n,) or a single label
        Environment label of each transition (any hashable).
    episode : array-like of shape (n,), optional
        Episode id per transition (default: all 0).
    terminated, truncated : array-like of shape (n,), optional
    state_names, action_names : sequence of str, optional
        Default ``x1..xd`` and ``a1..aa``.
    accounting : mapping str -> int, optional
        How the adapter that built the table accounted for what it read (e.g. transitions
        read, kept, and dropped with the reason).

    Examples
    --------
    >>> import numpy as np
    >>> obs = np.zeros((4, 2)); nxt = np.ones((4, 2))
    >>> table = TransitionTable(obs, np.zeros(4), np.arange(4.0), nxt, environment="train")
    >>> len(table), table.state_names, table.environment_labels
    (4, ('x1', 'x2'), ('train',))
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    environment: np.ndarray
    episode: np.ndarray | None = None
    terminated: np.ndarray | None = None
    truncated: np.ndarray | None = None
    state_names: tuple[str, ...] | None = None
    action_names: tuple[str, ...] | None = None
    accounting: Mapping[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        obs = _float_2d("observations", self.observations, None)
        n, d = obs.shape
        nxt = _float_2d("next_observations", self.next_observations, n)
        if nxt.shape[1] != d:
            raise ValueError(
                f"next_observations has {nxt.shape[1]} columns but observations has {d}"
            )
        act = _float_2d("actions", self.actions, n) if np.size(self.actions) or n == 0 \
            else np.zeros((n, 0))
        rew = np.asarray(self.rewards)
        if rew.ndim == 2 and rew.shape[1] == 1:
            rew = rew[:, 0]
        if rew.ndim != 1 or rew.shape[0] != n:
            raise ValueError(f"rewards must have shape ({n},), got {rew.shape}")
        rew = _float_2d("rewards", rew, n)[:, 0]
        env = self.environment
        if env is None:
            raise TypeError("environment is required: one label per transition or one label")
        if isinstance(env, Hashable) and not isinstance(env, np.ndarray):
            env = np.full(n, env, dtype=object) if not isinstance(env, (int, np.integer)) \
                else np.full(n, env)
        env = np.asarray(env)
        if env.shape != (n,):
            raise ValueError(f"environment must have shape ({n},), got {env.shape}")
        if env.dtype == object and pd.isna(pd.Series(env, dtype=object)).any():
            raise ValueError("environment contains missing labels; give every transition one")
        ep = np.zeros(n, dtype=np.int64) if self.episode is None else np.asarray(self.episode)
        if ep.shape != (n,):
            raise ValueError(f"episode must have shape ({n},), got {ep.shape}")
        if ep.dtype.kind not in "iu":
            raise TypeError(f"episode must hold integer ids, got dtype {ep.dtype}")
        names = self.state_names
        names = tuple(f"x{j + 1}" for j in range(d)) if names is None else tuple(map(str, names))
        if len(names) != d:
            raise ValueError(f"state_names has {len(names)} names for {d} state dimensions")
        anames = self.action_names
        anames = tuple(f"a{j + 1}" for j in range(act.shape[1])) if anames is None \
            else tuple(map(str, anames))
        if len(anames) != act.shape[1]:
            raise ValueError(f"action_names has {len(anames)} names for {act.shape[1]} actions")
        clash = set(names) & set(anames)
        if clash:
            raise ValueError(f"state and action names must differ; both use {sorted(clash)}")
        values = {
            "observations": obs, "actions": act, "rewards": rew, "next_observations": nxt,
            "environment": env, "episode": ep.astype(np.int64),
            "terminated": _flags("terminated", self.terminated, n),
            "truncated": _flags("truncated", self.truncated, n),
            "state_names": names, "action_names": anames,
            "accounting": MappingProxyType(dict(self.accounting)),
        }
        for key, value in values.items():
            if isinstance(value, np.ndarray):
                value = value.copy() if value is getattr(self, key) else value
                value.setflags(write=False)
            object.__setattr__(self, key, value)

    # ---------------------------------------------------------------- basics
    def __len__(self) -> int:
        return self.observations.shape[0]

    @property
    def state_dim(self) -> int:
        return self.observations.shape[1]

    @property
    def action_dim(self) -> int:
        return self.actions.shape[1]

    @property
    def environment_labels(self) -> tuple:
        """Distinct environment labels in order of first appearance."""
        return tuple(pd.unique(pd.Series(self.environment)).tolist())

    def __repr__(self) -> str:
        return (f"TransitionTable({len(self)} transitions, state_dim={self.state_dim}, "
                f"action_dim={self.action_dim}, environments={list(self.environment_labels)})")

    # ------------------------------------------------------------ transforms
    def select(self, rows: np.ndarray) -> TransitionTable:
        """A table of the given rows (boolean mask or indices)."""
        rows = np.asarray(rows)
        return TransitionTable(
            self.observations[rows], self.actions[rows], self.rewards[rows],
            self.next_observations[rows], self.environment[rows], self.episode[rows],
            self.terminated[rows], self.truncated[rows], self.state_names, self.action_names,
            {**self.accounting, "selected": int(np.count_nonzero(rows) if rows.dtype == bool
                                                else len(rows))},
        )

    def thin(self, every: int) -> TransitionTable:
        """Keep every ``every``-th transition of each episode (weakens serial dependence)."""
        if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
            raise ValueError(f"every must be a positive integer, got {every!r}")
        if every == 1:
            return self
        key = pd.Series(list(zip(self.environment.tolist(), self.episode.tolist())))
        position = key.groupby(key).cumcount().to_numpy()
        table = self.select(position % every == 0)
        return table.with_accounting(thinned_every=int(every),
                                     thinned_away=len(self) - len(table))

    def with_accounting(self, **counts: int) -> TransitionTable:
        """The same table with more accounting entries."""
        return TransitionTable(
            self.observations, self.actions, self.rewards, self.next_observations,
            self.environment, self.episode, self.terminated, self.truncated,
            self.state_names, self.action_names, {**self.accounting, **counts})

    @classmethod
    def concatenate(cls, tables: Sequence[TransitionTable]) -> TransitionTable:
        """Stack tables with the same state and action names; episode ids are kept
        distinct per (environment, episode)."""
        tables = list(tables)
        if not tables:
            raise ValueError("tables is empty; pass at least one TransitionTable")
        first = tables[0]
        for t in tables[1:]:
            if t.state_names != first.state_names or t.action_names != first.action_names:
                raise ValueError(
                    "cannot concatenate tables with different state or action names: "
                    f"{first.state_names}/{first.action_names} vs "
                    f"{t.state_names}/{t.action_names}"
                )
        offset = 0
        episodes = []
        for t in tables:
            episodes.append(t.episode + offset)
            offset += int(t.episode.max()) + 1 if len(t) else 0
        accounting: dict[str, int] = {}
        for t in tables:
            for k, v in t.accounting.items():
                accounting[k] = accounting.get(k, 0) + int(v)
        env = np.concatenate([np.asarray(t.environment, dtype=object) for t in tables])
        return cls(
            np.concatenate([t.observations for t in tables]),
            np.concatenate([t.actions for t in tables]),
            np.concatenate([t.rewards for t in tables]),
            np.concatenate([t.next_observations for t in tables]),
            env, np.concatenate(episodes),
            np.concatenate([t.terminated for t in tables]),
            np.concatenate([t.truncated for t in tables]),
            first.state_names, first.action_names, accounting,
        )

    def to_dataframe(self) -> pd.DataFrame:
        """One row per transition: state, action, reward, next state (``name_next``)..."""
        cols: dict[str, np.ndarray] = {}
        for j, name in enumerate(self.state_names):
            cols[name] = self.observations[:, j]
        for j, name in enumerate(self.action_names):
            cols[name] = self.actions[:, j]
        cols["reward"] = self.rewards
        for j, name in enumerate(self.state_names):
            cols[f"{name}_next"] = self.next_observations[:, j]
        cols["terminated"] = self.terminated
        cols["truncated"] = self.truncated
        cols["environment"] = self.environment
        cols["episode"] = self.episode
        return pd.DataFrame(cols)


def one_hot_actions(actions: np.ndarray, n_actions: int | None = None) -> np.ndarray:
    """One-hot encode integer actions, shape (n,) -> (n, n_actions)."""
    a = np.asarray(actions).reshape(-1)
    if a.dtype.kind not in "iu":
        if a.dtype.kind == "f" and np.all(a == np.round(a)):
            a = a.astype(np.int64)
        else:
            raise TypeError("discrete actions must be integers")
    k = int(a.max()) + 1 if n_actions is None else int(n_actions)
    if a.size and (a.min() < 0 or a.max() >= k):
        raise ValueError(f"actions must lie in 0..{k - 1}")
    out = np.zeros((a.size, k))
    out[np.arange(a.size), a] = 1.0
    return out
