"""Enumeration of candidate sets and a compact store of their p-values.

The ground floor of the search (it imports nothing from ``icp_rl.causal``): the result
objects keep their sets and p-values in ``SetPValues`` and ``SetList``, and every walk
draws its chunks of sets from ``combination_chunks``."""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator, Mapping, Sequence
from math import comb

import numpy as np

__all__ = ["count_subsets", "combination_chunks", "lexicographic_rank", "SetPValues", "SetList"]


def count_subsets(p: int, max_size: int) -> int:
    """Number of subsets of ``p`` items with at most ``max_size`` members (empty included)."""
    return sum(comb(p, s) for s in range(max_size + 1))


def _index_dtype(p: int) -> type:
    return np.int8 if p < 127 else (np.int16 if p < 32767 else np.int32)


#: Levels with at most this many sets are generated at once by array operations.
_ARRAY_LEVEL_MAX = 1 << 23


def _level(p: int, s: int, dtype) -> np.ndarray:
    """All ``s``-subsets of ``range(p)`` in lexicographic order, built column by column:
    each prefix (in order) is extended by every admissible larger element in increasing
    order, which keeps the order lexicographic. The members are kept in ``dtype`` (a byte
    each below 127 columns): a level of millions of sets costs a byte per member, not 8."""
    out = np.arange(p - s + 1, dtype=dtype)[:, None]
    for k in range(1, s):
        last = out[:, -1].astype(np.int64)
        stop = p - s + k  # the largest element position k may hold
        counts = stop - last
        rows = np.repeat(np.arange(len(out)), counts)
        start = np.repeat(np.cumsum(counts) - counts, counts)
        nxt = (last[rows] + 1 + (np.arange(len(rows)) - start)).astype(dtype)
        out = np.column_stack([out[rows], nxt])
    return out


def combination_chunks(p: int, s: int, chunk: int) -> Iterator[np.ndarray]:
    """Yield all ``s``-subsets of ``range(p)`` in lexicographic order, ``chunk`` at a time."""
    dtype = _index_dtype(p)
    if s == 0:
        yield np.zeros((1, 0), dtype=dtype)
        return
    if comb(p, s) <= _ARRAY_LEVEL_MAX:
        level = _level(p, s, dtype)
        for start in range(0, len(level), chunk):
            yield level[start:start + chunk]
        return
    it = itertools.combinations(range(p), s)
    while True:
        flat = np.fromiter(
            itertools.chain.from_iterable(itertools.islice(it, chunk)), dtype=dtype
        )
        if flat.size == 0:
            return
        yield flat.reshape(-1, s)


def lexicographic_rank(combo: Iterable[int], p: int) -> int:
    """Position of a sorted combination among all same-size subsets of ``range(p)``."""
    c = list(combo)
    s = len(c)
    return comb(p, s) - 1 - sum(comb(p - 1 - ci, s - i) for i, ci in enumerate(c))


class SetPValues(Mapping):
    """Read-only mapping ``frozenset of column indices -> p-value`` for every tested set.

    Sets are stored compactly as index arrays per set size (a byte per member for up to
    126 columns), so the ~2^20 sets of an exhaustive search over 20 predictors take a few
    tens of MB. Iteration follows the test order: by size, then lexicographically.

    Examples
    --------
    >>> import numpy as np
    >>> store = SetPValues(3, [np.zeros((1, 0), np.int8), np.array([[0], [1], [2]], np.int8)],
    ...                    [np.array([0.5]), np.array([0.1, 0.9, 0.2])])
    >>> store[frozenset({1})]
    0.9
    >>> len(store)
    4
    """

    def __init__(self, p: int, index_levels: list[np.ndarray], pvalue_levels: list[np.ndarray],
                 *, consume: bool = False):
        self._p = p
        grouped: dict[int, tuple[list[np.ndarray], list[np.ndarray]]] = {}
        for idx, pv in zip(index_levels, pvalue_levels):
            chunks = grouped.setdefault(idx.shape[1], ([], []))
            chunks[0].append(idx)
            chunks[1].append(pv)
        if consume:  # the caller hands its chunk lists over: each size's chunks are freed
            index_levels.clear()  # once joined, so the store's peak is one copy + a level
            pvalue_levels.clear()
        self._levels: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for s in sorted(grouped):  # one copy per size, at most
            idx_chunks, pv_chunks = grouped.pop(s)
            idx = idx_chunks[0] if len(idx_chunks) == 1 else np.concatenate(idx_chunks)
            pv = pv_chunks[0] if len(pv_chunks) == 1 else np.concatenate(pv_chunks)
            idx.setflags(write=False)
            pv.setflags(write=False)
            self._levels[s] = (idx, pv)

    def __getitem__(self, key: object) -> float:
        try:
            members = sorted(int(j) for j in key)  # type: ignore[union-attr]
        except TypeError:
            raise KeyError(key) from None
        level = self._levels.get(len(members))
        if level is None or any(j < 0 or j >= self._p for j in members):
            raise KeyError(key)
        idx, pv = level
        rank = lexicographic_rank(members, self._p)
        if rank < len(idx) and idx[rank].tolist() == members:
            return float(pv[rank])
        hits = np.flatnonzero((idx == np.asarray(members, dtype=idx.dtype)).all(axis=1))
        if hits.size:
            return float(pv[hits[0]])
        raise KeyError(key)

    def __iter__(self) -> Iterator[frozenset]:
        for s in sorted(self._levels):
            for row in self._levels[s][0].tolist():
                yield frozenset(row)

    def __len__(self) -> int:
        return sum(len(pv) for _, pv in self._levels.values())

    def __repr__(self) -> str:
        return f"SetPValues({len(self)} sets over {self._p} variables)"

    def levels(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Yield ``(indices (B, s), pvalues (B,))`` per set size, for vectorised use."""
        for s in sorted(self._levels):
            yield self._levels[s]

    def max_excluding(self) -> np.ndarray:
        """For each variable j, the largest p-value among sets not containing j."""
        best = np.zeros(self._p)
        step = 1 << 16  # chunks bound the temporaries (a level can hold millions of sets)
        shifts = np.arange(self._p, dtype=np.int64)

        def members(block: np.ndarray) -> np.ndarray:  # (B, p) bool
            if self._p <= 63 and block.shape[1]:  # the bits of one integer per set
                bits = np.bitwise_or.reduce(np.left_shift(1, block.astype(np.int64)), axis=1)
                return ((bits[:, None] >> shifts) & 1).astype(bool)
            member = np.zeros((len(block), self._p), dtype=bool)
            if block.shape[1]:
                np.put_along_axis(member, block.astype(np.intp), True, axis=1)
            return member

        # Small levels are pooled into one block, so that a search of a few thousand sets
        # costs a handful of array operations.
        pending: list[tuple[np.ndarray, np.ndarray]] = []

        def flush() -> None:
            nonlocal best
            member = np.concatenate([m for m, _ in pending])
            v = np.concatenate([w for _, w in pending])
            best = np.maximum(best, np.where(member, -np.inf, v[:, None]).max(axis=0))
            pending.clear()

        for idx, pv in self.levels():
            for start in range(0, len(pv), step):
                pending.append((members(idx[start:start + step]), pv[start:start + step]))
                if sum(len(v) for _, v in pending) >= step:
                    flush()
        if pending:
            flush()
        return np.maximum(best, 0.0)


class SetList(Sequence):
    """Read-only sequence of frozensets stored as index arrays (built on access).

    Hundreds of thousands of accepted sets cost a byte per member here instead of a
    Python frozenset each; indexing or iterating creates the frozensets on the fly.
    """

    def __init__(self, index_levels: list[np.ndarray]):
        self._levels = [a for a in index_levels if len(a)]
        for a in self._levels:
            a.setflags(write=False)
        self._offsets = np.cumsum([0] + [len(a) for a in self._levels])

    def __len__(self) -> int:
        return int(self._offsets[-1])

    def __getitem__(self, i):
        if isinstance(i, slice):
            return tuple(self[j] for j in range(*i.indices(len(self))))
        n = len(self)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError("set index out of range")
        level = int(np.searchsorted(self._offsets, i, side="right") - 1)
        return frozenset(self._levels[level][i - self._offsets[level]].tolist())

    def __iter__(self) -> Iterator[frozenset]:
        for a in self._levels:
            for row in a.tolist():
                yield frozenset(row)

    def __eq__(self, other: object) -> bool:
        if isinstance(other, (SetList, tuple, list)):
            return len(self) == len(other) and all(a == b for a, b in zip(self, other))
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        head = ", ".join(str(set(s)) for s in self[:3])
        more = ", ..." if len(self) > 3 else ""
        return f"SetList([{head}{more}], {len(self)} sets)"

    def index_levels(self) -> list[np.ndarray]:
        """The underlying ``(B, s)`` index arrays, one per chunk."""
        return list(self._levels)
