"""Sufficient statistics of ``[X, y]`` per environment.

The linear ICP tests need, for every candidate set, the pooled least-squares fit and each
environment's residual mean and variance. All of these follow from the per-environment
count, mean vector and centred cross-product matrix ("co-moment") of ``Z = [X, y]``.
The statistics are computed in one BLAS pass over the rows, are invariant to adding a
constant to a column (they are centred), and merge exactly across chunks (Chan, Golub &
LeVeque's pairwise update), so logged data can be streamed.

Every column is divided by a power of two near the size of its deviations before any
product is formed (``Moments.scale``), so columns of size 1e-160 or 1e155 neither
underflow nor overflow in their squares, and the division is exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Moments", "EnvironmentMoments", "power_of_two_scale", "MomentAccumulator"]

_CHUNK_ROWS = 16384


#: Unscaled cross products are used when every column's sum of squares lies in this range
#: (no product over- or underflows), else the rows are divided by powers of two first.
_SAFE_SS = (2.0 ** -900, 2.0 ** 900)


def _unscaled_block(S: np.ndarray, ys: np.ndarray, m: int, p: int):
    """Cross products of a shifted chunk ``[S, ys]`` without dividing the rows first:
    ``(comoment / scale scale', column sums / scale, scale)`` with power-of-two scales from
    the columns' root mean squares (exact), or None when a sum of squares is out of the
    safe range (then the caller scales the rows before multiplying, as for 1e-160 or
    1e155 data). Saves a pass over the rows and the slow column-wise reductions."""
    G = np.empty((p + 1, p + 1))
    G[:p, :p] = S.T @ S
    G[:p, p] = G[p, :p] = ys @ S
    G[p, p] = ys @ ys
    d = np.diag(G)
    # Diagonal entries in range bound every other entry (|G_ij| <= sqrt(G_ii G_jj), so it
    # is finite); a non-finite input makes its diagonal entry NaN or inf, out of range.
    if not np.all((d == 0) | ((d > _SAFE_SS[0]) & (d < _SAFE_SS[1]))):
        return None
    u = np.append(np.ones(m) @ S, ys.sum())
    comoment = G - np.outer(u, u) / m
    comoment = (comoment + comoment.T) / 2.0
    scale = power_of_two_scale(np.sqrt(d / m))
    return comoment / np.outer(scale, scale), u / scale, scale


def power_of_two_scale(magnitude: np.ndarray) -> np.ndarray:
    """Powers of two ``2**e`` with ``magnitude / 2**e`` in [0.5, 1); 1 where magnitude is 0.

    Dividing by a power of two is exact, so rescaling by these loses no digits.

    Examples
    --------
    >>> power_of_two_scale(np.array([3.0, 0.0, 1e-200])).tolist()[:2]
    [4.0, 1.0]
    """
    magnitude = np.asarray(magnitude, dtype=np.float64)
    usable = np.isfinite(magnitude) & (magnitude > 0)
    _, exponent = np.frexp(np.where(usable, magnitude, 0.5))
    return np.ldexp(1.0, exponent)


class Moments:
    """Count, mean and (scaled) centred cross-product matrix of a block of rows.

    Parameters
    ----------
    n : int
        Number of rows.
    mean : ndarray of shape (d,)
        Column means (data units). With ``origin`` given, the mean *relative to* the
        origin (``offset``): an origin that is a data row keeps the digits that a mean of
        1e13 + small would lose.
    comoment : ndarray of shape (d, d)
        ``sum_i (u_i - mean_u)(u_i - mean_u)^T`` of the rows divided elementwise by
        ``scale`` (``u_i = z_i / scale``);
        [`raw_comoment`][icp_rl.causal.Moments.raw_comoment] gives it in the data's units.
    scale : ndarray of shape (d,), optional
        Powers of two the columns were divided by (default all ones).
    origin : ndarray of shape (d,), optional
        See ``mean``.

    Examples
    --------
    >>> import numpy as np
    >>> Z = np.arange(12.0).reshape(6, 2)
    >>> a = Moments.from_rows(Z[:2]).merge(Moments.from_rows(Z[2:]))
    >>> bool(np.allclose(a.raw_comoment(), Moments.from_rows(Z).raw_comoment()))
    True
    """

    __slots__ = ("n", "origin", "offset", "comoment", "scale", "_cache")

    def __init__(self, n: int, mean: np.ndarray, comoment: np.ndarray,
                 scale: np.ndarray | None = None, origin: np.ndarray | None = None):
        mean = np.asarray(mean, dtype=np.float64)
        self.n = int(n)
        self.comoment = np.asarray(comoment, dtype=np.float64)
        self.scale = np.ones(mean.shape[0]) if scale is None else np.asarray(scale, float)
        if origin is None:
            self.origin, self.offset = mean, np.zeros(mean.shape[0])
        else:
            self.origin, self.offset = np.asarray(origin, dtype=np.float64), mean
        self._cache = None

    @property
    def mean(self) -> np.ndarray:
        """Column means in the data's units."""
        return self.origin + self.offset

    def __repr__(self) -> str:
        return f"Moments(n={self.n}, d={self.origin.shape[0]})"

    def mean_difference(self, other: Moments) -> np.ndarray:
        """``other.mean - self.mean`` without losing the digits of large common offsets."""
        return (other.origin - self.origin) + (other.offset - self.offset)

    @classmethod
    def empty(cls, d: int) -> Moments:
        return cls(0, np.zeros(d), np.zeros((d, d)), np.ones(d))

    def raw_comoment(self) -> np.ndarray:
        """The co-moment in the data's units (may overflow to inf for huge columns)."""
        with np.errstate(over="ignore", under="ignore"):
            return self.comoment * np.outer(self.scale, self.scale)

    def rescaled(self, scale: np.ndarray) -> Moments:
        """The same moments expressed with the column scales ``scale`` (powers of two)."""
        if np.array_equal(scale, self.scale):
            return self
        ratio = self.scale / scale
        with np.errstate(under="ignore"):
            return Moments(self.n, self.offset, self.comoment * np.outer(ratio, ratio), scale,
                           origin=self.origin)

    @classmethod
    def from_rows(cls, Z: np.ndarray) -> Moments:
        """Moments of the rows of ``Z`` (processed in chunks to bound memory).

        Each chunk is shifted by its first row and divided by a power of two per column
        before the cross product, ``M = S'S - u u' / n`` with ``S = (Z - z_0) / scale`` and
        ``u = S' 1``, so an offset common to all rows (say 1e13) cancels exactly and no
        square over- or underflows.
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
            fast = _unscaled_block(S, ys, m, p)
            if fast is not None:  # products in range: scaled afterwards, exactly
                comoment, u, scale = fast
                origin = np.append(Xb[0], yb[0])
                out = out.merge(cls(m, (u / m) * scale, comoment, scale, origin=origin))
                continue
            peak = np.abs(S).max(axis=0) if p else np.zeros(0)
            scale = power_of_two_scale(np.append(peak, np.abs(ys).max()))
            S /= scale[:p]
            ys /= scale[p]
            G = np.empty((p + 1, p + 1))
            G[:p, :p] = S.T @ S
            G[:p, p] = G[p, :p] = ys @ S
            G[p, p] = ys @ ys
            u = np.append(np.ones(m) @ S, ys.sum())
            comoment = G - np.outer(u, u) / m
            comoment = (comoment + comoment.T) / 2.0
            origin = np.append(Xb[0], yb[0])
            out = out.merge(cls(m, (u / m) * scale, comoment, scale, origin=origin))
        return out

    def merge(self, other: Moments) -> Moments:
        """Moments of the union of two disjoint blocks of rows."""
        if other.n == 0:
            return self
        if self.n == 0:
            return other
        scale = np.maximum(self.scale, other.scale)
        a, b = self.rescaled(scale), other.rescaled(scale)
        n = a.n + b.n
        gap = a.mean_difference(b)
        delta = gap / scale
        offset = a.offset + gap * (b.n / n)
        comoment = a.comoment + b.comoment + np.outer(delta, delta) * (a.n * b.n / n)
        return Moments(n, offset, comoment, scale, origin=a.origin)

    def select(self, columns: np.ndarray) -> Moments:
        """The moments of a subset (or reordering) of the columns."""
        columns = np.asarray(columns, dtype=np.intp)
        return Moments(self.n, self.offset[columns], self.comoment[np.ix_(columns, columns)],
                       self.scale[columns], origin=self.origin[columns])


def merge_all(parts: list[Moments]) -> Moments:
    """Merge a list of moments pairwise (a balanced tree: errors grow with log K)."""
    parts = list(parts)
    if not parts:
        raise ValueError("merge_all needs at least one Moments")
    while len(parts) > 1:
        parts = [parts[i].merge(parts[i + 1]) if i + 1 < len(parts) else parts[i]
                 for i in range(0, len(parts), 2)]
    return parts[0]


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
            order = np.argsort(codes, kind="stable")
            bounds = np.searchsorted(codes[order], np.arange(n_environments + 1))
            blocks = [order[bounds[k]:bounds[k + 1]] for k in range(n_environments)]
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
        return merge_all(list(self.per_environment))

    def leave_one_out(self, k: int) -> Moments:
        """Moments of all rows outside environment ``k``."""
        return self.leave_one_out_all()[k]

    def leave_one_out_all(self) -> list[Moments]:
        """Moments outside each environment, from prefix and suffix merges (O(K) merges)."""
        cached = self.__dict__.get("_loo")
        if cached is not None:
            return cached
        parts = self.per_environment
        K = len(parts)
        d = parts[0].mean.shape[0]
        prefix = [Moments.empty(d)]
        for m in parts[:-1]:
            prefix.append(prefix[-1].merge(m))
        suffix = [Moments.empty(d)]
        for m in parts[:0:-1]:
            suffix.append(suffix[-1].merge(m))
        out = [prefix[k].merge(suffix[K - 1 - k]) for k in range(K)]
        object.__setattr__(self, "_loo", out)
        return out

    def select(self, columns: np.ndarray) -> EnvironmentMoments:
        """The moments of a subset (or reordering) of the columns in every environment."""
        return EnvironmentMoments(tuple(m.select(columns) for m in self.per_environment))



# ---------------------------------------------------------------------------------------
# Streaming helpers: rows arrive chunk by chunk (a file's record batches, a Dask
# partition), each chunk tagged with environment codes; the per-environment moments of all
# columns are accumulated once, and every ICP call then takes a sub-block of them.


class MomentAccumulator:
    """Per-environment moments of the columns of ``Z``, added chunk by chunk.

    Parameters
    ----------
    width : int
        Number of columns of every chunk.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> Z, codes = rng.normal(size=(10, 3)), np.array([0, 1] * 5)
    >>> acc = MomentAccumulator(3)
    >>> acc.add(Z[:4], codes[:4]); acc.add(Z[4:], codes[4:])
    >>> stats = acc.result(2)
    >>> whole = EnvironmentMoments.from_arrays(Z[:, :2], Z[:, 2], codes, 2)
    >>> bool(np.allclose(stats.per_environment[1].raw_comoment(),
    ...                  whole.per_environment[1].raw_comoment()))
    True
    """

    def __init__(self, width: int):
        self.width = int(width)
        self.per_code: list[Moments] = []
        self.n = 0

    def _slot(self, k: int) -> None:
        while len(self.per_code) <= k:
            self.per_code.append(Moments.empty(self.width))

    def add(self, Z: np.ndarray, codes: np.ndarray) -> None:
        """Add the rows of ``Z`` (shape (m, width)) with environment codes 0, 1, ..."""
        Z = np.asarray(Z, dtype=np.float64)
        codes = np.asarray(codes)
        if Z.ndim != 2 or Z.shape[1] != self.width or codes.shape != (Z.shape[0],):
            raise ValueError(f"a chunk must have shape (m, {self.width}) with m codes, got "
                             f"{Z.shape} and {codes.shape}")
        m = Z.shape[0]
        if not m:
            return
        self.n += m
        first, last = int(codes.min()), int(codes.max())
        self._slot(last)
        if first == last:
            self.per_code[first] = self.per_code[first].merge(_block(Z))
            return
        if np.all(codes[1:] >= codes[:-1]):  # grouped already: slices, no copy
            ordered = Z
        else:
            order = np.argsort(codes.astype(np.int16) if last < 2**15 else codes,
                               kind="stable")
            codes = codes[order]
            ordered = Z[order]  # one chunk's copy, grouped by environment
        bounds = np.searchsorted(codes, np.arange(first, last + 2))
        for k in range(first, last + 1):
            start, stop = bounds[k - first], bounds[k - first + 1]
            if stop > start:
                self.per_code[k] = self.per_code[k].merge(_block(ordered[start:stop]))

    def merge(self, other: MomentAccumulator) -> MomentAccumulator:
        """Both accumulators' rows (codes must mean the same environments)."""
        if other.width != self.width:
            raise ValueError(f"cannot merge moments of {self.width} and {other.width} columns")
        out = MomentAccumulator(self.width)
        out._slot(max(len(self.per_code), len(other.per_code)) - 1)
        for k in range(len(out.per_code)):
            a = self.per_code[k] if k < len(self.per_code) else out.per_code[k]
            b = other.per_code[k] if k < len(other.per_code) else Moments.empty(self.width)
            out.per_code[k] = a.merge(b)
        out.n = self.n + other.n
        return out

    def result(self, n_environments: int | None = None) -> EnvironmentMoments:
        """The moments per environment code 0..K-1 (K: ``n_environments``, default the
        largest code seen plus one)."""
        K = len(self.per_code) if n_environments is None else int(n_environments)
        self._slot(K - 1)
        return EnvironmentMoments(tuple(self.per_code[:K]))


_SAFE_SQUARES = (1e-250, 1e250)


def _block(Z: np.ndarray) -> Moments:
    """Moments of one chunk, any memory order: shift by the first row, one GEMM.

    The computation of [`Moments.from_rows`][icp_rl.causal.Moments.from_rows] (``M = S'S -
    u u' / m`` with
    ``S = (Z - z_0) / scale``, ``scale`` powers of two near each column's spread), without
    splitting off a response column, so a column-major chunk (columns copied straight
    from a Parquet batch) needs no transposing copy. Dividing by powers of two is exact,
    so when no square can over- or underflow the products are formed first and divided
    after (same digits, two passes fewer); otherwise the columns are scaled first.
    """
    m, w = Z.shape
    if w == 0:
        return Moments(m, np.zeros(0), np.zeros((0, 0)))
    with np.errstate(all="ignore"):  # non-finite input is reported by the caller
        origin = np.array(Z[0], dtype=np.float64)
        S = Z - origin
        u = S.sum(axis=0)
        G = S.T @ S
        diag = np.diag(G)
        low, high = _SAFE_SQUARES
        if np.all(np.isfinite(G)) and np.all((diag == 0) | ((diag > low) & (diag < high))):
            scale = power_of_two_scale(np.sqrt(diag / m))
        else:
            scale = power_of_two_scale(np.maximum(S.max(axis=0), -S.min(axis=0)))
            S *= 1.0 / scale  # exact: powers of two
            u = S.sum(axis=0)
            G = S.T @ S
            return _finish(m, origin, u, G, scale)
        inv = 1.0 / scale
        return _finish(m, origin, u * inv, G * np.outer(inv, inv), scale)


def _finish(m: int, origin: np.ndarray, u: np.ndarray, G: np.ndarray, scale: np.ndarray
            ) -> Moments:
    comoment = G - np.outer(u, u) / m
    comoment = (comoment + comoment.T) / 2.0
    return Moments(m, (u / m) * scale, comoment, scale, origin=origin)
