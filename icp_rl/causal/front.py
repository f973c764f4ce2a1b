"""The front door of linear ICP on arrays:
[`icp_from_arrays`][icp_rl.causal.icp_from_arrays], behind
[`icp_rl.icp`][icp_rl.icp].

It checks the input, adds the covariates, narrows the search to the candidates (or a
preselection of them), and hands binary targets to the logistic engine
([`classification_icp`][icp_rl.causal.classification_icp]) and everything else
to the linear one ([`icp_from_moments`][icp_rl.causal.icp_from_moments]).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from ._names import named_columns
from ._validation import (
    ValidatedData,
    check_finite_moments,
    check_max_set_size,
    validate_covariates,
    validate_icp_data,
)
from .engines._restrict import expand_result, resolve_candidates, restrict_moments
from .engines.linear import icp_from_moments
from .engines.logistic import classification_icp
from .moments import EnvironmentMoments
from .options import ICPOptions, check_options
from .preselection import preselect
from .results.icp import ICPResult

__all__ = ["icp_from_arrays", "binary_target"]


def icp_from_arrays(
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
    """Invariant causal prediction of ``y`` from the columns of ``X``, arrays in memory.

    The array form of [`icp_rl.icp`][icp_rl.icp], which also takes table sources (Parquet,
    pyarrow Datasets, Dask) by column name.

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
        where the F-test of variances does not (``icp_rl.causal.invariance.robust``); it
        works on the residuals, so it needs the rows (not
        [`icp_from_moments`][icp_rl.causal.icp_from_moments] without ``rows=``)
        and costs O(n) per set. A callable ``f(residuals_in, residuals_out) -> p`` is applied
        per environment.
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
        Show a progress bar (tqdm, on stderr): True always, False never, None only for
        large searches.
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
        How many candidates a preselection keeps (it runs only when there are more
        candidates than this).
    seed : int, default 0
        Seed of the stability preselection's half-samples (and of the bootstrap test of
        binary targets); a numpy Generator or None also serve.
    family : {"auto", "gaussian", "binomial"}, default "auto"
        ``"auto"`` (R's rule): a y with exactly two distinct values is a binary target and
        goes to
        [`icp_rl.causal.classification_icp`][icp_rl.causal.classification_icp]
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
    >>> from icp_rl.causal import icp_from_arrays
    >>> rng = np.random.default_rng(1)
    >>> env = np.repeat([0, 1, 2], 300)
    >>> x1 = rng.normal(size=900) + env            # intervened on
    >>> y = 2.0 * x1 + rng.normal(size=900)
    >>> x2 = y + rng.normal(size=900) + 2 * (env == 2)
    >>> result = icp_from_arrays(np.column_stack([x1, x2]), y, env)
    >>> result.causal_names
    ('X1',)
    """
    binary = binary_target(y, family)
    alpha, opts = check_options(
        "icp", model="logistic" if binary else "linear", alpha=alpha, family=family,
        test=test, max_set_size=max_set_size, gof=gof, stop_if_empty=stop_if_empty,
        progress=progress, preselection=preselection, max_preselected=max_preselected,
        seed=seed)
    X = named_columns(X, feature_names)
    if binary:
        if covariates is not None or candidates is not None or preselection is not None:
            raise ValueError("covariates, candidates and preselection are not supported for "
                             "binary targets yet; pass family='gaussian' for a linear "
                             "probability model")
        return classification_icp(X, y, environments, alpha=alpha, test=opts.test,
                                  max_set_size=opts.max_set_size, gof=opts.gof,
                                  stop_if_empty=opts.stop_if_empty, progress=opts.progress,
                                  seed=opts.seed)
    data = validate_icp_data(X, y, environments, check_finite=False)
    p = data.X.shape[1]
    m = check_max_set_size(opts.max_set_size, p)
    full = data.X
    n_cov = 0
    if covariates is not None:
        cov = validate_covariates(covariates, len(data.y))
        n_cov = cov.shape[1]
        full = np.column_stack([data.X, cov])
    moments = EnvironmentMoments.from_arrays(full, data.y, data.codes, len(data.labels))
    check_finite_moments(data, moments)
    chosen, note = _choose_candidates(data, moments, candidates, opts)
    restricted = len(chosen) < p
    if restricted:
        keep = chosen + list(range(p, p + n_cov))
        moments = restrict_moments(moments, keep)
        full = full[:, keep]
        m = min(m, len(chosen)) if opts.max_set_size is not None else len(chosen)
    rows = (full, data.y, data.codes)  # in memory already: ill-conditioned sets refit
    names = tuple(data.feature_names[j] for j in chosen)
    result = icp_from_moments(
        moments, names, data.labels, alpha=alpha, test=opts.test,
        max_set_size=m, gof=opts.gof_level(alpha), stop_if_empty=opts.stop_if_empty,
        progress=opts.progress, rows=rows, n_covariates=n_cov,
    )
    if not restricted:
        return result
    return expand_result(result, chosen, data.feature_names, tuple(chosen), note)


def _choose_candidates(data: ValidatedData, moments: EnvironmentMoments, candidates: object,
                       opts: ICPOptions) -> tuple[list[int], str | None]:
    """The columns to search (``candidates``, then ``preselection`` of them) and a note."""
    chosen = resolve_candidates(candidates, data.feature_names)
    method = opts.preselection
    if method is None or len(chosen) <= opts.max_preselected:
        return chosen, None
    pooled = restrict_moments(moments, chosen).pooled()
    raw = pooled.raw_comoment()
    gram, cross = raw[:-1, :-1], raw[:-1, -1]
    rows_xy = (data.X[:, chosen], data.y) if method == "stability" else None
    picked = preselect(method, gram, cross, pooled.n, opts.max_preselected, rows=rows_xy,
                       seed=opts.seed)
    note = f"{method} preselection kept {len(picked)} of {len(chosen)} candidates"
    return [chosen[j] for j in picked], note


def binary_target(y: object, family: object) -> bool:
    """Whether ``icp_from_arrays`` fits ``y`` by logistic regression: ``family="binomial"``, or
    ``"auto"`` and exactly two distinct values (R's rule).

    Examples
    --------
    >>> binary_target([0, 1, 1, 0], "auto"), binary_target([0, 1, 1, 0], "gaussian")
    (True, False)
    """
    if not isinstance(family, str):
        return False
    return family == "binomial" or (family == "auto" and _is_binary(y))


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
