"""FDR control by the e-Closure principle on ICP's local p-values."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Mapping

import numpy as np

from ._sets import (
    _RTOL,
    Levels,
    _from_result,
    _min_untested_overlap,
    _model_rejected,
    _overlap,
    _per_variable_pvalues,
    _prepare,
    _query,
)
from .calibrators import _calibrator, _evalues


def _fits(outside, size, e, alpha: float):
    """The e-Closure condition of one set: ``|R - S| <= alpha |R| e_S`` (with rounding slack)."""
    return outside <= alpha * size * e * (1 + _RTOL)



# -------------------------------------------------------------------------- e-Closure
def is_fdr_admissible(set_pvalues: Mapping, n_variables: int, alpha: float,
                      variables: Iterable[int], *, calibrator: str | Callable = "step",
                      untested: str = "assume", gof: float | None = None) -> bool:
    """Whether the set ``variables`` is in the e-Closure family at FDR level alpha.

    Any set of the family, chosen in any way after seeing the data, has FDR <= alpha
    (see [`fdr_discoveries`][icp_rl.causal.error_control.fdr_discoveries], which returns a
    largest one). Shortcut: R is in the family iff ``|R - S| <= alpha |R| f(p_S)`` for
    every tested set S. The empty set always is; when the model is rejected (no set has
    p > alpha, or best p <= ``gof``) only the empty set is, as for ICP.

    Cost: O(total size of the tested sets).

    Examples
    --------
    >>> sets = {frozenset(): 0.001, frozenset({0}): 0.01, frozenset({1}): 0.01,
    ...         frozenset({0, 1}): 0.6}
    >>> is_fdr_admissible(sets, 2, 0.05, [0, 1]), is_fdr_admissible(sets, 2, 0.05, [0])
    (True, True)
    """
    p, levels = _prepare(set_pvalues, n_variables, alpha, untested)
    query = _query(variables, p)
    f = _calibrator(calibrator, alpha)
    if not query.size:
        return True
    if _model_rejected(levels, alpha, gof):
        return False
    member = np.zeros(p, dtype=bool)
    member[query] = True
    r = len(query)
    for idx, pv in levels:
        if not np.all(_fits(r - _overlap(idx, member), r, _evalues(f, pv), alpha)):
            return False
    if untested == "accept":
        k = _min_untested_overlap(levels, p, member)
        if k is not None and not _fits(r - k, r, float(_evalues(f, np.ones(1))[0]), alpha):
            return False
    return True


def _pick(candidates: list[tuple[int, ...]], pvar: np.ndarray) -> frozenset:
    """The member of the largest admissible sets reported: the smallest sum of per-variable
    p-values (most evidence), then the lexicographically first."""
    return frozenset(min(candidates, key=lambda c: (math.fsum(pvar[list(c)]), c)))


def _constraints(levels: Levels, f: Callable, alpha: float, universe: np.ndarray,
                 p: int) -> tuple[np.ndarray, np.ndarray]:
    """The binding conditions (``alpha e_S < 1``) as (bit masks of S within the universe,
    smallest e-value per mask); duplicates after restriction keep the strictest."""
    pos = np.full(p, -1, dtype=np.int64)
    pos[universe] = np.arange(len(universe))
    masks, evals = [], []
    for idx, pv in levels:
        e = _evalues(f, pv)
        keep = alpha * e < 1
        if not keep.any():
            continue
        where = pos[idx[keep]]
        bits = np.where(where >= 0, np.left_shift(1, np.maximum(where, 0)), 0)
        masks.append(bits.sum(axis=1) if idx.shape[1] else np.zeros(int(keep.sum()), np.int64))
        evals.append(e[keep])
    if not masks:
        return np.zeros(0, np.int64), np.zeros(0)
    m, e = np.concatenate(masks).astype(np.int64), np.concatenate(evals)
    order = np.lexsort((e, m))
    m, e = m[order], e[order]
    first = np.concatenate([[True], m[1:] != m[:-1]])
    return m[first], e[first]


def _universe(levels: Levels, f: Callable, p: int, untested: str) -> np.ndarray:
    """Variables an admissible set may hold: those in every set with e-value 0 (such a set
    forces R inside it), and with "accept" and ``f(1) = 0`` in every untested set."""
    inside = np.ones(p, dtype=bool)
    for idx, pv in levels:
        zero = _evalues(f, pv) == 0
        if zero.any():
            counts = np.bincount(idx[zero].ravel(), minlength=p)
            inside &= counts == int(zero.sum())
    if untested == "accept" and float(_evalues(f, np.ones(1))[0]) == 0:
        without = np.zeros(p, dtype=np.int64)
        for idx, _ in levels:
            without += len(idx) - np.bincount(idx.ravel(), minlength=p)
        inside &= without == 2 ** max(p - 1, 0)  # no untested set lacks j
    return np.flatnonzero(inside)


def _popcount(x: np.ndarray) -> np.ndarray:
    if hasattr(np, "bitwise_count"):
        return np.bitwise_count(x).astype(np.int64)
    b = x.astype(np.int64).view(np.uint8).reshape(*x.shape, 8)
    return np.unpackbits(b, axis=-1).sum(axis=-1).astype(np.int64)


def _masks_of_size(u: int, r: int, chunk: int = 1 << 14):
    """Bit masks of the r-subsets of ``range(u)``, in chunks."""
    combos = itertools.combinations(range(u), r)
    while True:
        block = list(itertools.islice(combos, chunk))
        if not block:
            return
        arr = np.asarray(block, dtype=np.int64).reshape(len(block), r)
        yield np.left_shift(1, arr).sum(axis=1) if r else np.zeros(len(block), np.int64)


def _untested_ok(levels: Levels, p: int, universe: np.ndarray, masks: np.ndarray, r: int,
                 e1: float, alpha: float) -> np.ndarray:
    """The "accept" condition of the untested sets for each candidate (rows of bit masks)."""
    ok = np.ones(len(masks), dtype=bool)
    for i, mask in enumerate(masks.tolist()):
        member = np.zeros(p, dtype=bool)
        member[universe[[b for b in range(len(universe)) if mask >> b & 1]]] = True
        k = _min_untested_overlap(levels, p, member)
        ok[i] = k is None or bool(_fits(r - k, r, e1, alpha))
    return ok


def _exact_search(levels: Levels, f: Callable, alpha: float, p: int, universe: np.ndarray,
                  untested: str, pvar: np.ndarray) -> frozenset:
    """Largest admissible subset of the universe, by size from the top (exact)."""
    cmask, ce = _constraints(levels, f, alpha, universe, p)
    e1 = float(_evalues(f, np.ones(1))[0])
    for r in range(len(universe), 0, -1):
        limit = alpha * r * ce * (1 + _RTOL)
        found: list[tuple[int, ...]] = []
        for masks in _masks_of_size(len(universe), r):
            if len(cmask):
                outside = r - _popcount(masks[:, None] & cmask[None, :])
                masks = masks[np.all(outside <= limit[None, :], axis=1)]
            if untested == "accept" and len(masks):
                masks = masks[_untested_ok(levels, p, universe, masks, r, e1, alpha)]
            found += [tuple(int(universe[b]) for b in range(len(universe)) if m >> b & 1)
                      for m in masks.tolist()]
        if found:
            return _pick(found, pvar)
    return frozenset()


def fdr_discoveries(set_pvalues: Mapping, n_variables: int, alpha: float, *,
                    calibrator: str | Callable = "step", untested: str = "assume",
                    gof: float | None = None, search: str = "auto",
                    max_exact: int = 1 << 22) -> frozenset:
    """Causal predictors at false discovery rate alpha, by the e-Closure principle.

    Returns a largest set R with ``|R - S| <= alpha |R| f(p_S)`` for every tested set S,
    where f is a p-to-e calibrator. ``E[|R - S*| / |R|] <= alpha`` for it and for every
    other set of this family, however chosen
    ([`is_fdr_admissible`][icp_rl.causal.error_control.is_fdr_admissible] checks one).

    Parameters
    ----------
    set_pvalues, n_variables, alpha, untested, gof
        As in [`true_discovery_bound`][icp_rl.causal.error_control.true_discovery_bound];
        alpha is the FDR level. Model rejected: the empty set, as ICP.
    calibrator : {"step", "icp", "power"} or callable, default "step"
        [`step_calibrator`][icp_rl.causal.error_control.step_calibrator] ``(alpha)`` (keeps
        ICP's estimate at level alpha/2),
        [`icp_calibrator`][icp_rl.causal.error_control.icp_calibrator] (returns ICP's
        estimate at level alpha exactly),
        [`power_calibrator`][icp_rl.causal.error_control.power_calibrator] ``(1/2)``, or any
        non-increasing f with ``integral_0^1 f <= 1`` mapping an array of p-values to e-values.
    search : {"auto", "exact", "greedy"}, default "auto"
        "exact" finds a largest member (ties: smallest sum of per-variable p-values, then
        lexicographic). "greedy" tries the prefixes of the variables ordered by ICP's
        per-variable p-values and returns the largest admissible one (always valid, maybe
        not largest). "auto": exact when ``2^u * (binding sets) <= max_exact``, u the
        number of variables that can be in an admissible set.

    Returns
    -------
    frozenset of int

    Notes
    -----
    *e-Closure* (Xu et al. 2025; Li & Goeman, the section on FDR control). Given an
    e-value E_I for every intersection hypothesis H_I, the family ``{R : |R & I| <= alpha
    |R| E_I for all I}`` has ``FDP(R) <= alpha E_N`` for the true nulls N, so every member
    has FDR <= alpha. Here ``E_I = f(p_I) = min {f(p_S) : S tested, S & I empty}``: under
    H_I S* is such a set, so ``E_I <= f(p_{S*})``, whose mean is <= 1.

    *Shortcut.* R is in the family iff ``|R - S| <= alpha |R| f(p_S)`` for every tested S.
    (If: for I take S attaining p_I; S misses I, so ``|R & I| <= |R - S|``. Only if: take
    I = R - S, which S misses, so ``f(p_I) <= f(p_S)``.) One check costs O(sum of the set
    sizes) instead of O(2^p sets); the direct proof is ``FDP(R) = |R - S*|/|R| <= alpha
    f(p_{S*})``. A set S with ``alpha f(p_S) >= 1`` never binds; one with ``f(p_S) = 0``
    forces R inside S.

    *What ICP keeps.* If ``f = 1/alpha`` on ``[0, t]``, the union of an admissible set with
    ICP's estimate at level t is admissible (sets with p <= t never bind, the others
    contain that estimate), so every largest member contains it. No calibrator keeps ICP's
    estimate at level alpha itself and adds anything: keeping it when only the empty set
    is disjoint from it and ``p_empty <= alpha`` needs ``f >= 1/alpha`` on ``[0, alpha]``,
    which spends the whole integral; f is then 0 above alpha and the family is exactly the
    subsets of ICP's estimate ([`icp_calibrator`][icp_rl.causal.error_control.icp_calibrator]).

    Cost: the exact search is exponential, O(2^u * binding sets) bit operations (u <= p);
    the greedy one O(p * sum of the set sizes).

    Examples
    --------
    >>> sets = {frozenset(): 0.001, frozenset({0}): 0.06, frozenset({1}): 0.06,
    ...         frozenset({0, 1}): 0.6}
    >>> sorted(fdr_discoveries(sets, 2, 0.05)), sorted(fdr_discoveries(sets, 2, 0.05,
    ...                                                              calibrator="icp"))
    ([0, 1], [])
    """
    p, levels = _prepare(set_pvalues, n_variables, alpha, untested)
    f = _calibrator(calibrator, alpha)
    if search not in ("auto", "exact", "greedy"):
        raise ValueError(f"search must be 'auto', 'exact' or 'greedy', got {search!r}")
    if _model_rejected(levels, alpha, gof):
        return frozenset()
    universe = _universe(levels, f, p, untested)
    pvar = _per_variable_pvalues(levels, p, untested)
    if search == "auto":
        n_binding = len(_constraints(levels, f, alpha, universe, p)[0])
        search = "exact" if 2.0 ** len(universe) * max(n_binding, 1) <= max_exact else "greedy"
    if search == "exact":
        return _exact_search(levels, f, alpha, p, universe, untested, pvar)
    order = sorted(universe.tolist(), key=lambda j: (pvar[j], j))
    for r in range(len(order), 0, -1):
        if is_fdr_admissible(set_pvalues, p, alpha, order[:r], calibrator=f,
                             untested=untested):
            return frozenset(order[:r])
    return frozenset()


def fdr_discoveries_bruteforce(set_pvalues: Mapping, n_variables: int, alpha: float, *,
                               calibrator: str | Callable = "step", untested: str = "assume",
                               gof: float | None = None) -> frozenset:
    """The e-Closure FDR set by its definition, enumerating every R and every I.

    ``E_I = min {f(p_S) : S disjoint from I}`` (untested sets: skipped with "assume", p = 1
    with "accept"; none: H_I is false under the assumption, ``E_I = inf``); R is admissible
    iff ``|R & I| <= alpha |R| E_I`` for all non-empty I; returns a largest admissible R
    with the same tie rule and conventions as
    [`fdr_discoveries`][icp_rl.causal.error_control.fdr_discoveries], which must agree.

    Cost: O(4^p + 2^p * tested sets) time and memory; p <= 10.

    Examples
    --------
    >>> sets = {frozenset(): 0.001, frozenset({0}): 0.06, frozenset({1}): 0.06,
    ...         frozenset({0, 1}): 0.6}
    >>> sorted(fdr_discoveries_bruteforce(sets, 2, 0.05))
    [0, 1]
    """
    p, levels = _prepare(set_pvalues, n_variables, alpha, untested)
    if p > 10:
        raise ValueError(f"the brute force is for p <= 10 variables, got {p}")
    f = _calibrator(calibrator, alpha)
    if _model_rejected(levels, alpha, gof):
        return frozenset()
    all_masks = np.arange(2 ** p, dtype=np.int64)
    e_of = np.full(2 ** p, np.nan)  # e-value of each set, NaN: not tested
    for idx, pv in levels:
        bits = np.left_shift(1, idx).sum(axis=1) if idx.shape[1] else np.zeros(len(idx), int)
        e_of[bits] = _evalues(f, pv)
    if untested == "accept":
        e_of[np.isnan(e_of)] = float(_evalues(f, np.ones(1))[0])
    tested = np.flatnonzero(~np.isnan(e_of))
    disjoint = (all_masks[:, None] & tested[None, :]) == 0  # (I, S)
    e_inter = np.where(disjoint, e_of[tested][None, :], np.inf).min(axis=1)  # E_I
    size = _popcount(all_masks)
    inter = _popcount(all_masks[1:, None] & all_masks[None, 1:])  # (R, I), both non-empty
    ok = np.concatenate([[True], np.all(_fits(inter, size[1:, None], e_inter[None, 1:], alpha),
                                        axis=1)])
    best = int(size[ok].max())
    if best == 0:
        return frozenset()
    found = [tuple(j for j in range(p) if m >> j & 1) for m in all_masks[ok & (size == best)]]
    return _pick(found, _per_variable_pvalues(levels, p, untested))




def icp_fdr_discoveries(result, *, calibrator: str | Callable = "step",
                        untested: str = "assume", search: str = "auto") -> frozenset:
    """[`fdr_discoveries`][icp_rl.causal.error_control.fdr_discoveries] of an ``ICPResult``
    at FDR level ``result.alpha``, with its ``gof`` model-rejection rule.

    Examples
    --------
    >>> import icp_rl
    >>> rng = np.random.default_rng(1)
    >>> env = np.repeat([0, 1, 2], 300)
    >>> x1 = rng.normal(size=900) + env
    >>> y = 2.0 * x1 + rng.normal(size=900)
    >>> res = icp_rl.icp(np.column_stack([x1, rng.normal(size=900)]), y, env)
    >>> sorted(icp_fdr_discoveries(res, calibrator="icp")) == sorted(res.causal_set)
    True
    """
    sets, p, alpha, gof = _from_result(result)
    return fdr_discoveries(sets, p, alpha, calibrator=calibrator, untested=untested,
                           gof=gof, search=search)
