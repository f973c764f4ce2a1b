"""Transitions from a pandas DataFrame with one row per step."""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np
import pandas as pd

from ..transitions import TransitionTable
from ._common import numeric_array
from .arrays import assemble_rows

__all__ = ["from_dataframe"]


def _columns(value: str | Sequence[str] | None, arg: str) -> list[Hashable]:
    if value is None:
        return []
    if isinstance(value, str) or not isinstance(value, Sequence):
        return [value]
    cols = list(value)
    if len(set(cols)) != len(cols):
        raise ValueError(f"{arg} names a column more than once: {cols}")
    return cols


def _numeric_column(df: pd.DataFrame, col: Hashable, arg: str) -> np.ndarray:
    s = df[col]
    label = f"column {col!r} ({arg})"
    if not (pd.api.types.is_numeric_dtype(s) or pd.api.types.is_bool_dtype(s)):
        raise TypeError(f"{label} must be numeric, got dtype {s.dtype}")
    missing = s.isna().to_numpy()
    if missing.any():
        raise ValueError(f"{label} has {int(missing.sum())} missing value(s), first at row "
                         f"{int(np.flatnonzero(missing)[0])}; drop or repair those rows")
    numpy_dtype = getattr(s.dtype, "numpy_dtype", None)
    arr = s.to_numpy(dtype=numpy_dtype) if numpy_dtype is not None else s.to_numpy()
    return numeric_array(label, arr)


def from_dataframe(
    df: pd.DataFrame,
    *,
    state_columns: str | Sequence[str],
    action_columns: str | Sequence[str],
    reward_column: str,
    next_state_columns: str | Sequence[str] | None = None,
    environment_column: str | None = None,
    environment: Any = None,
    episode_column: str | None = None,
    terminated_column: str | None = None,
    truncated_column: str | None = None,
    discrete_actions: bool | None = None,
    n_actions: int | None = None,
) -> TransitionTable:
    """Transitions from a DataFrame with one row per step.

    The column names become the table's ``state_names`` and ``action_names`` (a single
    integer action column ``a`` that is one-hot encoded becomes ``a_0, a_1, ...``). The
    rules of [`from_arrays`][icp_rl.rl.from_arrays] apply; in particular, without
    ``next_state_columns`` each row is paired with the next row of its episode (and
    environment), and the last row of each episode is dropped as ``dropped_no_successor``.

    Parameters
    ----------
    df : pandas.DataFrame
    state_columns, action_columns : str or sequence of str
    reward_column : str
    next_state_columns : str or sequence of str, optional
        Same length and order as ``state_columns``.
    environment_column : str, optional
        Column of environment labels; give it or ``environment``, not both.
    environment : label, optional
        One environment label for every row.
    episode_column : str, optional
        Episode ids; rows of an episode are taken in row order.
    terminated_column, truncated_column : str, optional
        Boolean (or 0/1) flags.
    discrete_actions, n_actions
        As in [`from_arrays`][icp_rl.rl.from_arrays].

    Returns
    -------
    TransitionTable

    Examples
    --------
    >>> import pandas as pd
    >>> df = pd.DataFrame({"pos": [0.0, 1.0, 2.0, 0.0, 1.0], "push": [1, 1, 0, 1, 0],
    ...                    "r": [0.0, 0.0, 1.0, 0.0, 0.0], "ep": [0, 0, 0, 1, 1],
    ...                    "env": ["a", "a", "a", "b", "b"]})
    >>> t = from_dataframe(df, state_columns="pos", action_columns="push", reward_column="r",
    ...                    episode_column="ep", environment_column="env")
    >>> t.state_names, t.action_names, t.environment.tolist()
    (('pos',), ('push_0', 'push_1'), ['a', 'a', 'b'])
    >>> dict(t.accounting)
    {'read': 5, 'kept': 3, 'dropped_no_successor': 2}
    """
    if not isinstance(df, pd.DataFrame):
        raise TypeError(f"df must be a pandas DataFrame, got {type(df).__name__}")
    if (environment_column is None) == (environment is None):
        raise TypeError("give exactly one of environment_column (a column of labels) or "
                        "environment (one label for all rows)")
    states = _columns(state_columns, "state_columns")
    if not states:
        raise ValueError("state_columns is empty; name at least one state column")
    actions = _columns(action_columns, "action_columns")
    nexts = _columns(next_state_columns, "next_state_columns")
    if next_state_columns is not None and len(nexts) != len(states):
        raise ValueError(f"next_state_columns has {len(nexts)} columns but state_columns has "
                         f"{len(states)}; list them in the same order")
    asked = {
        "state_columns": states, "action_columns": actions, "reward_column": [reward_column],
        "next_state_columns": nexts, "environment_column": _columns(environment_column, ""),
        "episode_column": _columns(episode_column, ""),
        "terminated_column": _columns(terminated_column, ""),
        "truncated_column": _columns(truncated_column, ""),
    }
    for arg, cols in asked.items():
        missing = [c for c in cols if c not in df.columns]
        if missing:
            raise ValueError(f"df has no column(s) {missing} (named in {arg}); its columns are "
                             f"{list(df.columns)}")

    def block(cols: list[Hashable], arg: str) -> np.ndarray:
        arrays = [_numeric_column(df, c, arg) for c in cols]
        if not arrays:
            return np.zeros((len(df), 0))
        return arrays[0] if len(arrays) == 1 else np.column_stack(arrays)

    obs = block(states, "state_columns")
    act = block(actions, "action_columns")
    if act.ndim == 1 and act.dtype.kind == "f":
        act = act[:, None]
    rew = _numeric_column(df, reward_column, "reward_column")
    nxt = block(nexts, "next_state_columns") if nexts else None

    def column(col: str | None) -> np.ndarray | None:
        return None if col is None else df[col].to_numpy()

    action_names: list[str] | None = [str(c) for c in actions]
    single_int = act.ndim == 1 and act.dtype.kind in "iu"
    if len(actions) == 1 and (discrete_actions or (discrete_actions is None and single_int)):
        action_names = None  # set below, once the number of categories is known
    names = {"observations": f"state_columns {states}", "actions": f"action_columns {actions}",
             "rewards": f"reward_column {reward_column!r}",
             "next_observations": f"next_state_columns {nexts}",
             "terminated": f"terminated_column {terminated_column!r}",
             "truncated": f"truncated_column {truncated_column!r}",
             "episode": f"episode_column {episode_column!r}",
             "environment": f"environment_column {environment_column!r}"}
    table = assemble_rows(
        observations=obs, actions=act, rewards=rew, next_observations=nxt,
        terminated=column(terminated_column), truncated=column(truncated_column),
        episode=column(episode_column),
        environment=environment if environment_column is None else column(environment_column),
        state_names=[str(c) for c in states], action_names=action_names,
        discrete_actions=discrete_actions, n_actions=n_actions, names=names,
    )
    if action_names is None:
        name = str(actions[0])
        table = TransitionTable(
            table.observations, table.actions, table.rewards, table.next_observations,
            table.environment, table.episode, table.terminated, table.truncated,
            table.state_names, [f"{name}_{k}" for k in range(table.action_dim)],
            table.accounting,
        )
    return table
