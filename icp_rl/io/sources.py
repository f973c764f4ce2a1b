"""Thin functions over [`open_source`][icp_rl.io.open_source], for the modules that
ask one question of a table input: is it a table, its columns, its description, the
per-environment moments of named columns.

Table sources are a pandas DataFrame, a Parquet file / directory / glob, a
``pyarrow.dataset.Dataset``, a ``dask.dataframe.DataFrame`` and a mapping
``{environment label: one of these}``; every source is read in one pass, chunk by chunk;
pyarrow and dask are imported only for their sources.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .accumulate import SourceMoments
from .kinds import open_source, recognise
from .source import DataSource, check_batch_rows

__all__ = ["is_table_source", "column_names", "source_moments", "describe_source",
           "open_source"]

#: The kinds that ``is_table_source`` reports: one table each (a mapping of tables is
#: opened by ``open_source`` but not reported, because callers such as
#: ``select_causal_state`` read ``{label: buffer}`` mappings themselves).
SINGLE_TABLE_KINDS = ("dataframe", "parquet", "dataset", "dask")


def is_table_source(obj: Any) -> bool:
    """A DataFrame, Parquet path / Dataset, Dask DataFrame or open DataSource (nothing is
    read, neither pyarrow nor dask imported).

    Examples
    --------
    >>> import pandas as pd
    >>> is_table_source(pd.DataFrame()), is_table_source("logs/*.parquet"), is_table_source(3)
    (True, True, False)
    """
    if isinstance(obj, DataSource):
        return True
    kind = recognise(obj, nested=False)
    return kind is not None and kind.name in SINGLE_TABLE_KINDS


def describe_source(obj: Any) -> str:
    """The source in words, for messages (``"the DataFrame"``, a path, ...).

    Examples
    --------
    >>> import pandas as pd
    >>> describe_source(pd.DataFrame({"x": [1.0]}))
    'the DataFrame'
    """
    return open_source(obj).describe()


def column_names(obj: Any) -> tuple[str, ...]:
    """Every column of a table source (Hive partition columns included).

    Examples
    --------
    >>> import pandas as pd
    >>> column_names({"a": pd.DataFrame({"x": [1.0]}), "b": pd.DataFrame({"x": [2.0]})})
    ('x', 'environment')
    """
    return open_source(obj).column_names


def source_moments(obj: Any, columns: Sequence[str], environment: str, *,
                   batch_rows: int | None = None) -> SourceMoments:
    """Per-environment moments of ``columns`` of a table source, in one pass.

    Parameters
    ----------
    obj : DataFrame, Parquet path / glob / directory, pyarrow Dataset, Dask DataFrame,
        mapping ``{environment label: one of these}`` or DataSource
    columns : sequence of str
        Numeric columns.
    environment : str
        The column of environment labels (of a mapping: the name its keys take).
    batch_rows : int, optional
        Rows per chunk (Parquet record batches, DataFrame slices).

    Examples
    --------
    >>> import pandas as pd
    >>> df = pd.DataFrame({"x": [0.0, 1.0, 2.0, 3.0], "e": ["a", "a", "b", "b"]})
    >>> s = source_moments(df, ["x"], "e")
    >>> s.labels, s.moments.sizes.tolist(), [float(m.mean[0]) for m in s.moments.per_environment]
    (('a', 'b'), [2, 2], [0.5, 2.5])
    """
    check_batch_rows(batch_rows)
    src = obj if isinstance(obj, DataSource) else open_source(obj, environment=environment)
    return src.moments(columns, environment=environment, batch_rows=batch_rows)
