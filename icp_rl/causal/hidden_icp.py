"""Invariant causal prediction under hidden variables: R's ``hiddenICP``.

Under shift interventions that act on the predictors but not on the target or on the hidden
variables, the difference between environments of the second moments satisfies
``E_in[x y] - E_out[x y] = (E_in[x x'] - E_out[x x']) beta`` even when hidden variables
confound x and y, so ``beta`` is identified from moment differences alone (Rothenhaeusler,
Buehlmann & Meinshausen; Peters, Buehlmann & Meinshausen 2016, section 5).
"""

from __future__ import annotations

import numpy as np
from scipy import special, stats

from ._validation import validate_icp_data
from .moments import power_of_two_scale
from .options import check_options
from .results.hidden import HiddenICPResult
from .results.icp import EnvironmentSummary

__all__ = ["hidden_icp", "HiddenICPResult"]


def _rcond(A: np.ndarray) -> float:
    """Reciprocal 1-norm condition number (0 for a singular matrix), as R's ``solve`` checks."""
    try:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            c = float(np.linalg.cond(A, 1))
    except np.linalg.LinAlgError:
        return 0.0
    return 0.0 if not np.isfinite(c) or c <= 0 else 1.0 / c


def hidden_icp(
    X: object,
    y: object,
    environments: object,
    *,
    alpha: float = 0.1,
    intercept: bool = False,
) -> HiddenICPResult:
    """Causal effects under hidden confounding from shift interventions (R's ``hiddenICP``).

    For each environment k against the rest (once, for the first environment, when there
    are 2): ``DS = X_in'X_in / n_in - X_out'X_out / n_out``, ``Drho = X_in'y_in / n_in -
    X_out'y_out / n_out``, ``beta = DS^-1 Drho``; the rows' influence
    ``Z_i = DS^-1 x_i (y_i - x_i'beta)`` gives ``sigma = sqrt(diag(cov(Z_in) / n_in +
    cov(Z_out) / n_out))``. With ``K`` environments, ``p_j = min_k min(1, 2K (1 -
    pt(|beta_j| / sigma_j, n - 1)))`` and the interval is the intersection of ``beta +-
    qnorm(1 - alpha / (2K)) sigma`` over the comparisons. The moments are not centred:
    mean shifts count as interventions.

    Parameters
    ----------
    X : array-like or DataFrame of shape (n, p)
        Numeric predictors, ``n > p``.
    y : array-like of shape (n,)
        Numeric response.
    environments : array-like of shape (n,)
        One label per row; at least 2 environments of at least 3 rows each, ordered by
        first appearance.
    alpha : float, default 0.1
        Level of the intervals and of
        [`HiddenICPResult.causal_set`][icp_rl.causal.HiddenICPResult.causal_set]. The
        default 0.1 is R's ``hiddenICP`` default, kept so that a call without ``alpha``
        gives R's numbers; the statistics do not ask for it (``alpha`` is the level of
        each variable's test here): pass ``alpha=0.05`` for the level of the other
        methods.
    intercept : bool, default False
        Add a constant column to X (its results are dropped).

    Returns
    -------
    HiddenICPResult

    Raises
    ------
    ValueError
        On invalid input, ``n <= p``, or a singular moment difference ``DS`` (the
        environments do not shift every direction of X).
    TypeError
        For an ``alpha`` that is not a number or an ``intercept`` that is not a bool.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> env = np.repeat([0, 1, 2], 1000)
    >>> h = rng.normal(size=3000)                       # hidden confounder
    >>> x = h + rng.normal(size=3000) * (1 + env)       # noise intervention on x
    >>> y = 0.5 * x + 2 * h + rng.normal(size=3000)
    >>> res = hidden_icp(x.reshape(-1, 1), y, env)
    >>> bool(res.conf_int[0, 0] < 0.5 < res.conf_int[0, 1]), res.causal_names
    (True, ('X1',))
    """
    alpha, opts = check_options("hidden_icp", alpha=alpha, intercept=intercept)
    intercept = opts.intercept
    data = validate_icp_data(X, y, environments)
    Xa, ya = data.X, data.y
    n, p = Xa.shape
    if n <= p:
        raise ValueError(f"hidden_icp needs more rows than predictors, got n={n} and p={p}")
    if intercept:
        Xa = np.column_stack([np.ones(n), Xa])
    # The moments are not centred, so scale (not shift): dividing every column and y by a
    # power of two near its root mean square is exact, keeps squares finite for columns of
    # 1e-160 or 1e155, and leaves every t statistic unchanged; the results are mapped back.
    peak = power_of_two_scale(np.abs(Xa).max(axis=0))
    col_scale = power_of_two_scale(np.sqrt(np.mean((Xa / peak) ** 2, axis=0))) * peak
    y_scale = float(power_of_two_scale(np.array(np.abs(ya).max())))
    Xa = Xa / col_scale
    ya = ya / y_scale
    back = y_scale / col_scale  # scaled coefficient -> original units
    q = Xa.shape[1]
    K = len(data.labels)
    comparisons = K if K > 2 else 1
    z = stats.norm.ppf(max(0.5, 1.0 - alpha / (2.0 * K)))
    pvalues = np.ones(q)
    lower = np.full(q, -np.inf)
    upper = np.full(q, np.inf)
    maximin = np.zeros(q)
    beta_sum = np.zeros(q)
    for k in range(comparisons):
        inside = data.codes == k
        Xi, Xo, yi, yo = Xa[inside], Xa[~inside], ya[inside], ya[~inside]
        ni, no = len(yi), len(yo)
        DS = Xi.T @ Xi / ni - Xo.T @ Xo / no
        Drho = Xi.T @ yi / ni - Xo.T @ yo / no
        if not np.all(np.isfinite(DS)) or _rcond(DS) < np.finfo(float).eps:
            raise ValueError(
                f"the second-moment difference between environment {data.labels[k]!r} and the "
                "rest is singular: the environments do not shift every direction of X (drop "
                "collinear or unshifted columns)"
            )
        DSI = np.linalg.inv(DS)
        beta = np.linalg.solve(DS, Drho)
        beta_sum += beta
        Z = (Xa @ DSI.T) * (ya - Xa @ beta)[:, None]
        var = (np.var(Z[inside], axis=0, ddof=1) / ni
               + np.var(Z[~inside], axis=0, ddof=1) / no)
        sigma = np.sqrt(var)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(sigma > 0, np.abs(beta) / np.where(sigma > 0, sigma, 1.0),
                         np.where(beta == 0, 0.0, np.inf))
        pvalues = np.minimum(pvalues, 2.0 * K * special.stdtr(n - 1.0, -t))
        half = z * sigma
        candidate = np.sign(beta) * np.maximum(0.0, np.abs(beta) - half)
        maximin = candidate if k == 0 else np.where(np.abs(candidate) > np.abs(maximin),
                                                    candidate, maximin)
        lower = np.maximum(lower, beta - half)
        upper = np.minimum(upper, beta + half)
    with np.errstate(over="ignore"):
        lower, upper, maximin = lower * back, upper * back, maximin * back
        beta_sum = beta_sum * back
    conf = np.sort(np.column_stack([lower, upper]), axis=1)
    keep = slice(1, None) if intercept else slice(None)
    return HiddenICPResult(
        pvalues=np.ascontiguousarray(pvalues[keep]),
        conf_int=np.ascontiguousarray(conf[keep]),
        maximin=np.ascontiguousarray(maximin[keep]) + 0.0,
        betahat=np.ascontiguousarray((beta_sum / comparisons)[keep]),
        feature_names=data.feature_names,
        alpha=alpha,
        environments=EnvironmentSummary(tuple(data.labels), tuple(int(v) for v in data.sizes)),
        intercept=bool(intercept),
    )
