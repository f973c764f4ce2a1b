"""Sufficient statistics of ``[X, y]`` per environment.

The linear ICP tests need, for every candidate set, the pooled least-squares fit and each
environment's residual mean and variance. All of these follow from the per-environment
count, mean vector and centred cross-product matrix ("co-moment") of ``Z = [X, y]``.
The statistics are computed in one BLAS pass over the rows, are invariant to adding a
constant to a column (they are centred), and merge exactly across chunks (Chan, Golub &
LeVeque's pairwise update), so logged data can be streamed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Moments", "EnvironmentMoments"]

_CHUNK_ROWS = 16384


@dataclass(frozen=True)
class Moments:
    """Count, mean and centred cross-product matrix of a block of rows.

    Attributes
    ----------
    n : int
        Number of rows.
    mean : ndarray of shape (d,)
    comoment : ndarray of shape (d, d)
        ``sum_i (z_i - mean)(z_i - mean)^T``.

    Examples
    --------
    >>> import numpy as np
    >>> Z = np.arange(12.0).reshape(6, 2)
    >>> a = Moments.from_rows(Z[:2]).merge(Moments.from_rows(Z[2:]))
    >>> bool(np.allclose(a.comoment, Moments.from_rows(Z).comoment))
    True
    """

    n: int
    mean: np.ndarray
    comoment: np.ndarray

    @classmethod
    def empty(cls, d: int) -> Moments:
        return cls(0, np.zeros(d), np.zeros((d, d)))

    @classmethod
    def from_rows(cls, Z: np.ndarray) -> Moments:
        """Moments of the rows of ``Z`` (processed in chunks to bound memory).

        Each chunk is shifted by its first row before the cross product, ``M = S'S -
        u u' / n`` with ``S = Z - z_0`` and ``u = S' 1``, so the cost is one subtraction and
        one BLAS pass, and an offset common to all rows (say 1e6) cancels exactly.
        """
        Z = np.asarray(Z, dtype=np.float64)
        return cls.from_columns(Z[:, :-1], Z[:, -1]) if Z.shape[1] else cls.empty(0)

    @classmethod
    def from_columns(cls, X: np.ndarray, y: np.ndarray) -> Moments:
        """Moments of the rows of ``[X, y]`` without materialising the joined matrix."""
        n, p = X.shape
        with np.errstate(all="ignore"):  # non-finite input is reported by the caller
            return cls._from_columns(X, y, n, p)

    @classmethod
    def _from_columns(cls, X: np.ndarray, y: np.ndarray, n: int, p: int) -> Moments:
        out = cls.empty(p + 1)
        shifted = np.empty((min(n, _CHUNK_ROWS), p))
        for start in range(0, n, _CHUNK_ROWS):
            Xb = X[start:start + _CHUNK_ROWS]
            yb = y[start:start + _CHUNK_ROWS]
            m = len(yb)
            S = shifted[:m]
            np.subtract(Xb, Xb[0], out=S)  # contiguous: one fast pass
            ys = yb - yb[0]
            G = np.empty((p + 1, p + 1))
            G[:p, :p] = S.T @ S
            G[:p, p] = G[p, :p] = ys @ S
            G[p, p] = ys @ ys
            u = np.append(np.ones(m) @ S, ys.sum())
            comoment = G - np.outer(u, u) / m
            comoment = (comoment + comoment.T) / 2.0
            origin = np.append(Xb[0], yb[0])
            out = out.merge(cls(m, origin + u / m, comoment))
        return out

    def merge(self, other: Moments) -> Moments:
        """Moments of the union of two disjoint blocks of rows."""
        if other.n == 0:
            return self
        if self.n == 0:
            return other
        n = self.n + other.n
        delta = other.mean - self.mean
        mean = self.mean + delta * (other.n / n)
        comoment = self.comoment + other.comoment + np.outer(delta, delta) * (
            self.n * other.n / n
        )
        return Moments(n, mean, comoment)


@dataclass(frozen=True)
class EnvironmentMoments:
    """Per-environment moments of ``Z = [X, y]`` (the last column is the response).

    Attributes
    ----------
    per_environment : tuple of Moments
        One entry per environment, in order.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> X, y = rng.normal(size=(100, 2)), rng.normal(size=100)
    >>> env = np.repeat([0, 1], 50)
    >>> stats = EnvironmentMoments.from_arrays(X, y, env, n_environments=2)
    >>> stats.sizes.tolist()
    [50, 50]
    """

    per_environment: tuple[Moments, ...]

    @classmethod
    def from_arrays(
        cls, X: np.ndarray, y: np.ndarray, codes: np.ndarray, n_environments: int
    ) -> EnvironmentMoments:
        """Compute the moments from rows; ``codes`` holds environment indices 0..K-1."""
        X = np.asarray(X, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        codes = np.asarray(codes)
        if codes.size and np.all(codes[1:] >= codes[:-1]):
            bounds = np.searchsorted(codes, np.arange(n_environments + 1))
            blocks = [slice(bounds[k], bounds[k + 1]) for k in range(n_environments)]
        else:
            blocks = [np.flatnonzero(codes == k) for k in range(n_environments)]
        out = [Moments.from_columns(X[rows], y[rows]) for rows in blocks]
        return cls(tuple(out))

    def merge(self, other: EnvironmentMoments) -> EnvironmentMoments:
        """Add another chunk of rows (with the same environments) to these statistics."""
        if len(other.per_environment) != len(self.per_environment):
            raise ValueError(
                "cannot merge moments over different numbers of environments "
                f"({len(self.per_environment)} vs {len(other.per_environment)})"
            )
        return EnvironmentMoments(tuple(
            a.merge(b) for a, b in zip(self.per_environment, other.per_environment)
        ))

    @property
    def sizes(self) -> np.ndarray:
        return np.array([m.n for m in self.per_environment], dtype=np.int64)

    def pooled(self) -> Moments:
        out = self.per_environment[0]
        for m in self.per_environment[1:]:
            out = out.merge(m)
        return out

    def leave_one_out(self, k: int) -> Moments:
        """Moments of all rows outside environment ``k``."""
        out = None
        for j, m in enumerate(self.per_environment):
            if j != k:
                out = m if out is None else out.merge(m)
        assert out is not None
        return out
