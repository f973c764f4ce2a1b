"""Nonlinear Invariant Causal Prediction (Heinze-Deml, Peters & Meinshausen, 2018).

The search of R's ``nonlinearICP``: the empty set, then all subsets by size
([`walk_one_by_one`][icp_rl.causal.search.one_by_one.walk_one_by_one]), each tested for
invariance with a flexible regression
([`icp_rl.causal.invariance.nonlinear`][icp_rl.causal.invariance.nonlinear]); the estimate is
the intersection of the accepted sets, and when it is empty the *defining sets*
([`minimal_hitting_sets`][icp_rl.causal.search.minimal.minimal_hitting_sets]: the minimal sets
that meet every accepted set) say which groups hold at least one parent. The result is a
[`NonlinearICPResult`][icp_rl.causal.NonlinearICPResult].
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ._validation import (
    ValidatedData,
    check_max_set_size,
    check_regressor,
    validate_covariates,
    validate_icp_data,
)
from .invariance.nonlinear import (
    GAIN_TOLERANCE,
    callable_pvalue,
    canonical_rows,
    environment_folds,
    environment_split,
    ks_pvalue,
    one_hot,
    out_of_fold_predictions,
    prediction_gain_pvalue,
    random_forest_importance,
    residual_distribution_pvalue,
    target_prediction_pvalue,
)
from .options import NONLINEAR_PRESELECTION, check_options
from .results.icp import EnvironmentSummary
from .results.nonlinear import NonlinearICPResult
from .search.minimal import MAX_HITTING_CANDIDATES, from_mask, minimal_hitting_sets
from .search.one_by_one import OneByOneWalk, walk_one_by_one
from .search.sets import SetList, SetPValues, count_subsets
from .search.walk import describe_test

__all__ = ["NonlinearICPResult", "nonlinear_icp", "minimal_hitting_sets",
           "MAX_NONLINEAR_SETS", "MAX_HITTING_CANDIDATES"]

#: A search above this many sets (each costing ``n_folds`` fits) needs ``max_set_size``
#: or ``preselection``.
MAX_NONLINEAR_SETS = 2**14
PRESELECTION_METHODS = NONLINEAR_PRESELECTION


def nonlinear_icp(
    X: object,
    y: object,
    environments: object,
    *,
    test: str | Callable = "residual_distribution",
    regressor: object = None,
    alpha: float = 0.05,
    max_set_size: int | None = None,
    stop_if_empty: bool = True,
    preselection: str | None = None,
    max_preselected: int = 8,
    n_folds: int | None = None,
    seed: int = 0,
    progress: bool | None = None,
    covariates: object = None,
    tolerance: float = GAIN_TOLERANCE,
) -> NonlinearICPResult:
    """Nonlinear invariant causal prediction of ``y`` from the columns of ``X``.

    The empty set, then every subset S by size (up to ``max_set_size``), is tested for
    invariance of the conditional distribution of y given X_S across environments; S is
    accepted when its p-value exceeds ``alpha``. The estimate, the intersection of the
    accepted sets, lies within the causal parents with probability about ``1 - alpha``
    (the tests are asymptotic, so the level holds only approximately).

    Parameters
    ----------
    X : array-like or DataFrame of shape (n, p)
        Numeric predictors. DataFrame column names become feature names, else ``X1..Xp``.
    y : array-like of shape (n,)
        Numeric response.
    environments : array-like of shape (n,)
        One hashable label per row; at least 2 environments with at least 3 rows each.
    test : str or callable, default "residual_distribution"
        Nonlinear ICP has tests of its own; the default is R's ``nonlinearICP`` default.
        ``"residual_distribution"``: out-of-fold residuals of the regression of y on X_S
        (y minus its mean for the empty set), Levene test of the variances and Wilcoxon
        tests of each environment against the rest (see
        [`residual_distribution_pvalue`][icp_rl.causal.invariance.nonlinear.residual_distribution_pvalue]).
        ``"ks"``: Kolmogorov-Smirnov tests of the same residuals. ``"target_prediction"``: an F-test
        of whether the environment improves predictions of y on a held-out 20% of each
        environment
        ([`target_prediction_pvalue`][icp_rl.causal.invariance.nonlinear.target_prediction_pvalue]).
        A callable ``f(residuals, environments) -> p`` gets the out-of-fold residuals and the
        environment codes (ints 0..K-1), both in the canonical row order (see ``seed``).
        ``"prediction_gain"``: does adding the environment dummies to X_S improve the
        cross-fitted predictions by more than ``tolerance`` times the cross-validated
        error of the richest model (every candidate, the covariates and the environment:
        the regressor's approximation floor)
        ([`prediction_gain_pvalue`][icp_rl.causal.invariance.nonlinear.prediction_gain_pvalue])?
        The test for deterministic simulators, where residuals are approximation error and
        the residual tests reject every set.
    regressor : scikit-learn regressor, optional
        Cloned for every fit; an unset ``random_state`` becomes ``seed``. Default
        ``RandomForestRegressor(n_estimators=100, min_samples_leaf=5)``: no tuning,
        deterministic, single-threaded, and the forest of R's tests (its out-of-bag
        predictions become out-of-fold ones here); see
        [`default_regressor`][icp_rl.causal.invariance.nonlinear.default_regressor].
    alpha : float, default 0.05
        Level of the invariance tests.
    max_set_size : int, optional
        Largest set size to test (default: all sizes).
    stop_if_empty : bool, default True
        The default True (R's ``stopIfEmpty = TRUE``; linear ICP: False) because every set
        costs ``n_folds`` regression fits here, not microseconds; the estimate is the same
        either way, the rest of the result partial. R's pruning, once two sets are
        accepted: while the estimate is non-empty, a later set containing it is skipped
        (its outcome cannot change the estimate); once the estimate is empty, a later set
        containing an accepted set is skipped (it cannot change the defining sets), so
        after accepting the empty set and one more set the search stops. Any skip makes
        the result partial (``complete=False``): per-variable p-values are then exact for
        the estimate's members and lower bounds (still above alpha) for the others. False
        tests every set.
    preselection : {"random_forest"}, optional
        When ``p > max_preselected``, search only the ``max_preselected`` columns with the
        largest random-forest impurity importance for y (R's ``varSelectionRF``, see
        [`random_forest_importance`][icp_rl.causal.invariance.nonlinear.random_forest_importance]);
        the others get p-value 1 and ``preselected`` lists the kept columns.
    max_preselected : int, default 8
        How many candidates a preselection keeps (it runs only when there are more
        candidates than this).
    n_folds : int, optional
        Folds of the out-of-fold predictions (rows of every environment spread evenly) of
        the residual tests, default 5 (an integer >= 2); ``"target_prediction"`` uses a
        held-out split instead, and refuses ``n_folds`` rather than ignore it.
    seed : int, default 0
        Seeds the folds, the held-out split, the preselection forest and the regressor (an
        integer >= 0: it is the regressor's ``random_state``).
        These draws are made on the rows in a canonical order (environments sorted by
        label, rows within one sorted by their values), so the result does not change when
        the rows or the environments are given in another order.
    progress : bool, optional
        Show a progress bar (tqdm, on stderr): True always, False never, None only for
        large searches. Here a large search has 64 sets or more.
    covariates : array-like of shape (n, c), optional
        Columns entered in every regression but never searched over (for example the
        actions of a transition); the empty set is then the regression on them alone.
    tolerance : float, default 0.1
        Margin of the ``"prediction_gain"`` test (ignored by the others).

    Returns
    -------
    NonlinearICPResult

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn.ensemble import RandomForestRegressor
    >>> rng = np.random.default_rng(0)
    >>> env = np.repeat([0, 1], 200)
    >>> x1 = rng.normal(size=400) + 2 * env            # intervened on
    >>> y = np.tanh(x1) + 0.3 * rng.normal(size=400)
    >>> x2 = y + 0.3 * rng.normal(size=400) + env      # an effect, intervened on
    >>> forest = RandomForestRegressor(n_estimators=20, min_samples_leaf=10)
    >>> result = nonlinear_icp(np.column_stack([x1, x2]), y, env, regressor=forest)
    >>> result.causal_names
    ('X1',)
    """
    alpha, opts = check_options(
        "nonlinear_icp", alpha=alpha, test=test, max_set_size=max_set_size,
        stop_if_empty=stop_if_empty, preselection=preselection,
        max_preselected=max_preselected, n_folds=n_folds, seed=seed, progress=progress,
        tolerance=tolerance)
    test_spec, seed = opts.test, opts.seed
    if opts.n_folds is not None and test_spec == "target_prediction":
        raise ValueError("n_folds applies to the residual tests; test='target_prediction' "
                         "fits once and predicts a held-out 20% of each environment")
    given, data, cov = _canonical_data(X, y, environments, covariates)
    n_folds = 5 if opts.n_folds is None else opts.n_folds
    reg = check_regressor(regressor, seed)
    n, p = data.X.shape
    if n_folds > n:
        raise ValueError(f"n_folds = {n_folds} exceeds the {n} rows; pass n_folds <= {n}")
    candidates, preselected, notes = _preselect(data, opts.preselection,
                                                opts.max_preselected, seed)
    q = len(candidates)
    m = check_max_set_size(opts.max_set_size, q)
    total = count_subsets(q, m)
    if total > MAX_NONLINEAR_SETS:
        raise ValueError(
            f"a search over {q} predictors would test {total:,} sets (more than "
            f"{MAX_NONLINEAR_SETS:,}), each with {n_folds} regression fits; pass "
            "max_set_size (e.g. max_set_size=3) or preselection='random_forest'"
        )
    tester = _SetTester(data, cov, candidates, reg, test_spec, seed, n_folds, m,
                        opts.tolerance)
    walk = walk_one_by_one(tester, candidates, p, m, total, alpha, opts.stop_if_empty,
                           opts.progress)
    return _result(walk, given, p, candidates, preselected, total, notes, alpha=alpha,
                   test=describe_test(test_spec), regressor=repr(reg), max_set_size=m)


def _canonical_data(X: object, y: object, environments: object, covariates: object
                    ) -> tuple[ValidatedData, ValidatedData, np.ndarray]:
    """The data as given, the same in the canonical row order, and its covariate columns."""
    given = validate_icp_data(X, y, environments)
    p_given = given.X.shape[1]
    if covariates is not None:   # covariates travel with their rows into the canonical order
        given = replace(given, X=np.column_stack(
            [given.X, validate_covariates(covariates, len(given.y))]))
    # Folds, held-out rows and forest bootstraps are drawn on the rows in a canonical order,
    # so the p-values depend on the data, not on the order of its rows or environments.
    data = canonical_rows(given)
    cov = data.X[:, p_given:]
    data = replace(data, X=data.X[:, :p_given])
    return given, data, cov


def _preselect(data: ValidatedData, preselection: str | None, max_preselected: int, seed: int
               ) -> tuple[np.ndarray, tuple[int, ...] | None, list[str]]:
    """The columns to search, the preselected ones (None: all) and a note."""
    p = data.X.shape[1]
    if preselection is None or p <= max_preselected:
        return np.arange(p), None, []
    importance = random_forest_importance(data.X, data.y, seed)
    top = np.lexsort((np.arange(p), -importance))[:max_preselected]
    candidates = np.sort(top)
    note = (f"random-forest preselection kept {max_preselected} of {p} variables: "
            + ", ".join(data.feature_names[j] for j in candidates))
    return candidates, tuple(int(j) for j in candidates), [note]


class _SetTester:
    """The p-value of one set of columns under the chosen test, on the canonical rows."""

    def __init__(self, data: ValidatedData, cov: np.ndarray, candidates: np.ndarray, reg,
                 test_spec, seed: int, n_folds: int, m: int, tolerance: float):
        self.data, self.cov, self.candidates, self.reg = data, cov, candidates, reg
        self.test_spec, self.seed, self.tolerance = test_spec, seed, tolerance
        self.dummies = one_hot(data.codes)
        K = len(data.labels)
        if test_spec == "target_prediction":
            self.split = environment_split(data.codes, seed)
            if len(self.split[1]) - m - K < 1:
                raise ValueError(
                    f"the target-prediction test holds out {len(self.split[1])} rows, too few "
                    f"for sets of {m} predictors and {K - 1} environment dummies; pass "
                    f"max_set_size <= {max(len(self.split[1]) - K - 1, 0)} or use more rows")
        self.folds = environment_folds(data.codes, n_folds, seed)
        self._floor: np.ndarray | None = None

    def reference(self) -> np.ndarray:
        """Cross-fitted loss on every candidate, the covariates and the environment."""
        if self._floor is None:
            data = self.data
            full = np.column_stack([data.X[:, self.candidates], self.cov, self.dummies])
            self._floor = (data.y - out_of_fold_predictions(self.reg, full, data.y, self.folds,
                                                            self.seed)) ** 2
        return self._floor

    def __call__(self, cols: np.ndarray) -> float:
        data, cov, test_spec, reg, seed = self.data, self.cov, self.test_spec, self.reg, self.seed
        Xs = np.column_stack([data.X[:, cols], cov]) if cov.shape[1] else data.X[:, cols]
        if test_spec == "target_prediction":
            return target_prediction_pvalue(Xs, data.y, data.codes, reg, self.split, seed)
        if test_spec == "prediction_gain":
            return prediction_gain_pvalue(Xs, self.dummies, data.y, reg, self.folds, seed,
                                          self.tolerance, reference_loss=self.reference())
        if Xs.shape[1] == 0:
            resid = data.y - data.y.mean()
        else:
            resid = data.y - out_of_fold_predictions(reg, Xs, data.y, self.folds, seed)
        if test_spec == "residual_distribution":
            return residual_distribution_pvalue(resid, data.codes)
        if test_spec == "ks":
            return ks_pvalue(resid, data.codes)
        return callable_pvalue(test_spec, resid, data.codes)


def _result(walk: OneByOneWalk, given: ValidatedData, p: int, candidates: np.ndarray,
            preselected: tuple[int, ...] | None, total: int, notes: list[str],
            **fields: Any) -> NonlinearICPResult:
    """The result of a finished walk: estimate, per-variable p-values, defining sets."""
    store = SetPValues(p, walk.idx_levels, walk.pv_levels)
    complete = walk.n_tested == total
    if not complete:
        notes.append(f"stop_if_empty skipped {total - walk.n_tested} of {total} sets whose "
                     "outcome could not change the estimate or the defining sets; p-values of "
                     "variables outside the estimate are lower bounds")
    accepted = walk.accepted
    causal = from_mask(walk.inter) if accepted else frozenset()
    defining: tuple[frozenset, ...] = ()
    defining_complete = True
    if not accepted:
        notes.append("no set accepted: the invariance model is rejected; every p-value is 1")
        pvalues = np.ones(p)
    else:
        pvalues = store.max_excluding()
        if preselected is not None:
            outside = np.setdiff1d(np.arange(p), candidates)
            pvalues[outside] = 1.0
        if not causal:
            if 0 in accepted:
                notes.append("the empty set was accepted: no defining sets")
            else:
                defining, defining_complete = minimal_hitting_sets(
                    from_mask(a) for a in accepted)
                if not defining_complete:
                    notes.append(f"defining-set search stopped after {MAX_HITTING_CANDIDATES:,}"
                                 " candidates; larger defining sets may be missing")
    return NonlinearICPResult(
        causal_set=causal,
        accepted_sets=SetList(walk.acc_levels),
        set_pvalues=store,
        pvalues=pvalues,
        defining_sets=defining,
        defining_sets_complete=defining_complete,
        preselected=preselected,
        complete=complete,
        feature_names=given.feature_names,
        environments=EnvironmentSummary(tuple(given.labels),
                                        tuple(int(v) for v in given.sizes)),
        notes=tuple(notes),
        **fields,
    )
