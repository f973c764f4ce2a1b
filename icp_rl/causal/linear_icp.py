"""Linear Invariant Causal Prediction (Peters, Buehlmann & Meinshausen, 2016)."""

from __future__ import annotations

import dataclasses
import functools
import sys
from collections.abc import Callable, Sequence
from math import comb
from numbers import Integral

import numpy as np
import pandas as pd
from scipy import special
from tqdm.auto import tqdm

from .._progress import show_progress
from . import _kernels
from ._diagnostics import conditioning_notes, heavy_tail_note, row_residuals
from ._engine import LinearEngine, PooledFit
from ._names import named_columns
from ._restrict import expand_result, resolve_candidates, restrict_moments
from ._subsets import SetList, SetPValues, combination_chunks, count_subsets
from ._validation import (
    check_alpha,
    check_finite_moments,
    check_flag,
    validate_covariates,
    validate_icp_data,
)
from .invariance_tests import (
    approximate_pvalues,
    callable_pvalues,
    exact_pvalues,
    resolve_test,
)
from .moments import EnvironmentMoments
from .preselection import PRESELECTION_METHODS, preselect
from .result import EnvironmentSummary, ICPResult, SetCoefficients
from .robust_test import robust_pvalues

__all__ = ["icp", "icp_from_moments", "MAX_EXHAUSTIVE_SETS"]

#: An exhaustive search above this many sets needs an explicit ``max_set_size``.
MAX_EXHAUSTIVE_SETS = 2**25
#: Searches with at least this many sets show a progress bar unless ``progress=False``.
PROGRESS_THRESHOLD = 100_000


def _check_max_set_size(max_set_size: object, p: int) -> int:
    if max_set_size is None:
        return p
    if isinstance(max_set_size, bool) or not isinstance(max_set_size, Integral):
        raise TypeError(
            f"max_set_size must be an integer or None, got {type(max_set_size).__name__}"
        )
    m = int(max_set_size)
    if m < 0:
        raise ValueError(f"max_set_size must be >= 0, got {m}")
    return min(m, p)


def icp(
    X: object,
    y: object,
    environments: object,
    *,
    alpha: float = 0.05,
    test: str | Callable = "approximate",
    max_set_size: int | None = None,
    gof: float | None = None,
    stop_if_empty: bool = False,
    progress: bool | None = None,
    covariates: object = None,
    candidates: object = None,
    preselection: str | None = None,
    max_preselected: int = 8,
    seed: int = 0,
    family: str = "auto",
    feature_names: Sequence[str] | None = None,
) -> ICPResult:
    """Invariant causal prediction of ``y`` from the columns of ``X``.

    Every subset S of the predictors (up to ``max_set_size`` members, the empty set
    included) is tested for invariance of the linear model of y on X_S across the
    environments; the estimated causal set is the intersection of the accepted sets.
    Under the ICP assumptions it is contained in the true causal parents with probability
    at least ``1 - alpha``.

    Parameters
    ----------
    X : array-like or DataFrame of shape (n, p)
        Numeric predictors. DataFrame column names become feature names, else ``X1..Xp``.
    y : array-like of shape (n,)
        Numeric response.
    environments : array-like of shape (n,)
        One hashable label per row (ints, strings, categorical); at least 2 environments
        with at least 3 rows each, ordered by first appearance.
    alpha : float, default 0.05
        Level of the invariance tests and of the confidence intervals.
    test : {"approximate", "normal", "exact", "robust"} or callable, default "approximate"
        ``"approximate"`` (alias ``"normal"``): pooled OLS residuals of each environment
        against the rest, Welch t-test of the means and F-test of the variances.
        ``"exact"``: Chow's prediction test of each environment against the fit on the
        others, on all rows (R subsamples at most 200 rows per environment).
        ``"robust"``: the Welch t-test of the means and the Brown-Forsythe (median Levene)
        test of the spreads, which keeps its level for heavy-tailed or skewed noise
        where the F-test of variances does not (``icp_rl.causal.robust_test``); it
        works on the residuals, so it needs the rows (not
        [`icp_from_moments`][icp_rl.causal.linear_icp.icp_from_moments] without ``rows=``) and costs
        O(n) per set. A callable ``f(residuals_in, residuals_out) -> p`` is applied per environment.
    max_set_size : int, optional
        Largest set size to test (default: all sizes).
    gof : float, optional
        The model is rejected when the best set's p-value is <= ``gof``; default
        ``max(0.01, alpha)``.
    stop_if_empty : bool, default False
        Search only for the estimate: skip supersets of the current intersection of the
        accepted sets (accepting them cannot change it) and stop as soon as the
        intersection is empty. The estimate is exact; set p-values, per-variable p-values
        and intervals are then partial (``result.complete`` is False).
    progress : bool, optional
        Show a progress bar (tqdm, on stderr); default: only for large searches.
    covariates : array-like of shape (n, c), optional
        Columns included in every regression but never selected (for example the actions
        of a transition): each set S is tested as the model of y on [1, covariates, X_S].
    candidates : sequence of names or 0-based indices, optional
        Restrict the search to these columns (the others get p-value 1).
    preselection : {None, "lasso", "stability", "boosting"}, default None
        When there are more than ``max_preselected`` candidates, choose that many first
        (R's methods, see [`icp_rl.causal.preselection`][icp_rl.causal.preselection]), then test
        every subset of them up to ``max_set_size``. ``result.preselected`` says which were chosen.
    max_preselected : int, default 8
    seed : int, default 0
        Seed of the stability preselection's half-samples (and of the bootstrap test of
        binary targets).
    family : {"auto", "gaussian", "binomial"}, default "auto"
        ``"auto"`` (R's rule): a y with exactly two distinct values is a binary target and
        goes to [`icp_rl.causal.classification_icp`][icp_rl.causal.logistic_icp.classification_icp]
        (logistic regression; tests ``"approximate"`` or ``"bootstrap"``); otherwise linear
        regression.
    feature_names : sequence of str, optional
        Names of the columns of an array ``X`` (default ``X1..Xp``; a DataFrame's column
        names are its feature names).

    Returns
    -------
    ICPResult

    Examples
    --------
    >>> import numpy as np
    >>> import icp_rl
    >>> rng = np.random.default_rng(1)
    >>> env = np.repeat([0, 1, 2], 300)
    >>> x1 = rng.normal(size=900) + env            # intervened on
    >>> y = 2.0 * x1 + rng.normal(size=900)
    >>> x2 = y + rng.normal(size=900) + 2 * (env == 2)
    >>> result = icp_rl.icp(np.column_stack([x1, x2]), y, env)
    >>> result.causal_names
    ('X1',)
    """
    alpha = check_alpha(alpha)
    stop_if_empty = check_flag(stop_if_empty, "stop_if_empty")
    progress = check_flag(progress, "progress", allow_none=True)
    X = named_columns(X, feature_names)
    if family not in ("auto", "gaussian", "binomial"):
        raise ValueError(f"family must be 'auto', 'gaussian' or 'binomial', got {family!r}")
    if family == "binomial" or (family == "auto" and _is_binary(y)):
        if covariates is not None or candidates is not None or preselection is not None:
            raise ValueError("covariates, candidates and preselection are not supported for "
                             "binary targets yet; pass family='gaussian' for a linear "
                             "probability model")
        from .logistic_icp import classification_icp

        return classification_icp(X, y, environments, alpha=alpha, test=test,
                                  max_set_size=max_set_size, gof=gof,
                                  stop_if_empty=stop_if_empty, progress=progress, seed=seed)
    test_spec = resolve_test(test)
    gof_value = max(0.01, alpha) if gof is None else check_alpha(gof, "gof")
    data = validate_icp_data(X, y, environments, check_finite=False)
    p = data.X.shape[1]
    m = _check_max_set_size(max_set_size, p)
    full = data.X
    n_cov = 0
    if covariates is not None:
        cov = validate_covariates(covariates, len(data.y))
        n_cov = cov.shape[1]
        full = np.column_stack([data.X, cov])
    moments = EnvironmentMoments.from_arrays(full, data.y, data.codes, len(data.labels))
    check_finite_moments(data, moments)
    chosen = resolve_candidates(candidates, data.feature_names)
    note = None
    if preselection is not None and len(chosen) > max_preselected:
        if isinstance(max_preselected, bool) or not isinstance(max_preselected, Integral) \
                or max_preselected < 1:
            raise ValueError(f"max_preselected must be a positive integer, got "
                             f"{max_preselected!r}")
        pooled = restrict_moments(moments, chosen).pooled()
        raw = pooled.raw_comoment()
        gram, cross = raw[:-1, :-1], raw[:-1, -1]
        rows_xy = (data.X[:, chosen], data.y) if preselection == "stability" else None
        picked = preselect(preselection, gram, cross, pooled.n, int(max_preselected),
                           rows=rows_xy, seed=seed)
        chosen = [chosen[j] for j in picked]
        note = (f"{preselection} preselection kept {len(chosen)} of "
                f"{len(resolve_candidates(candidates, data.feature_names))} candidates")
    elif preselection is not None and preselection not in PRESELECTION_METHODS:
        raise ValueError(f"unknown preselection {preselection!r}; valid: "
                         f"{list(PRESELECTION_METHODS)} or None")
    restricted = len(chosen) < p
    if restricted:
        keep = chosen + list(range(p, p + n_cov))
        moments = restrict_moments(moments, keep)
        full = full[:, keep]
        m = min(m, len(chosen)) if max_set_size is not None else len(chosen)
    rows = (full, data.y, data.codes)  # in memory already: ill-conditioned sets refit
    names = tuple(data.feature_names[j] for j in chosen)
    result = icp_from_moments(
        moments, names, data.labels, alpha=alpha, test=test_spec,
        max_set_size=m, gof=gof_value, stop_if_empty=stop_if_empty, progress=progress,
        rows=rows, n_covariates=n_cov,
    )
    if not restricted:
        return result
    return expand_result(result, chosen, data.feature_names, tuple(chosen), note)


def _is_binary(y: object) -> bool:
    """Whether y has exactly two distinct values (cheap exit for continuous y)."""
    try:
        arr = np.asarray(y).ravel()
        if arr.dtype.kind in "biuf" and arr.size > 1000 and len(np.unique(arr[:1000])) > 2:
            return False
        values = pd.unique(pd.Series(arr).dropna())
    except (TypeError, ValueError):
        return False
    return len(values) == 2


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
    listed in the result's notes. See
    [`icp`][icp_rl.causal.linear_icp.icp] for the rest.
    """
    alpha = check_alpha(alpha)
    stop_if_empty = check_flag(stop_if_empty, "stop_if_empty")
    progress = check_flag(progress, "progress", allow_none=True)
    test_spec = resolve_test(test)
    gof = max(0.01, alpha) if gof is None else check_alpha(gof, "gof")
    feature_names = tuple(feature_names)
    p = len(feature_names)
    m = _check_max_set_size(max_set_size, p)
    sizes = moments.sizes
    K = len(sizes)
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
    engine = LinearEngine(moments, rows=rows)
    test_name = test_spec if isinstance(test_spec, str) else (
        "callable:" + getattr(test_spec, "__name__", type(test_spec).__name__))
    show = (total >= PROGRESS_THRESHOLD) if progress is None else bool(progress)
    idx_levels: list[np.ndarray] = []
    pv_levels: list[np.ndarray] = []
    accepted = _Accepted(p, alpha, recompute=lambda levels: _recompute(engine, levels, p, c))
    complete = True
    skipped = 0
    bar = tqdm(total=total, disable=not show_progress(show), unit="sets", desc="ICP",
               file=sys.stderr, leave=False)
    # The search is thousands of small BLAS calls: one BLAS thread each (a second thread
    # only adds wake-ups, and halves the speed when another process is busy).
    limits = _single_blas_thread()
    compiled = test_spec == "approximate" and _kernels.load_for(total)
    batched = (_lattice_pvalues(engine, p, m, c, sizes)
               if compiled and total <= LATTICE_MAX and not stop_if_empty else None)
    try:
        for s in range(m + 1):
            chunks = ((batched[s][0],) if batched is not None
                      else combination_chunks(p, s, _chunk_size(s + c, K, p + c, compiled)))
            for idx in chunks:
                if stop_if_empty and len(accepted) and s:
                    # Accepting a superset of the current intersection cannot change the
                    # estimate: skip those sets.
                    required = np.flatnonzero(accepted.intersection)
                    member = np.zeros((len(idx), p), dtype=bool)
                    np.put_along_axis(member, idx.astype(np.intp), True, axis=1)
                    superset = member[:, required].all(axis=1)
                    if superset.any():
                        skipped += int(superset.sum())
                        bar.update(int(superset.sum()))
                        idx = idx[~superset]
                        if not len(idx):
                            continue
                full_idx = _with_covariates(idx, p, c)
                pv, fit = (batched[s][1:] if batched is not None
                           else _set_pvalues(engine, full_idx, test_spec, sizes, rows))
                idx_levels.append(idx)
                pv_levels.append(pv)
                keep = pv > alpha
                if keep.any():
                    acc = idx[keep]
                    coef, se, intercept = engine.coefficients(full_idx[keep], fit.select(keep))
                    accepted.add(acc, coef[:, c:], se[:, c:], intercept)
                bar.update(len(pv))
                if stop_if_empty and accepted.intersection_is_empty():
                    complete = bool(sum(len(v) for v in pv_levels) == total)
                    break
            else:
                continue
            break
    finally:
        bar.close()
        limits.unregister()
    if skipped:
        complete = False
    store = SetPValues(p, idx_levels, pv_levels, consume=True)
    result = _assemble(store, accepted, alpha, gof, test_name, m, complete, feature_names,
                       labels, sizes)
    notes = conditioning_notes(engine, feature_names)
    if isinstance(rows, tuple) and test_spec in ("approximate", "exact"):
        best = _best_set(store, c)
        notes += heavy_tail_note(engine, rows, best) if best is not None else ()
    return dataclasses.replace(result, notes=result.notes + notes) if notes else result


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


def _lattice_pvalues(engine: LinearEngine, p: int, m: int, c: int, sizes: np.ndarray):
    """Approximate-test p-values and fits of every set of up to ``m`` columns at once:
    ``[(idx, pv, fit)]`` by set size."""
    levels = _lattice_levels(p, m)
    stats = engine.pooled_statistics_levels([_with_covariates(idx, p, c) for idx in levels])
    exact = np.concatenate([engine.exact_fits(_with_covariates(idx, p, c), fit)
                            for idx, (fit, _, _) in zip(levels, stats)])
    pv = approximate_pvalues(np.concatenate([mk for _, mk, _ in stats]),
                             np.concatenate([q for _, _, q in stats]), sizes, exact)
    bounds = np.cumsum([0] + [len(idx) for idx in levels])
    return [(idx, pv[bounds[s]:bounds[s + 1]], stats[s][0]) for s, idx in enumerate(levels)]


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


class _Accepted:
    """Accumulates accepted sets chunk by chunk: coefficients, intersection, interval hull."""

    def __init__(self, p: int, alpha: float, recompute=None):
        self.p = p
        # recompute(idx_levels) -> (estimate_levels, std_error_levels, intercept): with it,
        # the per-set coefficients are not stored but recomputed when first read.
        self.recompute = recompute
        self.z = float(special.ndtri(1.0 - alpha / 4.0))  # stats.norm.ppf, 1 ms cheaper
        self.index_chunks: list[np.ndarray] = []
        self.estimate: list[np.ndarray] = []  # (B, s) per chunk
        self.std_error: list[np.ndarray] = []
        self.intercept: list[np.ndarray] = []
        self.intersection = np.ones(p, dtype=bool)
        self.lower = np.full(p, np.inf)
        self.upper = np.full(p, -np.inf)
        self.count = np.zeros(p, dtype=np.int64)  # accepted sets holding each variable
        self.n = 0

    def __len__(self) -> int:
        return self.n

    def add(self, acc: np.ndarray, coef: np.ndarray, se: np.ndarray,
            intercept: np.ndarray) -> None:
        B = len(acc)
        self.index_chunks.append(acc)
        if self.recompute is None:
            self.estimate.append(np.ascontiguousarray(coef))
            self.std_error.append(np.ascontiguousarray(se))
            self.intercept.append(intercept)
        self.n += B
        cols = acc.astype(np.intp).ravel()
        self.count += np.bincount(cols, minlength=self.p)
        self.intersection &= self.count == self.n
        if not acc.shape[1]:
            self.lower = np.minimum(self.lower, 0.0)
            self.upper = np.maximum(self.upper, 0.0)
            return
        with np.errstate(invalid="ignore"):
            lo = (coef - self.z * se).ravel()
            hi = (coef + self.z * se).ravel()
        low = np.full(self.p, np.inf)
        high = np.full(self.p, -np.inf)
        np.minimum.at(low, cols, lo)
        np.maximum.at(high, cols, hi)
        # {0} for variables outside a set: the hull then contains 0.
        outside = np.bincount(cols, minlength=self.p) < B
        low = np.where(outside, np.minimum(low, 0.0), low)
        high = np.where(outside, np.maximum(high, 0.0), high)
        self.lower = np.minimum(self.lower, low)
        self.upper = np.maximum(self.upper, high)

    def intersection_is_empty(self) -> bool:
        return bool(self.n) and not self.intersection.any()

    def coefficients(self) -> SetCoefficients:
        sets = SetList(self.index_chunks)
        if not self.index_chunks:
            return SetCoefficients.from_levels(sets, self.p, [], [], np.zeros(0))
        if self.recompute is not None:
            levels = sets.index_levels()
            return SetCoefficients.from_levels(sets, self.p, None, None, None,
                                               compute=lambda: self.recompute(levels))
        keep = [i for i, a in enumerate(self.index_chunks) if len(a)]
        return SetCoefficients.from_levels(
            sets, self.p, [self.estimate[i] for i in keep], [self.std_error[i] for i in keep],
            np.concatenate(self.intercept))

    def intervals(self) -> tuple[np.ndarray, np.ndarray]:
        """Hull of ``coef +- z se`` over accepted sets and the maximin effects."""
        if not self.n:
            return np.zeros((self.p, 2)), np.zeros(self.p)
        conf = np.column_stack([self.lower, self.upper])
        L, U = self.lower, self.upper
        same_side = np.sign(L) * np.sign(U) >= 0
        maximin = np.where(same_side, np.sign(U) * np.minimum(np.abs(L), np.abs(U)), 0.0)
        return conf, maximin


def _assemble(store, accepted: _Accepted, alpha, gof, test_name, m, complete, feature_names,
              labels, sizes) -> ICPResult:
    p = len(feature_names)
    best = max((float(pv.max()) for _, pv in store.levels() if len(pv)), default=0.0)
    rejected = best <= gof
    coefficients = accepted.coefficients()
    notes: list[str] = []
    causal = frozenset(int(j) for j in np.flatnonzero(accepted.intersection)) if len(
        accepted) else frozenset()
    if rejected:
        notes.append(f"model rejected: best set p-value {best:.3g} <= gof {gof:g}")
        causal = frozenset()
        pvalues = np.ones(p)
        conf_int = None
        maximin = None
    else:
        pvalues = store.max_excluding()
        conf_int, maximin = accepted.intervals()
    if not complete:
        notes.append("stop_if_empty: supersets of the running estimate were skipped or the "
                     "search stopped once the estimate was empty; p-values, accepted sets "
                     "and intervals cover only the sets tested")
    return ICPResult(
        causal_set=causal,
        accepted_sets=coefficients.sets,
        set_pvalues=store,
        pvalues=pvalues,
        conf_int=conf_int,
        maximin=maximin,
        coefficients=coefficients,
        model_rejected=bool(rejected),
        best_pvalue=best,
        feature_names=feature_names,
        environments=EnvironmentSummary(tuple(labels), tuple(int(v) for v in sizes)),
        alpha=alpha,
        gof=gof,
        test=test_name,
        max_set_size=m,
        complete=complete,
        notes=tuple(notes),
    )


def _best_set(store: SetPValues, c: int) -> np.ndarray | None:
    """Column indices (covariates first) of the set with the largest p-value."""
    best_idx, best_p = None, -1.0
    for idx, pv in store.levels():
        if len(pv) and pv.max() > best_p:
            best_p, best_idx = float(pv.max()), idx[int(np.argmax(pv))]
    if best_idx is None:
        return None
    return _with_covariates(best_idx[None, :], store._p, c)[0]
