"""Invariance tests of nonlinear ICP (Heinze-Deml, Peters & Meinshausen, 2018).

Each test returns one p-value for the null hypothesis that the conditional distribution of
y given X_S is the same in every environment, from a flexible regression of y on X_S.
Environments are integer codes ``0..K-1``; "rest" means all rows outside environment k.

* [`residual_distribution_pvalue`][icp_rl.causal.invariance.nonlinear.residual_distribution_pvalue]
  (R's ``InvariantResidualDistributionTest`` with ``leveneAndWilcoxResidualDistributions``)
  and [`ks_pvalue`][icp_rl.causal.invariance.nonlinear.ks_pvalue] (its
  ``ksResidualDistributions`` variant) compare the distributions of out-of-fold residuals.
* [`target_prediction_pvalue`][icp_rl.causal.invariance.nonlinear.target_prediction_pvalue]
  (R's ``InvariantTargetPrediction`` with ``fTestTargetY``) asks whether adding the
  environment improves held-out predictions.
* [`prediction_gain_pvalue`][icp_rl.causal.invariance.nonlinear.prediction_gain_pvalue] asks
  whether adding columns (the environment, for the invariance test) improves *cross-fitted*
  predictions by more than a tolerance relative to the regressor's own cross-validated error:
  the test for deterministic simulators, whose residuals are approximation error (see its
  docstring).

The names ``test=`` accepts are resolved by [`registry`][icp_rl.causal.invariance.registry];
the regressor is checked (and defaulted, ``default_regressor``) by ``icp_rl.causal._validation``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np
from scipy import stats

from .._validation import ValidatedData, default_regressor

# scikit-learn is imported where it is used, not at ``import icp_rl`` (it costs ~0.5 s).

__all__ = [
    "canonical_rows",
    "default_regressor",
    "environment_folds",
    "environment_split",
    "ks_pvalue",
    "out_of_fold_predictions",
    "prediction_gain_pvalue",
    "relevance_pvalues",
    "random_forest_importance",
    "residual_distribution_pvalue",
    "target_prediction_pvalue",
]

#: Default tolerance of the prediction-gain test: gains below this fraction of the
#: cross-validated error with the extra columns count as none.
GAIN_TOLERANCE = 0.1

#: Share of each environment's rows held out by the target-prediction test (R: 0.2).
TEST_FRACTION = 0.2


def fresh_regressor(regressor: object, seed: int) -> object:
    """An unfitted clone; an unset ``random_state`` parameter is set to ``seed``."""
    from sklearn.base import clone

    est = clone(regressor)
    params = est.get_params(deep=False)
    if "random_state" in params and params["random_state"] is None:
        est.set_params(random_state=seed)
    return est


def _label_key(label: object) -> tuple[str, str]:
    return type(label).__qualname__, repr(label)


def canonical_rows(data: ValidatedData) -> ValidatedData:
    """``data`` with its rows in a canonical order: environments sorted by label (their
    codes renumbered in that order), rows within an environment sorted by their values.

    Everything random in the nonlinear tests (folds, held-out rows, forest bootstraps)
    is drawn on this order, so permuting the rows, or listing the environments in another
    order, leaves every p-value unchanged. Identical rows are interchangeable.

    Examples
    --------
    >>> from icp_rl.causal._validation import ValidatedData
    >>> d = ValidatedData(X=np.array([[3.0], [1.0], [2.0]]), y=np.zeros(3),
    ...                   codes=np.array([0, 1, 0]), labels=("b", "a"), feature_names=("x",))
    >>> c = canonical_rows(d)
    >>> c.X[:, 0].tolist(), c.codes.tolist(), c.labels
    ([1.0, 2.0, 3.0], [0, 1, 1], ('a', 'b'))
    """
    by_label = sorted(range(len(data.labels)), key=lambda k: _label_key(data.labels[k]))
    rank = np.empty(len(by_label), dtype=np.int64)
    rank[by_label] = np.arange(len(by_label))
    codes = rank[data.codes]
    keys = [data.X[:, j] for j in range(data.X.shape[1] - 1, -1, -1)]
    order = np.lexsort([*keys, data.y, codes])  # last key first: environment, y, X
    return ValidatedData(X=data.X[order], y=data.y[order], codes=codes[order],
                         labels=tuple(data.labels[k] for k in by_label),
                         feature_names=data.feature_names)


def environment_folds(codes: np.ndarray, n_folds: int, seed: int) -> list[np.ndarray]:
    """Fold number of each row: every environment's rows are shuffled and dealt in turn.

    Returns one array of row indices per fold; each fold holds about ``1 / n_folds`` of
    every environment.

    Examples
    --------
    >>> [f.tolist() for f in environment_folds(np.array([0, 0, 1, 1]), 2, seed=0)]
    [[0, 2], [1, 3]]
    """
    fold = np.empty(len(codes), dtype=np.intp)
    rng = np.random.default_rng(seed)
    start = 0
    for k in range(int(codes.max()) + 1):
        rows = np.flatnonzero(codes == k)
        fold[rng.permutation(rows)] = (start + np.arange(len(rows))) % n_folds
        start += len(rows)
    return [np.flatnonzero(fold == f) for f in range(n_folds) if np.any(fold == f)]


def out_of_fold_predictions(regressor: object, Xs: np.ndarray, y: np.ndarray,
                            folds: list[np.ndarray], seed: int) -> np.ndarray:
    """Predictions of y for every row from a clone fitted on the other folds."""
    pred = np.empty(len(y))
    everything = np.ones(len(y), dtype=bool)
    for test_rows in folds:
        train = everything.copy()
        train[test_rows] = False
        est = fresh_regressor(regressor, seed)
        est.fit(Xs[train], y[train])
        pred[test_rows] = np.asarray(est.predict(Xs[test_rows]), dtype=np.float64).ravel()
    return pred


def _one_vs_rest(codes: np.ndarray) -> tuple[list[int], int]:
    """Environments to compare with the rest and the Bonferroni factor c."""
    K = int(codes.max()) + 1
    return ([0], 1) if K == 2 else (list(range(K)), K)


@contextmanager
def _quiet() -> Iterator[None]:
    """Silence scipy/numpy warnings from degenerate (constant) samples."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        yield


def _finite_or_one(p: float) -> float:
    return 1.0 if not math.isfinite(p) else float(p)


def residual_distribution_pvalue(residuals: np.ndarray, codes: np.ndarray) -> float:
    """Levene test of equal variances and Wilcoxon rank-sum tests of equal location.

    ``p = min(1, 2 min(p_Levene, c min_k p_Wilcoxon(k vs rest)))`` with c = 1 and only the
    first environment against the other for 2 environments, else c = K over all K
    environments. Levene uses the mean as centre (R's ``levene.test(location = "mean")``).
    Degenerate (constant) samples give p = 1 for that part.

    Examples
    --------
    >>> r = np.linspace(-1.0, 1.0, 20)
    >>> env = np.repeat([0, 1], 20)
    >>> residual_distribution_pvalue(np.r_[r, r], env)
    1.0
    >>> residual_distribution_pvalue(np.r_[r, 3 * r], env) < 0.001  # variances differ
    True
    """
    residuals = np.asarray(residuals, dtype=np.float64)
    envs, c = _one_vs_rest(codes)
    K = int(codes.max()) + 1
    with _quiet():
        groups = [residuals[codes == k] for k in range(K)]
        p_levene = _finite_or_one(stats.levene(*groups, center="mean").pvalue)
        p_wilcox = min(
            _finite_or_one(stats.mannwhitneyu(residuals[codes == k], residuals[codes != k],
                                              alternative="two-sided").pvalue)
            for k in envs
        )
    return float(min(1.0, 2.0 * min(p_levene, c * p_wilcox)))


def ks_pvalue(residuals: np.ndarray, codes: np.ndarray) -> float:
    """``min(1, c min_k p_KS(k vs rest))``: two-sample Kolmogorov-Smirnov tests.

    As in
    [`residual_distribution_pvalue`][icp_rl.causal.invariance.nonlinear.residual_distribution_pvalue],
    2 environments give one comparison (c = 1), K > 2 environments give K comparisons and
    c = K.

    Examples
    --------
    >>> r = np.r_[np.linspace(-1, 1, 20), np.linspace(2, 4, 20)]
    >>> ks_pvalue(r, np.repeat([0, 1], 20)) < 1e-6
    True
    """
    residuals = np.asarray(residuals, dtype=np.float64)
    envs, c = _one_vs_rest(codes)
    with _quiet():
        p = min(_finite_or_one(stats.ks_2samp(residuals[codes == k],
                                              residuals[codes != k]).pvalue) for k in envs)
    return float(min(1.0, c * p))


def environment_split(codes: np.ndarray, seed: int,
                      test_fraction: float = TEST_FRACTION) -> tuple[np.ndarray, np.ndarray]:
    """Stratified train/test rows: ``round(test_fraction n_k)`` (at least 1) of each
    environment's rows, drawn at random, are held out.

    Examples
    --------
    >>> train, test = environment_split(np.repeat([0, 1], 10), seed=0)
    >>> len(train), len(test)
    (16, 4)
    """
    rng = np.random.default_rng(seed)
    held = np.zeros(len(codes), dtype=bool)
    for k in range(int(codes.max()) + 1):
        rows = np.flatnonzero(codes == k)
        m = min(len(rows) - 1, max(1, int(round(test_fraction * len(rows)))))
        held[rng.choice(rows, size=m, replace=False)] = True
    return np.flatnonzero(~held), np.flatnonzero(held)


def one_hot(codes: np.ndarray) -> np.ndarray:
    """Dummy columns of environments 1..K-1 (environment 0 is the baseline)."""
    K = int(codes.max()) + 1
    return (codes[:, None] == np.arange(1, K)[None, :]).astype(np.float64)


def target_prediction_pvalue(Xs: np.ndarray, y: np.ndarray, codes: np.ndarray,
                             regressor: object, split: tuple[np.ndarray, np.ndarray],
                             seed: int) -> float:
    """Does knowing the environment improve held-out predictions of y given X_S?

    On the training rows of ``split`` the regressor is fitted to y from X_S (the training
    mean when S is empty) and from ``[X_S, D]``, D the K - 1 environment dummies. On the
    ``n_test`` held-out rows, with SSE the sums of squared prediction errors,
    ``dimE = K - 1`` and ``s = |S|``::

        F = ((SSE_X - SSE_XE) / dimE) / (SSE_XE / (n_test - s - 1 - dimE))
        p = P(F(dimE, n_test - s - 1 - dimE) > F)

    (R's ``fTestTargetY``; R takes dimE = 1 for a factor E whatever its number of levels,
    which agrees for 2 environments.) ``SSE_XE = 0`` gives p = 1 if ``SSE_X = 0`` else 0.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> codes = np.repeat([0, 1], 100)
    >>> y = 2.0 * codes + rng.normal(size=200)
    >>> from sklearn.linear_model import LinearRegression
    >>> p = target_prediction_pvalue(np.zeros((200, 0)), y, codes, LinearRegression(),
    ...                              environment_split(codes, seed=0), seed=0)
    >>> p < 1e-6
    True
    """
    train, test = split
    s = Xs.shape[1]
    dim_e = int(codes.max())
    dof = len(test) - s - 1 - dim_e
    if dof < 1:
        raise ValueError(
            f"the target-prediction test holds out {len(test)} rows, too few for sets of "
            f"{s} predictors and {dim_e} environment dummies; pass a smaller max_set_size "
            "or use more rows"
        )
    D = one_hot(codes)
    if s == 0:
        pred_x = np.full(len(test), y[train].mean())
    else:
        est = fresh_regressor(regressor, seed).fit(Xs[train], y[train])
        pred_x = np.asarray(est.predict(Xs[test]), dtype=np.float64).ravel()
    XE = np.column_stack([Xs, D])
    est = fresh_regressor(regressor, seed).fit(XE[train], y[train])
    pred_xe = np.asarray(est.predict(XE[test]), dtype=np.float64).ravel()
    sse_x = float(np.sum((y[test] - pred_x) ** 2))
    sse_xe = float(np.sum((y[test] - pred_xe) ** 2))
    if sse_xe <= 0.0:
        return 1.0 if sse_x <= 0.0 else 0.0
    F = ((sse_x - sse_xe) / dim_e) / (sse_xe / dof)
    return float(min(1.0, stats.f.sf(F, dim_e, dof)))


def _cross_fitted(regressor: object, X: np.ndarray, y: np.ndarray,
                  folds: list[np.ndarray], seed: int) -> np.ndarray:
    """Out-of-fold predictions; with no columns, the mean of the training folds."""
    if X.shape[1]:
        return out_of_fold_predictions(regressor, X, y, folds, seed)
    pred = np.empty(len(y))
    total, n = float(y.sum()), len(y)
    for rows in folds:
        pred[rows] = (total - float(y[rows].sum())) / (n - len(rows))
    return pred


def prediction_gain_pvalue(A: np.ndarray, B: np.ndarray, y: np.ndarray, regressor: object,
                           folds: list[np.ndarray], seed: int,
                           tolerance: float = GAIN_TOLERANCE,
                           loss_with_b: np.ndarray | None = None,
                           reference_loss: np.ndarray | None = None,
                           loss_without_b: np.ndarray | None = None) -> float:
    """One-sided test that the columns B improve cross-fitted predictions of y from A.

    Both regressions (y on A, y on [A, B]) are cross-fitted on ``folds``; with per-row
    squared errors ``l_A``, ``l_AB`` and ``l_ref`` (``reference_loss``: the cross-fitted
    error of the richest model, for example on every candidate, the covariates and the
    environment; default ``l_AB``) the null hypothesis is

        E[l_A - l_AB] <= tolerance * E[l_ref]

    (B gains less than ``tolerance`` times the error the regressor cannot get below),
    tested by a one-sided t-test of the mean of ``d = l_A - l_AB - tolerance l_ref``.

    Why this form. In a deterministic simulator, y is an exact function of the parents,
    so the residuals of a set that holds the parents are the regressor's approximation
    error, and that error differs between environments whose state distributions differ:
    residual-distribution tests then reject every set. Here the environment (B = the
    environment dummies, for the invariance test of A = X_S) is judged by what it adds to
    the prediction, against the regressor's own cross-validated error: a set holding the
    parents gains nothing from knowing the environment (both fits approximate the same
    function), while a set that misses a parent gains whenever the environments shift that
    parent's conditional distribution. The tolerance makes it an equivalence-style margin:
    gains within ``tolerance`` of the remaining error are treated as approximation noise.
    The rows of a cross-fit are treated as independent (an approximation, as for any
    cross-validated comparison). The test concerns the conditional *mean* of y given A:
    environments that change only the spread of y given X_S are not detected.

    ``loss_with_b`` may pass precomputed ``l_AB`` (to reuse one fit of [A, B]), and
    ``loss_without_b`` precomputed ``l_A`` (to test several B against one A).
    ``reference_loss`` calibrates the margin on the approximation floor, so that a set
    missing a parent is not excused by its own large error.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> from sklearn.linear_model import LinearRegression
    >>> X = rng.uniform(-2, 2, size=(400, 2)); y = X[:, 0] ** 2   # exact, deterministic
    >>> folds = environment_folds(np.zeros(400, dtype=int), 2, seed=0)
    >>> prediction_gain_pvalue(X[:, :1] ** 2, X[:, 1:], y, LinearRegression(), folds, 0) > 0.05
    True
    >>> prediction_gain_pvalue(X[:, 1:], X[:, :1] ** 2, y, LinearRegression(), folds, 0) < 1e-6
    True
    """
    if not (np.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be a finite number >= 0, got {tolerance!r}")
    A = np.asarray(A, dtype=np.float64).reshape(len(y), -1)
    B = np.asarray(B, dtype=np.float64).reshape(len(y), -1)
    loss_a = (y - _cross_fitted(regressor, A, y, folds, seed)) ** 2 \
        if loss_without_b is None else np.asarray(loss_without_b)
    if loss_with_b is None:
        loss_with_b = (y - _cross_fitted(regressor, np.column_stack([A, B]), y, folds,
                                         seed)) ** 2
    ref = loss_with_b if reference_loss is None else np.asarray(reference_loss)
    d = loss_a - loss_with_b - tolerance * ref
    mean = float(d.mean())
    sd = float(d.std(ddof=1)) if len(d) > 1 else 0.0
    if not sd > 0.0:
        return 0.0 if mean > 0.0 else 1.0
    return float(stats.t.sf(mean / (sd / math.sqrt(len(d))), len(d) - 1))


def relevance_pvalues(X: np.ndarray, y: np.ndarray, codes: np.ndarray, regressor: object,
                      folds: list[np.ndarray], seed: int, covariates: np.ndarray | None = None,
                      tolerance: float = GAIN_TOLERANCE) -> np.ndarray:
    """Per column j of X: does x_j improve the cross-fitted prediction of y from all the
    other columns, the covariates and the environment dummies (a leave-one-covariate-out
    [`prediction_gain_pvalue`][icp_rl.causal.invariance.nonlinear.prediction_gain_pvalue])?

    The nonlinear counterpart of a regression with environment-specific coefficients: the
    environment dummies let the fit differ between environments, and a column counts as
    relevant when leaving it out costs more than ``tolerance`` of the full fit's error.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> X = rng.uniform(-2, 2, size=(600, 3)); codes = np.repeat([0, 1, 2], 200)
    >>> y = np.sin(X[:, 0]) * (1 + codes)                      # deterministic, env-specific
    >>> folds = environment_folds(codes, 2, seed=0)
    >>> from sklearn.ensemble import RandomForestRegressor
    >>> forest = RandomForestRegressor(20, min_samples_leaf=5, random_state=0)
    >>> p = relevance_pvalues(X, y, codes, forest, folds, 0)
    >>> bool(p[0] < 1e-6), bool(p[1] > 0.05), bool(p[2] > 0.05)
    (True, True, True)
    """
    n, p = X.shape
    cov = np.zeros((n, 0)) if covariates is None else np.asarray(covariates).reshape(n, -1)
    rest = np.column_stack([cov, one_hot(codes)])
    full = np.column_stack([X, rest])
    loss_full = (y - _cross_fitted(regressor, full, y, folds, seed)) ** 2
    out = np.ones(p)
    for j in range(p):
        A = np.column_stack([np.delete(X, j, axis=1), rest])
        out[j] = prediction_gain_pvalue(A, X[:, j:j + 1], y, regressor, folds, seed,
                                        tolerance, loss_with_b=loss_full)
    return out


def callable_pvalue(test: Callable, residuals: np.ndarray, codes: np.ndarray) -> float:
    """Call a user test ``f(residuals, environments)`` and check that it gave a p-value."""
    p = test(residuals, codes.copy())
    try:
        value = float(p)
    except (TypeError, ValueError):
        raise TypeError(
            f"the test function must return a p-value (a float in [0, 1]), got "
            f"{type(p).__name__}"
        ) from None
    if not (0.0 <= value <= 1.0):
        raise ValueError(f"the test function returned {p!r}; a p-value must lie in [0, 1]")
    return value


def random_forest_importance(X: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    """Impurity (mean decrease in squared error) importance of each column for y.

    The forest follows R's ``varSelectionRF`` (``randomForest`` defaults): 100 trees,
    ``sqrt(p)`` candidate columns per split, bootstrap samples of ``min(n, 500)`` rows,
    at least 5 rows per leaf. Impurity importance is R's ``IncNodePurity``; it needs no
    extra fits, unlike permutation importance.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(200, 3))
    >>> int(np.argmax(random_forest_importance(X, np.tanh(X[:, 2]), seed=0)))
    2
    """
    from sklearn.ensemble import RandomForestRegressor

    forest = RandomForestRegressor(n_estimators=100, max_features="sqrt", min_samples_leaf=5,
                                   max_samples=min(len(y), 500), random_state=seed)
    forest.fit(X, y)
    return np.asarray(forest.feature_importances_, dtype=np.float64)
