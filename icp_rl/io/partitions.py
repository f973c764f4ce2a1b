"""Partition columns of Parquet sources: values fixed per file, held in the file's path.

A Hive-partitioned directory (``logs/env=g8/day=3/part.parquet``) or a
``pyarrow.dataset.Dataset`` opened with ``partitioning=`` stores some columns in the paths
of its files, not in the files. Each file then has a mapping ``{column: value}``; a column
that is missing from a file's path (or ``__HIVE_DEFAULT_PARTITION__``) has the value None
there, which is an error only when the column is read.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from typing import Any
from urllib.parse import unquote

__all__ = ["Partitions", "hive_partitions", "dataset_partitions", "NULL_PARTITION"]

#: The Hive name of a missing partition value.
NULL_PARTITION = "__HIVE_DEFAULT_PARTITION__"
_INTEGER = re.compile(r"^[+-]?\d+$")


class Partitions:
    """Partition columns, their types and each file's values.

    Attributes
    ----------
    columns : tuple of str
        In order of first appearance.
    types : dict
        ``column -> pyarrow type`` (integers ``int64`` in Hive paths, else ``string``).
    values : list of dict
        One ``{column: value or None}`` per file.
    """

    def __init__(self, columns: Sequence[str], types: dict[str, Any],
                 values: list[dict[str, Any]]):
        self.columns = tuple(columns)
        self.types = dict(types)
        self.values = [{c: v.get(c) for c in self.columns} for v in values]

    @classmethod
    def none(cls, n_files: int) -> Partitions:
        return cls((), {}, [{} for _ in range(n_files)])

    def without(self, physical: Sequence[str]) -> Partitions:
        """Without the columns that the files hold themselves (the file's column wins)."""
        keep = [c for c in self.columns if c not in set(physical)]
        return Partitions(keep, {c: self.types[c] for c in keep}, self.values)


def _segments(path: str, base: str) -> list[tuple[str, str]]:
    rel = os.path.relpath(os.path.dirname(os.path.abspath(path)), os.path.abspath(base))
    if rel.startswith(os.pardir):
        return []
    parts = [] if rel == os.curdir else rel.split(os.sep)
    return [tuple(p.split("=", 1)) for p in parts if "=" in p and not p.startswith("=")]


def hive_partitions(files: Sequence[str], base: str) -> Partitions:
    """The ``key=value`` directories between ``base`` and each file.

    Values are URI-decoded; a key whose every value is an integer is an integer column,
    else a string column (as pyarrow's ``partitioning="hive"`` infers).

    Examples
    --------
    >>> p = hive_partitions(["logs/env=g8/day=3/a.parquet", "logs/env=h1/day=4/b.parquet"],
    ...                     "logs")
    >>> p.columns, p.values
    (('env', 'day'), [{'env': 'g8', 'day': 3}, {'env': 'h1', 'day': 4}])
    """
    import pyarrow as pa

    raw = [dict(_segments(f, base)) for f in files]
    columns: list[str] = []
    for r in raw:
        columns += [k for k in r if k not in columns]
    if not columns:
        return Partitions.none(len(files))
    types, values = {}, [{} for _ in files]
    for c in columns:
        texts = [None if r.get(c) in (None, NULL_PARTITION) else unquote(r[c]) for r in raw]
        integer = all(t is None or _INTEGER.match(t) for t in texts)
        types[c] = pa.int64() if integer else pa.string()
        for v, t in zip(values, texts):
            v[c] = None if t is None else (int(t) if integer else t)
    return Partitions(columns, types, values)


def dataset_partitions(dataset: Any, fragments: Sequence[Any]) -> Partitions:
    """The partition columns of a pyarrow Dataset and each fragment's values."""
    import pyarrow.dataset as ds

    partitioning = getattr(dataset, "partitioning", None)
    columns = list(partitioning.schema.names) if partitioning is not None else []
    values = []
    for fragment in fragments:
        expression = getattr(fragment, "partition_expression", None)
        keys = ds.get_partition_keys(expression) if expression is not None else {}
        columns += [k for k in keys if k not in columns]
        values.append(dict(keys))
    names = set(dataset.schema.names)
    columns = [c for c in columns if c in names]
    return Partitions(columns, {c: dataset.schema.field(c).type for c in columns}, values)


def glob_base(pattern: str) -> str:
    """The directory before the first wildcard of a glob pattern."""
    head = re.split(r"[*?\[]", pattern, maxsplit=1)[0]
    return os.path.dirname(head) or os.curdir
