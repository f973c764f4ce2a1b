"""Residual-invariance tests of linear ICP, vectorised over candidate sets.

Each function takes statistics for a batch of ``B`` sets and returns ``B`` p-values for the
null hypothesis that the conditional distribution of y given X_S is the same in every
environment: the approximate test (Welch's t-test of the residual means and the F-test of
their variances, each environment against the rest) and the exact test (Chow's prediction
test of each environment against the fit on the other rows). The statistics come from
the Gram-matrix engine (``icp_rl.causal.engines._gram.LinearEngine``), so no function here
touches the rows except
[`callable_pvalues`][icp_rl.causal.invariance.linear.callable_pvalues]. The names that
``test=`` accepts are resolved by [`registry`][icp_rl.causal.invariance.registry].
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import special

from .. import _kernels

__all__ = [
    "approximate_pvalues",
    "exact_pvalues",
    "callable_pvalues",
    "welch_pvalues",
    "variance_ratio_pvalues",
]


def welch_pvalues(m1, v1, n1, m2, v2, n2) -> np.ndarray:
    """Two-sided Welch t-test p-values from group means, variances (ddof 1) and sizes."""
    a = v1 / n1
    b = v2 / n2
    se2 = a + b
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.abs(m1 - m2) / np.sqrt(se2)
        df = se2 * se2 / (a * a / (n1 - 1) + b * b / (n2 - 1))
    p = 2.0 * special.stdtr(np.where(np.isfinite(df), df, 1.0), -np.where(np.isnan(t), 0, t))
    # Both variances zero: equal means give 1, different means 0.
    degenerate = ~(se2 > 0)
    if np.any(degenerate):
        p = np.where(degenerate, np.where(m1 == m2, 1.0, 0.0), p)
    return np.minimum(p, 1.0)


def variance_ratio_pvalues(v1, n1, v2, n2) -> np.ndarray:
    """Two-sided F-test p-values of ``v1 / v2`` (R's ``var.test``), ddof 1 variances.

    Only the smaller tail is evaluated (the lower tail below 1, the upper tail above), so
    each p-value costs one incomplete-beta evaluation and keeps full relative precision.
    """
    shape = np.shape(v1)
    df1 = np.broadcast_to(np.asarray(n1 - 1, dtype=np.float64), shape)
    df2 = np.broadcast_to(np.asarray(n2 - 1, dtype=np.float64), shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        F = v1 / v2
    both_zero = (v1 == 0) & (v2 == 0)
    F = np.where(both_zero, 1.0, F)
    upper = (F >= 1.0) & np.isfinite(F)
    p = _two_sided_f(df1, df2, F, F < 1.0, upper)
    return np.where(both_zero, 1.0, p)


def _two_sided_f(df1, df2, F, lower, upper) -> np.ndarray:
    """Two-sided F-test p-values from the smaller tail of ``F(df1, df2)``: the lower tail
    where ``lower``, the upper tail where ``upper``, 0 elsewhere (an infinite ratio)."""
    tail = np.zeros(np.shape(F))
    if lower.any():
        tail[lower] = special.fdtr(df1[lower], df2[lower], F[lower])
    if upper.any():
        tail[upper] = special.fdtrc(df1[upper], df2[upper], F[upper])
    return np.clip(2.0 * np.minimum(tail, 1.0 - tail), 0.0, 1.0)


#: Screening applies to statistics whose degrees of freedom are at least this large.
SCREEN_MIN_DF = 50.0


def _approx_z_t(t: np.ndarray, df: np.ndarray) -> np.ndarray:
    """Wallace's (1959) normal approximation of a t statistic, accurate for df >= 10."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return (8 * df + 1) / (8 * df + 3) * np.sqrt(df * np.log1p(t * t / df))


def _approx_z_f(F: np.ndarray, d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Paulson's (1942) normal approximation of an F statistic (absolute value)."""
    a, b = 2.0 / (9.0 * d1), 2.0 / (9.0 * d2)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        c = np.cbrt(F)
        return np.abs(((1 - b) * c - (1 - a)) / np.sqrt(a + b * c * c))


def _rest_moments(means: np.ndarray, ss: np.ndarray, nk: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Mean and centred sum of squares of the residuals outside each environment.

    O(B K) memory: ``ss_rest_k = sum_{j != k} ss_j + sum_{j != k} n_j (m_j - mr_k)^2`` and the
    second sum is ``T2 - n_k m_k^2 - nr_k mr_k^2`` with ``T2 = sum_j n_j m_j^2`` (all
    quantities centred at the pooled mean, so nothing large cancels).
    """
    n = nk.sum()
    nr = n - nk
    grand = (means @ nk) / n
    c = means - grand[:, None]
    total = c @ nk  # ~0 up to rounding; kept for exactness
    mr_c = (total[:, None] - c * nk) / nr
    t2 = (c * c) @ nk
    between = t2[:, None] - nk * c * c - nr * mr_c * mr_c
    ss_rest = ss.sum(axis=1, keepdims=True) - ss + np.maximum(between, 0.0)
    return mr_c + grand[:, None], ss_rest


def _screen_masks(means, mr, vk, vr, nk_b, nr_b) -> tuple[np.ndarray, np.ndarray]:
    """Which of the 2K statistics need their exact tail: those within a 5% + 0.25 band of
    the most extreme one on the normal scale, and every one with df < SCREEN_MIN_DF."""
    a, b = vk / nk_b, vr / nr_b
    se2 = a + b
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.abs(means - mr) / np.sqrt(se2)
        df = se2 * se2 / (a * a / (nk_b - 1) + b * b / (nr_b - 1))
        F = vk / vr
    zt = _approx_z_t(t, df)
    zf = _approx_z_f(F, nk_b - 1.0, nr_b - 1.0)
    always_t = ~(np.isfinite(zt) & (df >= SCREEN_MIN_DF))
    always_f = ~(np.isfinite(zf) & (np.minimum(nk_b, nr_b) - 1.0 >= SCREEN_MIN_DF))
    zmax = np.maximum(np.where(always_t, -np.inf, zt).max(axis=1),
                      np.where(always_f, -np.inf, zf).max(axis=1))
    threshold = (zmax - (0.05 * np.abs(zmax) + 0.25))[:, None]
    return always_t | (zt >= threshold), always_f | (zf >= threshold)


def approximate_pvalues(means: np.ndarray, ss: np.ndarray, sizes: np.ndarray,
                        exact_fit: np.ndarray | None = None, *,
                        screen: bool = True) -> np.ndarray:
    """R's "normal" test: each environment's residuals against the rest.

    ``p_k = 2 min(Welch p, F-test p)``, ``p = min(1, (K - 1) min_k p_k)``.

    Only the smallest of the 2K p-values enters ``p``. With ``screen=True``, cheap normal
    approximations (Wallace for t, Paulson for F) rank the 2K statistics and the exact
    tail probabilities are evaluated only for those within a wide margin of the most
    extreme one (a 5% + 0.25 band on the normal scale, far wider than the error of the
    approximations for df >= 50; statistics with fewer degrees of freedom are always
    evaluated exactly). The returned values are exact tail probabilities either way; the
    tests check that screening never changes them.

    Parameters
    ----------
    means, ss : ndarray of shape (B, K)
        Per-environment residual mean and centred sum of squares.
    sizes : ndarray of shape (K,)
    exact_fit : ndarray of shape (B,), bool, optional
        Sets whose pooled fit is exact get p-value 1.
    screen : bool, default True
    """
    B, K = means.shape
    nk = sizes.astype(np.float64)
    if screen and _kernels.active():
        return _compiled_approximate_pvalues(means, ss, nk, exact_fit)
    nr = nk.sum() - nk
    shape = (B, K)
    nk_b = np.broadcast_to(nk, shape)
    nr_b = np.broadcast_to(nr, shape)
    mr, ss_rest = _rest_moments(means, ss, nk)
    vk = ss / (nk - 1.0)
    vr = ss_rest / (nr - 1.0)
    if screen:
        cand_t, cand_f = _screen_masks(means, mr, vk, vr, nk_b, nr_b)
    else:
        cand_t = cand_f = np.ones(shape, dtype=bool)
    pt = np.full(shape, np.inf)
    pf = np.full(shape, np.inf)
    pt[cand_t] = welch_pvalues(means[cand_t], vk[cand_t], nk_b[cand_t], mr[cand_t],
                               vr[cand_t], nr_b[cand_t])
    pf[cand_f] = variance_ratio_pvalues(vk[cand_f], nk_b[cand_f], vr[cand_f], nr_b[cand_f])
    pk = 2.0 * np.minimum(pt, pf)
    p = np.minimum(1.0, (K - 1) * pk.min(axis=1))
    if exact_fit is not None:
        p = np.where(exact_fit, 1.0, p)
    return p


def _compiled_approximate_pvalues(means, ss, nk, exact_fit) -> np.ndarray:
    """The screened approximate test with the screening and the last step compiled
    (numba): the same candidates get the same exact tails, with no (B, K) temporaries."""
    cand = _kernels.screen_candidates(means, ss, nk, SCREEN_MIN_DF)
    pt = np.minimum(2.0 * special.stdtr(cand.t_df, cand.t_arg), 1.0)
    pf = _two_sided_f(cand.f_d1, cand.f_d2, cand.f_ratio, ~cand.f_upper, cand.f_upper)
    return _kernels.combine_candidates(cand, pt, pf, exact_fit, means.shape[1] - 1)


def exact_pvalues(rss_all: np.ndarray, rss_rest: np.ndarray, rank_rest: np.ndarray,
                  sizes: np.ndarray, total_rest: np.ndarray, *,
                  exact_rest: np.ndarray | None = None,
                  rounding: np.ndarray | None = None) -> np.ndarray:
    """Chow's prediction test of each environment against the fit on the other rows.

    ``F_k = ((RSS_all - RSS_rest) / n_k) / (RSS_rest / (n_rest - q))`` with ``q`` the number
    of fitted coefficients (intercept included), compared with ``F(n_k, n_rest - q)``;
    ``p = min(1, K min_k p_k)``. ``RSS_all - RSS_rest`` equals the quadratic form
    ``d' (I + X_k (X_rest' X_rest)^-1 X_k')^-1 d`` of the prediction errors ``d``.

    Parameters
    ----------
    rss_all : ndarray of shape (B,)
    rss_rest, rank_rest : ndarray of shape (B, K)
    sizes : ndarray of shape (K,)
    total_rest : ndarray of shape (K,)
        Total sum of squares of y outside each environment (same units as the RSS).
    exact_rest : ndarray of shape (B, K), bool, optional
        Fits outside k that are exact at rounding level (default ``rss_rest <= 1e-10
        total_rest``).
    rounding : ndarray of shape (B,), optional
        Rounding level of the sum of squares: an exact fit outside k is invariant when the
        pooled fit's increase stays below it (default ``1e-10 total_rest``).
    """
    B, K = rss_rest.shape
    nk = sizes.astype(np.float64)
    nr = nk.sum() - nk
    dof = nr[None, :] - rank_rest - 1.0
    increase = np.maximum(rss_all[:, None] - rss_rest, 0.0)
    if exact_rest is None:
        exact_rest = rss_rest <= 1e-10 * total_rest[None, :]
    level = 1e-10 * total_rest[None, :] if rounding is None else rounding[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        F = (increase / nk[None, :]) / (rss_rest / np.maximum(dof, 1.0))
    F = np.where(exact_rest, 0.0, F)
    pk = special.fdtrc(nk[None, :] * np.ones_like(F), np.maximum(dof, 1.0), F)
    # Exact fit outside k: invariant iff the same fit is exact inside k too.
    pk = np.where(exact_rest, np.where(increase <= level, 1.0, 0.0), pk)
    return np.minimum(1.0, K * pk.min(axis=1))


def callable_pvalues(test: Callable, residuals: np.ndarray, codes: np.ndarray,
                     n_environments: int) -> float:
    """A user test ``f(residuals_in, residuals_out) -> p`` per environment (R's way).

    ``p = min(1, (K - 1) min_k f(r_k, r_rest))``.
    """
    pk = []
    for k in range(n_environments):
        inside = codes == k
        value = test(residuals[inside], residuals[~inside])
        try:
            value = float(value)
        except (TypeError, ValueError) as exc:
            raise TypeError(
                f"test callable must return a p-value (a float), got {type(value).__name__}"
            ) from exc
        if not (0.0 <= value <= 1.0):
            raise ValueError(f"test callable returned {value!r}; a p-value must lie in [0, 1]")
        pk.append(value)
    return min(1.0, (n_environments - 1) * min(pk))
