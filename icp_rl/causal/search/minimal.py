"""Minimal sets over the sets a search tested: the two searches that follow an ICP walk.

- [`minimal_accepted_sets`][icp_rl.causal.search.minimal.minimal_accepted_sets]: the
  accepted sets none of whose non-empty strict subsets is accepted (the minimally invariant
  sets of invariant ancestry search), one pass by size over every set of the lattice, each
  set's children found by their lexicographic rank;
- [`minimal_hitting_sets`][icp_rl.causal.search.minimal.minimal_hitting_sets]: the minimal
  sets that meet every accepted set (the defining sets of nonlinear ICP), on sets as bit
  masks ([`to_mask`][icp_rl.causal.search.minimal.to_mask],
  [`from_mask`][icp_rl.causal.search.minimal.from_mask]).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from math import comb
from typing import Any

import numpy as np

from .sets import SetPValues

__all__ = ["minimal_accepted_sets", "minimal_hitting_sets", "MAX_HITTING_CANDIDATES",
           "to_mask", "from_mask"]

#: Rows per chunk of the minimality pass (bounds its memory).
_CHUNK = 1 << 18


#: The defining-set search examines at most this many candidate sets.
MAX_HITTING_CANDIDATES = 100_000


def _binomials(p: int, m: int) -> np.ndarray:
    """``T[n, k] = C(n, k)`` for ``n <= p``, ``k <= m`` (int64; bounded by the set count)."""
    T = np.zeros((p + 1, m + 1), dtype=np.int64)
    for n in range(p + 1):
        for k in range(min(n, m) + 1):
            T[n, k] = comb(n, k)
    return T


def _ranks(idx: np.ndarray, p: int, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lexicographic ranks of sorted rows ``c`` (B, s) among the s-subsets of ``range(p)``,
    and of each row's children ``c - {c_i}`` (B, s) among the (s-1)-subsets.

    ``rank(c) = C(p, s) - 1 - sum_k C(p-1-c_k, s-k)``. Dropping ``c_i`` keeps the terms of
    the members after it and lowers the second argument of those before it by one, so all
    children come from a prefix and a suffix sum: O(s) per set.
    """
    B, s = idx.shape
    c = idx.astype(np.intp)
    k = np.arange(s)
    after = T[p - 1 - c, s - k]             # the row's own terms
    before = T[p - 1 - c, s - 1 - k]        # the same members one position earlier
    rank = T[p, s] - 1 - after.sum(axis=1)
    prefix = np.cumsum(before, axis=1) - before              # sum over k < i
    suffix = after.sum(axis=1, keepdims=True) - np.cumsum(after, axis=1)  # sum over k > i
    children = T[p, s - 1] - 1 - prefix - suffix
    return rank, children


def minimal_accepted_sets(set_pvalues: SetPValues | Any, p: int, max_set_size: int,
                          level: float) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    """Sets with p-value > ``level`` none of whose non-empty strict subsets has one.

    ``set_pvalues`` must hold every non-empty subset of ``range(p)`` with at most
    ``max_set_size`` members (the empty set is not consulted: the caller decides it).
    Returns, per size 1..max_set_size, the minimal accepted sets as sorted index rows
    ``(k, s)`` and their p-values ``(k,)``.

    One pass by size: ``covered[S]`` ("S or one of its subsets is accepted") is
    ``accepted[S] or covered[S - {j}]`` for some member j, looked up by lexicographic rank,
    so the cost is O(sum_s C(p, s) * s), linear in the number of set members tested.
    """
    m = int(max_set_size)
    levels = {idx.shape[1]: (idx, pv) for idx, pv in set_pvalues.levels()}
    T = _binomials(p, m)
    covered_prev = np.zeros(1, dtype=bool)  # the empty set: rejected (decided by the caller)
    out_idx: list[np.ndarray] = []
    out_pv: list[np.ndarray] = []
    for s in range(1, m + 1):
        total = int(T[p, s])
        if s not in levels or len(levels[s][1]) != total:
            have = 0 if s not in levels else len(levels[s][1])
            raise ValueError(f"set_pvalues holds {have} sets of size {s}, expected all "
                             f"{total}; run the search without stop_if_empty")
        idx_all, pv_all = levels[s]
        covered = np.zeros(total, dtype=bool)
        seen = np.zeros(total, dtype=bool)
        found_idx, found_pv = [], []
        for start in range(0, total, _CHUNK):
            idx = np.sort(np.asarray(idx_all[start:start + _CHUNK], dtype=np.intp), axis=1)
            pv = np.asarray(pv_all[start:start + _CHUNK], dtype=np.float64)
            accepted = pv > level
            rank, children = _ranks(idx, p, T)
            if covered_prev.any():
                dominated = covered_prev[children].any(axis=1)
            else:
                dominated = np.zeros(len(pv), dtype=bool)
            seen[rank] = True
            covered[rank] = accepted | dominated
            keep = accepted & ~dominated
            if keep.any():
                found_idx.append(idx[keep])
                found_pv.append(pv[keep])
        if not seen.all():
            raise ValueError(f"set_pvalues does not hold every set of size {s} exactly once")
        out_idx.append(np.concatenate(found_idx) if found_idx else np.zeros((0, s), np.int64))
        out_pv.append(np.concatenate(found_pv) if found_pv else np.zeros(0))
        covered_prev = covered
    return tuple(out_idx), tuple(out_pv)


def to_mask(members: Iterable[int]) -> int:
    """The bit mask of a set of column indices (bit j for column j)."""
    out = 0
    for j in members:
        out |= 1 << int(j)
    return out


def from_mask(mask: int) -> frozenset:
    """The column indices of a bit mask."""
    return frozenset(j for j in range(mask.bit_length()) if mask >> j & 1)


def minimal_hitting_sets(sets: Iterable[Iterable[int]],
                         max_candidates: int = MAX_HITTING_CANDIDATES
                         ) -> tuple[tuple[frozenset, ...], bool]:
    """All minimal sets that share at least one member with every set in ``sets``.

    Candidates are drawn from the members of ``sets`` by increasing size, so the output is
    ordered by size, then lexicographically. Members of singleton sets belong to every
    hitting set and are fixed first. At most ``max_candidates`` candidates are examined; the
    second value is False when that cap stopped the search (the sets found are then all the
    minimal hitting sets up to the last size searched completely, plus some of the next).
    No set hits an empty set: a collection containing one gives ``((), True)``.

    Examples
    --------
    >>> minimal_hitting_sets([{0, 1}, {1, 2}, {0, 2}])
    ((frozenset({0, 1}), frozenset({0, 2}), frozenset({1, 2})), True)
    >>> minimal_hitting_sets([{3}, {0, 1}, {1, 3}])
    ((frozenset({0, 3}), frozenset({1, 3})), True)
    """
    masks = sorted({to_mask(s) for s in sets}, key=lambda m: (m.bit_count(), m))
    if not masks:
        return (), True
    if masks[0] == 0:
        return (), True
    minimal = [m for i, m in enumerate(masks) if not any(o & m == o for o in masks[:i])]
    forced = to_mask(j for m in minimal if m.bit_count() == 1 for j in from_mask(m))
    rest = [m for m in minimal if not m & forced]
    universe = sorted(from_mask(to_mask(j for m in rest for j in from_mask(m))))
    found: list[int] = []
    examined = 0
    for size in range(len(rest) + 1 if rest else 1):
        for combo in itertools.combinations(universe, size):
            examined += 1
            if examined > max_candidates:
                return tuple(from_mask(forced | h) for h in found), False
            cand = to_mask(combo)
            if all(cand & m for m in rest) and not any(h & cand == h for h in found):
                found.append(cand)
    return tuple(from_mask(forced | h) for h in found), True
