"""What the error-control procedures share: validated set p-values grouped by size, queries,
the model-rejection rule and per-variable p-values."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np

_UNTESTED = ("assume", "accept")
#: relative slack of ``|R \ S| <= alpha |R| e`` so that equality survives rounding
#: (``alpha * (1 / alpha)`` need not be 1 in floating point)
_RTOL = 1e-12
Levels = list  # [(indices (B, s) int array, p-values (B,) float array), ...] per set size




# ----------------------------------------------------------------------------- input
def _prepare(set_pvalues: Mapping, n_variables: int, alpha: float,
             untested: str) -> tuple[int, Levels]:
    """Validate the common arguments; the tested sets as per-size index arrays."""
    if isinstance(n_variables, bool) or not isinstance(n_variables, (int, np.integer)) \
            or n_variables < 0:
        raise ValueError(f"n_variables must be an int >= 0, got {n_variables!r}")
    if not (isinstance(alpha, (int, float, np.floating)) and 0 < float(alpha) < 1):
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    if untested not in _UNTESTED:
        raise ValueError(f"untested must be one of {_UNTESTED}, got {untested!r}")
    if not isinstance(set_pvalues, Mapping):
        raise TypeError("set_pvalues must be a mapping frozenset -> p-value, got "
                        f"{type(set_pvalues).__name__}")
    p = int(n_variables)
    if hasattr(set_pvalues, "levels"):  # icp_rl's compact store: already grouped by size
        levels = [(np.asarray(i, dtype=np.int64), np.asarray(v, dtype=float))
                  for i, v in set_pvalues.levels() if len(v)]
    else:
        grouped: dict[int, tuple[list, list]] = {}
        for key, value in set_pvalues.items():
            members = sorted({int(j) for j in key})
            grouped.setdefault(len(members), ([], []))
            grouped[len(members)][0].append(members)
            grouped[len(members)][1].append(float(value))
        levels = [(np.array(grouped[s][0], dtype=np.int64).reshape(len(grouped[s][0]), s),
                   np.asarray(grouped[s][1], dtype=float)) for s in sorted(grouped)]
    for idx, pv in levels:
        if idx.size and (idx.min() < 0 or idx.max() >= p):
            raise ValueError(f"set_pvalues has a set with a member outside 0..{p - 1}")
        if np.any(~(pv >= 0) | (pv > 1)):
            raise ValueError("set p-values must lie in [0, 1] (no NaN)")
    return p, levels


def _query(variables: Iterable[int] | None, p: int) -> np.ndarray:
    """Sorted distinct 0-based indices; all variables when None."""
    if variables is None:
        return np.arange(p)
    out = sorted({int(j) for j in variables})
    if out and (out[0] < 0 or out[-1] >= p):
        raise ValueError(f"variables must be indices in 0..{p - 1}, got {out}")
    return np.asarray(out, dtype=np.int64)


def _model_rejected(levels: Levels, alpha: float, gof: float | None) -> bool:
    """No tested set accepted at alpha (or, with ``gof``, the best p-value <= gof)."""
    best = max((float(pv.max()) for _, pv in levels), default=0.0)
    return best <= alpha or (gof is not None and best <= gof)


def _overlap(idx: np.ndarray, member: np.ndarray) -> np.ndarray:
    """``|S & R|`` for every row S of ``idx``; ``member`` is R as a (p,) bool mask."""
    return member[idx].sum(axis=1) if idx.shape[1] else np.zeros(len(idx), dtype=np.int64)


def _min_untested_overlap(levels: Levels, p: int, member: np.ndarray) -> int | None:
    """``min |S & R|`` over the sets S that were *not* tested, None when all were.

    Counting, not enumerating: there are ``C(r, k) 2^(p - r)`` sets with ``|S & R| = k``;
    if fewer of them were tested, an untested one exists. O(sum of the tested set sizes).
    """
    r = int(member.sum())
    counts = np.zeros(r + 1, dtype=np.int64)
    for idx, _ in levels:
        counts += np.bincount(_overlap(idx, member), minlength=r + 1)[:r + 1]
    for k in range(r + 1):
        if int(counts[k]) < math.comb(r, k) * 2 ** (p - r):
            return k
    return None


def _per_variable_pvalues(levels: Levels, p: int, untested: str) -> np.ndarray:
    """ICP's per-variable p-values, ``max {p_S : j not in S}`` (1 for an untested such S)."""
    best = np.zeros(p)
    step = 1 << 16  # rows per block: bounded temporaries for levels of millions of sets
    for idx_all, pv_all in levels:
        for start in range(0, len(idx_all), step):
            idx, pv = idx_all[start:start + step], pv_all[start:start + step]
            inside = np.zeros((len(idx), p), dtype=bool)
            if idx.shape[1]:
                np.put_along_axis(inside, idx, True, axis=1)
            best = np.maximum(best, np.where(inside, -np.inf, pv[:, None]).max(axis=0,
                                                                                initial=0))
    if untested == "accept":
        tested_without = np.zeros(p, dtype=np.int64)
        for idx, _ in levels:
            tested_without += len(idx) - np.bincount(idx.ravel(), minlength=p)
        best[tested_without < 2 ** max(p - 1, 0)] = 1.0
    return best


# ------------------------------------------------------------------- ICP result helpers
def _from_result(result) -> tuple[Mapping, int, float, float]:
    if not getattr(result, "complete", True):
        raise ValueError("the result is partial (stop_if_empty skipped sets); rerun ICP "
                         "with stop_if_empty=False")
    return result.set_pvalues, len(result.feature_names), float(result.alpha), result.gof
