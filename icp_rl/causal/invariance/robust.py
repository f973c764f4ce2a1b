"""An invariance test of residuals that keeps its level without normality.

The approximate test compares each environment's residual variance with the rest's by an
F-test, whose level depends on the kurtosis of the residuals: with t3, Laplace or skewed
noise it rejects invariant sets far more often than alpha. The robust test keeps the Welch
t-test of the residual means (valid by the central limit theorem) and replaces the F-test
by the Brown-Forsythe test (Levene's test on absolute deviations from the group median),
whose level holds for heavy-tailed and skewed distributions. Per environment
``p_k = 2 min(p_Welch, p_BF)``; over environments ``p = min(1, (K - 1) min_k p_k)``, as in
the approximate test. It needs the residuals, so the rows, not moments alone.

References
----------
Brown, M. B. & Forsythe, A. B. (1974). Robust tests for the equality of variances.
JASA 69, 364-367.
"""

from __future__ import annotations

import numpy as np
from scipy import special

from .linear import welch_pvalues

__all__ = ["brown_forsythe_pvalues", "robust_pvalues"]


def brown_forsythe_pvalues(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Two-group Brown-Forsythe p-values, batched over the rows of ``a`` and ``b``.

    ``z = |r - median(group)|``; the one-way ANOVA F of z between the two groups, which for
    two groups is the square of the pooled two-sample t statistic on ``n - 2`` degrees of
    freedom.

    Parameters
    ----------
    a : ndarray of shape (B, n1)
    b : ndarray of shape (B, n2)

    Returns
    -------
    ndarray of shape (B,)

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> a, b = rng.standard_t(3, size=(1, 200)), 3 * rng.standard_t(3, size=(1, 300))
    >>> bool(brown_forsythe_pvalues(a, b)[0] < 1e-3)
    True
    """
    n1, n2 = a.shape[1], b.shape[1]
    za = np.abs(a - np.median(a, axis=1, keepdims=True))
    zb = np.abs(b - np.median(b, axis=1, keepdims=True))
    ma, mb = za.mean(axis=1), zb.mean(axis=1)
    ss = ((za - ma[:, None]) ** 2).sum(axis=1) + ((zb - mb[:, None]) ** 2).sum(axis=1)
    df = n1 + n2 - 2.0
    se = np.sqrt(ss / df * (1.0 / n1 + 1.0 / n2))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.abs(ma - mb) / se
    p = 2.0 * special.stdtr(df, -np.where(np.isfinite(t), t, 0.0))
    # No spread in either group: equal deviations give 1, different ones 0.
    degenerate = ~(se > 0)
    return np.where(degenerate, np.where(ma == mb, 1.0, 0.0), np.minimum(p, 1.0))


def robust_pvalues(residuals: np.ndarray, codes: np.ndarray, n_environments: int) -> np.ndarray:
    """Welch t-test of means and Brown-Forsythe test of spreads, each environment vs the rest.

    Parameters
    ----------
    residuals : ndarray of shape (B, n)
        Residuals of ``B`` candidate sets (any common scale; the test is scale-free).
    codes : ndarray of shape (n,)
        Environment index of each row, 0..K-1.
    n_environments : int

    Returns
    -------
    ndarray of shape (B,)
        ``min(1, (K - 1) min_k 2 min(p_Welch_k, p_BF_k))``.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> codes = np.repeat([0, 1, 2], 100)
    >>> r = rng.laplace(size=(2, 300)); r[1] *= 1 + (codes == 2)
    >>> p = robust_pvalues(r, codes, 3)
    >>> bool(p[0] > 0.05), bool(p[1] < 0.05)
    (True, True)
    """
    K = int(n_environments)
    best = np.full(residuals.shape[0], np.inf)
    for k in range(K):
        inside = codes == k
        a, b = residuals[:, inside], residuals[:, ~inside]
        n1, n2 = a.shape[1], b.shape[1]
        pt = welch_pvalues(a.mean(axis=1), a.var(axis=1, ddof=1), n1,
                           b.mean(axis=1), b.var(axis=1, ddof=1), n2)
        pv = brown_forsythe_pvalues(a, b)
        best = np.minimum(best, 2.0 * np.minimum(pt, pv))
    return np.minimum(1.0, (K - 1) * best)
