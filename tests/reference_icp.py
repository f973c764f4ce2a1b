"""A plain reference implementation of linear ICP: per-set OLS on the rows, scipy tests.

Slow and obvious on purpose; the fast engine is checked against it.
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy import stats


def design(X: np.ndarray, S) -> np.ndarray:
    return np.column_stack([np.ones(len(X)), X[:, list(S)]])


def ols(A: np.ndarray, y: np.ndarray):
    coef, _, rank, _ = np.linalg.lstsq(A, y, rcond=None)
    return coef, y - A @ coef, rank


def approximate_pvalue(X, y, codes, S) -> float:
    K = codes.max() + 1
    _, r, _ = ols(design(X, S), y)
    pk = []
    for k in range(K):
        a, b = r[codes == k], r[codes != k]
        pt = stats.ttest_ind(a, b, equal_var=False).pvalue
        F = a.var(ddof=1) / b.var(ddof=1)
        pf = 2 * min(stats.f.cdf(F, len(a) - 1, len(b) - 1), stats.f.sf(F, len(a) - 1,
                                                                       len(b) - 1))
        pk.append(2 * min(pt, pf))
    return min(1.0, (K - 1) * min(pk))


def exact_pvalue(X, y, codes, S) -> float:
    K = codes.max() + 1
    A = design(X, S)
    pk = []
    for k in range(K):
        inside = codes == k
        Ar, yr = A[~inside], y[~inside]
        coef, rr, rank = ols(Ar, yr)
        d = y[inside] - A[inside] @ coef
        C = np.eye(inside.sum()) + A[inside] @ np.linalg.pinv(Ar.T @ Ar) @ A[inside].T
        stat = d @ np.linalg.solve(C, d) / inside.sum() / (rr @ rr / (len(yr) - rank))
        pk.append(stats.f.sf(stat, inside.sum(), len(yr) - rank))
    return min(1.0, K * min(pk))


def all_set_pvalues(X, y, codes, test="approximate", max_size=None) -> dict:
    p = X.shape[1]
    fn = approximate_pvalue if test == "approximate" else exact_pvalue
    out = {}
    for s in range(p + 1 if max_size is None else max_size + 1):
        for S in itertools.combinations(range(p), s):
            out[frozenset(S)] = fn(X, y, codes, S)
    return out


def coefficients(X, y, S):
    """OLS estimate and standard errors of the predictors in S (pooled fit)."""
    A = design(X, S)
    coef, r, rank = ols(A, y)
    sigma2 = r @ r / (len(y) - rank)
    cov = sigma2 * np.linalg.inv(A.T @ A)
    return coef[1:], np.sqrt(np.diag(cov))[1:]
