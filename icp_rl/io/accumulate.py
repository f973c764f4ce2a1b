"""Per-environment moments of named columns, accumulated chunk by chunk from any source.

A source (DataFrame, Parquet record batches, Dask partitions, episodes) hands over chunks
of rows as a float64 block ``Z`` with per-row environment labels; labels get codes in
order of first appearance across the whole source, so every path gives the same
environments in the same order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from .._arrays import _all_finite, _label
from ..causal.moments import EnvironmentMoments, MomentAccumulator, Moments
from .frames import frame_block

__all__ = ["LabelIndex", "Accumulation", "SourceMoments", "PartialMoments", "CHUNK_ROWS",
           "FROM_COLUMN"]

#: Rows per chunk when a source in memory (a DataFrame, a TransitionTable) is split.
CHUNK_ROWS = 1 << 16


class _FromColumn:
    """The environment of every row is read from the environment column (the default)."""

    def __repr__(self) -> str:
        return "FROM_COLUMN"

    def __reduce__(self) -> str:  # one object, also after pickling (Dask worker processes)
        return "FROM_COLUMN"


#: The ``label`` that says "read each row's environment from the environment column"; any
#: other label is the one environment of every row (a member of a mapping of tables).
FROM_COLUMN: Any = _FromColumn()


class LabelIndex:
    """Environment labels -> codes 0, 1, ... in order of first appearance."""

    def __init__(self) -> None:
        self.labels: list[Any] = []
        self._index: dict[tuple[type, Any], int] = {}

    def codes_of(self, uniques: Sequence[Any]) -> np.ndarray:
        out = np.empty(len(uniques), dtype=np.int64)
        for j, raw in enumerate(uniques):
            label = _label(raw)
            key = (type(label), label)
            if key not in self._index:
                self._index[key] = len(self.labels)
                self.labels.append(label)
            out[j] = self._index[key]
        return out

    def encode(self, values: np.ndarray, where: str, column: str) -> np.ndarray:
        """Codes of per-row labels (a NaN or None label is an error naming the column)."""
        codes, uniques = pd.factorize(values, sort=False, use_na_sentinel=True)
        if (codes < 0).any():
            raise ValueError(f"{where}: column {column!r} has "
                             f"{int((codes < 0).sum())} missing environment label(s); give "
                             "every transition one")
        return self.codes_of(list(uniques))[codes]


@dataclass(frozen=True)
class SourceMoments:
    """Per-environment moments of ``columns`` and how the rows were read.

    Attributes
    ----------
    moments : EnvironmentMoments
        Of all ``columns``, in that order.
    columns : tuple of str
    labels : tuple
        Environment labels, in order of first appearance.
    accounting : dict
        ``read`` and ``kept`` rows (equal: rows are never dropped silently; a bad value is
        an error), plus ``files`` / ``batches`` / ``partitions`` where they apply.
    """

    moments: EnvironmentMoments
    columns: tuple[str, ...]
    labels: tuple
    accounting: dict[str, int] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.moments.sizes.sum())

    def index(self, names: Sequence[str]) -> list[int]:
        missing = [c for c in names if c not in self.columns]
        if missing:
            raise ValueError(f"no column(s) {missing}; the moments cover {list(self.columns)}")
        return [self.columns.index(c) for c in names]

    def block(self, columns: Sequence[str]) -> EnvironmentMoments:
        """Moments of the named columns (the response last) from the full moments."""
        return self.moments.select(np.asarray(self.index(columns)))


@dataclass
class PartialMoments:
    """Moments of one part of a source (a Dask partition), keyed by label; mergeable."""

    labels: list
    per_label: list[Moments]
    rows: int
    parts: int = 1

    def merge(self, other: PartialMoments) -> PartialMoments:
        labels = list(self.labels)
        per = list(self.per_label)
        keys = {(type(v), v): i for i, v in enumerate(labels)}
        for label, m in zip(other.labels, other.per_label):
            key = (type(label), label)
            if key in keys:
                per[keys[key]] = per[keys[key]].merge(m)
            else:
                keys[key] = len(labels)
                labels.append(label)
                per.append(m)
        return PartialMoments(labels, per, self.rows + other.rows, self.parts + other.parts)


class Accumulation:
    """Chunks of rows in, [`SourceMoments`][icp_rl.io.SourceMoments] out."""

    def __init__(self, columns: Sequence[str]):
        self.columns = tuple(columns)
        self.labels = LabelIndex()
        self.acc = MomentAccumulator(len(self.columns))
        self.rows = 0
        self.chunks = 0

    def add(self, Z: np.ndarray, codes: np.ndarray, where: str, checked: bool = False
            ) -> None:
        """Add a block (rows of ``columns``) whose environment codes came from
        ``self.labels``; non-finite values are reported naming ``where`` and the column
        (``checked``: the caller has checked them)."""
        if not checked:
            check_finite_block(Z, self.columns, where, self.rows)
        self.acc.add(Z, codes)
        self.rows += Z.shape[0]
        self.chunks += 1

    def partial(self) -> PartialMoments:
        stats = self.acc.result(len(self.labels.labels))
        return PartialMoments(list(self.labels.labels), list(stats.per_environment), self.rows)

    def label_codes(self, label: Any, m: int, where: str, column: str) -> np.ndarray:
        """``m`` codes of one environment ``label`` (a missing label is an error)."""
        if pd.api.types.is_scalar(label) and pd.isna(label):
            raise ValueError(f"{where}: column {column!r} has {m} missing environment "
                             "label(s); give every transition one")
        return np.full(m, self.labels.codes_of([label])[0], dtype=np.int64)

    def result(self, **accounting: int) -> SourceMoments:
        stats = self.acc.result(len(self.labels.labels))
        return SourceMoments(stats, self.columns, tuple(self.labels.labels),
                             {"read": self.rows, "kept": self.rows, **accounting})


def from_partial(part: PartialMoments, columns: Sequence[str], **accounting: int
                 ) -> SourceMoments:
    return SourceMoments(EnvironmentMoments(tuple(part.per_label)), tuple(columns),
                         tuple(part.labels), {"read": part.rows, "kept": part.rows,
                                              **accounting})


def check_finite_block(Z: np.ndarray, columns: Sequence[str], where: str, offset: int) -> None:
    if _all_finite(Z):
        return
    bad = ~np.isfinite(Z)
    j = int(np.flatnonzero(bad.any(axis=0))[0])
    row = int(np.flatnonzero(bad[:, j])[0])
    raise ValueError(f"{where}: column {columns[j]!r} has {int(bad[:, j].sum())} NaN or "
                     f"infinite value(s) in this chunk, first at row {offset + row} of the "
                     "source; drop or repair those transitions")


def frame_moments(df: pd.DataFrame, columns: Sequence[str], environment: str,
                  where: str = "df", chunk_rows: int = CHUNK_ROWS,
                  acc: Accumulation | None = None, *, label: Any = FROM_COLUMN
                  ) -> Accumulation:
    """Accumulate a pandas DataFrame's columns chunk by chunk (one chunk copied at a time);
    every row's environment is ``label`` when one is given (no column is read then)."""
    wanted = [*columns, environment] if label is FROM_COLUMN else list(columns)
    missing = [c for c in wanted if c not in df.columns]
    if missing:
        raise ValueError(f"{where} has no column(s) {missing}; its columns are "
                         f"{list(map(str, df.columns))[:30]}")
    acc = acc or Accumulation(columns)
    Z = np.empty((min(len(df), chunk_rows), len(columns)), order="F")
    for start in range(0, len(df), chunk_rows):
        part = df.iloc[start:start + chunk_rows]
        if label is FROM_COLUMN:
            codes = acc.labels.encode(part[environment].to_numpy(), where, environment)
            codes, order = group_rows(codes)
        else:
            codes, order = acc.label_codes(label, len(part), where, environment), None
        block = frame_block(part, columns, where, order, Z[:len(part)])
        acc.add(block, codes, where, checked=True)
    return acc


def group_rows(codes: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Codes sorted (stably) and the row order that groups a chunk by environment (None
    when the chunk holds one environment)."""
    if not len(codes) or codes.min() == codes.max():
        return codes, None
    order = np.argsort(codes.astype(np.int16) if codes.max() < 2**15 else codes,
                       kind="stable")
    return codes[order], order
