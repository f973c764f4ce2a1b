"""One table of environment-tagged transitions, the common input of the RL tools."""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from types import MappingProxyType
from typing import Any

import numpy as np
import pandas as pd

from .._arrays import _all_finite, _label
from .layout import TransitionLayout
from .table_io import dataframe_fields, parquet_frame, table_to_dataframe, table_to_parquet

__all__ = ["TransitionTable", "one_hot_actions", "encode_labels"]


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
    if not _all_finite(arr):
        bad = ~np.isfinite(arr)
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
    return arr.astype(bool, copy=False)


def encode_labels(environment: Any, n: int) -> tuple[np.ndarray, tuple]:
    """Per-row environment labels (or one label) as integer codes and the label list.

    Codes are 0..K-1 in order of first appearance.

    Examples
    --------
    >>> codes, labels = encode_labels(["b", "a", "b"], 3)
    >>> codes.tolist(), labels
    ([0, 1, 0], ('b', 'a'))
    """
    if environment is None:
        raise TypeError("environment is required: one label per transition or one label")
    if isinstance(environment, Hashable) and not isinstance(environment, np.ndarray):
        return np.zeros(n, dtype=np.int64), (_label(environment),) if n else ()
    env = environment.to_numpy() if isinstance(environment, (pd.Series, pd.Index)) \
        else np.asarray(environment)
    if env.shape != (n,):
        raise ValueError(f"environment must have shape ({n},), got {env.shape}")
    if env.dtype.kind in "biu":
        values = env
    elif env.dtype.kind == "f":
        if np.isnan(env).any():
            raise ValueError("environment contains missing labels; give every transition one")
        values = env
    else:
        values = env.astype(object) if env.dtype.kind in "US" else env
    codes, uniques = pd.factorize(values, sort=False, use_na_sentinel=True)
    if (codes < 0).any():
        raise ValueError("environment contains missing labels; give every transition one")
    return codes.astype(np.int64, copy=False), tuple(_label(u) for u in uniques)


def _readonly(arr: np.ndarray) -> np.ndarray:
    """A read-only view: no copy, and the caller's array keeps its flags."""
    view = arr.view()
    view.setflags(write=False)
    return view


class TransitionTable:
    """Transitions ``(x, a, r, x')`` with their environment label and episode.

    The table does not copy arrays it does not change: float64 arrays are held as
    read-only views of the arrays passed in (other dtypes are converted once), so do not
    modify those arrays afterwards. Environment labels are held as integer codes
    (``environment_codes``) into ``environment_labels``; ``environment`` gives one label
    per row on request.

    Parameters
    ----------
    observations, next_observations : array-like of shape (n, d)
    actions : array-like of shape (n, a) or (n,)
        Numeric actions; one-hot encode discrete actions (see ``one_hot_actions``).
    rewards : array-like of shape (n,)
    environment : array-like of shape (n,) or a single label
        Environment label of each transition (any hashable); with ``environment_labels``,
        integer codes into that list instead.
    episode : array-like of shape (n,), optional
        Episode id per transition (default: all 0).
    terminated, truncated : array-like of shape (n,), optional
    state_names, action_names : sequence of str, optional
        Default ``x1..xd`` and ``a1..aa``.
    accounting : mapping str -> int, optional
        How the adapter that built the table accounted for what it read (e.g. transitions
        read, kept, and dropped with the reason).
    environment_labels : sequence, optional
        The labels that integer codes in ``environment`` refer to. The table keeps its
        labels in order of first appearance (renumbering the codes) and drops labels no
        row uses.

    Examples
    --------
    >>> import numpy as np
    >>> obs = np.zeros((4, 2)); nxt = np.ones((4, 2))
    >>> table = TransitionTable(obs, np.zeros(4), np.arange(4.0), nxt, environment="train")
    >>> len(table), table.state_names, table.environment_labels
    (4, ('x1', 'x2'), ('train',))
    >>> table.observations is obs, np.shares_memory(table.observations, obs)
    (False, True)
    >>> two = TransitionTable(obs, np.zeros(4), np.arange(4.0), nxt,
    ...                       environment=[0, 1, 1, 0], environment_labels=["lo", "hi"])
    >>> two.environment.tolist(), two.environment_codes.tolist()
    (['lo', 'hi', 'hi', 'lo'], [0, 1, 1, 0])
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    environment_codes: np.ndarray
    environment_labels: tuple
    episode: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    accounting: Mapping[str, int]

    def __init__(
        self,
        observations: Any,
        actions: Any,
        rewards: Any,
        next_observations: Any,
        environment: Any,
        episode: Any = None,
        terminated: Any = None,
        truncated: Any = None,
        state_names: Sequence[str] | None = None,
        action_names: Sequence[str] | None = None,
        accounting: Mapping[str, int] | None = None,
        *,
        environment_labels: Sequence | None = None,
    ) -> None:
        obs = _float_2d("observations", observations, None)
        n, d = obs.shape
        nxt = _float_2d("next_observations", next_observations, n)
        if nxt.shape[1] != d:
            raise ValueError(
                f"next_observations has {nxt.shape[1]} columns but observations has {d}"
            )
        act = _float_2d("actions", actions, n) if np.size(actions) or n == 0 \
            else np.zeros((n, 0))
        rew = np.asarray(rewards)
        if rew.ndim == 2 and rew.shape[1] == 1:
            rew = rew[:, 0]
        if rew.ndim != 1 or rew.shape[0] != n:
            raise ValueError(f"rewards must have shape ({n},), got {rew.shape}")
        rew = _float_2d("rewards", rew, n)[:, 0]
        codes, labels = self._codes(environment, environment_labels, n)
        ep = np.zeros(n, dtype=np.int64) if episode is None else np.asarray(episode)
        if ep.shape != (n,):
            raise ValueError(f"episode must have shape ({n},), got {ep.shape}")
        if ep.dtype.kind not in "iu":
            raise TypeError(f"episode must hold integer ids, got dtype {ep.dtype}")
        names = state_names
        names = tuple(f"x{j + 1}" for j in range(d)) if names is None else tuple(map(str, names))
        if len(names) != d:
            raise ValueError(f"state_names has {len(names)} names for {d} state dimensions")
        anames = action_names
        anames = tuple(f"a{j + 1}" for j in range(act.shape[1])) if anames is None \
            else tuple(map(str, anames))
        if len(anames) != act.shape[1]:
            raise ValueError(f"action_names has {len(anames)} names for {act.shape[1]} actions")
        clash = set(names) & set(anames)
        if clash:
            raise ValueError(f"state and action names must differ; both use {sorted(clash)}")
        values = {
            "observations": obs, "actions": act, "rewards": rew, "next_observations": nxt,
            "environment_codes": codes, "environment_labels": labels,
            "episode": ep.astype(np.int64, copy=False),
            "terminated": _flags("terminated", terminated, n),
            "truncated": _flags("truncated", truncated, n),
            "state_names": names, "action_names": anames,
            "accounting": MappingProxyType(dict(accounting or {})),
            "_environment": None,
        }
        for key, value in values.items():
            if isinstance(value, np.ndarray):
                value = _readonly(value)
            object.__setattr__(self, key, value)

    @staticmethod
    def _codes(environment: Any, labels: Sequence | None, n: int) -> tuple[np.ndarray, tuple]:
        if labels is None:
            return encode_labels(environment, n)
        labels = tuple(_label(v) for v in labels)
        if len(set(labels)) != len(labels):
            raise ValueError(f"environment_labels must be distinct, got {list(labels)}")
        codes = np.asarray(environment)
        if codes.shape != (n,) or codes.dtype.kind not in "iu":
            raise ValueError(
                "with environment_labels, environment must hold one integer code per "
                f"transition (shape ({n},)), got dtype {codes.dtype} and shape {codes.shape}")
        if n and (codes.min() < 0 or codes.max() >= len(labels)):
            raise ValueError(f"environment codes must lie in 0..{len(labels) - 1} "
                             f"(one per entry of environment_labels), got "
                             f"{int(codes.min())}..{int(codes.max())}")
        # Codes renumbered in order of first appearance (as for per-row labels); labels no
        # row uses are dropped.
        order, uniques = pd.factorize(codes, sort=False)
        if len(uniques) == len(labels) and np.array_equal(uniques, np.arange(len(labels))):
            return codes.astype(np.int64, copy=False), labels
        return order.astype(np.int64, copy=False), tuple(labels[int(u)] for u in uniques)

    def __setattr__(self, key: str, value: Any) -> None:
        raise AttributeError(f"TransitionTable is immutable; cannot set {key!r}")

    def __reduce__(self):
        return (_rebuild, (self.observations, self.actions, self.rewards,
                           self.next_observations, self.environment_codes, self.episode,
                           self.terminated, self.truncated, self.state_names,
                           self.action_names, dict(self.accounting),
                           self.environment_labels))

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
    def environment(self) -> np.ndarray:
        """One environment label per transition (built from the codes on first use)."""
        if self._environment is None:
            labels = self.environment_labels
            if all(isinstance(v, (int, np.integer)) and not isinstance(v, bool)
                   for v in labels):
                table = np.asarray(labels, dtype=np.int64)
            else:
                table = np.empty(len(labels), dtype=object)
                table[:] = list(labels)
            object.__setattr__(self, "_environment",
                               _readonly(table[self.environment_codes] if len(labels)
                                         else np.zeros(0, dtype=object)))
        return self._environment

    def __repr__(self) -> str:
        return (f"TransitionTable({len(self)} transitions, state_dim={self.state_dim}, "
                f"action_dim={self.action_dim}, environments={list(self.environment_labels)})")

    # ------------------------------------------------------------ transforms
    def _replace(self, **changes: Any) -> TransitionTable:
        fields = {
            "observations": self.observations, "actions": self.actions,
            "rewards": self.rewards, "next_observations": self.next_observations,
            "environment": self.environment_codes, "episode": self.episode,
            "terminated": self.terminated, "truncated": self.truncated,
            "state_names": self.state_names, "action_names": self.action_names,
            "accounting": self.accounting, "environment_labels": self.environment_labels,
        }
        fields.update(changes)
        labels = fields.pop("environment_labels")
        return TransitionTable(**fields, environment_labels=labels)

    def select(self, rows: np.ndarray) -> TransitionTable:
        """A table of the given rows (boolean mask or indices)."""
        rows = np.asarray(rows)
        return self._replace(
            observations=self.observations[rows], actions=self.actions[rows],
            rewards=self.rewards[rows], next_observations=self.next_observations[rows],
            environment=self.environment_codes[rows], episode=self.episode[rows],
            terminated=self.terminated[rows], truncated=self.truncated[rows],
            accounting={**self.accounting, "selected": int(
                np.count_nonzero(rows) if rows.dtype == bool else len(rows))},
        )

    def thin(self, every: int) -> TransitionTable:
        """Keep every ``every``-th transition of each episode (weakens serial dependence)."""
        if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
            raise ValueError(f"every must be a positive integer, got {every!r}")
        if every == 1:
            return self
        episode = pd.factorize(self.episode)[0]
        key = pd.Series(self.environment_codes * (int(episode.max()) + 1 if len(self) else 1)
                        + episode)
        position = key.groupby(key).cumcount().to_numpy()
        table = self.select(position % every == 0)
        return table.with_accounting(thinned_every=int(every),
                                     thinned_away=len(self) - len(table))

    def with_accounting(self, **counts: int) -> TransitionTable:
        """The same table (no copy of the data) with more accounting entries."""
        return self._replace(accounting={**self.accounting, **counts})

    def with_environment(self, environment: Any) -> TransitionTable:
        """The same transitions (no copy) with other environment labels (one label, or
        one per transition)."""
        return self._replace(environment=environment, environment_labels=None)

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
        labels: list = []
        index: dict = {}
        codes = []
        for t in tables:
            remap = np.empty(len(t.environment_labels), dtype=np.int64)
            for j, label in enumerate(t.environment_labels):
                key = (type(label), label)
                if key not in index:
                    index[key] = len(labels)
                    labels.append(label)
                remap[j] = index[key]
            codes.append(remap[t.environment_codes])
        return cls(
            np.concatenate([t.observations for t in tables]),
            np.concatenate([t.actions for t in tables]),
            np.concatenate([t.rewards for t in tables]),
            np.concatenate([t.next_observations for t in tables]),
            np.concatenate(codes), np.concatenate(episodes),
            np.concatenate([t.terminated for t in tables]),
            np.concatenate([t.truncated for t in tables]),
            first.state_names, first.action_names, accounting, environment_labels=labels,
        )

    # ------------------------------------------------------ files and frames
    def to_dataframe(self) -> pd.DataFrame:
        """One row per transition in the layout the CLI and
        [`from_dataframe`][icp_rl.rl.TransitionTable.from_dataframe] read.

        Columns ``obs_<name>``, ``action_<name>``, ``reward``, ``next_obs_<name>``,
        ``environment``, ``episode``, ``terminated``, ``truncated`` (see
        [`icp_rl.rl.TransitionLayout`][icp_rl.rl.TransitionLayout]).

        Examples
        --------
        >>> import numpy as np
        >>> t = TransitionTable(np.zeros((2, 1)), np.ones((2, 1)), np.ones(2),
        ...                     np.ones((2, 1)), environment="lab")
        >>> list(t.to_dataframe().columns)  # doctest: +NORMALIZE_WHITESPACE
        ['obs_x1', 'action_a1', 'reward', 'next_obs_x1', 'environment', 'episode',
         'terminated', 'truncated']
        >>> TransitionTable.from_dataframe(t.to_dataframe()).state_names
        ('x1',)
        """
        return table_to_dataframe(self)

    def to_parquet(self, path: Any, **kwargs: Any) -> None:
        """Write the table to a Parquet file in the
        [`to_dataframe`][icp_rl.rl.TransitionTable.to_dataframe] layout (needs
        pyarrow, the ``io`` extra); ``kwargs`` go to ``pyarrow.parquet.write_table``
        (e.g. ``row_group_size``). Read it back with
        [`read_parquet`][icp_rl.rl.TransitionTable.read_parquet], stream it
        into [`icp_rl.select_causal_state`][icp_rl.select_causal_state],
        or pass it to ``icp-rl select-state``."""
        table_to_parquet(self, path, **kwargs)

    @classmethod
    def from_dataframe(cls, df: pd.DataFrame, **layout: Any) -> TransitionTable:
        """A table from a DataFrame in the
        [`to_dataframe`][icp_rl.rl.TransitionTable.to_dataframe] layout; ``layout``
        overrides the column names (see
        [`icp_rl.rl.TransitionLayout`][icp_rl.rl.TransitionLayout])."""
        return TransitionTable(**dataframe_fields(df, TransitionLayout(**layout)))

    @classmethod
    def read_parquet(cls, path: Any, **layout: Any) -> TransitionTable:
        """Load a Parquet file, directory or glob written by
        [`to_parquet`][icp_rl.rl.TransitionTable.to_parquet] (or in its
        layout) into memory. To analyse files larger than memory, pass the path to
        [`icp_rl.select_causal_state`][icp_rl.select_causal_state]
        instead, which streams it."""
        lay = TransitionLayout(**layout)
        frame, where = parquet_frame(path, lay)
        return TransitionTable(**dataframe_fields(frame, lay, where))


def _rebuild(obs, act, rew, nxt, codes, episode, term, trunc, names, anames, acc, labels):
    return TransitionTable(obs, act, rew, nxt, codes, episode, term, trunc, names, anames, acc,
                           environment_labels=labels)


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
