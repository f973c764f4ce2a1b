"""Preselection of candidate variables when there are too many for an exhaustive search.

The three methods of R's InvariantCausalPrediction 0.8, computed from the pooled centred
cross products of ``[X, y]`` (so the rows are not revisited, except by the stability
method, which resamples them):

- ``"lasso"``: one lasso path on standardised predictors (no cross-validation); for
  k = 1, 2, ... the union of the variables active at the penalties with exactly k non-zero
  coefficients; the largest such union with at most ``max_preselected`` members is kept.
- ``"stability"``: the same walk on 20 half-samples; the ``max_preselected`` variables
  chosen most often are kept.
- ``"boosting"``: componentwise L2 boosting (100 steps, step size 0.1) on centred data;
  the variables ever selected are kept, the most frequently selected first when there
  are more than ``max_preselected``.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.linalg import solve_triangular

__all__ = ["PRESELECTION_METHODS", "preselect"]

PRESELECTION_METHODS = ("lasso", "stability", "boosting")


def _standardised(gram: np.ndarray, cross: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                  np.ndarray]:
    scale = np.sqrt(np.maximum(np.diag(gram), 0.0))
    ok = scale > 0
    inv = np.where(ok, 1.0 / np.where(ok, scale, 1.0), 0.0)
    return gram * inv[:, None] * inv[None, :], cross * inv, ok


def _alpha_grid(U: np.ndarray, v: np.ndarray, n_alphas: int, eps: float) -> np.ndarray:
    """The penalties ``lasso_path`` would choose for ``n_alphas`` (a log grid from the
    smallest penalty that selects nothing down to ``eps`` times it), passed explicitly:
    ``alphas=<int>`` is accepted by scikit-learn >= 1.7 only, ``n_alphas`` by < 1.9 only."""
    alpha_max = float(np.abs(U.T @ v).max()) / len(v) if len(v) else 0.0
    if not alpha_max > 0:
        return np.full(n_alphas, np.finfo(float).resolution)
    return np.geomspace(alpha_max, alpha_max * eps, num=n_alphas)


def _lasso_walk(gram: np.ndarray, cross: np.ndarray, n: int, max_selected: int,
                n_alphas: int = 100) -> list[int]:
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.linear_model import lasso_path

    G, c, ok = _standardised(gram, cross)
    p = len(c)
    # A p x p design with the same cross products: U'U = G, U'v = c. The lasso path (the
    # sequence of supports over a log grid of penalties) depends on the data only
    # through these.
    U = np.linalg.cholesky(G + 1e-10 * np.eye(p)).T
    v = solve_triangular(U, c, trans="T")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        _, coefs, _ = lasso_path(U, v, alphas=_alpha_grid(U, v, n_alphas, eps=1e-3),
                                 precompute=True)
    active = coefs != 0
    active[~ok] = False
    nnz = active.sum(axis=0)
    chosen: list[int] = []
    for k in range(1, max_selected + 1):
        cols = np.flatnonzero(nnz == k)
        if cols.size == 0:
            continue
        union = np.flatnonzero(active[:, cols].any(axis=1))
        if len(union) <= max_selected:
            chosen = union.tolist()
    if not chosen:
        # No penalty gives a small enough support: take the first variables to enter.
        entry = np.argmax(active, axis=1).astype(float)
        entry[~active.any(axis=1)] = np.inf
        chosen = sorted(np.argsort(entry, kind="stable")[:max_selected].tolist())
    return sorted(chosen)


def _boosting(gram: np.ndarray, cross: np.ndarray, max_selected: int, steps: int = 100,
              nu: float = 0.1) -> list[int]:
    diag = np.diag(gram).copy()
    ok = diag > 0
    beta = np.zeros(len(cross))
    counts = np.zeros(len(cross), dtype=int)
    for _ in range(steps):
        resid_cross = cross - gram @ beta  # X' r
        gain = np.where(ok, resid_cross ** 2 / np.where(ok, diag, 1.0), -np.inf)
        j = int(np.argmax(gain))
        if gain[j] <= 0:
            break
        beta[j] += nu * resid_cross[j] / diag[j]
        counts[j] += 1
    ever = np.flatnonzero(counts)
    if len(ever) > max_selected:
        order = np.lexsort((ever, -counts[ever]))
        ever = ever[order[:max_selected]]
    return sorted(ever.tolist())


def preselect(method: str, gram: np.ndarray, cross: np.ndarray, n: int, max_preselected: int,
              *, rows: tuple[np.ndarray, np.ndarray] | None = None,
              seed: int = 0) -> list[int]:
    """Indices (into the columns of ``gram``) of the preselected candidate variables.

    Parameters
    ----------
    method : {"lasso", "stability", "boosting"}
    gram, cross : ndarray
        Pooled centred ``X'X`` (p x p) and ``X'y`` (p,).
    n : int
        Number of rows.
    max_preselected : int
    rows : (X, y), optional
        Needed by ``"stability"`` (half-samples of the rows).
    seed : int
        Seed of the stability half-samples.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(500, 20)); y = X[:, 3] - 2 * X[:, 7] + rng.normal(size=500)
    >>> Xc, yc = X - X.mean(0), y - y.mean()
    >>> preselect("boosting", Xc.T @ Xc, Xc.T @ yc, 500, 2)
    [3, 7]
    """
    if method not in PRESELECTION_METHODS:
        raise ValueError(
            f"unknown preselection {method!r}; valid: {list(PRESELECTION_METHODS)} or None")
    if method == "lasso":
        return _lasso_walk(gram, cross, n, max_preselected)
    if method == "boosting":
        return _boosting(gram, cross, max_preselected)
    if rows is None:
        raise ValueError("stability preselection needs the rows (X, y)")
    X, y = rows
    rng = np.random.default_rng(seed)
    counts = np.zeros(gram.shape[0])
    for _ in range(20):
        half = rng.choice(len(y), size=len(y) // 2, replace=False)
        Xh = X[half] - X[half].mean(axis=0)
        yh = y[half] - y[half].mean()
        counts[_lasso_walk(Xh.T @ Xh, Xh.T @ yh, len(half), max_preselected)] += 1
    order = np.lexsort((np.arange(len(counts)), -counts))
    return sorted(order[:max_preselected][counts[order[:max_preselected]] > 0].tolist())
