"""Running ICP on a subset of the columns and mapping the result back to all columns."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from .._names import column_indices
from ..moments import EnvironmentMoments
from ..results.icp import ICPResult, SetCoefficients
from ..search.sets import SetList, SetPValues, _index_dtype

__all__ = ["resolve_candidates", "restrict_moments", "expand_result"]


def resolve_candidates(candidates: object, feature_names: Sequence[str]) -> list[int]:
    """Column indices from names or 0-based indices; validated, sorted, unique."""
    if candidates is None:
        return list(range(len(feature_names)))
    if isinstance(candidates, (str, bytes)) or not hasattr(candidates, "__iter__"):
        raise TypeError("candidates must be a sequence of column names or 0-based indices")
    out = column_indices(candidates, feature_names, "candidates")
    if not out:
        raise ValueError("candidates is empty; pass at least one column")
    return sorted(set(out))


def restrict_moments(moments: EnvironmentMoments, columns: Sequence[int]) -> EnvironmentMoments:
    """Moments of ``[X[:, columns], y]`` from those of ``[X, y]`` (y is the last column)."""
    keep = np.asarray(list(columns) + [moments.per_environment[0].mean.shape[0] - 1])
    return moments.select(keep)


def expand_result(result: ICPResult, chosen: Sequence[int], feature_names: Sequence[str],
                  preselected: tuple[int, ...] | None, note: str | None) -> ICPResult:
    """Map a result over the ``chosen`` columns back to all ``feature_names``.

    Variables outside ``chosen`` were never tested: their per-variable p-value is 1 and
    their interval ``[0, 0]`` (they are in no accepted set), as in R.
    """
    p = len(feature_names)
    chosen_arr = np.asarray(chosen, dtype=np.int64)
    dtype = _index_dtype(p)

    def remap(a: np.ndarray) -> np.ndarray:
        return chosen_arr[a.astype(np.intp)].astype(dtype) if a.size else a.astype(dtype)

    levels = list(result.set_pvalues.levels())
    store = SetPValues(p, [remap(idx) for idx, _ in levels], [pv.copy() for _, pv in levels])
    sets = SetList([remap(a) for a in result.accepted_sets.index_levels()])
    coef = result.coefficients

    def widen(a: np.ndarray, fill=0.0) -> np.ndarray:
        out = np.full((a.shape[0], p), fill, dtype=a.dtype)
        out[:, chosen_arr] = a
        return out

    coefficients = SetCoefficients(sets, widen(coef.estimate), widen(coef.std_error),
                                   coef.intercept.copy(), widen(coef.included, False))
    pvalues = np.ones(p)
    pvalues[chosen_arr] = result.pvalues
    conf_int = maximin = None
    if result.conf_int is not None:
        conf_int = np.zeros((p, 2))
        conf_int[chosen_arr] = result.conf_int
        maximin = np.zeros(p)
        maximin[chosen_arr] = result.maximin
    notes = result.notes + ((note,) if note else ())
    return dataclasses.replace(
        result, causal_set=frozenset(int(chosen_arr[j]) for j in result.causal_set),
        accepted_sets=sets, set_pvalues=store, pvalues=pvalues, conf_int=conf_int,
        maximin=maximin, coefficients=coefficients, feature_names=tuple(feature_names),
        preselected=preselected, notes=notes)
