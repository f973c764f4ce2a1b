"""Helpers shared by the adapters: array checks, action encoding, episode ids, assembly.

Every adapter reads raw arrays from its source, cuts them into chronological *streams*
(one per parallel environment copy or sub-buffer), decides per row whether it is a valid
transition, and hands the kept rows to [`Chunks`][icp_rl.rl.adapters._common.Chunks], which stacks
them, encodes the actions, checks the values and builds the
[`TransitionTable`][icp_rl.rl.TransitionTable] with an ``accounting`` that satisfies
``read == kept + sum(dropped_*)``.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ..transitions import TransitionTable, one_hot_actions

__all__ = [
    "Chunks", "accounting", "encode_actions", "episodes_from_flags", "flag_array",
    "numeric_array", "require_attrs", "rows2d", "rows_environment", "single_label",
    "space_categories", "to_numpy",
]

MISSING = object()


def to_numpy(value: Any, name: str) -> np.ndarray:
    """``np.asarray`` that also unwraps tensors (``.detach()``, ``.cpu()``, ``.numpy()``)."""
    x = value
    for method in ("detach", "cpu", "numpy"):
        fn = getattr(x, method, None)
        if callable(fn) and not isinstance(x, np.ndarray):
            x = fn()
    try:
        return np.asarray(x)
    except Exception as exc:  # pragma: no cover - depends on exotic inputs
        raise TypeError(f"{name} could not be converted to an array: {exc}") from exc


def rows2d(arr: np.ndarray, lead: int = 1) -> np.ndarray:
    """Reshape to ``arr.shape[:lead] + (features,)``; safe for zero rows (unlike ``-1``)."""
    return arr.reshape(*arr.shape[:lead], int(np.prod(arr.shape[lead:], dtype=np.int64)))


def numeric_array(name: str, value: Any) -> np.ndarray:
    """The value as a numeric array; TypeError if not numeric, ValueError on NaN/inf."""
    arr = value if isinstance(value, np.ndarray) else to_numpy(value, name)
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"{name} must be numeric, got dtype {arr.dtype}")
    if arr.dtype.kind == "f" and arr.size:
        bad = ~np.isfinite(arr)
        if bad.any():
            rows = np.flatnonzero(rows2d(bad).any(axis=1)) if arr.ndim \
                else np.array([0])
            raise ValueError(
                f"{name} contains {int(bad.sum())} NaN or infinite value(s) in "
                f"{rows.size} row(s), first at row {int(rows[0])}; drop or repair them"
            )
    return arr


def flag_array(name: str, value: Any, n: int) -> np.ndarray:
    """Boolean flags of length ``n`` (None: all False); accepts bools or 0/1."""
    if value is None:
        return np.zeros(n, dtype=bool)
    arr = to_numpy(value, name)
    if arr.dtype == object:
        if pd.isna(pd.Series(arr.reshape(-1), dtype=object)).any():
            raise ValueError(f"{name} contains missing values; give every row a flag")
        arr = arr.astype(float)
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"{name} must hold booleans (or 0/1), got dtype {arr.dtype}")
    arr = arr.reshape(-1) if arr.ndim > 1 and arr.size == n else arr
    if arr.shape != (n,):
        raise ValueError(f"{name} has shape {arr.shape} but there are {n} rows")
    if arr.dtype.kind == "f" and not np.isin(arr, (0.0, 1.0)).all():
        raise ValueError(f"{name} must hold booleans (or 0/1), got other values")
    if arr.dtype.kind in "iu" and not np.isin(arr, (0, 1)).all():
        raise ValueError(f"{name} must hold booleans (or 0/1), got other values")
    return arr.astype(bool)


def require_attrs(obj: Any, attrs: tuple[str, ...], name: str, kind: str) -> None:
    """TypeError naming the first missing attribute."""
    missing = [a for a in attrs if getattr(obj, a, MISSING) is MISSING]
    if missing:
        raise TypeError(
            f"{name} has no attribute(s) {missing}; expected {kind} "
            f"(got {type(obj).__name__})"
        )


def is_row_labels(environment: Any) -> bool:
    """Whether ``environment`` is one label per row (array-like) rather than one label."""
    if isinstance(environment, (np.ndarray, pd.Series, pd.Index, pd.Categorical, list)):
        return True
    return not isinstance(environment, Hashable)


def rows_environment(environment: Any, n: int, name: str = "environment") -> np.ndarray | None:
    """Per-row labels as an array of shape (n,), or None when a single label is given."""
    if environment is None:
        raise TypeError(f"{name} is required: one label (e.g. 'train') or one label per row")
    if not is_row_labels(environment):
        return None
    env = np.asarray(environment)
    if env.shape != (n,):
        raise ValueError(f"{name} has shape {env.shape} but there are {n} rows")
    if pd.isna(pd.Series(env, dtype=object)).any():
        raise ValueError(f"{name} contains missing labels; give every row one")
    return env


def single_label(environment: Any, name: str = "environment") -> Any:
    """Check that ``environment`` is one label (buffers hold one environment)."""
    if environment is None:
        raise TypeError(f"{name} is required: the label of the environment the data came from")
    if is_row_labels(environment):
        raise TypeError(
            f"{name} must be one label for the whole source (its parallel copies are one "
            "environment); convert sources of different environments separately and "
            "combine them with TransitionTable.concatenate"
        )
    return environment


def space_categories(space: Any) -> tuple[int, int] | None:
    """``(n, start)`` of a ``gymnasium.spaces.Discrete``-like space, else None."""
    if space is None or type(space).__name__ != "Discrete":
        return None
    n = getattr(space, "n", None)
    if n is None:
        return None
    return int(n), int(getattr(space, "start", 0))


def encode_actions(
    actions: np.ndarray,
    *,
    name: str = "actions",
    discrete_actions: bool | None = None,
    n_actions: int | None = None,
    space: Any = None,
) -> tuple[np.ndarray, bool]:
    """Actions as a 2-D array, one-hot encoded when discrete; returns (array, one_hot).

    The rule: actions are one-hot encoded when ``discrete_actions=True``, or when
    ``discrete_actions`` is None (the default) and there is one action component per
    transition (shape ``(n,)`` or ``(n, 1)``) that is either integer-typed or comes from
    a ``Discrete`` action space. The number of categories is ``n_actions`` if given, else
    the action space's ``n``, else ``max + 1``. ``discrete_actions=False`` never encodes.
    """
    a = numeric_array(name, actions)
    if a.ndim == 0 or a.ndim > 2:
        raise ValueError(f"{name} must have shape (n,) or (n, action_dim), got {a.shape}")
    single = a.ndim == 1 or a.shape[1] == 1
    cats = space_categories(space)
    if discrete_actions is None:
        discrete = single and (cats is not None or a.dtype.kind in "iu")
    else:
        discrete = bool(discrete_actions)
        if discrete and not single:
            raise ValueError(
                f"discrete_actions=True needs one integer action per transition, but {name} "
                f"has shape {a.shape}"
            )
    if not discrete:
        return (a[:, None] if a.ndim == 1 else a), False
    flat = a.reshape(-1)
    if flat.dtype.kind == "f":
        if not np.all(flat == np.round(flat)):
            raise TypeError(f"{name} are discrete but hold non-integer values")
    flat = flat.astype(np.int64)
    start = cats[1] if cats is not None else 0
    flat = flat - start
    if n_actions is not None:
        if isinstance(n_actions, bool) or not isinstance(n_actions, (int, np.integer)) \
                or n_actions < 1:
            raise ValueError(f"n_actions must be a positive integer, got {n_actions!r}")
        k = int(n_actions)
    elif cats is not None:
        k = cats[0]
    else:
        k = int(flat.max()) + 1 if flat.size else 0
    if flat.size and (flat.min() < 0 or flat.max() >= k):
        raise ValueError(
            f"{name} must lie in {start}..{start + k - 1} ({k} categories), got values "
            f"{int(flat.min()) + start}..{int(flat.max()) + start}; pass n_actions"
        )
    if not flat.size:
        return np.zeros((0, k)), True
    return one_hot_actions(flat, k), True


def episodes_from_flags(done: np.ndarray) -> np.ndarray:
    """Episode index (0, 1, ...) per row of one chronological stream: a new episode
    starts after every row whose flag is set."""
    done = np.asarray(done, dtype=bool)
    start = np.zeros(done.shape[0], dtype=np.int64)
    start[1:] = done[:-1]
    return np.cumsum(start)


def accounting(read: int, kept: int, **dropped: int) -> dict[str, int]:
    """``{"read", "kept", "dropped_<reason>"...}``; checks read == kept + dropped."""
    out = {"read": int(read), "kept": int(kept)}
    out.update({f"dropped_{k}": int(v) for k, v in dropped.items()})
    if out["read"] != out["kept"] + sum(int(v) for v in dropped.values()):  # pragma: no cover
        raise RuntimeError(f"internal accounting error: {out}")
    return out


@dataclass
class Chunks:
    """Kept rows of one or more streams, stacked into a TransitionTable by
    [`build`][icp_rl.rl.adapters._common.Chunks.build]."""

    obs: list[np.ndarray] = field(default_factory=list)
    act: list[np.ndarray] = field(default_factory=list)
    rew: list[np.ndarray] = field(default_factory=list)
    nxt: list[np.ndarray] = field(default_factory=list)
    term: list[np.ndarray] = field(default_factory=list)
    trunc: list[np.ndarray] = field(default_factory=list)
    episode: list[np.ndarray] = field(default_factory=list)
    offset: int = 0

    def add(self, obs: np.ndarray, act: np.ndarray, rew: np.ndarray, nxt: np.ndarray,
            term: np.ndarray, trunc: np.ndarray, episode: np.ndarray, *,
            n_episodes: int | None = None) -> None:
        """Add one stream's kept rows. ``episode`` holds stream-local ids 0..k-1 that are
        shifted to stay distinct from earlier streams (``n_episodes=None``: ids are global
        already and kept as they are)."""
        self.obs.append(rows2d(obs))
        self.act.append(rows2d(act) if act.ndim > 2 else act)
        self.rew.append(rew)
        self.nxt.append(rows2d(nxt))
        self.term.append(np.asarray(term, dtype=bool))
        self.trunc.append(np.asarray(trunc, dtype=bool))
        episode = np.asarray(episode, dtype=np.int64)
        if n_episodes is None:
            self.episode.append(episode)
        else:
            self.episode.append(episode + self.offset)
            self.offset += int(n_episodes)

    def build(self, *, environment: Any, counts: Mapping[str, int],
              names: Mapping[str, str] | None = None, state_names: Any = None,
              action_names: Any = None, discrete_actions: bool | None = None,
              n_actions: int | None = None, action_space: Any = None) -> TransitionTable:
        """Stack, check and encode the rows into a TransitionTable with ``counts``."""
        names = dict(names or {})
        label = {k: names.get(k, k) for k in ("observations", "actions", "rewards",
                                              "next_observations")}
        if not self.obs:
            raise ValueError("the source holds no data to read transitions from")
        obs = numeric_array(label["observations"], np.concatenate(self.obs))
        nxt = numeric_array(label["next_observations"], np.concatenate(self.nxt))
        if nxt.shape[1] != obs.shape[1]:
            raise ValueError(f"{label['next_observations']} has {nxt.shape[1]} columns but "
                             f"{label['observations']} has {obs.shape[1]}")
        raw = np.concatenate([a if a.ndim > 1 else a[:, None] for a in self.act])
        act, _ = encode_actions(raw, name=label["actions"], discrete_actions=discrete_actions,
                                n_actions=n_actions, space=action_space)
        rew = numeric_array(label["rewards"], np.concatenate(
            [rows2d(r) for r in self.rew]))
        if rew.shape[1] != 1:
            raise ValueError(f"{label['rewards']} must hold one reward per transition, got "
                             f"{rew.shape[1]} per row")
        return TransitionTable(
            obs, act, rew[:, 0], nxt, environment, np.concatenate(self.episode),
            np.concatenate(self.term), np.concatenate(self.trunc), state_names, action_names,
            dict(counts),
        )
