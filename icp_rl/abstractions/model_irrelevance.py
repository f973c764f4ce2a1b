"""Does a set of state columns form a model-irrelevance abstraction on the data?

``phi(x) = x[state_indices]`` is a model-irrelevance abstraction when the reward and the
next value of ``phi`` depend on ``x`` only through ``phi(x)`` (and the action). On logged
transitions this is a testable claim: for each target (the reward and each next
``phi`` variable), the pooled F-test of the excluded state variables given ``phi`` and the
actions, with environment intercepts
([`nested_f_test_from_moments`][icp_rl.causal.invariance.regression.nested_f_test_from_moments]);
the per-target p-values are combined by Bonferroni.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..causal._validation import check_alpha, check_int, check_regressor, encode_environments
from ..causal.invariance.nonlinear import (
    GAIN_TOLERANCE,
    environment_folds,
    one_hot,
    prediction_gain_pvalue,
)
from ..causal.invariance.regression import FTestResult, nested_f_test_from_moments
from ..causal.moments import EnvironmentMoments
from ..causal.results.base import ResultBase
from ..rl.layout import TransitionLayout
from ..rl.moments import TransitionMoments
from ..rl.transitions import TransitionTable
from .misa_data import irrelevance_data
from .misa_settings import default_nonlinear_regressor

__all__ = ["ModelIrrelevanceResult", "model_irrelevance_test"]

ACTION_MODES = ("covariate", "ignore")


@dataclass(frozen=True)
class ModelIrrelevanceResult(ResultBase):
    """Outcome of
    [`model_irrelevance_test`][icp_rl.model_irrelevance_test].

    Attributes
    ----------
    pvalue : float
        Bonferroni combination ``min(1, T min_t p_t)`` over the T targets.
    pvalues : mapping str -> float
        Per target: ``"reward"`` and ``"next <name>"`` for every kept state variable.
    tests : mapping str -> FTestResult
    state_names, excluded_names : tuple of str
    alpha : float
    rejected : bool
        ``pvalue <= alpha``: the excluded variables help predict some target, so the kept
        columns are not a model-irrelevance abstraction (under the linear model).
    notes : tuple of str
        What the test wants the reader to know (empty unless given).

    The result follows the contract of
    [`ResultBase`][icp_rl.causal.results.base.ResultBase]: ``to_frame`` has one row per
    target; no ``plot``.
    """

    pvalue: float
    pvalues: Mapping[str, float]
    tests: Mapping[str, FTestResult]
    state_names: tuple[str, ...]
    excluded_names: tuple[str, ...]
    alpha: float
    actions: str
    n_transitions: int
    model: str = "linear"
    notes: tuple[str, ...] = field(default=())

    @property
    def rejected(self) -> bool:
        return self.pvalue <= self.alpha

    def summary(self) -> str:
        """A readable account, one line per target."""
        verdict = ("REJECTED: the excluded variables predict a target beyond the state"
                   if self.rejected else "not rejected")
        kind = ("pooled F-tests with environment intercepts" if self.model == "linear" else
                f"cross-fitted prediction-gain tests, {self.model}")
        lines = [
            f"Model-irrelevance test ({kind})",
            f"  state: {', '.join(self.state_names) or '(none)'}   excluded: "
            f"{', '.join(self.excluded_names) or '(none)'}   actions: {self.actions}",
            f"  transitions: {self.n_transitions}   alpha: {self.alpha:g}",
            f"  combined p-value (Bonferroni over {len(self.pvalues)} targets): "
            f"{self.pvalue:.4g}   {verdict}",
        ]
        for target, pv in self.pvalues.items():
            t = self.tests.get(target)
            stat = f"F = {t.F:.4g} on ({t.df1}, {t.df2})   " if t is not None else ""
            lines.append(f"  {target:<20} {stat}p = {pv:.4g}")
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)

    def to_frame(self):
        """One row per target (``"reward"``, ``"next <name>"``), as a pandas DataFrame.

        Columns: ``pvalue`` (the target's test), ``F``, ``df1`` and ``df2`` (its F-test;
        missing, NaN and ``<NA>``, with a nonlinear model, whose prediction-gain tests have
        no F statistic). ``summary_frame()`` is the same table.

        Examples
        --------
        >>> import numpy as np
        >>> from icp_rl.rl import TransitionTable
        >>> rng = np.random.default_rng(0)
        >>> x = rng.normal(size=(400, 2))
        >>> t = TransitionTable(x, np.zeros((400, 0)), x[:, 0], x + rng.normal(size=(400, 2)),
        ...                     environment=np.repeat([0, 1], 200))
        >>> model_irrelevance_test(t, [0]).to_frame().index.tolist()
        ['reward', 'next x1']
        """
        import pandas as pd

        targets = list(self.pvalues)
        tests = [self.tests.get(t) for t in targets]
        return pd.DataFrame({
            "pvalue": [float(self.pvalues[t]) for t in targets],
            "F": [np.nan if t is None else float(t.F) for t in tests],
            "df1": pd.array([None if t is None else int(t.df1) for t in tests], dtype="Int64"),
            "df2": pd.array([None if t is None else int(t.df2) for t in tests], dtype="Int64"),
        }, index=pd.Index(targets, name="target"))

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dictionary."""
        return {
            "pvalue": self.pvalue,
            "rejected": self.rejected,
            "alpha": self.alpha,
            "actions": self.actions,
            "state_names": list(self.state_names),
            "excluded_names": list(self.excluded_names),
            "n_transitions": self.n_transitions,
            "model": self.model,
            "pvalues": dict(self.pvalues),
            "per_target": {k: {"F": t.F if np.isfinite(t.F) else "inf", "df1": t.df1,
                               "df2": t.df2, "pvalue": t.pvalue}
                           for k, t in self.tests.items()},
        }


def _state_columns(state_indices: Sequence[Any], names: Sequence[str]) -> list[int]:
    out = []
    for s in state_indices:
        if isinstance(s, str):
            if s not in names:
                raise ValueError(f"state_indices names {s!r}, which is not a state variable; "
                                 f"state variables are {list(names)}")
            out.append(list(names).index(s))
        elif isinstance(s, (int, np.integer)) and not isinstance(s, bool):
            if not 0 <= int(s) < len(names):
                raise ValueError(f"state_indices holds {s}, outside 0..{len(names) - 1}")
            out.append(int(s))
        else:
            raise TypeError(f"state_indices must hold ints or state names, got {s!r}")
    if len(set(out)) != len(out):
        raise ValueError(f"state_indices repeats a variable: {list(state_indices)}")
    return sorted(out)


def irrelevance_from_table(table: TransitionTable, columns: Sequence[int], alpha: float,
                           actions: str, regressor: object = None, *, n_folds: int = 2,
                           seed: int = 0, tolerance: float = GAIN_TOLERANCE
                           ) -> ModelIrrelevanceResult:
    """The test on an environment-tagged table (``columns``: sorted state indices).

    With a ``regressor``, each target's test is the cross-fitted prediction-gain test of
    the excluded variables given ``phi``, the actions and the environment dummies."""
    names = table.state_names
    d, k = table.state_dim, table.action_dim if actions == "covariate" else 0
    excluded = [j for j in range(d) if j not in set(columns)]
    regressors = np.column_stack([table.observations, table.actions[:, :k]])
    codes, labels = encode_environments(table.environment, len(table))
    K = len(labels)
    kept = list(columns) + list(range(d, d + k))
    targets = [("reward", table.rewards)] + [
        (f"next {names[j]}", table.next_observations[:, j]) for j in columns]
    tests: dict[str, FTestResult] = {}
    pvalues: dict[str, float] = {}
    if regressor is None:
        for label, y in targets:
            m = EnvironmentMoments.from_arrays(regressors, y, codes, K)
            tests[label] = nested_f_test_from_moments(m, kept, excluded)
        pvalues = {k_: t.pvalue for k_, t in tests.items()}
    else:
        folds = environment_folds(codes, n_folds, seed)
        A = np.column_stack([regressors[:, kept], one_hot(codes)])
        B = regressors[:, excluded]
        for label, y in targets:
            pvalues[label] = 1.0 if not excluded else prediction_gain_pvalue(
                A, B, y, regressor, folds, seed, tolerance)
    combined = float(min(1.0, len(pvalues) * min(pvalues.values())))
    return ModelIrrelevanceResult(
        pvalue=combined, pvalues=pvalues, tests=tests,
        state_names=tuple(names[j] for j in columns),
        excluded_names=tuple(names[j] for j in excluded), alpha=alpha, actions=actions,
        n_transitions=len(table),
        model="linear" if regressor is None else type(regressor).__name__)


def irrelevance_from_moments(moments: EnvironmentMoments, names: Sequence[str],
                             action_dim: int, columns: Sequence[int], alpha: float,
                             actions: str, n: int) -> ModelIrrelevanceResult:
    """The linear test from the per-environment moments of ``[state, actions, reward,
    next state]`` (the columns of [`TransitionMoments`][icp_rl.rl.TransitionMoments]):
    the same F-tests as [`irrelevance_from_table`][icp_rl.abstractions.model_irrelevance.
    irrelevance_from_table] without the rows."""
    d = len(names)
    k = action_dim if actions == "covariate" else 0
    excluded = [j for j in range(d) if j not in set(columns)]
    regressors = list(range(d)) + list(range(d, d + k))
    kept = list(columns) + list(range(d, d + k))
    reward = d + action_dim
    targets = [("reward", reward)] + [(f"next {names[j]}", reward + 1 + j) for j in columns]
    tests: dict[str, FTestResult] = {}
    for label, col in targets:
        m = moments.select(np.asarray(regressors + [col]))
        tests[label] = nested_f_test_from_moments(m, kept, excluded)
    pvalues = {k_: t.pvalue for k_, t in tests.items()}
    combined = float(min(1.0, len(pvalues) * min(pvalues.values())))
    return ModelIrrelevanceResult(
        pvalue=combined, pvalues=pvalues, tests=tests,
        state_names=tuple(names[j] for j in columns),
        excluded_names=tuple(names[j] for j in excluded), alpha=alpha, actions=actions,
        n_transitions=int(n), model="linear")


def model_irrelevance_test(buffer: Any, state_indices: Sequence[Any], *,
                           environments: Any = None, alpha: float = 0.05,
                           actions: str = "covariate", model: Any = "linear",
                           n_folds: int = 2, seed: int = 0,
                           tolerance: float = GAIN_TOLERANCE,
                           layout: TransitionLayout | None = None) -> ModelIrrelevanceResult:
    """Test whether ``phi(x) = x[state_indices]`` predicts the reward and the next ``phi``
    as well as the whole state does.

    For the reward and for the next value of every kept variable, the pooled F-test (one
    intercept per environment) of the excluded state variables given ``phi`` and the
    actions; the combined p-value is ``min(1, T min_t p_t)`` over the T targets. A small
    p-value says the excluded variables carry information about some target, so ``phi``
    is not a model-irrelevance abstraction; a large one says the data show no such
    evidence (under the linear model: a nonlinear dependence may go unseen).

    Parameters
    ----------
    buffer : TransitionTable, mapping, sequence, a single source, or a table source
        The inputs of
        [`select_causal_state`][icp_rl.select_causal_state], read
        the same way ([`icp_rl.io.open_source`][icp_rl.io.open_source]): replay
        buffers and their mappings or lists
        ([`as_environment_table`][icp_rl.abstractions.as_environment_table]),
        tables in the transition layout (a DataFrame, Parquet files, a pyarrow Dataset, a
        Dask DataFrame, a mapping ``{environment label: table}``: the linear test runs
        from their moments, in one pass), or precomputed
        [`TransitionMoments`][icp_rl.rl.TransitionMoments]. A nonlinear model
        needs the rows: Parquet and Dask sources are refused for it.
    state_indices : sequence of int or str
        The kept state variables (indices or names).
    environments : array-like, optional
        One environment label per transition, for a single source.
    alpha : float, default 0.05
        Level of the combined test (``rejected`` is ``pvalue <= alpha``).
    actions : {"covariate", "ignore"}, default "covariate"
        Whether the actions enter every regression.
    model : {"linear", "nonlinear"} or scikit-learn regressor, default "linear"
        ``"linear"``: the F-tests above. Otherwise, per target, the cross-fitted
        prediction-gain test
        ([`prediction_gain_pvalue`][icp_rl.causal.invariance.nonlinear.prediction_gain_pvalue])
        of the excluded variables given ``phi``, the actions and the environment dummies,
        with the regressor (``"nonlinear"``: the default of ``select_causal_state``).
    n_folds, seed, tolerance
        Of the nonlinear test.
    layout : TransitionLayout, optional
        The column names of table sources (``obs_<name>``, ``reward``, the environment
        column, ...), as in ``select_causal_state``.

    Returns
    -------
    ModelIrrelevanceResult

    Examples
    --------
    >>> import numpy as np
    >>> import icp_rl
    >>> from icp_rl.rl import TransitionTable
    >>> rng = np.random.default_rng(0)
    >>> tables = []
    >>> for e in range(2):
    ...     x = rng.normal(size=(500, 3))
    ...     nxt = np.column_stack([x[:, 0] + rng.normal(size=500),
    ...                            x[:, 0] + x[:, 2] + rng.normal(size=500),
    ...                            rng.normal(size=500)])
    ...     tables.append(TransitionTable(x, np.zeros((500, 0)), x[:, 0] + 0.1 *
    ...                                   rng.normal(size=500), nxt, environment=e))
    >>> icp_rl.model_irrelevance_test(tables, [0]).rejected        # r and x1' need x1 only
    False
    >>> icp_rl.model_irrelevance_test(tables, [0, 1]).rejected     # x2' needs x3 too
    True
    """
    alpha = check_alpha(alpha)
    if actions not in ACTION_MODES:
        raise ValueError(f"actions must be one of {list(ACTION_MODES)}, got {actions!r}")
    linear = isinstance(model, str) and model == "linear"
    data = irrelevance_data(buffer, environments, not linear, layout=layout)
    if isinstance(state_indices, (str, bytes)) or not isinstance(state_indices, Sequence):
        raise TypeError("state_indices must be a sequence of state indices or names, got "
                        f"{type(state_indices).__name__}")
    columns = _state_columns(state_indices, data.state_names)
    regressor = None
    if isinstance(model, str):
        if model not in ("linear", "nonlinear"):
            raise ValueError(f"model must be 'linear', 'nonlinear' or a scikit-learn "
                             f"regressor, got {model!r}")
        if model == "nonlinear":
            regressor = default_nonlinear_regressor(seed)
    else:
        regressor = check_regressor(model, seed)
    if isinstance(data, TransitionMoments):  # a table source, streamed: the linear test
        return irrelevance_from_moments(data.stats.moments, data.state_names,
                                        data.action_dim, columns, alpha, actions, data.n)
    return irrelevance_from_table(data, columns, alpha, actions, regressor,
                                  n_folds=check_int(n_folds, "n_folds", 2),
                                  seed=check_int(seed, "seed", 0), tolerance=tolerance)
