"""``icp_rl.icp`` and ``icp_rl.invariant_ancestry_search``: the array functions of
[`icp_rl.causal`][icp_rl.causal], plus tables named by column.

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

from .causal.ancestry import invariant_ancestry_search as _rows_ias
from .causal.ancestry import invariant_ancestry_search_from_moments
from .causal.front import icp as _rows_icp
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
        "boosting"), ``max_preselected``, as in
        [`icp_rl.causal.icp`][icp_rl.causal.icp].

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

    The table counterpart of
    [`icp_rl.causal.invariant_ancestry_search`][icp_rl.causal.invariant_ancestry_search]:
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
    return _rows_icp(X, y, environments, **kwargs)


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
    if _table_call(X, y, environments, target, environment, "invariant_ancestry_search"):
        return ias_table(X, target=target, environment=environment, **kwargs)
    return _rows_ias(X, y, environments, **kwargs)


icp.__doc__ = (
    "Invariant causal prediction of ``y`` from the columns of ``X`` - or of a table's "
    "``target`` column.\n\n"
    "    ``icp_rl.icp(X, y, environments, ...)`` is\n"
    "    [`icp_rl.causal.icp`][icp_rl.causal.icp] (documented below). In "
    "addition,\n"
    "    ``icp_rl.icp(source, target='y', environment='env', predictors=None, "
    "covariates=None,\n    batch_rows=None, ...)`` accepts a Parquet file, "
    "directory or glob, a ``pyarrow.dataset.Dataset``,\n    a Dask DataFrame, "
    "a pandas DataFrame or a mapping ``{environment label: one of these}``,\n    read in "
    "one streamed pass (see\n"
    "    [`icp_table`][icp_rl._icp_front.icp_table]), and "
    "``icp_rl.icp(dask_X, dask_y, environments)``\n    takes Dask arrays chunked along the "
    "rows.\n" + (_rows_icp.__doc__ or "").split("\n", 1)[1])

invariant_ancestry_search.__doc__ = (
    "Invariant ancestry search: ancestors of ``y`` among the columns of ``X`` - or of a "
    "table's ``target`` column.\n\n"
    "    ``icp_rl.invariant_ancestry_search(X, y, environments, ...)`` is\n"
    "    [`icp_rl.causal.invariant_ancestry_search`][icp_rl.causal.ancestry."
    "invariant_ancestry_search]\n    (documented below). In addition,\n"
    "    ``icp_rl.invariant_ancestry_search(source, target='y', environment='env', "
    "predictors=None,\n    covariates=None, batch_rows=None, ...)`` accepts every table "
    "input of ``icp_rl.icp``\n    (see [`ias_table`][icp_rl._icp_front.ias_table]).\n"
    + (_rows_ias.__doc__ or "").split("\n", 1)[1])
