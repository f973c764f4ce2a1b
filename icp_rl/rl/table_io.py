"""Transition tables to and from DataFrames and Parquet files in the transition layout.

The engine of
[`TransitionTable.to_dataframe`][icp_rl.rl.TransitionTable.to_dataframe],
[`to_parquet`][icp_rl.rl.TransitionTable.to_parquet],
[`from_dataframe`][icp_rl.rl.TransitionTable.from_dataframe] and
[`read_parquet`][icp_rl.rl.TransitionTable.read_parquet]. Tables are read by
their attributes, and what is read from a frame comes back as the arguments that build a
table, so this module sits below [`icp_rl.rl.transitions`][icp_rl.rl.transitions] and does
not import it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ..io.frames import frame_block, frame_column
from ..io.parquet import ParquetSource
from .layout import TransitionLayout

__all__ = ["table_to_dataframe", "table_to_parquet", "dataframe_fields", "parquet_frame"]


def table_to_dataframe(table: Any, layout: TransitionLayout | None = None) -> pd.DataFrame:
    """One row per transition of ``table`` (a ``TransitionTable``) in ``layout``."""
    lay = layout or TransitionLayout()
    cols: dict[str, Any] = {}
    for j, name in enumerate(table.state_names):
        cols[lay.obs_prefix + name] = table.observations[:, j]
    for j, name in enumerate(table.action_names):
        cols[lay.action_prefix + name] = table.actions[:, j]
    cols[lay.reward] = table.rewards
    for j, name in enumerate(table.state_names):
        cols[lay.next_prefix + name] = table.next_observations[:, j]
    cols[lay.environment] = table.environment
    cols[lay.episode] = table.episode
    cols[lay.terminated] = table.terminated
    cols[lay.truncated] = table.truncated
    return pd.DataFrame(cols)


def table_to_parquet(table: Any, path: Any, **kwargs: Any) -> None:
    """Write ``table`` (a ``TransitionTable``) to Parquet in the default layout.

    Environment labels must be all strings or all integers (TypeError otherwise);
    ``kwargs`` go to ``pyarrow.parquet.write_table``.
    """
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError("writing Parquet needs pyarrow: pip install 'icp_rl[io]'") from exc
    frame = table_to_dataframe(table)
    labels = table.environment_labels
    if not all(isinstance(v, (str, int, np.integer)) and not isinstance(v, bool)
               for v in labels) or len({type(v) for v in labels}) > 1:
        raise TypeError("to_parquet writes environment labels that are all strings or all "
                        f"integers; got {list(labels)}; relabel with with_environment()")
    if labels and isinstance(labels[0], str):
        frame[TransitionLayout().environment] = frame["environment"].astype(str)
    pq.write_table(pa.Table.from_pandas(frame, preserve_index=False), path, **kwargs)


def _optional_column(df: pd.DataFrame, col: str | None, kind: str,
                     where: str) -> np.ndarray | None:
    """An optional episode (integer ids) or flag column; None when absent."""
    if col is None:
        return None
    s = df[col]
    if s.isna().any():
        raise ValueError(f"{where}: column {col!r} has missing values")
    arr = s.to_numpy()
    if kind == "episode" and arr.dtype.kind == "f" and np.all(arr == np.round(arr)):
        arr = arr.astype(np.int64)
    if kind == "episode" and arr.dtype.kind not in "iu":
        raise TypeError(f"{where}: column {col!r} must hold integer episode ids, got "
                        f"dtype {arr.dtype}")
    return arr


def dataframe_fields(df: pd.DataFrame, layout: TransitionLayout | None = None,
                     where: str = "df") -> dict[str, Any]:
    """The keyword arguments of ``TransitionTable`` read from a DataFrame in ``layout``.

    Errors name ``where`` and the column; ``accounting`` counts the rows read and kept.

    Examples
    --------
    >>> import pandas as pd
    >>> df = pd.DataFrame({"obs_x": [0.0, 1.0], "reward": [1.0, 0.0],
    ...                    "next_obs_x": [1.0, 2.0], "environment": ["a", "a"]})
    >>> fields = dataframe_fields(df)
    >>> fields["state_names"], fields["next_observations"].tolist(), fields["accounting"]
    (('x',), [[1.0], [2.0]], {'read': 2, 'kept': 2})
    """
    lay = layout or TransitionLayout()
    if not isinstance(df, pd.DataFrame):
        raise TypeError(f"df must be a pandas DataFrame, got {type(df).__name__}")
    r = lay.resolve(df.columns, where)
    env = df[r.environment_column]
    if env.isna().any():
        raise ValueError(f"{where}: column {r.environment_column!r} has missing environment "
                         "labels; give every transition one")
    n = len(df)
    return {
        "observations": frame_block(df, r.obs_columns, where),
        "actions": frame_block(df, r.action_columns, where),
        "rewards": frame_column(df, r.reward_column, where),
        "next_observations": frame_block(df, r.next_columns, where),
        "environment": env.to_numpy(),
        "episode": _optional_column(df, r.episode_column, "episode", where),
        "terminated": _optional_column(df, r.terminated_column, "flag", where),
        "truncated": _optional_column(df, r.truncated_column, "flag", where),
        "state_names": r.state_names, "action_names": r.action_names,
        "accounting": {"read": n, "kept": n},
    }


def parquet_frame(path: Any, layout: TransitionLayout | None = None
                  ) -> tuple[pd.DataFrame, str]:
    """The layout's columns of a Parquet file, directory or glob, and its description.

    Only the columns a table needs are read; read the frame with
    [`dataframe_fields`][icp_rl.rl.table_io.dataframe_fields] and the description as
    ``where``.
    """
    lay = layout or TransitionLayout()
    source = ParquetSource(path)
    r = lay.resolve(source.column_names, source.describe())
    wanted = list(r.moment_columns) + [r.environment_column] + [
        c for c in (r.episode_column, r.terminated_column, r.truncated_column) if c]
    return source.read_pandas(wanted), source.describe()
