"""Logged transitions of any size reduced, in one pass, to what linear MISA needs.

Linear MISA regresses the reward and each next-state variable on the current state (and
actions). All of its ICP calls follow from the per-environment moments of the
``2 d + a + 1`` columns ``[state, actions, reward, next state]``, computed here once from
a [`TransitionTable`][icp_rl.rl.transitions.TransitionTable] (chunk by chunk, no copy of the data),
a DataFrame
or Parquet files in the [`TransitionLayout`][icp_rl.rl.layout.TransitionLayout] (streamed in record
batches), a Dask DataFrame (per partition, merged by a tree reduction), or Minari / HDF5
episodes (episode by episode).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pandas as pd

from ..causal.moments import EnvironmentMoments, Moments
from ..io.accumulate import CHUNK_ROWS, Accumulation, PartialMoments, SourceMoments
from ..io.sources import (
    column_names,
    describe_source,
    is_table_source,
    open_source,
    source_moments,
)
from .episodes import episode_moments, is_episode_source
from .layout import TransitionLayout
from .moments import TransitionMoments
from .transitions import TransitionTable

__all__ = ["TransitionMoments", "transition_moments", "is_streamed_source", "moment_records",
           "from_moment_records"]


def is_streamed_source(obj: Any) -> bool:
    """Parquet paths and Datasets, Dask DataFrames and DataFrames in the layout."""
    if isinstance(obj, pd.DataFrame):
        return TransitionLayout().matches(obj.columns)
    return is_table_source(obj) or _is_episode_file(obj)


def _is_episode_file(obj: Any) -> bool:
    return isinstance(obj, (str, os.PathLike)) and os.fspath(obj).lower().endswith(
        (".h5", ".hdf5"))


def table_moments(table: TransitionTable, chunk_rows: int = CHUNK_ROWS) -> TransitionMoments:
    """One chunked pass over a table's arrays (one chunk copied at a time)."""
    d, a = table.state_dim, table.action_dim
    layout = TransitionLayout()
    cols = layout.moment_columns(table.state_names, table.action_names)
    acc = Accumulation(cols)
    remap = acc.labels.codes_of(table.environment_labels)
    Z = np.empty((min(len(table), chunk_rows), 2 * d + a + 1))
    for start in range(0, len(table), chunk_rows):
        stop = min(start + chunk_rows, len(table))
        block = Z[:stop - start]
        block[:, :d] = table.observations[start:stop]
        block[:, d:d + a] = table.actions[start:stop]
        block[:, d + a] = table.rewards[start:stop]
        block[:, d + a + 1:] = table.next_observations[start:stop]
        # values were checked when the table was built
        acc.add(block, remap[table.environment_codes[start:stop]], "the table", checked=True)
    stats = acc.result()
    return TransitionMoments(
        SourceMoments(stats.moments, stats.columns, stats.labels, dict(table.accounting)),
        table.state_names, table.action_names, table)


def transition_moments(source: Any, *, layout: TransitionLayout | None = None,
                       batch_rows: int | None = None, environment: Any = None
                       ) -> TransitionMoments:
    """Per-environment moments of ``[state, actions, reward, next state]``, in one pass.

    Parameters
    ----------
    source : TransitionTable, DataFrame, Parquet path / directory / glob, pyarrow
        Dataset, Dask DataFrame, Minari dataset or HDF5 episode file
        Tables in the [`TransitionLayout`][icp_rl.rl.layout.TransitionLayout] (``obs_<name>``,
        ``next_obs_<name>``, ``action_<name>``, ``reward``, ``environment``).
    layout : TransitionLayout, optional
        Other column names.
    batch_rows : int, optional
        Rows per record batch or chunk (bounds the memory of a streamed source).
    environment : label, optional
        For Minari datasets and HDF5 episode files: their environment label.

    Returns
    -------
    TransitionMoments

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.rl import TransitionTable
    >>> rng = np.random.default_rng(0)
    >>> t = TransitionTable(rng.normal(size=(6, 2)), np.zeros((6, 0)), np.ones(6),
    ...                     rng.normal(size=(6, 2)), environment=[0, 0, 0, 1, 1, 1])
    >>> tm = transition_moments(t)
    >>> tm.stats.columns, tm.labels, tm.stats.moments.sizes.tolist()
    (('obs_x1', 'obs_x2', 'reward', 'next_obs_x1', 'next_obs_x2'), (0, 1), [3, 3])
    >>> df = t.to_dataframe()
    >>> bool(np.allclose(transition_moments(df).stats.moments.pooled().raw_comoment(),
    ...                  tm.stats.moments.pooled().raw_comoment()))
    True
    """
    if isinstance(source, TransitionTable):
        return table_moments(source, batch_rows or CHUNK_ROWS)
    if is_episode_source(source) or _is_episode_file(source):
        if environment is None:
            raise TypeError("environment is required for Minari datasets and HDF5 episode "
                            "files: the label of the environment the data came from")
        return episode_moments(source, environment=environment)
    if environment is not None:
        raise TypeError("environment= is for Minari and HDF5 sources; tables carry an "
                        "environment column (set its name with layout=TransitionLayout("
                        "environment=...))")
    lay = layout or TransitionLayout()
    src = open_source(source)
    r = lay.resolve(column_names(src), describe_source(src))
    stats = source_moments(src, list(r.moment_columns), r.environment_column,
                           batch_rows=batch_rows)
    return TransitionMoments(stats, r.state_names, r.action_names)


def moment_records(frame: Any, layout: TransitionLayout | None = None) -> pd.DataFrame:
    """Moments of one part of a table, one row per environment, as plain values.

    The function to map over the partitions of a distributed table (e.g. Spark's
    ``mapInPandas``): each row holds ``environment`` (as a string), ``n``, and the
    moments as lists of floats - ``origin`` (a data row), ``offset`` (the mean relative to
    it), ``comoment`` (the centred cross products of the columns divided by ``scale``,
    powers of two; flattened row-major) and ``scale`` - and the ``columns`` they are of.
    Merge the rows of all parts with [`from_moment_records`][icp_rl.rl.logged.from_moment_records].

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.rl import TransitionTable
    >>> t = TransitionTable(np.arange(8.0).reshape(4, 2), np.zeros((4, 0)), np.ones(4),
    ...                     np.ones((4, 2)), environment=["a", "b", "a", "b"])
    >>> rec = moment_records(t.to_dataframe())
    >>> rec[["environment", "n"]].to_dict("list")
    {'environment': ['a', 'b'], 'n': [2, 2]}
    """
    lay = layout or TransitionLayout()
    r = lay.resolve(frame.columns, "the partition")
    tm = transition_moments(frame, layout=lay)
    cols = list(r.moment_columns)
    return pd.DataFrame({
        "environment": [str(v) for v in tm.labels],
        "n": [m.n for m in tm.stats.moments.per_environment],
        "origin": [m.origin.tolist() for m in tm.stats.moments.per_environment],
        "offset": [m.offset.tolist() for m in tm.stats.moments.per_environment],
        "comoment": [m.comoment.ravel().tolist() for m in tm.stats.moments.per_environment],
        "scale": [m.scale.tolist() for m in tm.stats.moments.per_environment],
        "columns": [cols] * len(tm.labels),
    })


def from_moment_records(records: pd.DataFrame, layout: TransitionLayout | None = None
                        ) -> TransitionMoments:
    """Merge the rows of [`moment_records`][icp_rl.rl.logged.moment_records] from every part
    (exactly) into
    [`TransitionMoments`][icp_rl.rl.logged.TransitionMoments] for
    [`icp_rl.select_causal_state`][icp_rl.abstractions.linear_misa.select_causal_state].

    Examples
    --------
    >>> import numpy as np, pandas as pd
    >>> from icp_rl.rl import TransitionTable
    >>> rng = np.random.default_rng(0)
    >>> t = TransitionTable(rng.normal(size=(40, 2)), np.zeros((40, 0)), rng.normal(size=40),
    ...                     rng.normal(size=(40, 2)), environment=np.repeat(["a", "b"], 20))
    >>> df = t.to_dataframe()
    >>> parts = [moment_records(df.iloc[i:i + 15]) for i in range(0, 40, 15)]
    >>> merged = from_moment_records(pd.concat(parts))
    >>> whole = transition_moments(t)
    >>> bool(np.allclose(merged.stats.moments.per_environment[1].raw_comoment(),
    ...                  whole.stats.moments.per_environment[1].raw_comoment()))
    True
    """
    if not len(records):
        raise ValueError("records is empty: no part of the table held transitions")
    fields = ("environment", "n", "origin", "offset", "comoment", "scale")
    missing = [c for c in (*fields, "columns") if c not in records.columns]
    if missing:
        raise ValueError(f"records lack the column(s) {missing}; pass the rows that "
                         "moment_records returned")
    cols = [str(c) for c in records["columns"].iloc[0]]
    if any([str(c) for c in row] != cols for row in records["columns"]):
        raise ValueError("records describe different columns; every part must have the "
                         "same layout")
    lay = layout or TransitionLayout()
    r = lay.resolve(cols + [lay.environment], "the records")
    w = len(cols)
    total: PartialMoments | None = None
    for label, n, origin, offset, comoment, scale in records[list(fields)].itertuples(
            index=False):
        m = Moments(int(n), np.asarray(offset, dtype=np.float64),
                    np.asarray(comoment, dtype=np.float64).reshape(w, w),
                    np.asarray(scale, dtype=np.float64),
                    origin=np.asarray(origin, dtype=np.float64))
        part = PartialMoments([label], [m], int(n))
        total = part if total is None else total.merge(part)
    assert total is not None
    stats = SourceMoments(EnvironmentMoments(tuple(total.per_label)), tuple(cols),
                          tuple(total.labels), {"read": total.rows, "kept": total.rows,
                                                "parts": len(records)})
    return TransitionMoments(stats, r.state_names, r.action_names)
