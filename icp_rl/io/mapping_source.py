"""A mapping ``{environment label: table}`` as one [`DataSource`][icp_rl.io.source.DataSource]:
each member's rows belong to the environment of its key.

The environment column is virtual (the keys); it must not be a column of a member as well
(that would say two things about the rows' environments). Each member is read in its own
one pass (files, batches, partitions as its kind does) and the per-environment moments are
merged exactly, in key order.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import pandas as pd

from .accumulate import FROM_COLUMN, PartialMoments, SourceMoments, from_partial
from .source import DataSource

__all__ = ["MappingSource"]

_BRIEF = {"dataframe": "a DataFrame", "dask": "a Dask DataFrame"}
_SHOWN = 4


class MappingSource(DataSource):
    """One table per environment: ``{label: DataSource}``.

    Parameters
    ----------
    members : dict
        ``label -> DataSource`` (open them with [`open_source`][icp_rl.io.kinds.open_source],
        which opens a mapping of raw tables, files or frames for you).
    environment : str, optional
        The name of the column that the keys become (default ``"environment"``).

    Examples
    --------
    >>> import pandas as pd
    >>> from icp_rl.io import open_source
    >>> src = open_source({"lab": pd.DataFrame({"x": [1.0, 2.0]}),
    ...                    "field": pd.DataFrame({"x": [5.0]})}, environment="site")
    >>> src.column_names, src.describe()
    (('x', 'site'), "the mapping of 2 tables ('lab': a DataFrame, 'field': a DataFrame)")
    >>> s = src.moments(["x"])
    >>> s.labels, s.moments.sizes.tolist(), s.accounting
    (('lab', 'field'), [2, 1], {'read': 3, 'kept': 3, 'batches': 2, 'tables': 2})
    """

    kind = "mapping"

    def __init__(self, members: dict[Any, DataSource], *, environment: str | None = None):
        super().__init__(environment=environment)
        if not members:
            raise ValueError("the mapping holds no tables; pass {environment label: table} "
                             "with one table per environment")
        self.members = dict(members)
        env = self.environment
        for label, member in self.members.items():
            if not isinstance(member, DataSource):
                raise TypeError(f"mapping member {label!r} must be a DataSource, got "
                                f"{type(member).__name__}")
            if env in member.column_names:
                raise ValueError(
                    f"mapping member {label!r} ({member.describe()}) has a column {env!r}, "
                    f"the column the mapping's keys become; drop that column from the "
                    f"tables, name the keys' column otherwise (environment=...), or pass "
                    "the concatenated table, which carries its environments itself")

    def with_environment(self, environment: str | None) -> DataSource:
        if environment is None or environment == self._environment:
            return self
        return MappingSource(self.members, environment=environment)

    @property
    def column_names(self) -> tuple[str, ...]:
        """The columns every member has (in the first member's order), then the keys'."""
        first, *rest = self.members.values()
        common = [c for c in first.column_names if all(c in m.column_names for m in rest)]
        return (*common, self.environment)

    @property
    def partition_columns(self) -> tuple[str, ...]:
        first, *rest = self.members.values()
        common = [c for c in first.partition_columns
                  if all(c in m.partition_columns for m in rest)]
        return (*common, self.environment)

    @property
    def in_memory(self) -> bool:  # type: ignore[override]
        return all(m.in_memory for m in self.members.values())

    def describe(self) -> str:
        items = [f"{k!r}: {_BRIEF.get(m.kind) or m.describe()}"
                 for k, m in list(self.members.items())[:_SHOWN]]
        more = ", ..." if len(self.members) > _SHOWN else ""
        return f"the mapping of {len(self.members)} tables ({', '.join(items)}{more})"

    def source_moments(self, columns: list[str], environment: str, batch_rows: int | None,
                       label: Any) -> SourceMoments:
        if label is not FROM_COLUMN:
            raise TypeError("a mapping cannot be a member of a mapping")
        if environment != self.environment:
            raise ValueError(f"the environment column of {self.describe()} is "
                             f"{self.environment!r} (its keys), not {environment!r}; open "
                             f"it with environment={environment!r} to name the keys so")
        total, accounting = None, {}
        for key, member in self.members.items():
            stats = member.source_moments(columns, environment, batch_rows, key)
            part = PartialMoments(list(stats.labels), list(stats.moments.per_environment),
                                  stats.n)
            total = part if total is None else total.merge(part)
            for k, v in stats.accounting.items():
                if k not in ("read", "kept"):
                    accounting[k] = accounting.get(k, 0) + int(v)
        return from_partial(total, columns, **accounting, tables=len(self.members))

    def to_frame(self, columns: Sequence[str] | None = None) -> pd.DataFrame:
        """The members' rows, concatenated in key order, with the keys' column."""
        columns = list(self.column_names if columns is None else columns)
        env = self.environment
        own = [c for c in columns if c != env]
        frames = []
        for key, member in self.members.items():
            frame = member.to_frame(own)
            frames.append(frame.assign(**{env: [key] * len(frame)})[columns])
        return pd.concat(frames, ignore_index=True)
