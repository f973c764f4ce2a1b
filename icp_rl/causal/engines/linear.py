"""Linear ICP from per-environment moments: the Gaussian family of R's ``ICP``
(Peters, Buehlmann & Meinshausen, 2016).

[`icp_from_moments`][icp_rl.causal.icp_from_moments] tests every subset on the
Gram-matrix engine (``_gram``) with the invariance tests of
[`invariance.linear`][icp_rl.causal.invariance.linear] (or the
[`robust`][icp_rl.causal.invariance.robust] test, or a callable one on the rows) and walks
the subsets with the shared [`search.walk`][icp_rl.causal.search.walk]; a small search with
the compiled kernels tests the whole lattice in one pass instead. The front door on rows is
[`icp`][icp_rl.icp].
"""

from __future__ import annotations

import dataclasses
import functools
import logging
from collections.abc import Callable, Sequence
from math import comb
from typing import NamedTuple

import numpy as np

from .. import _kernels
from .._validation import check_max_set_size
from ..invariance.linear import approximate_pvalues, callable_pvalues, exact_pvalues
from ..invariance.robust import robust_pvalues
from ..moments import EnvironmentMoments
from ..options import check_options
from ..results.icp import ICPResult
from ..search.sets import SetPValues, combination_chunks, count_subsets
from ..search.walk import (
    MAX_EXHAUSTIVE_SETS,
    AcceptedSets,
    NoteUntilFirstUpdate,
    SearchLog,
    assemble_result,
    describe_test,
    progress_bar,
    walk_subsets,
)
from ._diagnostics import conditioning_notes, heavy_tail_note, row_residuals
from ._gram import LinearEngine, PooledFit, pad_sets

_LOG = logging.getLogger("icp_rl")

__all__ = ["icp_from_moments", "MAX_EXHAUSTIVE_SETS"]


def _chunk_size(s: int, K: int, p: int, compiled: bool = False) -> int:
    """Sets per batch: ~32 MB of temporaries on the numpy path (s x s blocks per set);
    the compiled kernels keep O(s + K) per set, so their batches are larger (and then
    split over numba's threads)."""
    if compiled:
        return 1 << 16
    per_set = 8 * (K * max(s * s, p) + 4 * s * s + 8 * K * K + 16)
    return int(max(256, min(1 << 15, (32 << 20) // per_set)))


def icp_from_moments(
    moments: EnvironmentMoments,
    feature_names: Sequence[str],
    labels: Sequence,
    *,
    alpha: float = 0.05,
    test: str | Callable = "approximate",
    max_set_size: int | None = None,
    gof: float | None = None,
    stop_if_empty: bool = False,
    progress: bool | None = None,
    rows: tuple[np.ndarray, np.ndarray, np.ndarray] | Callable | None = None,
    n_covariates: int = 0,
) -> ICPResult:
    """ICP from precomputed per-environment moments of ``[X, y]`` (e.g. streamed chunks).

    With ``n_covariates = c``, the moments are of ``[X, C, y]`` and the c covariate columns
    enter every fit without being searched over. ``rows`` (``[X, C]``, y, environment
    codes, or a function returning them when first needed) is needed for a callable or
    ``"robust"`` test; with it, sets whose Gram-matrix fit has lost digits (near-collinear
    columns, near-exact fits) are refitted by QR from the rows, and without it they are
    listed in the result's notes.

    Parameters
    ----------
    moments : EnvironmentMoments
        Of ``[X, (covariates,) y]``, one entry per environment.
    feature_names : sequence of str
        The names of the columns of X.
    labels : sequence
        The environment labels, one per entry of ``moments.per_environment``.
    alpha, test, max_set_size, gof, stop_if_empty, progress
        As in [`icp`][icp_rl.icp] (checked as there).
    rows : tuple (X, y, codes) or callable, optional
        The rows ``[X, C]``, y and the environment codes, or a function returning them
        when first needed.
    n_covariates : int, default 0
        How many of the moments' columns after X are covariates.

    Returns
    -------
    ICPResult

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.causal import EnvironmentMoments, icp_from_moments
    >>> rng = np.random.default_rng(1)
    >>> env = np.repeat([0, 1, 2], 300)
    >>> x1 = rng.normal(size=900) + env
    >>> y = 2.0 * x1 + rng.normal(size=900)
    >>> x2 = y + rng.normal(size=900) + 2 * (env == 2)
    >>> stats = EnvironmentMoments.from_arrays(np.column_stack([x1, x2]), y, env, 3)
    >>> icp_from_moments(stats, ["x1", "x2"], [0, 1, 2]).causal_names
    ('x1',)
    """
    alpha, opts = check_options(
        "icp_from_moments", alpha=alpha, test=test, max_set_size=max_set_size, gof=gof,
        stop_if_empty=stop_if_empty, progress=progress)
    test_spec, gof, stop_if_empty, progress = (opts.test, opts.gof_level(alpha),
                                               opts.stop_if_empty, opts.progress)
    feature_names = tuple(feature_names)
    p = len(feature_names)
    m = check_max_set_size(opts.max_set_size, p)
    sizes = moments.sizes
    rows = _rows_for_test(rows, test_spec, len(sizes))
    total, c = _check_search_size(moments, p, m, n_covariates, test_spec)
    engine = LinearEngine(moments, rows=rows)
    accepted = AcceptedSets(p, alpha, recompute=lambda levels: _recompute(engine, levels, p, c))
    log = _search(engine, accepted, alpha, test_spec, rows, sizes, m, c, total, stop_if_empty,
                  progress)
    store = log.store(p, consume=True)
    result = assemble_result(store, accepted, alpha, gof, describe_test(test_spec), m,
                             log.complete, feature_names, labels, sizes, log.max_excluding)
    notes = conditioning_notes(engine, feature_names)
    if isinstance(rows, tuple) and test_spec in ("approximate", "exact"):
        best, coef = log.best if log.best is not None else (_best_set(store, c), None)
        notes += heavy_tail_note(engine, rows, best, coef) if best is not None else ()
    return dataclasses.replace(result, notes=result.notes + notes) if notes else result


def _rows_for_test(rows, test_spec, K: int):
    """The rows, loaded when the test needs them; an error when it needs them and has none."""
    if K < 2:
        raise ValueError(f"environments has {K} distinct label(s); ICP needs at least 2")
    if callable(rows) and (callable(test_spec) or test_spec == "robust"):
        rows = rows()
    if callable(test_spec) and rows is None:
        raise ValueError("a callable test needs the rows: pass rows=(X, y, codes)")
    if test_spec == "robust" and rows is None:
        raise ValueError(
            "test='robust' needs the residuals, i.e. the rows: pass rows=(X, y, codes) or call "
            "icp() on the data; from moments alone use test='approximate' or 'exact'")
    return rows


def _check_search_size(moments: EnvironmentMoments, p: int, m: int, n_covariates: int,
                       test_spec) -> tuple[int, int]:
    """The number of sets to test and of covariates, after checking that the search and its
    fits are possible."""
    sizes = moments.sizes
    total = count_subsets(p, m)
    if total > MAX_EXHAUSTIVE_SETS:
        raise ValueError(
            f"an exhaustive search over {p} predictors would test {total:,} sets (more than "
            f"{MAX_EXHAUSTIVE_SETS:,}); pass max_set_size (e.g. max_set_size=4) to limit the "
            "set size, or preselection='lasso' to choose candidates first"
        )
    n = int(sizes.sum())
    c = int(n_covariates)
    if moments.per_environment[0].mean.shape[0] != p + c + 1:
        raise ValueError(
            f"moments have {moments.per_environment[0].mean.shape[0] - 1} predictor columns "
            f"but {p} feature names and {c} covariates were given"
        )
    if n - m - c - 1 < 1:
        raise ValueError(
            f"{n} rows cannot fit sets of {m} predictors, {c} covariates and an intercept; pass "
            f"max_set_size <= {max(n - 2, 0)}"
        )
    if test_spec == "exact":
        smallest_rest = int(n - sizes.max())
        if smallest_rest - m - c - 1 < 1:
            raise ValueError(
                f"the exact test fits each environment's complement ({smallest_rest} rows "
                f"at least) with up to {m} predictors; pass max_set_size <= "
                f"{max(smallest_rest - 2, 0)}"
            )
    return total, c


def _search(engine: LinearEngine, accepted: AcceptedSets, alpha: float, test_spec, rows,
            sizes: np.ndarray, m: int, c: int, total: int, stop_if_empty: bool,
            progress: bool | None) -> SearchLog:
    """Walk the subsets of sizes 0..m, testing each chunk on the engine."""
    p = accepted.p
    K = len(sizes)

    def test_chunk(idx: np.ndarray) -> np.ndarray:
        full_idx = _with_covariates(idx, p, c)
        if lattice is not None:
            pv, fit = lattice.pvalues[idx.shape[1]], lattice.fits[idx.shape[1]]
        else:
            pv, fit = _set_pvalues(engine, full_idx, test_spec, sizes, rows)
        keep = pv > alpha
        if keep.any():
            coef, se, intercept = engine.coefficients(full_idx[keep], fit.select(keep))
            accepted.add(idx[keep], coef[:, c:], se[:, c:], intercept)
        return pv

    bar = progress_bar(total, progress, "ICP")
    # The search is thousands of small BLAS calls: one BLAS thread each (a second thread
    # only adds wake-ups, and halves the speed when another process is busy).
    limits = _single_blas_thread()
    if test_spec == "approximate" and _kernels.will_load(total):
        # the first large search of a process loads the kernels (compiles them once after
        # install): say so while it happens, on the bar and in the log
        _LOG.info("icp_rl: %s", _kernels.FIRST_COMPILE_NOTE)
        bar = NoteUntilFirstUpdate(bar, "ICP", _kernels.FIRST_COMPILE_NOTE)
    compiled = test_spec == "approximate" and _kernels.load_for(total)
    lattice = (_lattice_pvalues(engine, p, m, c, sizes, alpha)
               if compiled and total <= LATTICE_MAX and not stop_if_empty else None)

    def chunks(s: int):
        return ((lattice.levels[s],) if lattice is not None
                else combination_chunks(p, s, _chunk_size(s + c, K, p + c, compiled)))

    try:
        if lattice is not None and lattice.accepted is not None:
            return _lattice_log(lattice, accepted, alpha, p, bar)
        return walk_subsets(m, chunks, test_chunk, accepted, total, bar,
                            stop_if_empty=stop_if_empty, skip_supersets=stop_if_empty)
    finally:
        bar.close()
        limits.unregister()


def _lattice_log(lattice: _LatticePass, accepted: AcceptedSets, alpha: float, p: int,
                 bar) -> SearchLog:
    """The search log of a whole-lattice pass without refits: every level's p-values, the
    accepted sets added at once, and the per-variable p-values from the compiled kernel
    (``SetPValues.max_excluding`` is the reference)."""
    accepted.add_padded([lvl[pv > alpha] for lvl, pv in zip(lattice.levels, lattice.pvalues)],
                        *lattice.accepted)
    log = SearchLog(list(lattice.levels), list(lattice.pvalues))
    log.max_excluding = _kernels.max_excluding(*lattice.padded, p)
    log.best = lattice.best
    bar.update(sum(len(pv) for pv in lattice.pvalues))
    return log


def _recompute(engine: LinearEngine, levels: list[np.ndarray], p: int, c: int):
    """Coefficients of the accepted sets, recomputed on request (not stored by the search):
    one ``(B, s)`` array per level, fitted in slices to bound memory."""
    est, se, intercept = [], [], []
    for idx in levels:
        full = _with_covariates(idx, p, c)
        parts = []
        for start in range(0, len(idx), 1 << 14):
            part = full[start:start + (1 << 14)]
            parts.append(engine.coefficients(part, engine.pooled_fit(part)))
        est.append(np.concatenate([coef[:, c:] for coef, _, _ in parts]))
        se.append(np.concatenate([err[:, c:] for _, err, _ in parts]))
        intercept += [icpt for _, _, icpt in parts]
    return est, se, np.concatenate(intercept)


def _single_blas_thread():
    """Limit BLAS to one thread until ``.unregister()`` (threadpoolctl, a dependency of
    scikit-learn); a no-op object when it is unavailable. The controller is built once:
    building one scans the loaded libraries (milliseconds per search otherwise)."""
    global _BLAS_CONTROLLER
    if _BLAS_CONTROLLER is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:  # pragma: no cover - scikit-learn always brings it
            _BLAS_CONTROLLER = False
        else:
            _BLAS_CONTROLLER = ThreadpoolController()
    if _BLAS_CONTROLLER is False:
        class _NoLimit:
            def unregister(self) -> None:
                pass

        return _NoLimit()
    return _BLAS_CONTROLLER.limit(limits=1, user_api="blas")


_BLAS_CONTROLLER = None


def _with_covariates(idx: np.ndarray, p: int, c: int) -> np.ndarray:
    """Prepend the covariate columns ``p..p+c-1`` to every set (fitted first)."""
    if c == 0:
        return idx
    cov = np.broadcast_to(np.arange(p, p + c, dtype=idx.dtype), (len(idx), c))
    return np.concatenate([cov, idx], axis=1)


#: Searches with at most this many sets run the approximate test on every set in one
#: compiled pass (per-level overheads would dominate otherwise).
LATTICE_MAX = 1 << 16


@functools.lru_cache(maxsize=16)
def _lattice_levels(p: int, m: int) -> tuple[np.ndarray, ...]:
    """Every set of up to ``m`` of ``p`` columns, one read-only array per size (cached:
    small searches are repeated, e.g. once per target in MISA)."""
    levels = tuple(next(combination_chunks(p, s, comb(p, s))) for s in range(m + 1))
    for idx in levels:
        idx.setflags(write=False)
    return levels


@functools.lru_cache(maxsize=16)
def _lattice_padded(p: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """``pad_sets`` of ``_lattice_levels(p, m)``, read-only (cached likewise)."""
    padded = pad_sets(list(_lattice_levels(p, m)))
    for a in padded:
        a.setflags(write=False)
    return padded


class _LatticePass(NamedTuple):
    """Every set of up to ``m`` columns tested at once (``_lattice_pvalues``)."""

    levels: tuple[np.ndarray, ...]  # (B_s, s) per size
    pvalues: list[np.ndarray]  # (B_s,) per size
    fits: list[PooledFit] | None  # per size, when some fits were refitted from the rows
    # Without refits: every set padded, (idx (B, m), sizes (B,), p-values (B,)), and the
    # accepted ones, (idx, sizes, coef, se, intercept), covariates dropped.
    padded: tuple[np.ndarray, np.ndarray, np.ndarray] | None
    accepted: tuple[np.ndarray, ...] | None
    # and the set with the largest p-value (covariates first), with its coefficients when
    # it was accepted (else None)
    best: tuple[np.ndarray, np.ndarray | None] | None = None


def _lattice_pvalues(engine: LinearEngine, p: int, m: int, c: int, sizes: np.ndarray,
                     alpha: float) -> _LatticePass:
    """Approximate-test p-values and fits of every set of up to ``m`` columns at once.

    When some Gram fits are refitted from the rows, the per-size fits are returned and the
    caller adds the accepted sets level by level, as a per-level search does.
    """
    levels = _lattice_levels(p, m)
    full = [_with_covariates(idx, p, c) for idx in levels]
    st = engine.padded_statistics(full, None if c else _lattice_padded(p, m))
    bounds = np.cumsum([0] + [len(idx) for idx in levels])
    if st.bad.any():  # some sets are refitted from the rows: level by level
        stats = engine.pooled_statistics_levels(full, st)
        exact = np.concatenate([engine.exact_fits(f, fit) for f, (fit, _, _) in
                                zip(full, stats)])
        pv = approximate_pvalues(np.concatenate([mk for _, mk, _ in stats]),
                                 np.concatenate([q for _, _, q in stats]), sizes, exact)
        return _LatticePass(levels, [pv[bounds[s]:bounds[s + 1]] for s in range(len(levels))],
                            [fit for fit, _, _ in stats], None, None)
    # No refit: no suspect fit either, so a fit is exact at the rounding level of y.
    exact = st.rss <= engine.rounding_level(len(st.rss))
    pv = approximate_pvalues(st.means, st.ss, sizes, exact)
    keep = pv > alpha
    coef, se, intercept = engine.coefficients(st.idx[keep], st.fit(keep), st.sizes[keep])
    idx, set_sizes = st.idx[:, c:], st.sizes - c
    b = int(np.argmax(pv))  # the first of the largest, as _best_set picks it
    best = (st.idx[b, :st.sizes[b]],
            coef[int(keep[:b].sum()), :st.sizes[b]][None, :] if keep[b] else None)
    return _LatticePass(levels, [pv[bounds[s]:bounds[s + 1]] for s in range(len(levels))],
                        None, (idx, set_sizes, pv),
                        (idx[keep], set_sizes[keep], coef[:, c:], se[:, c:], intercept), best)


def _set_pvalues(engine: LinearEngine, idx: np.ndarray, test_spec, sizes: np.ndarray,
                 rows) -> tuple[np.ndarray, PooledFit]:
    if test_spec == "approximate":
        fit, means, ss = engine.pooled_statistics(idx)
        return approximate_pvalues(means, ss, sizes, engine.exact_fits(idx, fit)), fit
    fit = engine.pooled_fit(idx)
    if test_spec == "exact":
        K = len(sizes)
        rest = [engine.rest_fit(idx, k) for k in range(K)]
        rss_rest = np.stack([r.rss for r in rest], axis=1)
        rank_rest = np.stack([r.rank for r in rest], axis=1).astype(np.float64)
        totals = np.array([engine.rest_total(k) for k in range(K)])
        exact_rest = np.stack([engine.exact_fits(idx, r) for r in rest], axis=1)
        rounding = engine.rounding_level(len(idx))
        return exact_pvalues(fit.rss, rss_rest, rank_rest, sizes, totals,
                             exact_rest=exact_rest, rounding=rounding), fit
    X, y, codes = rows
    coef, _, _ = engine.coefficients(idx, fit)
    if test_spec == "robust":
        out = np.empty(len(idx))
        step = max(1, (1 << 22) // max(len(y), 1))
        for start in range(0, len(idx), step):
            block = [row_residuals(X, y, idx[b], coef[b])
                     for b in range(start, min(start + step, len(idx)))]
            out[start:start + len(block)] = robust_pvalues(np.stack(block), codes, len(sizes))
        return out, fit
    out = np.empty(len(idx))
    for b in range(len(idx)):
        resid = row_residuals(X, y, idx[b], coef[b])
        out[b] = callable_pvalues(test_spec, resid, codes, len(sizes))
    return out, fit


def _best_set(store: SetPValues, c: int) -> np.ndarray | None:
    """Column indices (covariates first) of the set with the largest p-value."""
    best_idx, best_p = None, -1.0
    for idx, pv in store.levels():
        if len(pv) and pv.max() > best_p:
            best_p, best_idx = float(pv.max()), idx[int(np.argmax(pv))]
    if best_idx is None:
        return None
    return _with_covariates(best_idx[None, :], store._p, c)[0]
