"""Row-accurate refits of ill-conditioned sets from triangular factors of the rows.

The Gram-matrix (moments) fit of a set loses about ``log10(cond(G))`` digits, which is
ruinous for near-collinear columns (``cond(X) = 1e8`` is ``cond(G) = 1e16``) and for
near-exact fits (the residual sum of squares is a difference of two nearly equal sums).
A QR factorisation of the rows does not square the condition number. Because
``X = Q R`` with Q orthonormal, the least-squares fit of y on any subset S of the columns is
the fit of ``R[:, y]`` on ``R[:, S]``: the ``d x d`` factor of the centred rows carries
everything a plain row-based QR fit of any set needs, at ``O(d s^2)`` per set instead of
``O(n s^2)``. Per-environment factors give the per-environment residual sums of squares;
factors merge exactly like moments (stack the two factors and the scaled mean difference,
refactor), so the pooled and leave-one-out factors cost O(K) small QRs.

The columns are in the engine's scaled units (centred, divided by a power of two, then by
the pooled root sum of squares), so the pooled factor has unit-norm columns and the
aliasing rule ``norm < 1e-7 x own norm`` is R's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._linalg import backward_solve

__all__ = ["RowFactors", "factor_fit", "QR_ALIAS_TOLERANCE"]

#: A column is aliased when its part orthogonal to the earlier kept columns of the set has
#: less than this fraction of its norm (R's ``qr`` tolerance 1e-7, i.e. 1 - R^2 < 1e-14).
QR_ALIAS_TOLERANCE = 1e-7
_CHUNK_ROWS = 16384


@dataclass(frozen=True)
class Factor:
    """Count, mean (``origin + offset``, data units) and the upper-triangular factor of the
    centred scaled rows (``R'R`` = their cross-product matrix)."""

    n: int
    origin: np.ndarray
    offset: np.ndarray
    R: np.ndarray  # (d, d)

    def gap(self, other) -> np.ndarray:
        """``other``'s mean minus this one's, keeping the digits of large offsets."""
        return (other.origin - self.origin) + (other.offset - self.offset)

    def merge(self, other: Factor, to_units: np.ndarray) -> Factor:
        if other.n == 0:
            return self
        if self.n == 0:
            return other
        n = self.n + other.n
        gap = self.gap(other)
        row = gap * to_units * np.sqrt(self.n * other.n / n)
        R = np.linalg.qr(np.vstack([self.R, other.R, row[None, :]]), mode="r")
        return Factor(n, self.origin, self.offset + gap * (other.n / n), _square(R))


def _square(R: np.ndarray) -> np.ndarray:
    d = R.shape[1]
    if R.shape[0] == d:
        return R
    out = np.zeros((d, d))
    out[:R.shape[0]] = R
    return out


def _rows_factor(Z: np.ndarray, moment_scale: np.ndarray, unit: np.ndarray) -> Factor:
    """Factor of one environment's rows: centred by a two-pass mean, scaled, chunked QR."""
    n, d = Z.shape
    origin = Z[0].copy()
    with np.errstate(over="ignore"):
        shift = np.zeros(d)
        for start in range(0, n, _CHUNK_ROWS):
            shift += ((Z[start:start + _CHUNK_ROWS] - origin) / moment_scale).sum(axis=0)
        shift /= n
        R = np.zeros((0, d))
        for start in range(0, n, _CHUNK_ROWS):
            block = ((Z[start:start + _CHUNK_ROWS] - origin) / moment_scale - shift) * unit
            R = np.linalg.qr(np.vstack([R, block]), mode="r")
    return Factor(n, origin, shift * moment_scale, _square(R))


class RowFactors:
    """Per-environment, pooled and leave-one-out factors of ``[X, y]`` (built on demand).

    Parameters
    ----------
    X, y, codes : ndarray
        The rows, ``codes`` holding environment indices 0..K-1.
    n_environments : int
    moment_scale, unit : ndarray of shape (d,)
        The engine's column scaling: a column ``z`` enters as ``(z - mean) / moment_scale *
        unit`` (``unit`` is 0 for a constant column).
    pooled : Moments
        The pooled moments (their mean is the centre of the pooled factor).
    """

    def __init__(self, X: np.ndarray, y: np.ndarray, codes: np.ndarray, n_environments: int,
                 moment_scale: np.ndarray, unit: np.ndarray, pooled):
        self.to_units = unit / moment_scale
        order = np.argsort(codes, kind="stable")
        bounds = np.searchsorted(codes[order], np.arange(n_environments + 1))
        self.envs: list[Factor] = []
        for k in range(n_environments):
            rows = order[bounds[k]:bounds[k + 1]]
            Z = np.column_stack([X[rows], y[rows]])
            self.envs.append(_rows_factor(Z, moment_scale, unit))
        d = len(unit)
        stacked = [f.R for f in self.envs]
        centre = Factor(pooled.n, pooled.origin, pooled.offset, np.zeros((0, d)))
        stacked.append(np.stack([np.sqrt(f.n) * centre.gap(f) * self.to_units
                                 for f in self.envs]))
        self.pooled = _square(np.linalg.qr(np.vstack(stacked), mode="r"))
        self.env_R = np.stack([f.R for f in self.envs])  # (K, d, d)
        self._rest: list[np.ndarray] | None = None
        self.d = d

    def rest(self) -> list[np.ndarray]:
        """Factor of the rows outside each environment (prefix and suffix merges)."""
        if self._rest is None:
            K, d = len(self.envs), self.d
            empty = Factor(0, np.zeros(d), np.zeros(d), np.zeros((d, d)))
            prefix = [empty]
            for f in self.envs[:-1]:
                prefix.append(prefix[-1].merge(f, self.to_units))
            suffix = [empty]
            for f in self.envs[:0:-1]:
                suffix.append(suffix[-1].merge(f, self.to_units))
            self._rest = [prefix[k].merge(suffix[K - 1 - k], self.to_units).R
                          for k in range(K)]
        return self._rest

    def environment_residual_ss(self, idx: np.ndarray, beta: np.ndarray,
                                response: int) -> np.ndarray:
        """Per-environment centred residual sums of squares, shape (B, K)."""
        B = len(idx)
        w = np.zeros((B, self.d))
        w[:, response] = 1.0
        if idx.shape[1]:
            np.put_along_axis(w, idx.astype(np.intp), -beta, axis=1)
        out = np.empty((B, len(self.envs)))
        for k in range(len(self.envs)):
            r = w @ self.env_R[k].T
            out[:, k] = np.einsum("bi,bi->b", r, r)
        return out


def factor_fit(R: np.ndarray, idx: np.ndarray, response: int):
    """Least squares of column ``response`` on the columns ``idx`` of a factor ``R``.

    Batched in-order Gram-Schmidt with reorthogonalisation (CGS2, as accurate as
    Householder QR for these purposes) over the ``d``-row matrices ``R[:, S]``; a column is
    aliased when its new part is below ``QR_ALIAS_TOLERANCE`` of its norm.

    Returns
    -------
    beta : ndarray (B, s)
    kept : ndarray (B, s) bool
    rss : ndarray (B,)
    L : ndarray (B, s, s), lower triangular with ``L L' = R_S' R_S`` on the kept columns
    """
    B, s = idx.shape
    d = R.shape[0]
    M = R[:, idx.astype(np.intp)].transpose(1, 0, 2) if s else np.zeros((B, d, 0))
    Q = np.zeros((B, d, s))
    U = np.zeros((B, s, s))
    kept = np.zeros((B, s), dtype=bool)
    for j in range(s):
        v = M[:, :, j].copy()
        norm0 = np.linalg.norm(v, axis=1)
        coef = np.zeros((B, j))
        for _ in range(2):
            if j:
                c = np.einsum("bdk,bd->bk", Q[:, :, :j], v)
                v -= np.einsum("bdk,bk->bd", Q[:, :, :j], c)
                coef += c
        nrm = np.linalg.norm(v, axis=1)
        ok = nrm > QR_ALIAS_TOLERANCE * norm0
        Q[:, :, j] = np.where(ok[:, None], v / np.where(ok, nrm, 1.0)[:, None], 0.0)
        U[:, :j, j] = np.where(ok[:, None], coef, 0.0)
        U[:, j, j] = np.where(ok, nrm, 0.0)
        kept[:, j] = ok
    yv = np.broadcast_to(R[:, response], (B, d)).copy()
    proj = np.zeros((B, s))
    for _ in range(2):
        c = np.einsum("bdk,bd->bk", Q, yv)
        yv -= np.einsum("bdk,bk->bd", Q, c)
        proj += c
    rss = np.einsum("bd,bd->b", yv, yv)
    L = U.transpose(0, 2, 1)
    beta = backward_solve(L, kept, proj)
    return beta, kept, rss, L
