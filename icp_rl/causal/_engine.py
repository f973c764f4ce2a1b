"""Least-squares fits of every candidate set from sufficient statistics.

All quantities are computed on a rescaled problem: each predictor and the response are
centred and divided by their pooled root sum of squares, so the pooled Gram matrix has a
unit diagonal. This makes the aliasing tolerance scale-free and leaves every test statistic
unchanged (t and F statistics are invariant to affine rescaling).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._linalg import backward_solve, batched_cholesky, forward_solve, inverse_diagonal
from .moments import EnvironmentMoments

__all__ = ["LinearEngine", "PooledFit", "EXACT_FIT_TOLERANCE"]

#: A set whose pooled fit leaves less than this fraction of the variance of y unexplained
#: is treated as an exact fit (its residuals carry no information; p-value 1).
EXACT_FIT_TOLERANCE = 1e-10


@dataclass(frozen=True)
class PooledFit:
    """Pooled fits of a batch of sets of one size, in scaled units."""

    beta: np.ndarray  # (B, s)
    kept: np.ndarray  # (B, s) bool, False for aliased columns
    rss: np.ndarray  # (B,) residual sum of squares / total sum of squares of y
    rank: np.ndarray  # (B,) number of non-aliased columns
    L: np.ndarray  # (B, s, s) Cholesky factors

    def select(self, mask: np.ndarray) -> PooledFit:
        """The fits of the sets where ``mask`` is True."""
        return PooledFit(self.beta[mask], self.kept[mask], self.rss[mask], self.rank[mask],
                         self.L[mask])


class LinearEngine:
    """Pooled and per-environment regression statistics for candidate sets.

    Parameters
    ----------
    moments : EnvironmentMoments
        Per-environment moments of ``[X, y]``.

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.causal.moments import EnvironmentMoments
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(200, 3)); y = X[:, 0] + rng.normal(size=200)
    >>> engine = LinearEngine(EnvironmentMoments.from_arrays(X, y, np.repeat([0, 1], 100), 2))
    >>> fit = engine.pooled_fit(np.array([[0]]))
    >>> coef, se, intercept = engine.coefficients(np.array([[0]]), fit)
    >>> bool(abs(coef[0, 0] - 1) < 0.2)
    True
    """

    def __init__(self, moments: EnvironmentMoments):
        self.moments = moments
        pooled = moments.pooled()
        d = pooled.mean.shape[0]
        p = d - 1
        self.p = p
        self.n = pooled.n
        self.sizes = moments.sizes.astype(np.float64)
        diag = np.diag(pooled.comoment).copy()
        sd = np.sqrt(np.maximum(diag, 0.0) / max(self.n, 1))
        self.constant = (sd[:p] <= 1e-11 * np.abs(pooled.mean[:p])) | (diag[:p] <= 0.0)
        if diag[p] <= 0.0:
            raise ValueError("y is constant; ICP needs a response that varies")
        scale = np.zeros(d)
        scale[:p] = np.where(self.constant, 0.0, 1.0 / np.sqrt(np.where(diag[:p] > 0,
                                                                         diag[:p], 1.0)))
        scale[p] = 1.0 / np.sqrt(diag[p])
        self.scale = scale
        outer = scale[:, None] * scale[None, :]
        self.mean = pooled.mean
        self.G = pooled.comoment * outer
        self.Gk = np.stack([m.comoment * outer for m in moments.per_environment])
        self.dmean = np.stack([(m.mean - pooled.mean) * scale for m in moments.per_environment])
        # Layout for the BLAS path of the per-environment quadratic forms.
        K = self.Gk.shape[0]
        self._Gk_xx_flat = np.ascontiguousarray(
            self.Gk[:, :p, :p].transpose(1, 0, 2).reshape(p, K * p))
        self._Gk_xy = np.ascontiguousarray(self.Gk[:, :p, p].T)  # (p, K)
        self._rest_G: dict[int, np.ndarray] = {}

    # ------------------------------------------------------------------ fits
    def _fit(self, G: np.ndarray, idx: np.ndarray) -> PooledFit:
        p = self.p
        B, s = idx.shape
        A = G[idx[:, :, None], idx[:, None, :]]
        b = G[idx, p]
        L, kept = batched_cholesky(A)
        w = forward_solve(L, kept, b)
        rss = np.maximum(G[p, p] - np.einsum("bs,bs->b", w, w), 0.0)
        beta = backward_solve(L, kept, w)
        return PooledFit(beta, kept, rss, kept.sum(axis=1), L)

    def pooled_fit(self, idx: np.ndarray) -> PooledFit:
        """Pooled OLS of y on [1, X_S] for each row of ``idx`` (B x s column indices)."""
        return self._fit(self.G, idx)

    def rest_fit(self, idx: np.ndarray, k: int) -> PooledFit:
        """OLS on the rows outside environment ``k`` (same scaling as the pooled fit)."""
        if k not in self._rest_G:
            rest = self.moments.leave_one_out(k)
            self._rest_G[k] = rest.comoment * (self.scale[:, None] * self.scale[None, :])
        return self._fit(self._rest_G[k], idx)

    def rest_total(self, k: int) -> float:
        """Scaled total sum of squares of y outside environment ``k``."""
        if k not in self._rest_G:
            self.rest_fit(np.zeros((1, 0), dtype=np.int64), k)
        return float(self._rest_G[k][self.p, self.p])

    # ----------------------------------------------------- per-environment stats
    def residual_moments(self, idx: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-environment mean and centred sum of squares of the pooled residuals.

        Returns arrays of shape (B, K), in scaled units.
        """
        p = self.p
        B, s = idx.shape
        K = self.Gk.shape[0]
        means = self.dmean[None, :, p] - np.einsum("kbs,bs->bk", self.dmean[:, idx], beta)
        if s == 0:
            ss = np.broadcast_to(self.Gk[:, p, p], (B, K)).copy()
        elif 4 * s * s < p * p:
            A = self.Gk[:, idx[:, :, None], idx[:, None, :]]
            quad = np.einsum("kbij,bi,bj->bk", A, beta, beta, optimize=True)
            cross = np.einsum("kbi,bi->bk", self.Gk[:, idx, p], beta)
            ss = self.Gk[None, :, p, p] - 2.0 * cross + quad
        else:
            full = np.zeros((B, p))
            np.put_along_axis(full, idx.astype(np.intp), beta, axis=1)
            Q = (full @ self._Gk_xx_flat).reshape(B, K, p)
            quad = np.einsum("bkp,bp->bk", Q, full)
            cross = full @ self._Gk_xy
            ss = self.Gk[None, :, p, p] - 2.0 * cross + quad
        return means, np.maximum(ss, 0.0)

    # ------------------------------------------------------------ coefficients
    def coefficients(
        self, idx: np.ndarray, fit: PooledFit
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Coefficients, standard errors and intercepts in the original units.

        Aliased columns get coefficient 0 and standard error ``inf`` (not identified).
        """
        p = self.p
        ratio = self.scale[idx] / self.scale[p]
        coef = fit.beta * ratio
        dof = self.n - fit.rank - 1
        sigma2 = np.where(dof > 0, fit.rss / np.maximum(dof, 1), np.inf)
        inv_diag = inverse_diagonal(fit.L, fit.kept)
        with np.errstate(invalid="ignore", over="ignore"):
            se = np.sqrt(np.maximum(sigma2[:, None] * inv_diag, 0.0)) * ratio
        se = np.where(fit.kept, se, np.inf)
        intercept = self.mean[p] - np.einsum("bs,bs->b", coef, self.mean[idx])
        return coef, se, intercept
