"""A ``dask.dataframe.DataFrame`` as a [`DataSource`][icp_rl.io.DataSource]: moments per
partition where the partition lives, merged by a tree reduction
([`dask_frame_moments`][icp_rl.io.dask_moments.dask_frame_moments])."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import pandas as pd

from .accumulate import SourceMoments
from .dask_moments import dask_frame_moments, is_dask_collection
from .frame_source import NamedFrameSource

__all__ = ["DaskSource", "is_dask_dataframe"]


def is_dask_dataframe(obj: Any) -> bool:
    """A Dask collection with columns (a Dask DataFrame; dask is not imported)."""
    return is_dask_collection(obj) and hasattr(obj, "columns")


class DaskSource(NamedFrameSource):
    """A Dask DataFrame.

    Parameters
    ----------
    frame : dask.dataframe.DataFrame
    environment : str, optional
        The column of environment labels.
    name : str
        The frame in messages (``describe()``).
    where : str
        Its partitions in messages about a column or row (``"partition 3"``).

    Examples
    --------
    >>> import numpy as np, pandas as pd, dask, dask.dataframe as dd
    >>> df = pd.DataFrame({"x": np.arange(6.0), "e": [0, 1] * 3})
    >>> src = DaskSource(dd.from_pandas(df, npartitions=2), environment="e")
    >>> with dask.config.set(scheduler="threads"):
    ...     s = src.moments(["x"])
    >>> s.moments.sizes.tolist(), s.accounting
    ([3, 3], {'read': 6, 'kept': 6, 'partitions': 2})
    """

    kind = "dask"

    frame_kind = "dask.dataframe.DataFrame"
    member_name = "the Dask DataFrame"
    member_where = " partition"

    @staticmethod
    def is_frame(frame: Any) -> bool:
        return is_dask_dataframe(frame)

    def __init__(self, frame: Any, *, environment: str | None = None,
                 name: str = "the Dask DataFrame", where: str = "partition"):
        super().__init__(frame, environment=environment, name=name, where=where)

    def source_moments(self, columns: list[str], environment: str, batch_rows: int | None,
                       label: Any) -> SourceMoments:
        return dask_frame_moments(self.frame, columns, environment, label=label,
                                  name=self.name, where=self.where)

    def to_frame(self, columns: Sequence[str] | None = None) -> pd.DataFrame:
        """The rows, computed into one pandas DataFrame."""
        frame = self.frame if columns is None else self.frame[list(columns)]
        return frame.compute()
