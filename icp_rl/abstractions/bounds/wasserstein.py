"""The 1-Wasserstein distance between weighted point sets (Euclidean ground metric).

* [`wasserstein1`][icp_rl.abstractions.bounds.wasserstein1] with
  ``method="lp"``: the transportation linear programme solved by
  scipy's HiGHS (``scipy.optimize.linprog``), exact; the reference.
* ``method="pot"``: POT's network simplex (``ot.emd2``, optional extra ``icp_rl[ot]``), exact
  and much faster on large samples.
* [`sliced_wasserstein1`][icp_rl.abstractions.bounds.sliced_wasserstein1]:
  the mean over random directions of the 1-d distance between
  the projected samples (exact in 1-d by sorting). Projections are 1-Lipschitz, so it is a
  *lower bound* of ``W1``; in one dimension it equals ``W1``. It is what ``"auto"`` falls
  back to on samples too large for the LP when POT is absent, and reports say so.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize, sparse
from scipy.spatial.distance import cdist
from scipy.stats import wasserstein_distance

__all__ = ["wasserstein1", "sliced_wasserstein1", "transport_plan", "have_pot",
           "LP_MAX_CELLS"]

#: Largest ``n * m`` the "auto" method hands to the scipy LP.
LP_MAX_CELLS = 40_000


def have_pot() -> bool:
    """Whether the optional POT package (``import ot``) is importable."""
    try:
        import ot  # noqa: F401
    except ImportError:
        return False
    return True


def _points(name: str, x: np.ndarray) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or len(arr) == 0:
        raise ValueError(f"{name} must be a non-empty array of shape (n, d), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def _weights(name: str, w: np.ndarray | None, n: int) -> np.ndarray:
    if w is None:
        return np.full(n, 1.0 / n)
    arr = np.asarray(w, dtype=np.float64).reshape(-1)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr < 0) or arr.sum() <= 0:
        raise ValueError(f"{name} must hold {n} finite non-negative weights with a positive "
                         f"sum, got shape {arr.shape}")
    return arr / arr.sum()


def _lp_plan(a: np.ndarray, b: np.ndarray, C: np.ndarray) -> np.ndarray:
    n, m = C.shape
    # plan T (n x m) flattened row-major; rows sum to a, columns sum to b
    rows = sparse.kron(sparse.eye(n), np.ones((1, m)))
    cols = sparse.kron(np.ones((1, n)), sparse.eye(m))
    A = sparse.vstack([rows, cols]).tocsr()
    res = optimize.linprog(C.ravel(), A_eq=A, b_eq=np.concatenate([a, b]), bounds=(0, None),
                           method="highs")
    if res.status != 0:
        raise RuntimeError(f"the transportation LP failed: {res.message}")
    return np.clip(res.x.reshape(n, m), 0, None)


def _lp(a: np.ndarray, b: np.ndarray, C: np.ndarray) -> float:
    return max(float((_lp_plan(a, b, C) * C).sum()), 0.0)


def transport_plan(x: np.ndarray, y: np.ndarray, a: np.ndarray | None = None,
                   b: np.ndarray | None = None, *, method: str = "lp") -> np.ndarray:
    """An optimal coupling (n x m, entries summing to 1) of the two weighted point sets
    for the Euclidean cost; ``method`` "lp" (scipy) or "pot" (``ot.emd``)."""
    X, Y = _points("x", x), _points("y", y)
    wa, wb = _weights("a", a, len(X)), _weights("b", b, len(Y))
    C = cdist(X, Y)
    if method == "pot" or (method == "auto" and have_pot()):
        import ot

        return np.asarray(ot.emd(wa, wb, C, numItermax=10_000_000))
    if method in ("lp", "auto"):
        return _lp_plan(wa, wb, C)
    raise ValueError(f"method must be 'lp', 'pot' or 'auto', got {method!r}")


def wasserstein1(x: np.ndarray, y: np.ndarray, a: np.ndarray | None = None,
                 b: np.ndarray | None = None, *, method: str = "lp") -> float:
    """``W1`` between ``sum_i a_i delta_{x_i}`` and ``sum_j b_j delta_{y_j}``.

    Parameters
    ----------
    x : array of shape (n, d) or (n,)
    y : array of shape (m, d) or (m,)
    a, b : arrays of shape (n,) and (m,), optional
        Non-negative weights (normalised here); uniform by default.
    method : {"lp", "pot", "auto"}
        "lp": scipy's linear programme (exact); "pot": ``ot.emd2`` (exact, needs POT);
        "auto": POT if installed, else the LP up to ``LP_MAX_CELLS`` pairs, else
        [`sliced_wasserstein1`][icp_rl.abstractions.bounds.sliced_wasserstein1]
        (a lower bound).

    Examples
    --------
    >>> bool(np.isclose(wasserstein1([[0.0], [1.0]], [[2.0], [3.0]]), 2.0))
    True
    """
    X, Y = _points("x", x), _points("y", y)
    if X.shape[1] != Y.shape[1]:
        raise ValueError(f"x and y must have the same dimension, got {X.shape[1]} and "
                         f"{Y.shape[1]}")
    wa, wb = _weights("a", a, len(X)), _weights("b", b, len(Y))
    if method == "auto":
        method = "pot" if have_pot() else ("lp" if len(X) * len(Y) <= LP_MAX_CELLS
                                           else "sliced")
    if method == "sliced":
        return sliced_wasserstein1(X, Y, wa, wb)
    if X.shape[1] == 1 and method == "lp":
        return float(wasserstein_distance(X[:, 0], Y[:, 0], wa, wb))
    C = cdist(X, Y)
    if method == "lp":
        return _lp(wa, wb, C)
    if method == "pot":
        import ot

        return max(float(ot.emd2(wa, wb, C, numItermax=10_000_000)), 0.0)
    raise ValueError(f"method must be 'lp', 'pot', 'auto' or 'sliced', got {method!r}")


def sliced_wasserstein1(x: np.ndarray, y: np.ndarray, a: np.ndarray | None = None,
                        b: np.ndarray | None = None, *, n_projections: int = 200,
                        seed: int = 0) -> float:
    """Sliced ``W1``: the mean over ``n_projections`` random unit directions of the exact
    1-d ``W1`` of the projections. A lower bound of ``W1`` (equal to it in 1-d).

    Examples
    --------
    >>> x = np.random.default_rng(0).normal(size=(50, 3))
    >>> bool(sliced_wasserstein1(x, x + 1) <= wasserstein1(x, x + 1) + 1e-9)
    True
    """
    X, Y = _points("x", x), _points("y", y)
    if X.shape[1] != Y.shape[1]:
        raise ValueError("x and y must have the same dimension")
    wa, wb = _weights("a", a, len(X)), _weights("b", b, len(Y))
    if X.shape[1] == 1:
        return float(wasserstein_distance(X[:, 0], Y[:, 0], wa, wb))
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(int(n_projections), X.shape[1]))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    px, py = X @ dirs.T, Y @ dirs.T
    return float(np.mean([wasserstein_distance(px[:, k], py[:, k], wa, wb)
                          for k in range(len(dirs))]))
