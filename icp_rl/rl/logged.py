"""Logged transitions of any size reduced, in one pass, to what linear MISA needs.

Linear MISA regresses the reward and each next-state variable on the current state (and
actions). All of its ICP calls follow from the per-environment moments of the
``2 d + a + 1`` columns ``[state, actions, reward, next state]``, computed here once from
any input that [`icp_rl.io.open_source`][icp_rl.io.open_source] recognises: a
[`TransitionTable`][icp_rl.rl.TransitionTable] or a replay buffer (chunk by
chunk, no copy of the data), a DataFrame or Parquet files in the
[`TransitionLayout`][icp_rl.rl.TransitionLayout] (streamed in record batches), a
Dask DataFrame (per partition, merged by a tree reduction), Minari / HDF5 episodes
(episode by episode), or a mapping ``{environment label: any of these}``.

[`open_transitions`][icp_rl.rl.logged.open_transitions] is the one door of
``select_causal_state`` and ``model_irrelevance_test``;
[`load_transitions`][icp_rl.rl.logged.load_transitions] (the rows in memory) and
[`stream_transitions`][icp_rl.rl.logged.stream_transitions] (the moments in one pass) read
what it opened.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import pandas as pd

from ..causal.moments import EnvironmentMoments, Moments
from ..io.accumulate import CHUNK_ROWS, PartialMoments, SourceMoments
from ..io.kinds import open_source, recognise
from ..io.mapping_source import MappingSource, member_frame
from ..io.source import DataSource
from .layout import TransitionLayout
from .moments import TransitionMoments
from .sources import BufferSource, table_moments
from .table_io import dataframe_fields
from .transitions import TransitionTable

__all__ = ["TransitionMoments", "transition_moments", "open_transitions", "load_transitions",
           "stream_transitions", "holds_buffers", "can_load", "is_streamed_source",
           "table_moments", "moment_records", "from_moment_records", "NEEDS_ENVIRONMENTS"]

#: The error for one buffer without environment labels.
NEEDS_ENVIRONMENTS = ("a single buffer needs environments= (one label per transition); or "
                      "pass {label: buffer} or a list of buffers, one per environment")
_STREAMED_KINDS = ("parquet", "dataset", "dask", "hdf5_episodes")


def is_streamed_source(obj: Any) -> bool:
    """Parquet paths and Datasets, Dask DataFrames, DataFrames in the layout and HDF5
    episode files: the inputs read in one pass without loading them (asked of
    [`icp_rl.io.recognise`][icp_rl.io.recognise]).

    Examples
    --------
    >>> is_streamed_source("logs/*.parquet"), is_streamed_source("runs/lab.h5")
    (True, True)
    >>> is_streamed_source([1, 2])
    False
    """
    if isinstance(obj, pd.DataFrame):
        return TransitionLayout().matches(obj.columns)
    if isinstance(obj, DataSource):
        return True
    kind = recognise(obj, nested=False)
    return kind is not None and kind.name in _STREAMED_KINDS


def open_transitions(buffer: Any, *, environments: Any = None,
                     layout: TransitionLayout | None = None) -> DataSource:
    """Open any input of ``select_causal_state`` / ``model_irrelevance_test``.

    A list or tuple of sources is the mapping ``{0: first, 1: second, ...}``; everything
    else goes to [`icp_rl.io.open_source`][icp_rl.io.open_source] as it is (an
    unsupported input is its ``TypeError``). ``environments`` (one label, or one per row)
    labels a single buffer in memory.

    Parameters
    ----------
    buffer : any input ``open_source`` recognises, or a list / tuple of them
    environments : label or array-like, optional
    layout : TransitionLayout, optional
        The column names of tables (and of the environment column).

    Returns
    -------
    DataSource

    Examples
    --------
    >>> import numpy as np
    >>> t = TransitionTable(np.zeros((2, 1)), np.zeros((2, 0)), np.ones(2), np.ones((2, 1)),
    ...                     environment="a")
    >>> src = open_transitions([t, t])
    >>> src.kind, list(src.members), load_transitions(src).environment_labels
    ('mapping', [0, 1], (0, 1))
    """
    if isinstance(buffer, Sequence) and not isinstance(buffer, (str, bytes)):
        buffer = dict(enumerate(buffer))
    if isinstance(buffer, Mapping) and not buffer:
        raise ValueError("buffer is empty; pass at least two environments' transitions")
    src = open_source(_opened_members(buffer, layout), layout=layout)
    if environments is None:
        return src
    if isinstance(src, MappingSource):
        raise TypeError("environments= is only for a single buffer; a mapping or sequence "
                        "already says which environment each buffer comes from")
    if not isinstance(src, BufferSource):
        env = (layout or TransitionLayout()).environment
        raise TypeError("environments= is for a single in-memory buffer; a table in the "
                        f"transition layout carries its {env!r} column")
    return src.with_labels(environments)


def _opened_members(buffer: Any, layout: TransitionLayout | None) -> Any:
    """A mapping's tables opened one by one (each recognised once, by ``open_source``),
    else ``buffer`` as it is: also a mapping that is one buffer (D4RL-style arrays) or has
    a value that is no table, for ``open_source``'s own answer (its message names that
    value)."""
    if not isinstance(buffer, Mapping):
        return buffer
    try:
        members = {key: open_source(value, layout=layout) for key, value in buffer.items()}
    except TypeError:
        return buffer
    for member in members.values():
        if isinstance(member, MappingSource):  # not a table: open_source says so
            return buffer
    return members


def _leaves(src: DataSource) -> list[DataSource]:
    return list(src.members.values()) if isinstance(src, MappingSource) else [src]


def holds_buffers(src: DataSource, in_memory: bool = True) -> bool:
    """Transitions in memory only: TransitionTables, replay buffers, Minari
    ``EpisodeData`` (alone or as the tables of a mapping); with ``in_memory=False``,
    Minari datasets and HDF5 episode files too."""
    for member in _leaves(src):
        if not (isinstance(member, BufferSource) and (member.in_memory or not in_memory)):
            return False
    return True


def can_load(src: DataSource) -> bool:
    """Whether ``load_transitions`` reads ``src``: buffers, Minari datasets, HDF5 episode
    files and DataFrames (not Parquet or Dask, which stream)."""
    return all(isinstance(m, BufferSource) or m.kind == "dataframe" for m in _leaves(src))


def _labelled(src: BufferSource, message: str = NEEDS_ENVIRONMENTS) -> BufferSource:
    if not src.labelled:
        raise TypeError(message)
    return src


def load_transitions(src: DataSource, layout: TransitionLayout | None = None
                     ) -> TransitionTable:
    """The rows of an opened source as one environment-tagged TransitionTable.

    A mapping's tables are concatenated in key order (a buffer labelled by its key; a
    table's own environment column must hold its key).
    """
    lay = layout or TransitionLayout()
    if isinstance(src, MappingSource):
        return TransitionTable.concatenate([
            _member_table(key, member, replace(lay, environment=src.environment))
            for key, member in src.members.items()])
    if isinstance(src, BufferSource):
        return _labelled(src).table()
    where = getattr(src, "where", src.describe())
    return TransitionTable(**dataframe_fields(src.to_frame(), lay, where))


def _member_table(key: Any, member: DataSource, lay: TransitionLayout) -> TransitionTable:
    if isinstance(member, BufferSource):
        return member.table()
    env = lay.environment
    columns = [c for c in member.column_names if c != env] + [env]
    frame = member_frame(key, member, env, columns)
    return TransitionTable(**dataframe_fields(frame, lay, f"mapping[{key!r}]"))


def stream_transitions(src: DataSource, layout: TransitionLayout | None = None,
                       batch_rows: int | None = None) -> TransitionMoments:
    """Per-environment moments of ``[state, actions, reward, next state]`` of an opened
    source, in one pass (buffers in memory:
    [`table_moments`][icp_rl.rl.sources.table_moments]; episodes:
    [`episode_moments`][icp_rl.rl.episodes.episode_moments]; tables: their columns in
    ``layout``)."""
    if isinstance(src, BufferSource):
        return _labelled(src).transition_moments(batch_rows)
    members = _leaves(src)
    if isinstance(src, MappingSource) and all(isinstance(m, BufferSource) for m in members):
        if holds_buffers(src):  # concatenated, as the rows are
            return table_moments(load_transitions(src), batch_rows or CHUNK_ROWS)
        out = None
        for member in members:  # e.g. one Minari dataset or HDF5 file per environment
            part = member.transition_moments(batch_rows)
            out = part if out is None else out.merge(part)
        return out
    lay = layout or TransitionLayout()
    r = lay.resolve(src.column_names, src.describe())
    stats = src.moments(list(r.moment_columns), environment=r.environment_column,
                        batch_rows=batch_rows)
    return TransitionMoments(stats, r.state_names, r.action_names)


def transition_moments(source: Any, *, layout: TransitionLayout | None = None,
                       batch_rows: int | None = None, environment: Any = None
                       ) -> TransitionMoments:
    """Per-environment moments of ``[state, actions, reward, next state]``, in one pass.

    Parameters
    ----------
    source : any input [`icp_rl.io.open_source`][icp_rl.io.open_source] recognises
        A TransitionTable or replay buffer, a DataFrame, Parquet path / directory / glob,
        pyarrow Dataset or Dask DataFrame in the
        [`TransitionLayout`][icp_rl.rl.TransitionLayout] (``obs_<name>``,
        ``next_obs_<name>``, ``action_<name>``, ``reward``, ``environment``), a Minari
        dataset or HDF5 episode file, or a mapping ``{environment label: any of these}``.
    layout : TransitionLayout, optional
        Other column names.
    batch_rows : int, optional
        Rows per record batch or chunk (bounds the memory of a streamed source).
    environment : label, optional
        For a source without environment labels (a replay buffer, a Minari dataset, an
        HDF5 episode file): its environment label.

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
    src = open_source(source, layout=layout)
    if isinstance(src, BufferSource) and not src.labelled:
        if environment is None:
            raise TypeError("environment is required for replay buffers, Minari datasets "
                            "and HDF5 episode files: the label of the environment the data "
                            "came from")
        src = src.as_member(environment)
    elif environment is not None:
        raise TypeError("environment= labels a source without labels of its own (a replay "
                        "buffer, a Minari dataset, an HDF5 episode file); tables carry an "
                        "environment column (set its name with layout=TransitionLayout("
                        "environment=...))")
    return stream_transitions(src, layout, batch_rows)


def moment_records(frame: Any, layout: TransitionLayout | None = None) -> pd.DataFrame:
    """Moments of one part of a table, one row per environment, as plain values.

    The function to map over the partitions of a distributed table (e.g. Spark's
    ``mapInPandas``): each row holds ``environment`` (as a string), ``n``, and the
    moments as lists of floats - ``origin`` (a data row), ``offset`` (the mean relative to
    it), ``comoment`` (the centred cross products of the columns divided by ``scale``,
    powers of two; flattened row-major) and ``scale`` - and the ``columns`` they are of.
    Merge the rows of all parts with [`from_moment_records`][icp_rl.rl.from_moment_records].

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
    """Merge the rows of [`moment_records`][icp_rl.rl.moment_records] from every part
    (exactly) into
    [`TransitionMoments`][icp_rl.rl.TransitionMoments] for
    [`icp_rl.select_causal_state`][icp_rl.select_causal_state].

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
