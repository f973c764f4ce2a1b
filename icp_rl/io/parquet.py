"""Parquet files, directories, globs and ``pyarrow.dataset.Dataset`` read in record batches.

Each file is read once, batch by batch (``pre_buffer`` off, so a whole row group is not
buffered ahead); memory is bounded by the batch size, not the file size. Before any data
is read every file's footer is checked: a file that is not Parquet, a missing column or a
column whose type differs from the first file's is one error naming the file and column.
Hive partition columns (``env=g8/part.parquet``, a Dataset's ``partitioning``) are
columns whose value is fixed per file ([`icp_rl.io.partitions`][icp_rl.io.partitions]).
"""

from __future__ import annotations

import glob
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .accumulate import FROM_COLUMN, Accumulation, SourceMoments, group_rows
from .partitions import NULL_PARTITION, Partitions, dataset_partitions, glob_base, hive_partitions
from .source import DataSource

__all__ = ["ParquetSource", "is_parquet_source", "is_parquet_path", "is_pyarrow_dataset",
           "parquet_moments", "DEFAULT_BATCH_ROWS"]

#: Rows per record batch: 2^16 rows of 23 float64 columns are about 12 MB.
DEFAULT_BATCH_ROWS = 1 << 16
_SUFFIXES = (".parquet", ".pq", ".parq")
_GLOB = set("*?[")


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.dataset as ds
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError("reading Parquet needs pyarrow: pip install 'icp_rl[io]'") from exc
    return pa, ds


def is_pyarrow_dataset(obj: Any) -> bool:
    """A ``pyarrow.dataset.Dataset`` (pyarrow is not imported)."""
    return type(obj).__module__.startswith("pyarrow") and hasattr(obj, "get_fragments")


def is_parquet_path(obj: Any) -> bool:
    """A path (str or Path) to a Parquet file, a directory or a glob (nothing is read)."""
    if isinstance(obj, (str, os.PathLike)):
        text = os.fspath(obj)
        return (text.lower().endswith(_SUFFIXES) or bool(_GLOB & set(text))
                or os.path.isdir(text))
    return False


def is_parquet_source(obj: Any) -> bool:
    """A path (str or Path) to a Parquet file, a directory, a glob, or a pyarrow Dataset."""
    return is_pyarrow_dataset(obj) or is_parquet_path(obj)


class ParquetSource(DataSource):
    """The Parquet files of a path, directory, glob or pyarrow Dataset.

    Parameters
    ----------
    source : str, Path or pyarrow.dataset.Dataset
        A file, a directory (all ``*.parquet`` below it, sorted), a glob pattern
        (``"logs/*.parquet"``, sorted), or a Dataset (its fragments, in order).
        Directories named ``key=value`` between a directory (or a glob's fixed part) and
        its files are Hive partitions, and a Dataset's partitioning (``partitioning=
        "hive"``) gives partition columns likewise: each file's value is the one of every
        row of the file (a column of the files themselves takes precedence).
    environment : str, optional
        The column of environment labels (a partition column or a column of the files).

    Examples
    --------
    >>> import pandas as pd, tempfile, os
    >>> folder = tempfile.mkdtemp()
    >>> for i in range(2):
    ...     pd.DataFrame({"x": [1.0, 2.0], "e": ["a", "b"]}).to_parquet(
    ...         os.path.join(folder, f"part{i}.parquet"))
    >>> src = ParquetSource(os.path.join(folder, "*.parquet"))
    >>> len(src.files), src.column_names
    (2, ('x', 'e'))
    >>> for env in ("g8", "h1"):                       # Hive: env=<label>/part.parquet
    ...     os.makedirs(os.path.join(folder, "hive", f"env={env}"))
    ...     pd.DataFrame({"x": [1.0, 2.0]}).to_parquet(
    ...         os.path.join(folder, "hive", f"env={env}", "part.parquet"))
    >>> hive = ParquetSource(os.path.join(folder, "hive"), environment="env")
    >>> hive.column_names, hive.partition_columns, hive.moments(["x"]).labels
    (('x', 'env'), ('env',), ('g8', 'h1'))
    """

    kind = "parquet"

    def __init__(self, source: Any, *, environment: str | None = None):
        super().__init__(environment=environment)
        pa, ds = _pyarrow()
        self.source = source
        if isinstance(source, (str, os.PathLike)):
            files, base = self._files(os.fspath(source))
            self.fragments = [(f, self._fragment(ds, f)) for f in files]
        elif hasattr(source, "get_fragments"):
            self.fragments = [(getattr(f, "path", f"fragment {i}"), f)
                              for i, f in enumerate(source.get_fragments())]
            if not self.fragments:
                raise ValueError("the pyarrow Dataset has no fragments (files)")
        else:
            raise TypeError("source must be a Parquet path, directory, glob or a "
                            f"pyarrow.dataset.Dataset, got {type(source).__name__}")
        self.files = [f for f, _ in self.fragments]
        self.schemas = [self._schema(f, frag) for f, frag in self.fragments]
        physical = tuple(self.schemas[0].names)
        if isinstance(source, (str, os.PathLike)):
            parts = hive_partitions(self.files, base) if base else Partitions.none(
                len(self.files))
        else:
            parts = dataset_partitions(source, [frag for _, frag in self.fragments])
        self.partitions = parts.without(physical)
        self._columns = physical + self.partitions.columns

    @staticmethod
    def _files(text: str) -> tuple[list[str], str | None]:
        """The files of a path, and the directory Hive partitions are relative to."""
        if _GLOB & set(text):
            files = sorted(glob.glob(text, recursive=True))
            if not files:
                raise ValueError(f"{text}: no files match this pattern")
            return files, glob_base(text)
        if os.path.isdir(text):
            files = sorted(str(p) for p in Path(text).rglob("*")
                           if p.is_file() and p.suffix.lower() in _SUFFIXES)
            if not files:
                raise ValueError(f"{text}: the directory holds no .parquet files")
            return files, text
        if os.path.exists(text):
            return [text], None
        raise FileNotFoundError(f"{text}: no such file or directory")

    @staticmethod
    def _fragment(ds, path: str):
        try:
            return next(iter(ds.dataset(path, format="parquet").get_fragments()))
        except Exception as exc:  # pyarrow raises ArrowInvalid and friends
            raise ValueError(f"{path}: not a readable Parquet file ({exc})") from exc

    @staticmethod
    def _schema(path: str, fragment):
        try:
            return fragment.physical_schema
        except Exception as exc:
            raise ValueError(f"{path}: not a readable Parquet file ({exc})") from exc

    @property
    def column_names(self) -> tuple[str, ...]:
        """The first file's columns, then the partition columns."""
        return self._columns

    @property
    def partition_columns(self) -> tuple[str, ...]:
        return self.partitions.columns

    def describe(self) -> str:
        src = self.source
        return os.fspath(src) if isinstance(src, (str, os.PathLike)) else "the pyarrow Dataset"

    def check(self, numeric: Sequence[str], other: Sequence[str] = ()) -> None:
        """Every file has the columns, numeric ones numeric, and the first file's types;
        every file has a value of the partition columns asked for."""
        pa, _ = _pyarrow()
        parts = self.partitions
        for c in numeric:
            kind = parts.types.get(c)
            if kind is not None and not (pa.types.is_integer(kind) or pa.types.is_floating(
                    kind) or pa.types.is_boolean(kind)):
                raise TypeError(f"{self.describe()}: partition column {c!r} must be "
                                f"numeric, got {kind}")
        first_file, first = self.files[0], self.schemas[0]
        for path, schema, values in zip(self.files, self.schemas, parts.values):
            names = set(schema.names)
            missing = [c for c in [*numeric, *other] if c not in names and c not in values]
            if missing:
                raise ValueError(f"{path}: no column(s) {missing}; the file has columns "
                                 f"{schema.names[:30]}")
            for c in [*numeric, *other]:
                if c in values:
                    if values[c] is None:
                        raise ValueError(f"{path}: the partition column {c!r} has no value "
                                         "for this file (a missing key=value directory or "
                                         f"{NULL_PARTITION}); give every file one")
                    continue
                kind = schema.field(c).type
                if c in numeric and not (pa.types.is_integer(kind) or pa.types.is_floating(kind)
                                         or pa.types.is_boolean(kind)):
                    raise TypeError(f"{path}: column {c!r} must be numeric, got {kind}")
                if c in first.names and first.field(c).type != kind:
                    raise TypeError(
                        f"{path}: column {c!r} has type {kind} but {first.field(c).type} in "
                        f"{first_file}; write every file with the same schema (mixed dtypes)")

    def batches(self, columns: Sequence[str], batch_rows: int = DEFAULT_BATCH_ROWS,
                ) -> Iterator[tuple[str, Any]]:
        """``(file, record batch)`` pairs of columns of the files, file by file, each row
        read once."""
        for i in range(len(self.fragments)):
            yield from self.fragment_batches(i, columns, batch_rows)

    def fragment_batches(self, i: int, columns: Sequence[str],
                         batch_rows: int = DEFAULT_BATCH_ROWS) -> Iterator[tuple[str, Any]]:
        """``(file, record batch)`` pairs of the ``i``-th file (columns of the file)."""
        _, ds = _pyarrow()
        options = ds.ParquetFragmentScanOptions(pre_buffer=False, use_buffered_stream=True,
                                                buffer_size=1 << 20)
        path, fragment = self.fragments[i]
        try:
            yield from ((path, b) for b in fragment.to_batches(
                columns=list(columns), batch_size=int(batch_rows), batch_readahead=1,
                fragment_readahead=1, fragment_scan_options=options, use_threads=True))
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: reading failed ({exc})") from exc

    def read_pandas(self, columns: Sequence[str]) -> pd.DataFrame:
        """The columns of every file in one DataFrame (in memory); partition columns hold
        each file's value."""
        self.check([], columns)
        fixed = [c for c in columns if c in self.partitions.columns]
        if not fixed:
            frames = [b.to_pandas() for _, b in self.batches(columns)]
        else:
            read = [c for c in columns if c not in fixed]
            frames = []
            for i, values in enumerate(self.partitions.values):
                for _, b in self.fragment_batches(i, read):
                    frame = b.to_pandas()
                    frames.append(frame.assign(**{c: [values[c]] * len(frame)
                                                  for c in fixed})[list(columns)])
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(
            columns=list(columns))

    def source_moments(self, columns: list[str], environment: str, batch_rows: int | None,
                       label: Any) -> SourceMoments:
        return parquet_moments(self, columns, environment,
                               batch_rows=batch_rows or DEFAULT_BATCH_ROWS, label=label)

    def to_frame(self, columns: Sequence[str] | None = None) -> pd.DataFrame:
        """The columns (default: all, partition columns included), read into memory."""
        return self.read_pandas(list(self.column_names if columns is None else columns))


def _numeric(column, name: str, where: str, offset: int) -> np.ndarray:
    from .._arrays import _all_finite

    if column.null_count:
        raise ValueError(f"{where}: column {name!r} has {column.null_count} missing "
                         "value(s); drop or repair those transitions")
    values = column.to_numpy(zero_copy_only=False)
    if not _all_finite(values):
        bad = ~np.isfinite(values)
        raise ValueError(f"{where}: column {name!r} has {int(bad.sum())} NaN or infinite "
                         f"value(s) in this batch, first at row "
                         f"{offset + int(np.flatnonzero(bad)[0])} of the file; drop or "
                         "repair those transitions")
    return values


def _labels(column, name: str, where: str, acc: Accumulation) -> np.ndarray:
    pa, _ = _pyarrow()
    if column.null_count:
        raise ValueError(f"{where}: column {name!r} has {column.null_count} missing "
                         "environment label(s); give every transition one")
    enc = column if pa.types.is_dictionary(column.type) else column.dictionary_encode()
    remap = acc.labels.codes_of(enc.dictionary.to_pylist())
    return remap[enc.indices.to_numpy(zero_copy_only=False)]


def parquet_moments(source: Any, columns: Sequence[str], environment: str, *,
                    batch_rows: int = DEFAULT_BATCH_ROWS, label: Any = FROM_COLUMN
                    ) -> SourceMoments:
    """Per-environment moments of ``columns`` of a Parquet source, in one streamed pass.

    Partition columns (Hive directories, a Dataset's partitioning) hold each file's value;
    ``label``, when given, is the environment of every row (no environment column is read).

    Examples
    --------
    >>> import numpy as np, pandas as pd, tempfile, os
    >>> path = os.path.join(tempfile.mkdtemp(), "t.parquet")
    >>> pd.DataFrame({"x": np.arange(6.0), "y": np.arange(6.0) ** 2,
    ...               "env": list("aabbab")}).to_parquet(path)
    >>> stats = parquet_moments(path, ["x", "y"], "env", batch_rows=4)
    >>> stats.labels, stats.moments.sizes.tolist(), stats.accounting
    (('a', 'b'), [3, 3], {'read': 6, 'kept': 6, 'files': 1, 'batches': 2})
    """
    src = source if isinstance(source, ParquetSource) else ParquetSource(source)
    columns = list(columns)
    src.check(columns, [environment] if label is FROM_COLUMN else [])
    acc = Accumulation(columns)
    Z = None
    for i, values in enumerate(src.partitions.values):
        fixed = {c: values[c] for c in [*columns, environment] if c in values}
        if label is not FROM_COLUMN:
            fixed[environment] = label
        read = [c for c in columns if c not in fixed] + (
            [] if environment in fixed else [environment])
        offset = 0
        for path, batch in src.fragment_batches(i, read, batch_rows):
            m = batch.num_rows
            offset += m
            if not m:
                continue
            if Z is None or Z.shape[0] < m:
                Z = np.empty((m, len(columns)), order="F")  # columns copied contiguously
            block = Z[:m]
            if environment in fixed:
                codes, order = acc.label_codes(fixed[environment], m, path, environment), None
            else:  # rows grouped by environment as they are copied
                codes, order = group_rows(_labels(batch.column(len(read) - 1), environment,
                                                  path, acc))
            _copy_columns(batch, columns, fixed, block, order, path, offset - m)
            acc.add(block, codes, path, checked=True)
    return acc.result(files=len(src.files), batches=acc.chunks)


def _copy_columns(batch: Any, columns: Sequence[str], fixed: dict[str, Any],
                  block: np.ndarray, order: np.ndarray | None, path: str, offset: int) -> None:
    """The batch's columns into ``block`` (rows in ``order``); fixed columns broadcast."""
    k = 0
    for j, name in enumerate(columns):
        if name in fixed:
            block[:, j] = fixed[name]
            continue
        values = _numeric(batch.column(k), name, path, offset)
        k += 1
        if order is None:
            block[:, j] = values
        elif values.dtype == np.float64:
            np.take(values, order, out=block[:, j])
        else:
            block[:, j] = values[order]
