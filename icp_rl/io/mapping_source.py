"""A mapping ``{environment label: table}`` as one [`DataSource`][icp_rl.io.DataSource]:
each member's rows belong to the environment of its key.

The environment column is virtual (the keys). A member may hold a column of that name as
well (a file written by ``TransitionTable.to_parquet`` holds its label in every row) only
when every one of its rows carries its key: a row with another label is an error naming
the member, the key and the label (the rows are never relabelled). Each member is read in
its own one pass (files, batches, partitions as its kind does) and the per-environment
moments are merged exactly, in key order.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import pandas as pd

from .._arrays import _label
from .accumulate import FROM_COLUMN, PartialMoments, SourceMoments, from_partial
from .source import DataSource

__all__ = ["MappingSource", "check_member_labels", "member_frame"]

_BRIEF = {"dataframe": "a DataFrame", "dask": "a Dask DataFrame"}
_SHOWN = 4


class MappingSource(DataSource):
    """One table per environment: ``{label: DataSource}``.

    Parameters
    ----------
    members : dict
        ``label -> DataSource`` (open them with [`open_source`][icp_rl.io.open_source],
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
        for label, member in self.members.items():
            if not isinstance(member, DataSource):
                raise TypeError(f"mapping member {label!r} must be a DataSource, got "
                                f"{type(member).__name__}")

    def with_environment(self, environment: str | None) -> DataSource:
        if environment is None or environment == self._environment:
            return self
        return MappingSource(self.members, environment=environment)

    @property
    def column_names(self) -> tuple[str, ...]:
        """The columns every member has (in the first member's order), then the keys'."""
        first, *rest = self.members.values()
        common = [c for c in first.column_names if c != self.environment
                  and all(c in m.column_names for m in rest)]
        return (*common, self.environment)

    @property
    def partition_columns(self) -> tuple[str, ...]:
        first, *rest = self.members.values()
        common = [c for c in first.partition_columns if c != self.environment
                  and all(c in m.partition_columns for m in rest)]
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
            own = environment in member.column_names  # its rows' labels must be the key
            stats = member.source_moments(columns, environment, batch_rows,
                                          FROM_COLUMN if own else key)
            if own:
                check_member_labels(key, member, environment, stats.labels)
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
        frames = [member_frame(key, member, self.environment, columns)
                  for key, member in self.members.items()]
        return pd.concat(frames, ignore_index=True)


def check_member_labels(key: Any, member: DataSource, environment: str,
                        labels: Sequence[Any]) -> None:
    """A member's own environment labels must all be its key (ValueError otherwise).

    Examples
    --------
    >>> import pandas as pd
    >>> from icp_rl.io import FrameSource
    >>> member = FrameSource(pd.DataFrame({"x": [1.0], "environment": ["g9"]}))
    >>> check_member_labels("g9", member, "environment", ["g9"])
    >>> check_member_labels("g8", member, "environment", ["g9"])
    Traceback (most recent call last):
    ...
    ValueError: mapping member 'g8' (the DataFrame) has rows labelled 'g9' in its ...
    """
    want = _label(key)
    bad = [v for v in labels if (type(v), v) != (type(want), want)]
    if bad:
        raise ValueError(
            f"mapping member {key!r} ({member.describe()}) has rows labelled "
            f"{', '.join(map(repr, bad[:3]))} in its environment column {environment!r}, "
            f"not its key {key!r}; a table of the mapping holds the rows of the "
            "environment of its key: key it by its own label, drop the column, name the "
            "keys' column otherwise (environment=...), or pass the concatenated table, "
            "which carries its environments itself")


def member_frame(key: Any, member: DataSource, environment: str,
                 columns: Sequence[str]) -> pd.DataFrame:
    """The ``columns`` of one member's rows, its key in the column ``environment`` (a
    column of the member's own is checked to hold the key)."""
    if environment in member.column_names:
        frame = member.to_frame(list(dict.fromkeys([*columns, environment])))
        check_member_labels(key, member, environment,
                            [_label(v) for v in pd.unique(frame[environment])])
        return frame[list(columns)]
    frame = member.to_frame([c for c in columns if c != environment])
    return frame.assign(**{environment: [key] * len(frame)})[list(columns)]
