"""A pandas DataFrame as a [`DataSource`][icp_rl.io.DataSource]: rows in memory, read
in chunks of ``CHUNK_ROWS`` rows (one chunk copied at a time)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import pandas as pd

from .accumulate import CHUNK_ROWS, SourceMoments, frame_moments
from .source import DataSource

__all__ = ["FrameSource", "NamedFrameSource"]


class NamedFrameSource(DataSource):
    """What the pandas and the Dask source share: a frame with columns, a name for messages
    about the whole source and a ``where`` for messages about one column or row. A
    subclass sets ``frame_kind`` (what the type check says), ``is_frame`` (the check) and
    ``member_name`` (its name as one member of a mapping)."""

    frame_kind = "frame"
    member_name = "the frame"
    member_where = ""

    @staticmethod
    def is_frame(frame: Any) -> bool:
        raise NotImplementedError

    def __init__(self, frame: Any, *, environment: str | None = None, name: str,
                 where: str):
        if not self.is_frame(frame):
            raise TypeError(f"frame must be a {self.frame_kind}, got {type(frame).__name__}")
        super().__init__(environment=environment)
        self.frame = frame
        self.name = name
        self.where = where

    def as_member(self, label: Any) -> NamedFrameSource:
        return type(self)(self.frame, environment=self._environment,
                          name=f"{self.member_name} of environment {label!r}",
                          where=f"mapping[{label!r}]{self.member_where}")

    @property
    def column_names(self) -> tuple[str, ...]:
        return tuple(map(str, self.frame.columns))

    def describe(self) -> str:
        return self.name


class FrameSource(NamedFrameSource):
    """A pandas DataFrame.

    Parameters
    ----------
    frame : pandas.DataFrame
    environment : str, optional
        The column of environment labels.
    name : str
        The frame in messages about the source as a whole (``describe()``).
    where : str
        The frame in messages about one of its columns or rows.

    Examples
    --------
    >>> import pandas as pd
    >>> src = FrameSource(pd.DataFrame({"x": [1.0, 2.0, 4.0], "e": [0, 0, 1]}))
    >>> s = src.moments(["x"], environment="e")
    >>> s.labels, s.moments.sizes.tolist(), s.accounting
    ((0, 1), [2, 1], {'read': 3, 'kept': 3, 'batches': 1})
    """

    kind = "dataframe"
    in_memory = True

    frame_kind = "pandas DataFrame"
    member_name = "the DataFrame"

    @staticmethod
    def is_frame(frame: Any) -> bool:
        return isinstance(frame, pd.DataFrame)

    def __init__(self, frame: pd.DataFrame, *, environment: str | None = None,
                 name: str = "the DataFrame", where: str = "df"):
        super().__init__(frame, environment=environment, name=name, where=where)

    def source_moments(self, columns: list[str], environment: str, batch_rows: int | None,
                       label: Any) -> SourceMoments:
        acc = frame_moments(self.frame, columns, environment, where=self.where,
                            chunk_rows=batch_rows or CHUNK_ROWS, label=label)
        return acc.result(batches=acc.chunks)

    def to_frame(self, columns: Sequence[str] | None = None) -> pd.DataFrame:
        """The frame itself (no copy), or its ``columns``."""
        if columns is None:
            return self.frame
        missing = [c for c in columns if c not in self.frame.columns]
        if missing:
            raise ValueError(f"{self.name} has no column(s) {missing}; its columns are "
                             f"{list(self.column_names)[:30]}")
        return self.frame[list(columns)]
