"""Regression tests from per-environment moments: which regressors matter for a response.

Two plain statistics, both computed from
[`EnvironmentMoments`][icp_rl.causal.EnvironmentMoments]
of ``Z = [X, y]`` (the last column is the response), so they need one pass over the rows
and merge across chunks like the ICP engine's statistics:

* [coefficient test][icp_rl.causal.invariance.regression.environment_coefficient_pvalues]
  (``environment_coefficient_pvalues``): a regression with **environment-specific
  coefficients and noise variances** (one OLS fit with intercept per environment); for every
  regressor j, the test of "its coefficient is 0 in every environment". The per-environment
  t-statistics are independent across environments; each is mapped exactly to a chi-square(1)
  quantile and their sum is referred to chi-square(k_j), k_j the number of environments in
  which j is estimable. A regressor that is constant or aliased within an environment gives
  that environment no evidence (p = 1 if it is nowhere estimable).
* [`nested_f_test_from_moments`][icp_rl.causal.invariance.regression.nested_f_test_from_moments]:
  the pooled F-test, with environment intercepts, of whether the columns ``tested`` add
  anything to the columns ``kept``.

Exact fits (residual sum of squares below ``EXACT_FIT * total sum of squares``, for example
a deterministic simulator and a correct linear model) have no noise to test against: a
coefficient then counts as non-zero when its contribution ``|beta_j| sd(x_j)`` exceeds
``EXACT_FIT_EFFECT * sd(y)``, and an F-test reports p = 0 when the tested columns reduce a
non-zero residual to (near) zero and p = 1 when there was nothing left to explain.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats

from .._validation import encode_environments
from ..moments import EnvironmentMoments, Moments
from ..results.base import ResultBase, json_float

__all__ = ["EXACT_FIT", "EXACT_FIT_EFFECT", "FTestResult", "environment_coefficient_pvalues",
           "environment_coefficient_test", "nested_f_test", "nested_f_test_from_moments"]

#: Relative residual sum of squares below which a fit counts as exact.
EXACT_FIT = 1e-12
#: In an exact fit, a coefficient counts as non-zero above this relative contribution.
EXACT_FIT_EFFECT = 1e-6
#: Relative eigenvalue below which directions of a standardised Gram matrix are aliased.
RANK_TOLERANCE = 1e-10


def _solve(gram: np.ndarray, cross: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Minimum-norm least squares from a Gram matrix: ``(beta, pseudo-inverse, rank)``.

    Columns are standardised by their diagonal first, so the rank decision does not depend
    on the units; zero-variance columns are dropped (coefficient 0).
    """
    p = gram.shape[0]
    beta = np.zeros(p)
    inv = np.zeros((p, p))
    if p == 0:
        return beta, inv, 0
    diag = np.diag(gram).copy()
    live = np.flatnonzero(diag > 0)
    if live.size == 0:
        return beta, inv, 0
    scale = np.sqrt(diag[live])
    g = gram[np.ix_(live, live)] / np.outer(scale, scale)
    w, v = np.linalg.eigh((g + g.T) / 2.0)
    keep = w > RANK_TOLERANCE * max(w.max(), 0.0)
    rank = int(keep.sum())
    ginv = (v[:, keep] / w[keep]) @ v[:, keep].T
    inv_live = ginv / np.outer(scale, scale)
    inv[np.ix_(live, live)] = inv_live
    beta[live] = inv_live @ cross[live]
    # j is estimable when e_j lies in the row space of the Gram matrix (not aliased)
    estimable = np.zeros(p, dtype=bool)
    estimable[live] = 1.0 - np.sum(v[:, keep] ** 2, axis=1) < 1e-8
    return beta, np.where(estimable[:, None] & estimable[None, :], inv, np.nan), rank


def _rss(m: Moments, cols: Sequence[int]) -> tuple[float, int]:
    """Residual sum of squares of y (last column) on ``cols`` plus an intercept, and the
    rank of ``cols``."""
    cols = list(cols)
    yy = float(m.comoment[-1, -1])
    if not cols:
        return max(yy, 0.0), 0
    gram = m.comoment[np.ix_(cols, cols)]
    cross = m.comoment[cols, -1]
    beta, _, rank = _solve(gram, cross)
    return max(yy - float(cross @ beta), 0.0), rank


def environment_coefficient_pvalues(moments: EnvironmentMoments,
                                    tested: Sequence[int] | None = None) -> np.ndarray:
    """p-values of "regressor j has coefficient 0 in every environment".

    Parameters
    ----------
    moments : EnvironmentMoments
        Per-environment moments of ``[X, y]``; every column of X is a regressor of every
        fit (with an intercept per environment).
    tested : sequence of int, optional
        The regressors to test (default: all columns of X).

    Returns
    -------
    ndarray of shape (len(tested),)

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(400, 2)); env = np.repeat([0, 1], 200)
    >>> y = X[:, 0] * (1 + env) + rng.normal(size=400) * (1 + 2 * env)
    >>> m = EnvironmentMoments.from_arrays(X, y, env, 2)
    >>> p = environment_coefficient_pvalues(m)
    >>> bool(p[0] < 1e-6), bool(p[1] > 0.01)
    (True, True)
    """
    envs = moments.per_environment
    p = envs[0].comoment.shape[0] - 1
    tested = list(range(p)) if tested is None else [int(j) for j in tested]
    chi2 = np.zeros(len(tested))
    df = np.zeros(len(tested), dtype=np.int64)
    exact_effect = np.zeros(len(tested), dtype=bool)
    for m in envs:
        C = m.comoment   # per-column power-of-two scales cancel in t-statistics
        gram, cross, yy = C[:p, :p], C[:p, -1], float(C[-1, -1])
        beta, inv, rank = _solve(gram, cross)
        rss = max(yy - float(cross @ beta), 0.0)
        dof = m.n - 1 - rank
        for i, j in enumerate(tested):
            if not np.isfinite(inv[j, j]) or gram[j, j] <= 0:
                continue  # constant or aliased here: no evidence from this environment
            if rss <= EXACT_FIT * yy:
                if yy > 0 and abs(beta[j]) * np.sqrt(gram[j, j]) > EXACT_FIT_EFFECT * np.sqrt(yy):
                    exact_effect[i] = True
                continue
            if dof < 1:
                continue
            se = np.sqrt(rss / dof * inv[j, j])
            t = beta[j] / se
            p_env = 2.0 * stats.t.sf(abs(t), dof)
            chi2[i] += stats.chi2.isf(p_env, 1) if p_env > 0 else np.inf
            df[i] += 1
    out = np.ones(len(tested))
    for i in range(len(tested)):
        if exact_effect[i]:
            out[i] = 0.0
        elif df[i] > 0:
            out[i] = float(stats.chi2.sf(chi2[i], df[i]))
    return out


def environment_coefficient_test(X: object, y: object, environments: object,
                                 covariates: object = None) -> np.ndarray:
    """Row-based front end of
    [`environment_coefficient_pvalues`][icp_rl.causal.invariance.regression.environment_coefficient_pvalues].

    ``covariates`` enter every fit but are not tested; returns one p-value per column of X.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> X = rng.normal(size=(300, 2)); env = np.repeat([0, 1, 2], 100)
    >>> p = environment_coefficient_test(X, 2 * X[:, 1] + rng.normal(size=300), env)
    >>> bool(p[1] < 1e-6)
    True
    """
    X = np.asarray(X, dtype=np.float64)
    if X.ndim == 1:
        X = X[:, None]
    y = np.asarray(y, dtype=np.float64).ravel()
    codes, labels = encode_environments(environments, len(y))
    full = X if covariates is None else np.column_stack(
        [X, np.asarray(covariates, dtype=np.float64).reshape(len(y), -1)])
    m = EnvironmentMoments.from_arrays(full, y, codes, len(labels))
    return environment_coefficient_pvalues(m, range(X.shape[1]))


@dataclass(frozen=True)
class FTestResult(ResultBase):
    """A nested-model F-test: ``F`` on ``(df1, df2)`` degrees of freedom and its p-value.

    ``rss_kept`` and ``rss_full`` are the residual sums of squares without and with the
    tested columns; ``notes`` is empty unless given. The result follows the contract of
    [`ResultBase`][icp_rl.causal.results.base.ResultBase]: one test, so its table has one
    row, and it has no ``plot``.

    Examples
    --------
    >>> r = FTestResult(4.0, 2, 97, 0.0214, 130.0, 120.0)
    >>> print(r.summary())
    Nested F-test: F = 4 on (2, 97) degrees of freedom, p = 0.0214
      residual sum of squares: 130 without the tested columns, 120 with them
    >>> r.to_frame().columns.tolist(), r.to_dict()["F"]
    (['F', 'df1', 'df2', 'pvalue', 'rss_kept', 'rss_full'], 4.0)
    """

    F: float
    df1: int
    df2: int
    pvalue: float
    rss_kept: float
    rss_full: float
    notes: tuple[str, ...] = field(default=())

    def summary(self) -> str:
        """The statistic, its degrees of freedom, its p-value and both residual sums of
        squares."""
        lines = [f"Nested F-test: F = {self.F:.4g} on ({self.df1}, {self.df2}) degrees of "
                 f"freedom, p = {self.pvalue:.4g}",
                 f"  residual sum of squares: {self.rss_kept:.4g} without the tested "
                 f"columns, {self.rss_full:.4g} with them"]
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dictionary (an infinite ``F`` becomes ``"inf"``)."""
        return {"F": json_float(self.F), "df1": int(self.df1), "df2": int(self.df2),
                "pvalue": json_float(self.pvalue), "rss_kept": json_float(self.rss_kept),
                "rss_full": json_float(self.rss_full), "notes": list(self.notes)}

    def to_frame(self):
        """One row (the test), columns ``F``, ``df1``, ``df2``, ``pvalue``, ``rss_kept``
        and ``rss_full`` (a pandas DataFrame). ``summary_frame()`` is the same table."""
        import pandas as pd

        return pd.DataFrame({"F": [float(self.F)], "df1": [int(self.df1)],
                             "df2": [int(self.df2)], "pvalue": [float(self.pvalue)],
                             "rss_kept": [float(self.rss_kept)],
                             "rss_full": [float(self.rss_full)]})


def nested_f_test_from_moments(moments: EnvironmentMoments, kept: Sequence[int],
                               tested: Sequence[int]) -> FTestResult:
    """Pooled F-test, with environment intercepts, of the columns ``tested`` given ``kept``.

    The pooled fit with one intercept per environment is the least-squares fit on the sum
    of the within-environment centred co-moments, so both residual sums of squares follow
    from ``moments``. ``df1`` is the rank the tested columns add (aliased or constant
    columns add nothing); ``df2 = n - K - rank(kept + tested)``.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(300, 3)); env = np.repeat([0, 1, 2], 100)
    >>> y = X[:, 0] + 2.0 * env + rng.normal(size=300)
    >>> m = EnvironmentMoments.from_arrays(X, y, env, 3)
    >>> nested_f_test_from_moments(m, [0], [1, 2]).pvalue > 0.01
    True
    >>> nested_f_test_from_moments(m, [1], [0]).pvalue < 1e-10
    True
    """
    kept = [int(j) for j in kept]
    tested = [int(j) for j in tested if int(j) not in set(kept)]
    envs = moments.per_environment
    # the co-moments are stored divided by per-column powers of two: bring every
    # environment to one scale before adding them (the F-test does not depend on it)
    common = np.max([m.scale for m in envs], axis=0)
    within = Moments(int(sum(m.n for m in envs)), np.zeros(envs[0].comoment.shape[0]),
                     sum(m.rescaled(common).comoment for m in envs))
    n, K = within.n, len(envs)
    unit = float(common[-1]) ** 2   # residual sums of squares in the data's units
    rss0, r0 = _rss(within, kept)
    rss1, r1 = _rss(within, kept + tested)
    df1, df2 = r1 - r0, n - K - r1
    total = float(within.comoment[-1, -1])
    if df1 <= 0 or rss0 <= EXACT_FIT * total:
        return FTestResult(0.0, max(df1, 0), df2, 1.0, rss0 * unit, rss1 * unit)
    if df2 < 1:
        raise ValueError(f"too few rows for the F-test: {n} rows, {K} environments and "
                         f"{r1} regressors leave {df2} residual degrees of freedom")
    if rss1 <= EXACT_FIT * total:
        return FTestResult(np.inf, df1, df2, 0.0, rss0 * unit, rss1 * unit)
    F = ((rss0 - rss1) / df1) / (rss1 / df2)
    return FTestResult(float(F), df1, df2, float(stats.f.sf(max(F, 0.0), df1, df2)),
                       rss0 * unit, rss1 * unit)


def nested_f_test(X_kept: object, X_tested: object, y: object,
                  environments: object) -> FTestResult:
    """Row-based front end of
    [`nested_f_test_from_moments`][icp_rl.causal.invariance.regression.nested_f_test_from_moments].

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(2)
    >>> a = rng.normal(size=200); b = rng.normal(size=200)
    >>> nested_f_test(a, b, a + b + rng.normal(size=200), np.repeat([0, 1], 100)).df1
    1
    """
    y = np.asarray(y, dtype=np.float64).ravel()
    n = len(y)
    A = np.asarray(X_kept, dtype=np.float64).reshape(n, -1)
    B = np.asarray(X_tested, dtype=np.float64).reshape(n, -1)
    codes, labels = encode_environments(environments, n)
    m = EnvironmentMoments.from_arrays(np.column_stack([A, B]), y, codes, len(labels))
    return nested_f_test_from_moments(m, range(A.shape[1]),
                                      range(A.shape[1], A.shape[1] + B.shape[1]))
