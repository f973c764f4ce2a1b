"""What linear MISA searches over: the design of [state, actions, reward, next state] and
the searches of one target (linear ICP or IAS, nonlinear ICP, the environment-specific
regression of the "significant" fallback)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from ..causal import icp_from_arrays, invariant_ancestry_search_from_arrays, nonlinear_icp
from ..causal.ancestry import ancestry_from_search
from ..causal.engines.block import icp_from_block
from ..causal.invariance.nonlinear import (
    GAIN_TOLERANCE,
    environment_folds,
    one_hot,
    out_of_fold_predictions,
    prediction_gain_pvalue,
    relevance_pvalues,
)
from ..causal.invariance.regression import (
    environment_coefficient_pvalues,
    nested_f_test_from_moments,
)
from ..causal.moments import EnvironmentMoments
from ..rl.logged import TransitionMoments, table_moments
from ..rl.transitions import TransitionTable
from .causal_state import REWARD

__all__ = ["SearchOptions"]


@dataclass(frozen=True)
class _Design:
    """Every column the searches read, ``Z = [state (d), actions (k), reward, next state (d)]``.

    ``moments``: the per-environment moments of Z, computed in one pass over any source
    ([`transition_moments`][icp_rl.rl.transition_moments]); every linear search, the
    linear fallback and the linear model-irrelevance check read sub-blocks of them.
    ``Z``, ``environment`` and ``codes``: the rows, kept only for what needs them (the
    nonlinear model, a callable or robust test, stability preselection), else None.
    Targets, candidates and covariates are column indices into Z."""

    moments: EnvironmentMoments
    labels: tuple
    names: tuple[str, ...]
    d: int
    k: int
    n: int
    Z: np.ndarray | None = None
    environment: np.ndarray | None = None
    codes: np.ndarray | None = None
    table: TransitionTable | None = None  # in-memory source of the moments (no copy)

    @classmethod
    def from_data(cls, data: TransitionMoments | TransitionTable) -> _Design:
        names = (data.state_names + data.action_names + (REWARD,)
                 + tuple(f"next {n}" for n in data.state_names))
        if isinstance(data, TransitionMoments):
            return cls(data.stats.moments, data.labels, names, data.state_dim,
                       data.action_dim, data.n, table=data.table)
        stats = table_moments(data).stats
        Z = np.column_stack([data.observations, data.actions, data.rewards,
                             data.next_observations])
        return cls(stats.moments, stats.labels, names, data.state_dim, data.action_dim,
                   len(data), Z, data.environment, data.environment_codes)

    @property
    def reward(self) -> int:
        return self.d + self.k

    def next_state(self, j: int) -> int:
        return self.d + self.k + 1 + j

    def rows(self, columns: Sequence[int], response: int):
        """``(Z[:, columns], Z[:, response], codes)`` from the in-memory table, built only
        when ICP must refit an ill-conditioned set by QR."""
        table = self.table
        d, k = self.d, self.k

        def column(c: int) -> np.ndarray:
            if c < d:
                return table.observations[:, c]
            if c < d + k:
                return table.actions[:, c - d]
            if c == d + k:
                return table.rewards
            return table.next_observations[:, c - d - k - 1]

        order = {label: i for i, label in enumerate(self.labels)}
        remap = np.array([order[label] for label in table.environment_labels])
        X = np.column_stack([column(c) for c in columns]) if columns else np.zeros((self.n, 0))
        return X, np.asarray(column(response), dtype=np.float64), \
            remap[table.environment_codes]

    def is_constant(self, column: int) -> bool:
        return not self.moments.pooled().comoment[column, column] > 0

    def constant_within_environments(self, column: int) -> bool:
        return all(not m.comoment[column, column] > 0 for m in self.moments.per_environment)


@dataclass(frozen=True)
class SearchOptions:
    """How the search of one target runs: everything but its level, which each call takes
    explicitly (``alpha=``), so that no level travels hidden in the options.

    ``method``: ``"icp"`` or ``"ias"`` (linear only); ``regressor``: None for linear ICP,
    else the regressor of nonlinear ICP; ``n_folds``, ``seed``, ``tolerance``: of the
    nonlinear cross-fits and prediction-gain tests (and of the nonlinear fallbacks)."""

    method: str = "icp"
    test: Any = "approximate"
    max_set_size: int | None = None
    progress: bool | None = None
    preselection: str | None = None
    max_preselected: int = 8
    regressor: Any = None
    n_folds: int = 2
    seed: int = 0
    tolerance: float = GAIN_TOLERANCE


def _target_search(design: _Design, target: int, candidates: Sequence[int],
                   covariates: Sequence[int], options: SearchOptions, *, alpha: float):
    """The search of column ``target`` at level ``alpha``: linear (ICP or IAS) without a
    regressor, else nonlinear ICP."""
    if options.regressor is None:
        return _linear_search(design, target, candidates, covariates, options, alpha=alpha)
    return _nonlinear_search(design, target, candidates, covariates, options, alpha=alpha)


def _linear_search(design: _Design, target: int, candidates: Sequence[int],
                   covariates: Sequence[int], options: SearchOptions, *, alpha: float):
    """Linear ICP of column ``target`` on ``candidates`` with ``covariates`` in every fit, at
    level ``alpha``, or with ``options.method="ias"`` Invariant Ancestry Search at overall
    level ``alpha`` on the same ICP p-values (IAS takes no preselection).

    The only place where linear MISA calls ICP: from the moments' sub-block, or (tests
    that need them) from the rows."""
    names = [design.names[c] for c in candidates]
    o = options
    if o.method == "ias" and design.Z is None:
        return ancestry_from_search(
            lambda **kw: icp_from_block(design.moments, design.labels, response=target,
                                        predictors=candidates, feature_names=names,
                                        covariates=covariates,
                                        response_name=design.names[target], test=o.test,
                                        progress=o.progress, **kw),
            len(candidates), o.max_set_size, alpha)
    if design.Z is None:
        return icp_from_block(design.moments, design.labels, response=target,
                              predictors=candidates, feature_names=names,
                              covariates=covariates, response_name=design.names[target],
                              rows=design.rows if design.table is not None else None,
                              alpha=alpha, test=o.test, max_set_size=o.max_set_size,
                              progress=o.progress, preselection=o.preselection,
                              max_preselected=o.max_preselected)
    X = pd.DataFrame(design.Z[:, list(candidates)], columns=names)
    cov = design.Z[:, list(covariates)] if covariates else None
    if o.method == "ias":
        return invariant_ancestry_search_from_arrays(
            X, design.Z[:, target], design.environment, covariates=cov, family="gaussian",
            alpha=alpha, test=o.test, max_set_size=o.max_set_size, progress=o.progress)
    return icp_from_arrays(X, design.Z[:, target], design.environment, covariates=cov,
                           family="gaussian", alpha=alpha, test=o.test,
                           max_set_size=o.max_set_size, progress=o.progress,
                           preselection=o.preselection, max_preselected=o.max_preselected)


def _ancestor_support(result: Any) -> dict[int, float]:
    """For each IAS ancestor, the largest p-value of a minimally invariant set holding it."""
    return {j: max(float(pv) for S, pv in zip(result.minimal_invariant_sets,
                                              result.minimal_pvalues) if j in S)
            for j in result.ancestors}


def _nonlinear_search(design: _Design, target: int, candidates: Sequence[int],
                      covariates: Sequence[int], options: SearchOptions, *, alpha: float):
    """Nonlinear ICP of column ``target`` on ``candidates`` with ``covariates`` in every fit,
    at level ``alpha``, with ``options.regressor``."""
    X = pd.DataFrame(design.Z[:, list(candidates)],
                     columns=[design.names[c] for c in candidates])
    cov = design.Z[:, list(covariates)] if covariates else None
    o = options
    # the "target_prediction" test holds out rows instead of cross-fitting: no n_folds
    folds = {} if o.test == "target_prediction" else {"n_folds": o.n_folds}
    return nonlinear_icp(X, design.Z[:, target], design.environment, covariates=cov,
                         alpha=alpha, test=o.test, regressor=o.regressor,
                         max_set_size=o.max_set_size, progress=o.progress,
                         preselection=o.preselection, max_preselected=o.max_preselected,
                         seed=o.seed, tolerance=o.tolerance, **folds)


def _significant_pvalues(design: _Design, target: int, candidates: Sequence[int],
                         covariates: Sequence[int], regressor: Any = None, n_folds: int = 2,
                         seed: int = 0, tolerance: float = GAIN_TOLERANCE) -> np.ndarray:
    """p-values of each candidate in the regression of ``target`` on candidates and
    covariates with environment-specific coefficients and noise variances (linear), or of
    its leave-one-out prediction gain given everything else and the environment
    (nonlinear, with a ``regressor``)."""
    if regressor is not None:
        folds = environment_folds(design.codes, n_folds, seed)
        cov = design.Z[:, list(covariates)] if covariates else None
        return relevance_pvalues(design.Z[:, list(candidates)], design.Z[:, target],
                                 design.codes, regressor, folds, seed, cov, tolerance)
    cols = list(candidates) + list(covariates) + [target]
    return environment_coefficient_pvalues(design.moments.select(np.asarray(cols)),
                                           range(len(candidates)))


def _forward_pvalues(design: _Design, target: int, kept: Sequence[int],
                     tested: Sequence[int], regressor: Any = None, n_folds: int = 2,
                     seed: int = 0, tolerance: float = GAIN_TOLERANCE) -> np.ndarray:
    """p-value of each column in ``tested``, one at a time, for predicting ``target`` beyond
    the columns ``kept``: the model-irrelevance check's own test restricted to one excluded
    variable. Linear: the pooled F-test with environment intercepts (one coefficient for
    every environment), from the moments. Nonlinear: the cross-fitted prediction-gain
    test given ``kept`` and the environment dummies, at the check's ``tolerance``."""
    kept, tested = list(kept), list(tested)
    if regressor is None:
        out = np.ones(len(tested))
        for i, j in enumerate(tested):
            m = design.moments.select(np.asarray(kept + [j, target]))
            out[i] = nested_f_test_from_moments(m, range(len(kept)), [len(kept)]).pvalue
        return out
    folds = environment_folds(design.codes, n_folds, seed)
    y = design.Z[:, target]
    A = np.column_stack([design.Z[:, kept], one_hot(design.codes)])
    loss_a = (y - out_of_fold_predictions(regressor, A, y, folds, seed)) ** 2
    return np.array([prediction_gain_pvalue(A, design.Z[:, [j]], y, regressor, folds, seed,
                                            tolerance, loss_without_b=loss_a)
                     for j in tested])


#: A nonlinear MISA search of more sets per target than this, with neither ``preselection``
#: nor ``max_set_size`` given, is refused before any fit (each set costs 2 * n_folds
#: regression fits: 2^10 sets of a 10-variable state take hours on 10^3-10^4 rows).
MAX_MISA_NONLINEAR_SETS = 2**8


def _check_nonlinear_budget(n_candidates: int, max_set_size: int | None,
                            preselection: str | None, max_preselected: int) -> None:
    """Refuse, before any fit, a nonlinear search the caller has not bounded whose
    per-target set count exceeds ``MAX_MISA_NONLINEAR_SETS``."""
    from ..causal.search.sets import count_subsets

    if preselection is not None or max_set_size is not None:
        return
    total = count_subsets(n_candidates, n_candidates)
    if total > MAX_MISA_NONLINEAR_SETS:
        k = max(1, min(max_preselected, MAX_MISA_NONLINEAR_SETS.bit_length() - 1))
        raise ValueError(
            f"the nonlinear search over {n_candidates} candidate state variables would test "
            f"{total:,} sets per target (more than {MAX_MISA_NONLINEAR_SETS}), each with "
            f"several regression fits; pass preselection='random_forest' (with e.g. "
            f"max_preselected={k}: 2^{k} sets per target) or max_set_size (e.g. "
            "max_set_size=2), or max_set_size=<number of candidates> to run the full search")
