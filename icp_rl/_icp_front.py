"""``icp_rl.icp`` and ``icp_rl.invariant_ancestry_search``: the array functions of
[`icp_rl.causal`][icp_rl.causal]
([`icp_from_arrays`][icp_rl.causal.icp_from_arrays],
[`invariant_ancestry_search_from_arrays`][icp_rl.causal.invariant_ancestry_search_from_arrays]),
plus tables named by column. They live above ``icp_rl.causal`` because the table sources
are ``icp_rl.io``'s, which ``icp_rl.causal`` may not import.

A Parquet file / directory / glob (Hive ``key=value`` directories included), a
``pyarrow.dataset.Dataset``, a Dask DataFrame, a pandas DataFrame or a mapping
``{environment label: one of these}`` with ``target=`` and ``environment=`` column names
is opened by [`icp_rl.io.open_source`][icp_rl.io.open_source], reduced in one
streamed pass to per-environment moments and tested from those
([`icp_table`][icp_rl._icp_front.icp_table], [`ias_table`][icp_rl._icp_front.ias_table]);
for ``icp``, Dask arrays ``X, y`` with an environment array likewise (per block, merged by
a tree reduction).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from .causal.ancestry import (
    invariant_ancestry_search_from_arrays,
    invariant_ancestry_search_from_moments,
)
from .causal.front import icp_from_arrays
from .causal.results.ancestry import IASResult
from .causal.results.icp import ICPResult
from .io.dask_moments import is_dask_collection
from .io.kinds import open_source, source_kinds

__all__ = ["icp", "icp_table", "invariant_ancestry_search", "ias_table"]

_MOMENT_OPTIONS = ("alpha", "test", "max_set_size", "gof", "stop_if_empty", "progress",
                   "candidates", "preselection", "max_preselected")
_IAS_OPTIONS = ("alpha", "test", "max_set_size", "alpha0", "max_minimal_sets", "progress")
#: Kinds that take the table path of ``icp`` even without ``target=`` (which they need).
_TABLE_KINDS = ("parquet", "dataset", "dask")


def icp_table(source: Any, *, target: str, environment: str,
              predictors: Sequence[str] | None = None,
              covariates: Sequence[str] | None = None, batch_rows: int | None = None,
              family: str = "auto", **options: Any) -> ICPResult:
    """Linear ICP of column ``target`` on ``predictors`` of a table source, in one pass.

    Parameters
    ----------
    source : DataFrame, Parquet path / directory / glob, pyarrow Dataset, Dask DataFrame
        Or a mapping ``{environment label: one of these}``: anything
        [`icp_rl.io.open_source`][icp_rl.io.open_source] opens. Hive partition
        columns (``env=g8/part.parquet``, a Dataset opened with ``partitioning="hive"``)
        are columns; a mapping's keys are the environment column.
    target, environment : str
        The response column and the column of environment labels (of a mapping: the name
        its keys take).
    predictors : sequence of str, optional
        Default: every other column (all must then be numeric) but partition columns,
        which are used only when named.
    covariates : sequence of str, optional
        Columns in every regression, never selected.
    batch_rows : int, optional
        Rows per record batch (bounds memory for Parquet).
    family : {"auto", "gaussian"}
        Table sources are fitted by the linear model (binary targets need the rows: load
        them and call
        [`icp_rl.causal.classification_icp`][icp_rl.causal.classification_icp]).
    **options
        ``alpha``, ``test`` ("approximate" or "exact"), ``max_set_size``, ``gof``,
        ``stop_if_empty``, ``progress``, ``candidates``, ``preselection`` ("lasso" or
        "boosting"), ``max_preselected``, as in [`icp_rl.icp`][icp_rl.icp].

    Examples
    --------
    >>> import numpy as np, pandas as pd
    >>> import icp_rl
    >>> rng = np.random.default_rng(1)
    >>> env = np.repeat([0, 1, 2], 300)
    >>> x1 = rng.normal(size=900) + env
    >>> y = 2.0 * x1 + rng.normal(size=900)
    >>> df = pd.DataFrame({"x1": x1, "x2": y + rng.normal(size=900) + 2 * (env == 2),
    ...                    "y": y, "env": env})
    >>> icp_rl.icp(df, target="y", environment="env").causal_names
    ('x1',)
    """
    from .causal.engines.block import icp_from_block

    src, predictors, covariates, stats = _table_moments(
        source, target, environment, predictors, covariates, batch_rows, family, options,
        _MOMENT_OPTIONS)
    p, c = len(predictors), len(covariates)
    result = icp_from_block(stats.moments, stats.labels, response=p + c,
                            predictors=range(p), feature_names=predictors,
                            covariates=range(p, p + c), response_name=target, **options)
    return _read_from(result, src, stats)


def ias_table(source: Any, *, target: str, environment: str,
              predictors: Sequence[str] | None = None,
              covariates: Sequence[str] | None = None, batch_rows: int | None = None,
              family: str = "auto", **options: Any) -> IASResult:
    """Invariant ancestry search of column ``target`` among ``predictors`` of a table
    source, in one pass.

    The table path of [`icp_rl.invariant_ancestry_search`][icp_rl.invariant_ancestry_search]
    (on arrays:
    [`invariant_ancestry_search_from_arrays`][icp_rl.causal.invariant_ancestry_search_from_arrays]):
    ``source``, ``target``, ``environment``, ``predictors``, ``covariates``, ``batch_rows``
    and ``family`` as in [`icp_table`][icp_rl._icp_front.icp_table] (the source is
    opened by [`icp_rl.io.open_source`][icp_rl.io.open_source] and reduced to
    per-environment moments), the search by
    [`invariant_ancestry_search_from_moments`][icp_rl.causal.invariant_ancestry_search_from_moments].

    Parameters
    ----------
    **options
        ``alpha``, ``test`` ("approximate" or "exact"), ``max_set_size``, ``alpha0``,
        ``max_minimal_sets``, ``progress``.

    Examples
    --------
    >>> import numpy as np, pandas as pd
    >>> import icp_rl
    >>> rng = np.random.default_rng(0)
    >>> env = np.repeat([0, 1, 2], 400)
    >>> x1 = rng.normal(size=1200) + 1.5 * env
    >>> x2 = x1 + rng.normal(size=1200)
    >>> y = x2 + rng.normal(size=1200)
    >>> df = pd.DataFrame({"x1": x1, "x2": x2, "x3": y + rng.normal(size=1200), "y": y,
    ...                    "env": env})
    >>> icp_rl.invariant_ancestry_search(df, target="y", environment="env").ancestor_names
    ('x1', 'x2')
    """
    src, predictors, covariates, stats = _table_moments(
        source, target, environment, predictors, covariates, batch_rows, family, options,
        _IAS_OPTIONS)
    result = invariant_ancestry_search_from_moments(stats.moments, predictors, stats.labels,
                                                    n_covariates=len(covariates), **options)
    return _read_from(result, src, stats)


def _table_moments(source: Any, target: str, environment: str,
                   predictors: Sequence[str] | None, covariates: Sequence[str] | None,
                   batch_rows: int | None, family: str, options: dict, allowed: tuple):
    """The source opened, its columns checked and their moments, for a table front."""
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise TypeError(f"option(s) {unknown} are not available for table sources; "
                        f"available: {list(allowed)}")
    if family not in ("auto", "gaussian"):
        raise ValueError("table sources are fitted by the linear model (family 'auto' or "
                         f"'gaussian'), got family={family!r}; load the rows for a binary "
                         "target")
    if not isinstance(target, str) or not isinstance(environment, str):
        raise TypeError("target= and environment= must be column names (str) for a table "
                        "source")
    src = open_source(source, environment=environment)
    predictors, covariates = _table_columns(src, target, environment, predictors, covariates)
    stats = src.moments(predictors + covariates + [target], environment=environment,
                        batch_rows=batch_rows)
    return src, predictors, covariates, stats


def _read_from(result: Any, src: Any, stats: Any) -> Any:
    """The result with the note of where and how its rows were read."""
    read = ", ".join(f"{k} {v}" for k, v in stats.accounting.items())
    return dataclasses.replace(result, notes=result.notes + (
        f"read from {src.describe()}: {read}",))


def _table_columns(src: Any, target: str, environment: str,
                   predictors: Sequence[str] | None, covariates: Sequence[str] | None
                   ) -> tuple[list[str], list[str]]:
    """The predictor and covariate columns, checked against the source's columns."""
    where = src.describe()
    names = list(src.column_names)
    for arg, col in (("target", target), ("environment", environment)):
        if col not in names:
            raise ValueError(f"{where} has no {arg} column {col!r}; its columns are "
                             f"{names[:30]}")
    covariates = list(covariates or [])
    if predictors is None:
        predictors = [c for c in names if c not in (target, environment, *covariates)
                      and c not in src.partition_columns]
    predictors = list(predictors)
    for arg, cols in (("predictors", predictors), ("covariates", covariates)):
        missing = [c for c in cols if c not in names]
        if missing:
            raise ValueError(f"{where} has no {arg} column(s) {missing}; its columns are "
                             f"{names[:30]}")
    if not predictors:
        raise ValueError("no predictor columns: pass predictors=[...]")
    return predictors, covariates


def icp(X: Any = None, y: Any = None, environments: Any = None, *,
        target: str | None = None, environment: str | None = None, **kwargs: Any
        ) -> ICPResult:
    """Invariant causal prediction of ``y`` from the columns of ``X``, or of a table's
    ``target`` column from its other columns.

    Every subset S of the predictors (up to ``max_set_size`` members, the empty set
    included) is tested for invariance of the model of y on X_S across the environments;
    the estimated causal set is the intersection of the accepted sets. Under the ICP
    assumptions it is contained in the true causal parents with probability at least
    ``1 - alpha``.

    Three forms of input:

    - arrays, ``icp(X, y, environments, ...)``: numpy arrays or pandas objects in memory,
      run by [`icp_rl.causal.icp_from_arrays`][icp_rl.causal.icp_from_arrays] with every
      option below (a binary ``y`` goes to logistic ICP,
      [`icp_rl.causal.classification_icp`][icp_rl.causal.classification_icp]);
    - a table source, ``icp(source, target="y", environment="env", ...)``: a Parquet
      file, directory or glob (Hive ``key=value`` directories included), a
      ``pyarrow.dataset.Dataset``, a Dask DataFrame, a pandas DataFrame or a mapping
      ``{environment label: one of these}``, opened by
      [`icp_rl.io.open_source`][icp_rl.io.open_source], reduced in one streamed pass to
      per-environment moments and tested from those by the linear model
      ([`icp_table`][icp_rl._icp_front.icp_table]);
    - Dask arrays, ``icp(dask_X, dask_y, environments)``, chunked along the rows: moments
      per block, merged by a tree reduction, tested by the linear model.

    Parameters
    ----------
    X : array-like or DataFrame of shape (n, p), or a table source
        Array form: the numeric predictors (DataFrame column names become feature names,
        else ``X1..Xp``). Table form: the source. A Parquet path, a pyarrow Dataset or a
        Dask DataFrame always takes the table form; a pandas DataFrame or a mapping takes
        it when ``target=`` and ``environment=`` are given.
    y : array-like of shape (n,), optional
        Array form: the numeric response. Not given with a table source.
    environments : array-like of shape (n,), optional
        Array form: one hashable label per row (ints, strings, categorical); at least 2
        environments with at least 3 rows each, ordered by first appearance. Not given
        with a table source.
    target : str, optional
        Table form: the response column.
    environment : str, optional
        Table form: the column of environment labels (of a mapping: the name its keys
        take).
    **kwargs
        The options below. A table source takes ``predictors``, ``covariates`` (as column
        names), ``batch_rows``, ``family`` ("auto" or "gaussian") and the moment options
        ``alpha``, ``test`` ("approximate" or "exact"), ``max_set_size``, ``gof``,
        ``stop_if_empty``, ``progress``, ``candidates``, ``preselection`` ("lasso" or
        "boosting") and ``max_preselected``; Dask arrays take ``feature_names`` and the
        same moment options; arrays take every option but ``predictors`` and
        ``batch_rows``.

    Other Parameters
    ----------------
    alpha : float, default 0.05
        Level of the invariance tests and of the confidence intervals.
    test : {"approximate", "normal", "exact", "robust"} or callable, default "approximate"
        ``"approximate"`` (alias ``"normal"``): pooled OLS residuals of each environment
        against the rest, Welch t-test of the means and F-test of the variances.
        ``"exact"``: Chow's prediction test of each environment against the fit on the
        others. ``"robust"`` (arrays only): the Welch t-test of the means and the
        Brown-Forsythe test of the spreads, for heavy-tailed or skewed noise. A callable
        ``f(residuals_in, residuals_out) -> p`` (arrays only) is applied per environment.
        Binary targets take ``"approximate"`` or ``"bootstrap"``.
    max_set_size : int, optional
        Largest set size to test (default: all sizes).
    gof : float, optional
        The model is rejected when the best set's p-value is <= ``gof``; default
        ``max(0.01, alpha)``.
    stop_if_empty : bool, default False
        Search only for the estimate: skip supersets of the current intersection of the
        accepted sets and stop as soon as it is empty. The estimate is exact; set
        p-values, per-variable p-values and intervals are then partial
        (``result.complete`` is False).
    progress : bool, optional
        Show a progress bar (tqdm, on stderr): True always, False never, None only for
        large searches.
    covariates : array-like of shape (n, c), or sequence of str, optional
        Columns included in every regression but never selected (for example the actions
        of a transition): an array (array form) or column names (table form).
    candidates : sequence of names or 0-based indices, optional
        Restrict the search to these columns (the others get p-value 1).
    preselection : {None, "lasso", "stability", "boosting"}, default None
        When there are more than ``max_preselected`` candidates, choose that many first
        (see [`icp_rl.causal.preselection`][icp_rl.causal.preselection]), then test every
        subset of them up to ``max_set_size``. ``"stability"`` needs the rows (arrays
        only).
    max_preselected : int, default 8
        How many candidates a preselection keeps.
    seed : int, default 0
        Arrays only: seed of the stability preselection and of the bootstrap test of
        binary targets; a numpy Generator or None also serve.
    family : {"auto", "gaussian", "binomial"}, default "auto"
        ``"auto"``: a ``y`` with exactly two distinct values is a binary target (logistic
        ICP, arrays only); otherwise linear regression. Table sources take "auto" or
        "gaussian" and are fitted by the linear model.
    feature_names : sequence of str, optional
        Arrays and Dask arrays: names of the columns of ``X`` (default ``X1..Xp``; a
        DataFrame's column names are its feature names).
    predictors : sequence of str, optional
        Table form: the predictor columns. Default: every other column (all must then be
        numeric) but partition columns, which are used only when named.
    batch_rows : int, optional
        Table form: rows per record batch (bounds memory for Parquet).

    Returns
    -------
    ICPResult
        The estimate, the accepted sets, per-variable p-values and confidence intervals.
        A table source's result notes where and how its rows were read.

    Raises
    ------
    TypeError
        A table source given ``y`` or ``environments`` arrays, or without both
        ``target=`` and ``environment=`` column names (or with names that are not str);
        an option that a table source or Dask arrays do not take; an option of the wrong
        type.
    ValueError
        An option out of range or unknown (``alpha``, ``test``, ``max_set_size``,
        ``family``, ...); input that cannot be tested (fewer than 2 environments or 3 rows
        in one, lengths that differ, non-numeric or non-finite values); a column missing
        from a table source; a ``family`` other than "auto" or "gaussian" for a table.

    Examples
    --------
    On arrays:

    >>> import numpy as np, pandas as pd
    >>> import icp_rl
    >>> rng = np.random.default_rng(1)
    >>> env = np.repeat([0, 1, 2], 300)
    >>> x1 = rng.normal(size=900) + env            # intervened on
    >>> y = 2.0 * x1 + rng.normal(size=900)
    >>> x2 = y + rng.normal(size=900) + 2 * (env == 2)
    >>> icp_rl.icp(np.column_stack([x1, x2]), y, env).causal_names
    ('X1',)

    On a table, by column name:

    >>> df = pd.DataFrame({"x1": x1, "x2": x2, "y": y, "env": env})
    >>> icp_rl.icp(df, target="y", environment="env").causal_names
    ('x1',)
    """
    if _table_call(X, y, environments, target, environment, "icp"):
        return icp_table(X, target=target, environment=environment, **kwargs)
    if is_dask_collection(X) or is_dask_collection(y):
        from .causal.engines.block import icp_from_block
        from .io.dask_moments import dask_array_moments

        names = kwargs.pop("feature_names", None)
        options = {k: kwargs.pop(k) for k in list(kwargs) if k in _MOMENT_OPTIONS}
        if kwargs:
            raise TypeError(f"option(s) {sorted(kwargs)} are not available for Dask arrays")
        stats = dask_array_moments(X, y, environments)
        p = len(stats.columns) - 1
        names = list(names) if names is not None else list(stats.columns[:-1])
        return icp_from_block(stats.moments, stats.labels, response=p, predictors=range(p),
                              feature_names=names, **options)
    return icp_from_arrays(X, y, environments, **kwargs)


def _table_call(X: Any, y: Any, environments: Any, target: Any, environment: Any,
                name: str) -> bool:
    """Whether a front takes the table path (column names, or a table source as X: the
    kinds of ``_TABLE_KINDS``, asked in the order of ``icp_rl.io.source_kinds()``)."""
    if target is None and environment is None:
        for kind in source_kinds():
            if kind.name in _TABLE_KINDS and kind.predicate(X):
                break
        else:
            return False
    if y is not None or environments is not None:
        raise TypeError(f"a table source takes column names: {name}(source, target='y', "
                        "environment='env'), not y or environments arrays")
    if target is None or environment is None:
        raise TypeError("a table source needs target= and environment= column names")
    return True


def invariant_ancestry_search(X: Any = None, y: Any = None, environments: Any = None, *,
                              target: str | None = None, environment: str | None = None,
                              **kwargs: Any) -> IASResult:
    """Invariant ancestry search: ancestors of ``y`` among the columns of ``X``, or of a
    table's ``target`` column among its other columns.

    Every set S of at most ``m = max_set_size`` predictors is tested for invariance with
    the tests of [`icp_rl.icp`][icp_rl.icp]; the estimate is the union of the
    *minimally invariant* sets: sets accepted (p-value > the per-set level) none of whose
    strict subsets is accepted (Mogensen, Thams & Peters, "Invariant Ancestry Search",
    ICML 2022, arXiv:2202.00913). The non-empty sets are tested at ``alpha / C(m)`` (a
    Bonferroni bound on the number of minimally invariant sets, or
    ``alpha / max_minimal_sets``), the empty set first at ``alpha0``; if it is not
    rejected the output is empty. The output is a subset of the ancestors of ``y`` with
    asymptotic probability at least ``1 - alpha``; see
    [`invariant_ancestry_search_from_arrays`][icp_rl.causal.invariant_ancestry_search_from_arrays]
    for the guarantee and its finite-sample limits.

    Two forms of input:

    - arrays, ``invariant_ancestry_search(X, y, environments, ...)``: numpy arrays or
      pandas objects in memory, run by
      [`invariant_ancestry_search_from_arrays`][icp_rl.causal.invariant_ancestry_search_from_arrays]
      with every option below;
    - a table source, ``invariant_ancestry_search(source, target="y", environment="env",
      ...)``: every table source of [`icp_rl.icp`][icp_rl.icp] (Parquet, pyarrow
      Dataset, Dask DataFrame, pandas DataFrame, a mapping of these), reduced in one
      streamed pass to per-environment moments and searched by the linear model
      ([`ias_table`][icp_rl._icp_front.ias_table]).

    Parameters
    ----------
    X : array-like or DataFrame of shape (n, p), or a table source
        Array form: the numeric predictors (DataFrame column names become feature names,
        else ``X1..Xp``). Table form: the source, as in [`icp_rl.icp`][icp_rl.icp].
    y : array-like of shape (n,), optional
        Array form: the response. Not given with a table source.
    environments : array-like of shape (n,), optional
        Array form: one hashable label per row; any number (>= 2) of environments. Not
        given with a table source.
    target : str, optional
        Table form: the response column.
    environment : str, optional
        Table form: the column of environment labels (of a mapping: the name its keys
        take).
    **kwargs
        The options below. A table source takes ``predictors``, ``covariates`` (as column
        names), ``batch_rows``, ``family`` ("auto" or "gaussian"), ``alpha``, ``test``
        ("approximate" or "exact"), ``max_set_size``, ``alpha0``, ``max_minimal_sets``
        and ``progress``; arrays take every option but ``predictors`` and
        ``batch_rows``.

    Other Parameters
    ----------------
    alpha : float, default 0.05
        Level of the guarantee.
    test : {"approximate", "exact", "robust"} or callable, default "approximate"
        As in [`icp_rl.icp`][icp_rl.icp] (``"robust"`` and callables on arrays only).
    max_set_size : int, optional
        Largest set size to test (default: all sizes). This is ``m`` (IAS_m when it is
        less than p).
    alpha0 : float, optional
        Level of the empty set's test, at most ``alpha``; default ``alpha / C(m)``.
    max_minimal_sets : int, optional
        A known upper bound on the number of minimally invariant sets; the per-set level
        is then ``alpha / max_minimal_sets``. Default ``C(m)`` (always valid).
    covariates : array-like of shape (n, c), or sequence of str, optional
        Columns in every regression, never selected: an array (array form) or column
        names (table form).
    candidates : sequence of names or indices, optional
        Arrays only: search only these columns (p = their number in ``C(m)``).
    progress : bool, optional
        Show a progress bar (tqdm, on stderr): True always, False never, None only for
        large searches.
    seed : int, default 0
        Arrays only: as in [`icp_rl.icp`][icp_rl.icp] (a numpy Generator or None also
        serve).
    family : {"auto", "gaussian", "binomial"}, default "auto"
        As in [`icp_rl.icp`][icp_rl.icp]; table sources take "auto" or "gaussian".
    predictors : sequence of str, optional
        Table form: the predictor columns. Default: every other column (all must then be
        numeric) but partition columns, which are used only when named.
    batch_rows : int, optional
        Table form: rows per record batch (bounds memory for Parquet).

    Returns
    -------
    IASResult
        The ancestors, the minimally invariant sets, the levels and, as
        ``result.icp_result``, ICP at the per-set level on the same p-values. A table
        source's result notes where and how its rows were read.

    Raises
    ------
    TypeError
        A table source given ``y`` or ``environments`` arrays, or without both
        ``target=`` and ``environment=`` column names (or with names that are not str);
        an option that a table source does not take; an option of the wrong type (for
        example a non-integer ``max_minimal_sets``).
    ValueError
        An option out of range or unknown (``alpha``, ``alpha0`` above ``alpha``,
        ``max_minimal_sets`` below 1 or above the number of sets searched, ``test``,
        ...); input that cannot be tested; a column missing from a table source; a
        ``family`` other than "auto" or "gaussian" for a table.

    Examples
    --------
    On arrays:

    >>> import numpy as np, pandas as pd
    >>> import icp_rl
    >>> rng = np.random.default_rng(0)
    >>> env = np.repeat([0, 1, 2], 400)
    >>> x1 = rng.normal(size=1200) + 1.5 * env      # intervened on; an ancestor of y
    >>> x2 = x1 + rng.normal(size=1200)             # the parent of y
    >>> y = x2 + rng.normal(size=1200)
    >>> x3 = y + rng.normal(size=1200)              # a child of y
    >>> result = icp_rl.invariant_ancestry_search(np.column_stack([x1, x2, x3]), y, env)
    >>> result.ancestor_names, result.icp_result.causal_names
    (('X1', 'X2'), ())

    On a table, by column name:

    >>> df = pd.DataFrame({"x1": x1, "x2": x2, "x3": x3, "y": y, "env": env})
    >>> icp_rl.invariant_ancestry_search(df, target="y", environment="env").ancestor_names
    ('x1', 'x2')
    """
    if _table_call(X, y, environments, target, environment, "invariant_ancestry_search"):
        return ias_table(X, target=target, environment=environment, **kwargs)
    return invariant_ancestry_search_from_arrays(X, y, environments, **kwargs)

