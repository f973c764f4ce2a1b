"""Linear ICP of one column on others, from per-environment moments of many columns.

When the moments of all columns of a table (say a transition's state, actions, reward
and next state) are computed once, every ICP call - any response, any predictors, any
always-included covariates - runs from a sub-block of them without touching the rows
again. Tests that need the rows (a callable ``test``, ``preselection="stability"``) are
not available here; use [`icp_rl.icp`][icp_rl.icp] on the rows for those.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from .._validation import check_environment_sizes, check_max_set_size
from ..moments import EnvironmentMoments
from ..options import check_options
from ..preselection import preselect
from ..results.icp import ICPResult
from ._restrict import expand_result, resolve_candidates
from .linear import icp_from_moments

__all__ = ["icp_from_block", "MIN_ROWS_PER_ENVIRONMENT"]

MIN_ROWS_PER_ENVIRONMENT = 3


def icp_from_block(
    moments: EnvironmentMoments,
    labels: Sequence,
    *,
    response: int,
    predictors: Sequence[int],
    feature_names: Sequence[str],
    covariates: Sequence[int] = (),
    response_name: str = "y",
    alpha: float = 0.05,
    test: str = "approximate",
    max_set_size: int | None = None,
    gof: float | None = None,
    stop_if_empty: bool = False,
    progress: bool | None = None,
    candidates: object = None,
    preselection: str | None = None,
    max_preselected: int = 8,
    rows: Callable | None = None,
) -> ICPResult:
    """ICP of column ``response`` on columns ``predictors`` of the moments' columns.

    Checks what [`icp_rl.icp`][icp_rl.icp] checks on rows, from the moments: at
    least two
    environments with at least three rows each, a response that varies, finite values.

    Parameters
    ----------
    moments : EnvironmentMoments
        Of all columns ``Z`` (the response need not be last).
    labels : sequence
        Environment labels, one per entry of ``moments.per_environment``.
    response : int
        Column index of the response.
    predictors : sequence of int
        Column indices searched over, named by ``feature_names``.
    feature_names : sequence of str
    covariates : sequence of int
        Columns in every fit, never selected (e.g. actions).
    response_name : str
        Used in error messages.
    alpha, test, max_set_size, gof, stop_if_empty, progress, candidates, preselection,
    max_preselected
        As in [`icp_rl.icp`][icp_rl.icp] (checked as there); ``test`` is
        ``"approximate"`` or ``"exact"`` and ``preselection`` ``"lasso"`` or ``"boosting"``
        (the others need the rows).
    rows : callable, optional
        ``rows(columns, response) -> (X, y, codes)``: the rows of those columns of ``Z``
        (codes in the moments' environment order), called only when some set's Gram fit
        has lost digits, to refit it by QR (else such sets are listed in the notes).

    Returns
    -------
    ICPResult

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.causal.moments import EnvironmentMoments
    >>> rng = np.random.default_rng(1)
    >>> env = np.repeat([0, 1, 2], 300)
    >>> x1 = rng.normal(size=900) + env
    >>> y = 2.0 * x1 + rng.normal(size=900)
    >>> x2 = y + rng.normal(size=900) + 2 * (env == 2)
    >>> Z = np.column_stack([y, x1, x2])            # response first: any order works
    >>> stats = EnvironmentMoments.from_arrays(Z[:, :-1], Z[:, -1], env, 3)
    >>> icp_from_block(stats, [0, 1, 2], response=0, predictors=[1, 2],
    ...                feature_names=["x1", "x2"]).causal_names
    ('x1',)
    """
    alpha, opts = check_options(
        "icp_from_block", alpha=alpha, test=test, max_set_size=max_set_size, gof=gof,
        stop_if_empty=stop_if_empty, progress=progress, preselection=preselection,
        max_preselected=max_preselected)
    if callable(opts.test) or opts.test == "robust":
        raise ValueError(f"test={test!r} needs the rows (residuals), which moments do not "
                         "keep; use test='approximate' or 'exact', or run icp_rl.icp on the "
                         "rows")
    labels = tuple(labels)
    predictors, covariates = list(predictors), list(covariates)
    feature_names = tuple(feature_names)
    if len(feature_names) != len(predictors):
        raise ValueError(f"{len(feature_names)} feature names for {len(predictors)} "
                         "predictors")
    sizes = moments.sizes
    if len(labels) != len(sizes):
        raise ValueError(f"{len(labels)} labels for {len(sizes)} environments")
    if len(sizes) < 2:
        raise ValueError(f"the data holds {len(sizes)} environment(s); ICP needs at least 2 "
                         "environments to test invariance")
    check_environment_sizes(labels, sizes, MIN_ROWS_PER_ENVIRONMENT)
    for m in moments.per_environment:
        if not (np.isfinite(m.mean).all() and np.isfinite(m.comoment).all()):
            raise ValueError("the moments are not finite (NaN or inf in the rows, or values "
                             "near 1e150 that overflow); drop or rescale those rows")
    pooled_var = moments.pooled().comoment[response, response]
    if not pooled_var > 0:
        raise ValueError(f"{response_name} is constant; ICP needs a response that varies")
    p = len(predictors)
    m = check_max_set_size(opts.max_set_size, p)
    chosen = resolve_candidates(candidates, feature_names)
    n_candidates = len(chosen)
    note = None
    if opts.preselection is not None and len(chosen) > opts.max_preselected:
        cols = [predictors[j] for j in chosen] + [response]
        pooled = moments.select(np.asarray(cols)).pooled()
        raw = pooled.raw_comoment()
        gram, cross = raw[:-1, :-1], raw[:-1, -1]
        picked = preselect(opts.preselection, gram, cross, pooled.n, opts.max_preselected)
        chosen = [chosen[j] for j in picked]
        note = (f"{opts.preselection} preselection kept {len(chosen)} of {n_candidates} "
                "candidates")
    restricted = len(chosen) < p
    if restricted:
        m = min(m, len(chosen)) if opts.max_set_size is not None else len(chosen)
    columns = [predictors[j] for j in chosen] + covariates
    block = moments.select(np.asarray(columns + [response]))
    names = tuple(feature_names[j] for j in chosen)
    result = icp_from_moments(block, names, labels, alpha=alpha, test=opts.test,
                              max_set_size=m, gof=opts.gof, stop_if_empty=opts.stop_if_empty,
                              progress=opts.progress, n_covariates=len(covariates),
                              rows=None if rows is None else (lambda: rows(columns, response)))
    if not restricted:
        return result
    return expand_result(result, chosen, feature_names, tuple(chosen), note)
