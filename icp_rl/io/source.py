"""``DataSource``: what every table input becomes once [`open_source`][icp_rl.io.open_source]
has recognised it.

A source knows its column names, describes itself for messages, reduces named columns to
per-environment moments in one pass ([`SourceMoments`][icp_rl.io.SourceMoments])
and, where the data allow, hands over its rows as a DataFrame. The implementations are
[`FrameSource`][icp_rl.io.FrameSource] (pandas),
[`ParquetSource`][icp_rl.io.ParquetSource] (files, directories, globs, pyarrow
Datasets, Hive partitions included), [`DaskSource`][icp_rl.io.DaskSource] and
[`MappingSource`][icp_rl.io.MappingSource] (one table per environment).
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

import pandas as pd

from .accumulate import FROM_COLUMN, SourceMoments

__all__ = ["DataSource", "DEFAULT_ENVIRONMENT", "FROM_COLUMN", "check_batch_rows"]

#: The name of the environment column when none is given (the transition layout's).
DEFAULT_ENVIRONMENT = "environment"


def check_batch_rows(batch_rows: Any) -> None:
    """A positive integer or None (ValueError otherwise)."""
    if batch_rows is not None and (isinstance(batch_rows, bool) or int(batch_rows) < 1):
        raise ValueError(f"batch_rows must be a positive integer, got {batch_rows!r}")


class DataSource(ABC):
    """A table input, recognised once: columns, a description, moments, rows.

    Subclasses implement ``column_names``, ``describe`` and ``source_moments`` (and
    ``to_frame`` where the rows can be had). Open one with
    [`open_source`][icp_rl.io.open_source] rather than directly.

    Parameters
    ----------
    environment : str, optional
        The name of the column of environment labels (default ``"environment"``).

    Attributes
    ----------
    kind : str
        The name of the recognised kind (``"dataframe"``, ``"parquet"``, ...).
    in_memory : bool
        Whether the rows are in memory already.

    Examples
    --------
    >>> import pandas as pd
    >>> from icp_rl.io import open_source
    >>> src = open_source(pd.DataFrame({"x": [0.0, 1.0, 2.0, 3.0], "e": list("aabb")}),
    ...                   environment="e")
    >>> src.kind, src.column_names, src.environment, src.describe()
    ('dataframe', ('x', 'e'), 'e', 'the DataFrame')
    >>> [float(m.mean[0]) for m in src.moments(["x"]).moments.per_environment]
    [0.5, 2.5]
    """

    kind: str = "source"
    in_memory: bool = False

    def __init__(self, *, environment: str | None = None):
        if environment is not None and not isinstance(environment, str):
            raise TypeError("environment must be the name (str) of the column of environment "
                            f"labels, got {type(environment).__name__}")
        self._environment = environment

    @property
    def environment(self) -> str:
        """The name of the column of environment labels."""
        return self._environment or DEFAULT_ENVIRONMENT

    def with_environment(self, environment: str | None) -> DataSource:
        """This source with another environment column name (a shallow copy; itself when
        the name is None or the same)."""
        if environment is None or environment == self._environment:
            return self
        out = copy.copy(self)
        DataSource.__init__(out, environment=environment)
        return out

    def as_member(self, label: Any) -> DataSource:
        """This source as the table of environment ``label`` in a mapping (messages name
        the label where the source's own description would not)."""
        return self

    @property
    @abstractmethod
    def column_names(self) -> tuple[str, ...]:
        """Every column the source can give, partition columns included."""

    @property
    def partition_columns(self) -> tuple[str, ...]:
        """Columns whose value is fixed per file or per mapping member (Hive partition keys,
        a mapping's environment); they are not stored in the rows."""
        return ()

    @abstractmethod
    def describe(self) -> str:
        """The source in words, for messages (``"the DataFrame"``, a path, ...)."""

    def moments(self, columns: Sequence[str], *, environment: str | None = None,
                batch_rows: int | None = None) -> SourceMoments:
        """Per-environment moments of ``columns``, in one pass.

        Parameters
        ----------
        columns : sequence of str
            Numeric columns.
        environment : str, optional
            The column of environment labels (default: the source's ``environment``).
        batch_rows : int, optional
            Rows per chunk (Parquet record batches, DataFrame slices).

        Returns
        -------
        SourceMoments
        """
        check_batch_rows(batch_rows)
        return self.source_moments(list(columns), environment or self.environment,
                                   batch_rows, FROM_COLUMN)

    @abstractmethod
    def source_moments(self, columns: list[str], environment: str, batch_rows: int | None,
                       label: Any) -> SourceMoments:
        """The moments pass. ``label`` is ``FROM_COLUMN`` (read ``environment``), or the one
        environment label of every row (a mapping member: no environment column is read)."""

    def to_frame(self, columns: Sequence[str] | None = None) -> pd.DataFrame:
        """The rows as a DataFrame (all columns, or ``columns``), loaded into memory."""
        raise TypeError(f"{self.describe()} cannot give its rows as a DataFrame; use its "
                        "moments")

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.describe()}, environment={self.environment!r})"
