"""Reference side of the ICP speed benchmark: synthetic data and a `causalicp` wrapper.

`make_problem` needs numpy only. `run_causalicp` imports `causalicp` (0.1.1, Gamella's
Python port of the R package) lazily, so this module also imports in the project's own
virtualenv, where `causalicp` is deliberately absent: it lives only in `.venv-bench`.

causalicp conventions mapped here:

* `causalicp.fit(data, target, alpha)` takes a *list* of per-environment matrices that
  hold the predictors *and* the response; `target` is the response's column index. We
  stack `[X_e, y_e]` per environment, so the target is column `p` and predictor column
  `j` of `X` keeps index `j` in causalicp's sets.
* `target` must be a built-in `int` (a numpy integer raises TypeError) and `alpha` a
  `float` (the int `1` raises TypeError).
* It tests every subset of the predictors (all 2**p, no size cap, no early stop), ordered
  by size. For each set: pooled OLS with intercept, then per environment a Welch t-test
  (means) and a two-sided F-test (variances) of that environment's residuals against all
  other environments' residuals; p-value = min(1, 2 * (K - 1) * min of the 2K p-values),
  the R package's Bonferroni factor (2(K-1), not 2K); a set is rejected iff p <= alpha.
* `Result.estimate` is the intersection of the accepted sets, or `None` if every set was
  rejected; we return an empty frozenset then and set `model_rejected=True`.
* A NaN p-value (zero-variance residuals) compares False with `<= alpha`, so causalicp
  *accepts* such a set. Does not occur on the continuous data below.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

__all__ = ["Problem", "causalicp_set_pvalue", "make_problem", "run_causalicp"]


class Problem(NamedTuple):
    X: np.ndarray  # (n, p) float64 predictors
    y: np.ndarray  # (n,) float64 response
    environments: np.ndarray  # (n,) int64 labels 0..n_envs-1, env 0 observational
    parents: frozenset  # 0-based columns of X that are the parents of y


def make_problem(p: int, n_envs: int, n_per_env: int, seed: int = 0) -> Problem:
    """Linear-Gaussian SCM over `p` predictors and a response `y`, with a known parent set.

    A random causal order is drawn over the p + 1 nodes with `y` near the middle, so that
    `y` has ancestors and descendants among the predictors. `y` gets min(3, #earlier)
    parents; every other node draws each earlier node as a parent with probability
    2 / p (about two parents each). Edge weights are +-U(0.5, 1.5), noise N(0, s^2) with
    s ~ U(0.7, 1.3). Environment 0 is observational; each other environment adds a mean
    shift of +-U(1.5, 3) to a random half of the predictors (never `y`), and every parent
    of `y` is shifted in at least one environment. The true parent set is invariant, so
    it is accepted with probability >= 1 - alpha; but mean shifts in few environments
    leave other sets invariant too, so ICP's estimate is often a strict subset of it.
    """
    if p < 1 or n_envs < 2 or n_per_env < 2:
        raise ValueError("need p >= 1, n_envs >= 2, n_per_env >= 2")
    rng = np.random.default_rng(seed)
    d = p + 1
    order = rng.permutation(d)  # order[k] = node at causal position k; node p is y
    y_pos = max(1, d // 2)
    k_y = int(np.flatnonzero(order == p)[0])
    order[[k_y, y_pos]] = order[[y_pos, k_y]]

    W = np.zeros((d, d))  # W[i, j] != 0  <=>  i -> j
    for k in range(1, d):
        j = order[k]
        earlier = order[:k]
        if j == p:
            pa = rng.choice(earlier, size=min(3, k), replace=False)
        else:
            pa = earlier[rng.random(k) < min(1.0, 2.0 / p)]
        W[pa, j] = rng.choice([-1.0, 1.0], size=len(pa)) * rng.uniform(0.5, 1.5, len(pa))
    parents = frozenset(int(i) for i in np.flatnonzero(W[:, p]))

    # Mean shifts: rows = environments, columns = nodes; y's column stays zero.
    shifts = np.zeros((n_envs, d))
    n_shift = max(1, p // 2)
    for e in range(1, n_envs):
        hit = rng.choice(p, size=n_shift, replace=False)
        shifts[e, hit] = rng.choice([-1.0, 1.0], size=n_shift) * rng.uniform(1.5, 3, n_shift)
    for j in parents:  # make sure each parent moves somewhere
        if not shifts[1:, j].any():
            e = int(rng.integers(1, n_envs))
            shifts[e, j] = rng.choice([-1.0, 1.0]) * rng.uniform(1.5, 3)

    n = n_envs * n_per_env
    env = np.repeat(np.arange(n_envs, dtype=np.int64), n_per_env)
    scale = rng.uniform(0.7, 1.3, d)
    V = np.empty((n, d))
    for j in order:  # parents are always filled before their children
        pa = np.flatnonzero(W[:, j])
        col = rng.standard_normal(n) * scale[j] + shifts[env, j]
        if len(pa):
            col += V[:, pa] @ W[pa, j]
        V[:, j] = col
    return Problem(np.ascontiguousarray(V[:, :p]), V[:, p].copy(), env, parents)


def _split(X: np.ndarray, y: np.ndarray, environments: np.ndarray) -> list[np.ndarray]:
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64).reshape(-1)
    environments = np.asarray(environments)
    if X.ndim != 2 or len(X) != len(y) or len(y) != len(environments):
        raise ValueError("X must be (n, p), y and environments length n")
    return [np.column_stack([X[environments == e], y[environments == e]])
            for e in np.unique(environments)]


def run_causalicp(X, y, environments, alpha: float = 0.05) -> dict:
    """Run `causalicp.fit` on (X, y, environments) and translate its result.

    Returns dict(accepted_sets=list of frozensets of 0-based columns of X, estimate=
    frozenset, seconds=float, model_rejected=bool). `seconds` covers `causalicp.fit`
    only (it builds its own pooled data and covariance inside), not the per-environment
    split done here.
    """
    import causalicp  # only in .venv-bench; never a project dependency

    data = _split(X, y, environments)
    target = int(data[0].shape[1] - 1)  # built-in int: causalicp rejects numpy ints
    t0 = time.perf_counter()
    res = causalicp.fit(data, target, alpha=float(alpha), precompute=True, verbose=False)
    seconds = time.perf_counter() - t0
    accepted = [frozenset(int(j) for j in S) for S in res.accepted_sets]
    estimate = frozenset() if res.estimate is None else frozenset(int(j) for j in res.estimate)
    return dict(accepted_sets=accepted, estimate=estimate, seconds=seconds,
                model_rejected=res.estimate is None)


def causalicp_set_pvalue(X, y, environments, S, alpha: float = 0.05) -> float:
    """causalicp's invariance p-value for one set S (0-based columns of X).

    Calls its private `_test_hypothesis`; for diagnosing accepted-set mismatches only.
    """
    from causalicp.data import _Data
    from causalicp.icp import _test_hypothesis

    data = _Data(_split(X, y, environments), method="scatter")
    _, _, pvalue, _ = _test_hypothesis(int(data.p - 1), {int(j) for j in S}, data, alpha)
    return float(pvalue)
