"""Least-squares fits of every candidate set from sufficient statistics.

All quantities are computed on a rescaled problem: each predictor and the response are
centred and divided by their pooled root sum of squares, so the pooled Gram matrix has a
unit diagonal. This makes the aliasing tolerance scale-free and leaves every test statistic
unchanged (t and F statistics are invariant to affine rescaling).

The Gram-matrix fit is fast but loses digits on ill-conditioned sets. Each fit carries an
estimate of its relative error (from the smallest Cholesky pivot, i.e. the condition
number of the scaled Gram block, and from the cancellation in its residual sum of
squares); sets above ``REFIT_TOLERANCE`` are refitted from triangular factors of the
rows (``icp_rl.causal.engines._row_factors``) when the rows are at hand, which gives the answer
of a plain QR fit on the rows. Without rows they are reported as ill-conditioned.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .. import _kernels
from .._linalg import (
    ALIAS_TOLERANCE,
    backward_solve,
    batched_cholesky,
    forward_solve,
    inverse_diagonal,
)
from ..moments import EnvironmentMoments
from ._row_factors import RowFactors, factor_fit

__all__ = ["LinearEngine", "PooledFit", "PaddedStatistics", "pad_sets", "REFIT_TOLERANCE",
           "EXACT_FIT_ROUNDING"]

_EPS = np.finfo(np.float64).eps
#: A Gram-matrix fit whose estimated relative error exceeds this is refitted from the rows.
REFIT_TOLERANCE = 1e-9
#: A fit is exact (p-value 1) when the root mean square of its residuals is below this
#: many ulps of the root mean square of y (offsets included).
EXACT_FIT_ROUNDING = 64.0


@dataclass(frozen=True)
class PooledFit:
    """Pooled fits of a batch of sets of one size, in scaled units."""

    beta: np.ndarray  # (B, s)
    kept: np.ndarray  # (B, s) bool, False for aliased columns
    rss: np.ndarray  # (B,) residual sum of squares / total sum of squares of y
    rank: np.ndarray  # (B,) number of non-aliased columns
    L: np.ndarray | None  # (B, s, s) lower factor, L L' = Gram block (None: compiled path)
    refit: np.ndarray  # (B,) bool: refitted from the row factors
    suspect: np.ndarray  # (B,) bool: ill-conditioned and not refitted (no rows)

    def select(self, mask: np.ndarray) -> PooledFit:
        """The fits of the sets where ``mask`` is True."""
        return PooledFit(self.beta[mask], self.kept[mask], self.rss[mask], self.rank[mask],
                         None if self.L is None else self.L[mask], self.refit[mask],
                         self.suspect[mask])


class PaddedStatistics(NamedTuple):
    """Compiled fits of sets of mixed sizes, padded: set ``b`` is ``idx[b, :sizes[b]]``."""

    idx: np.ndarray  # (B, m) column indices, 0 beyond a set's size
    sizes: np.ndarray  # (B,)
    beta: np.ndarray  # (B, m), 0 beyond a set's size
    kept: np.ndarray  # (B, m) bool, False beyond a set's size
    rss: np.ndarray  # (B,)
    means: np.ndarray  # (B, K) per-environment residual means
    ss: np.ndarray  # (B, K) per-environment residual sums of squares
    bad: np.ndarray  # (B,) bool: the Gram fit is not reliable (refit from the rows)

    def fit(self, rows: np.ndarray) -> PooledFit:
        """The Gram fits of the padded sets ``rows`` (none refitted, none suspect)."""
        kept = self.kept[rows]
        none = np.zeros(len(kept), dtype=bool)
        return PooledFit(self.beta[rows], kept, self.rss[rows], kept.sum(axis=1), None, none,
                         none)


def pad_sets(levels: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Batches of sets (each ``(B_i, s_i)``) as one ``(B, max s_i)`` int64 array, 0 beyond a
    set's size, and the sizes ``(B,)``."""
    width = max(idx.shape[1] for idx in levels)
    total = sum(len(idx) for idx in levels)
    padded = np.zeros((total, width), dtype=np.int64)
    sizes = np.empty(total, dtype=np.int64)
    at = 0
    for idx in levels:
        padded[at:at + len(idx), :idx.shape[1]] = idx
        sizes[at:at + len(idx)] = idx.shape[1]
        at += len(idx)
    return padded, sizes


class LinearEngine:
    """Pooled and per-environment regression statistics for candidate sets.

    Parameters
    ----------
    moments : EnvironmentMoments
        Per-environment moments of ``[X, y]``.
    rows : tuple (X, y, codes) or callable returning one, optional
        The rows behind the moments; ill-conditioned sets are then refitted from them (a
        callable is called only if some set needs it).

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

    def __init__(self, moments: EnvironmentMoments,
                 rows: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None):
        self.moments = moments
        pooled = moments.pooled()
        d = pooled.mean.shape[0]
        p = d - 1
        self.p = p
        self.n = pooled.n
        self.sizes = moments.sizes.astype(np.float64)
        diag = np.diag(pooled.comoment).copy()
        # Constant means exactly constant: centred (shifted) moments of a column with an
        # offset of 1e13 and a spread of 1e-3 are still positive.
        self.constant = ~(diag[:p] > 0.0)
        if not diag[p] > 0.0:
            raise ValueError("y is constant; ICP needs a response that varies")
        ms = pooled.scale
        unit = np.where(diag > 0, 1.0 / np.sqrt(np.where(diag > 0, diag, 1.0)), 0.0)
        self.moment_scale = ms
        self.unit = unit
        outer = unit[:, None] * unit[None, :]
        self.mean = pooled.mean
        self.pooled = pooled
        self.G = pooled.comoment * outer
        self.Gk = np.stack([m.rescaled(ms).comoment * outer for m in moments.per_environment])
        self.dmean = np.stack([pooled.mean_difference(m) / ms * unit
                               for m in moments.per_environment])
        # rms / sd of each column (offsets included), for the rounding level of a fit.
        with np.errstate(over="ignore", divide="ignore"):
            self.rms_ratio = np.sqrt(1.0 + (pooled.mean / ms * unit) ** 2 * self.n)
        # Layout for the BLAS path of the per-environment quadratic forms.
        K = self.Gk.shape[0]
        self._Gk_xx_flat = np.ascontiguousarray(
            self.Gk[:, :p, :p].transpose(1, 0, 2).reshape(p, K * p))
        self._Gk_xy = np.ascontiguousarray(self.Gk[:, :p, p].T)  # (p, K)
        self._rest_G: list[np.ndarray] | None = None
        self._rows = rows
        self._factors: RowFactors | None = None
        self.n_refit = 0
        self.n_suspect = 0
        self.suspect_sets: list[tuple[int, ...]] = []  # the first few, column indices

    # ------------------------------------------------------------- row factors
    @property
    def can_refit(self) -> bool:
        return self._rows is not None

    def factors(self) -> RowFactors:
        if self._factors is None:
            rows = self._rows() if callable(self._rows) else self._rows
            X, y, codes = rows  # type: ignore[misc]
            self._factors = RowFactors(X, y, codes, len(self.sizes), self.moment_scale,
                                       self.unit, self.pooled)
        return self._factors

    # ------------------------------------------------------------------ fits
    def _gram_fit(self, G: np.ndarray, idx: np.ndarray):
        p = self.p
        A = G[idx[:, :, None], idx[:, None, :]]
        b = G[idx, p]
        L, kept, pivots = batched_cholesky(A, return_pivots=True)
        w = forward_solve(L, kept, b)
        rss = np.maximum(G[p, p] - np.einsum("bs,bs->b", w, w), 0.0)
        beta = backward_solve(L, kept, w)
        min_pivot = pivots.min(axis=1) if idx.shape[1] else np.ones(len(idx))
        return beta, kept, rss, L, self._unreliable(beta, rss, min_pivot, G[p, p])

    @staticmethod
    def _unreliable(beta, rss, min_pivot, total) -> np.ndarray:
        """Gram fits whose estimated relative error exceeds ``REFIT_TOLERANCE``."""
        size = 1.0 + np.abs(beta) @ np.ones(beta.shape[1])  # a row sum, 4x faster
        with np.errstate(divide="ignore"):
            error = 32.0 * _EPS * (1.0 / np.maximum(min_pivot, 0.0)
                                   + size * size * total / np.maximum(rss, 1e-300))
        return error > REFIT_TOLERANCE

    def _fit(self, G: np.ndarray, idx: np.ndarray, factor: np.ndarray | None,
             gram=None) -> PooledFit:
        beta, kept, rss, L, bad = self._gram_fit(G, idx) if gram is None else gram
        refit = np.zeros(len(idx), dtype=bool)
        if bad.any() and self.can_refit:
            R = self.factors().pooled if factor is None else factor
            b2, k2, r2, L2 = factor_fit(R, idx[bad], self.p)
            beta, kept, rss = beta.copy(), kept.copy(), rss.copy()
            beta[bad], kept[bad], rss[bad] = b2, k2, r2
            if L is not None:
                L = L.copy()
                L[bad] = L2
            refit = bad
            bad = np.zeros_like(bad)
        return PooledFit(beta, kept, rss, kept.sum(axis=1), L, refit, bad)

    def pooled_fit(self, idx: np.ndarray) -> PooledFit:
        """Pooled OLS of y on [1, X_S] for each row of ``idx`` (B x s column indices).

        With the compiled kernels loaded, every batch is fitted by them (a few sets cost
        microseconds there and a fraction of a millisecond in numpy's stacked calls)."""
        if idx.shape[1] and _kernels.active():
            return self._compiled_statistics(idx)[0]
        fit = self._fit(self.G, idx, None)
        self._count(fit, idx)
        return fit

    def _compiled_statistics(self, idx: np.ndarray):
        """The compiled fits of ``idx`` (refits done) and their per-environment residual
        means and sums of squares as the kernels computed them (before any refit)."""
        beta, kept, rss, min_pivot, means, ss = _kernels.gram_statistics(
            self.G, self.Gk, self.dmean, idx, ALIAS_TOLERANCE)
        gram = (beta, kept, rss, None, self._unreliable(beta, rss, min_pivot, self.G[-1, -1]))
        fit = self._fit(self.G, idx, None, gram)
        self._count(fit, idx)
        return fit, means, ss

    def _count(self, fit: PooledFit, idx: np.ndarray) -> None:
        self.n_refit += int(fit.refit.sum())
        self.n_suspect += int(fit.suspect.sum())
        if fit.suspect.any() and len(self.suspect_sets) < 10:
            self.suspect_sets += [tuple(int(j) for j in row)
                                  for row in idx[fit.suspect][:10 - len(self.suspect_sets)]]

    def pooled_statistics(self, idx: np.ndarray) -> tuple[PooledFit, np.ndarray, np.ndarray]:
        """Pooled fits and per-environment residual means and sums of squares (B, K).

        Batches run in the compiled kernels once they are loaded
        (``icp_rl.causal._kernels``); the numpy path is the reference.
        """
        if not idx.shape[1] or not _kernels.active():
            fit = self.pooled_fit(idx)
            means, ss = self.residual_moments(idx, fit.beta, fit.refit)
            return fit, means, ss
        fit, means, ss = self._compiled_statistics(idx)
        if fit.refit.any():
            m2, s2 = self.residual_moments(idx[fit.refit], fit.beta[fit.refit],
                                           np.ones(int(fit.refit.sum()), dtype=bool))
            means[fit.refit], ss[fit.refit] = m2, s2
        return fit, means, ss

    def padded_statistics(self, levels: list[np.ndarray],
                          padded: tuple[np.ndarray, np.ndarray] | None = None
                          ) -> PaddedStatistics:
        """The compiled fits of several batches (each ``(B_i, s_i)``) in one pass, the sets
        padded to the largest size (needs the compiled kernels); ``padded``: their
        ``pad_sets(levels)``, when the caller has it already."""
        padded, sizes = pad_sets(levels) if padded is None else padded
        beta, kept, rss, min_pivot, means, ss = _kernels.gram_statistics(
            self.G, self.Gk, self.dmean, padded, ALIAS_TOLERANCE, sizes)
        bad = self._unreliable(beta, rss, min_pivot, self.G[-1, -1])
        return PaddedStatistics(padded, sizes, beta, kept, rss, means, ss, bad)

    def pooled_statistics_levels(
        self, levels: list[np.ndarray], st: PaddedStatistics
    ) -> list[tuple[PooledFit, np.ndarray, np.ndarray]]:
        """``pooled_statistics`` of several batches (each ``(B_i, s_i)``) from their
        ``padded_statistics`` ``st``, split back by batch; refits from the rows are done per
        batch as usual. For small searches, where per-batch overheads would dominate."""
        beta, kept, rss, means, ss, bad = st.beta, st.kept, st.rss, st.means, st.ss, st.bad
        out = []
        at = 0
        for idx in levels:
            B, s = idx.shape
            part = slice(at, at + B)
            at += B
            m, q = means[part], ss[part]
            if not bad[part].any():  # the common case: no refit, nothing to count
                k = kept[part, :s]
                none = np.zeros(B, dtype=bool)
                out.append((PooledFit(beta[part, :s], k, rss[part], k.sum(axis=1), None,
                                      none, none), m, q))
                continue
            gram = (beta[part, :s], kept[part, :s], rss[part], None, bad[part])
            fit = self._fit(self.G, idx, None, gram)
            self._count(fit, idx)
            if fit.refit.any():
                m, q = m.copy(), q.copy()
                m2, q2 = self.residual_moments(idx[fit.refit], fit.beta[fit.refit],
                                               np.ones(int(fit.refit.sum()), dtype=bool))
                m[fit.refit], q[fit.refit] = m2, q2
            out.append((fit, m, q))
        return out

    def _rest_grams(self) -> list[np.ndarray]:
        if self._rest_G is None:
            outer = self.unit[:, None] * self.unit[None, :]
            self._rest_G = [m.rescaled(self.moment_scale).comoment * outer
                            for m in self.moments.leave_one_out_all()]
        return self._rest_G

    def rest_fit(self, idx: np.ndarray, k: int) -> PooledFit:
        """OLS on the rows outside environment ``k`` (same scaling as the pooled fit)."""
        factor = self.factors().rest()[k] if self.can_refit else None
        return self._fit(self._rest_grams()[k], idx, factor)

    def rest_total(self, k: int) -> float:
        """Scaled total sum of squares of y outside environment ``k``."""
        return float(self._rest_grams()[k][self.p, self.p])

    def exact_fits(self, idx: np.ndarray, fit: PooledFit) -> np.ndarray:
        """Sets whose residuals are at the rounding level of the data (p-value 1).

        The residuals must be at the rounding level of y itself: their root mean square at
        most ``c eps rms(y)`` (offsets count, ``c`` = ``EXACT_FIT_ROUNDING``); in scaled
        units (y's total sum of squares 1) ``rss <= (c eps rho_y)^2`` with ``rho_y =
        rms(y) / sd(y)``. A Gram fit cannot resolve residuals below its own error; such
        sets are refitted from the rows when they are at hand, else they are suspect and
        an rss below the Gram error counts as exact.
        """
        tol = self.rounding_level(len(idx))
        # A suspect (unrefitted) Gram fit cannot tell an exact fit from its own rounding.
        size = 1.0 + np.abs(fit.beta) @ np.ones(fit.beta.shape[1])
        gram_noise = np.where(fit.suspect, 32.0 * _EPS * size * size, 0.0)
        return fit.rss <= np.maximum(tol, gram_noise)

    def rounding_level(self, n_sets: int) -> np.ndarray:
        """Residual sum of squares at the rounding level of y itself (scaled units); the
        same for every set, as a ``(n_sets,)`` array."""
        level = EXACT_FIT_ROUNDING * _EPS * self.rms_ratio[self.p]
        return np.full(n_sets, level * level)

    # ----------------------------------------------------- per-environment stats
    def residual_moments(self, idx: np.ndarray, beta: np.ndarray,
                         refit: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per-environment mean and centred sum of squares of the pooled residuals.

        Returns arrays of shape (B, K), in scaled units. Rows flagged in ``refit`` take the
        sums of squares from the row factors.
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
        if refit is not None and refit.any():
            ss[refit] = self.factors().environment_residual_ss(idx[refit], beta[refit], p)
        return means, np.maximum(ss, 0.0)

    # ------------------------------------------------------------ coefficients
    def coefficient_ratio(self, idx: np.ndarray) -> np.ndarray:
        """Factor from scaled to original coefficients: ``sd_y / sd_j``, overflow-safe."""
        p = self.p
        unit, ms = self.unit, self.moment_scale
        with np.errstate(over="ignore"):
            return (unit[idx] / unit[p]) * (ms[p] / ms[idx])

    def coefficients(
        self, idx: np.ndarray, fit: PooledFit, sizes: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Coefficients, standard errors and intercepts in the original units.

        Aliased columns get coefficient 0 and standard error ``inf`` (not identified). With
        ``sizes`` the sets are padded (``PaddedStatistics.fit``, compiled path): columns
        beyond a set's size are not kept, so they get 0 and ``inf`` too.
        """
        ratio = self.coefficient_ratio(idx)
        with np.errstate(over="ignore", invalid="ignore"):
            coef = np.where(fit.kept, fit.beta * ratio, 0.0)
        dof = self.n - fit.rank - 1
        sigma2 = np.where(dof > 0, fit.rss / np.maximum(dof, 1), np.inf)
        if fit.L is not None:
            inv_diag = inverse_diagonal(fit.L, fit.kept)
        else:  # compiled path; refitted rows come from the factors
            inv_diag = _kernels.gram_inverse_diagonal(self.G, idx, ALIAS_TOLERANCE, sizes)
            if fit.refit.any():
                _, _, _, L2 = factor_fit(self.factors().pooled, idx[fit.refit], self.p)
                inv_diag[fit.refit] = inverse_diagonal(L2, fit.kept[fit.refit])
        with np.errstate(invalid="ignore", over="ignore"):
            se = np.sqrt(np.maximum(sigma2[:, None] * inv_diag, 0.0)) * ratio
        se = np.where(fit.kept, se, np.inf)
        with np.errstate(over="ignore", invalid="ignore"):
            intercept = self.mean[self.p] - np.einsum("bs,bs->b", coef, self.mean[idx])
        return coef, se, intercept

