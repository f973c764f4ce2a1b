"""``icp_rl.icp``: [`icp_rl.causal.icp`][icp_rl.causal.glm_icp.front.icp] on arrays, plus tables
named by column.

A Parquet file / directory / glob, a ``pyarrow.dataset.Dataset``, a Dask DataFrame or a
pandas DataFrame with ``target=`` and ``environment=`` column names is reduced in one
streamed pass to per-environment moments and tested from those; Dask arrays ``X, y``
with an environment array likewise (per block, merged by a tree reduction).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from .causal.glm_icp import icp as _rows_icp
from .causal.result import ICPResult
from .io.dask_moments import is_dask_collection
from .io.parquet import is_parquet_source

__all__ = ["icp", "icp_table"]

_MOMENT_OPTIONS = ("alpha", "test", "max_set_size", "gof", "stop_if_empty", "progress",
                   "candidates", "preselection", "max_preselected")


def icp_table(source: Any, *, target: str, environment: str,
              predictors: Sequence[str] | None = None,
              covariates: Sequence[str] | None = None, batch_rows: int | None = None,
              family: str = "auto", **options: Any) -> ICPResult:
    """Linear ICP of column ``target`` on ``predictors`` of a table source, in one pass.

    Parameters
    ----------
    source : DataFrame, Parquet path / directory / glob, pyarrow Dataset or Dask DataFrame
    target, environment : str
        The response column and the column of environment labels.
    predictors : sequence of str, optional
        Default: every other column (all must then be numeric).
    covariates : sequence of str, optional
        Columns in every regression, never selected.
    batch_rows : int, optional
        Rows per record batch (bounds memory for Parquet).
    family : {"auto", "gaussian"}
        Table sources are fitted by the linear model (binary targets need the rows: load
        them and call
        [`icp_rl.causal.classification_icp`][icp_rl.causal.glm_icp.logistic.classification_icp]).
    **options
        ``alpha``, ``test`` ("approximate" or "exact"), ``max_set_size``, ``gof``,
        ``stop_if_empty``, ``progress``, ``candidates``, ``preselection`` ("lasso" or
        "boosting"), ``max_preselected``, as in
        [`icp_rl.causal.icp`][icp_rl.causal.glm_icp.front.icp].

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
    from .causal.glm_icp.block import icp_from_block
    from .io.sources import column_names, describe_source, open_source, source_moments

    unknown = sorted(set(options) - set(_MOMENT_OPTIONS))
    if unknown:
        raise TypeError(f"option(s) {unknown} are not available for table sources; "
                        f"available: {list(_MOMENT_OPTIONS)}")
    if family not in ("auto", "gaussian"):
        raise ValueError("table sources are fitted by the linear model (family 'auto' or "
                         f"'gaussian'), got family={family!r}; load the rows for a binary "
                         "target")
    if not isinstance(target, str) or not isinstance(environment, str):
        raise TypeError("target= and environment= must be column names (str) for a table "
                        "source")
    src = open_source(source)
    where = describe_source(src)
    names = list(column_names(src))
    for arg, col in (("target", target), ("environment", environment)):
        if col not in names:
            raise ValueError(f"{where} has no {arg} column {col!r}; its columns are "
                             f"{names[:30]}")
    covariates = list(covariates or [])
    if predictors is None:
        predictors = [c for c in names if c not in (target, environment, *covariates)]
    predictors = list(predictors)
    for arg, cols in (("predictors", predictors), ("covariates", covariates)):
        missing = [c for c in cols if c not in names]
        if missing:
            raise ValueError(f"{where} has no {arg} column(s) {missing}; its columns are "
                             f"{names[:30]}")
    if not predictors:
        raise ValueError("no predictor columns: pass predictors=[...]")
    stats = source_moments(src, predictors + covariates + [target], environment,
                           batch_rows=batch_rows)
    p, c = len(predictors), len(covariates)
    result = icp_from_block(stats.moments, stats.labels, response=p + c,
                            predictors=range(p), feature_names=predictors,
                            covariates=range(p, p + c), response_name=target, **options)
    read = ", ".join(f"{k} {v}" for k, v in stats.accounting.items())
    return dataclasses.replace(result, notes=result.notes + (f"read from {where}: {read}",))


def icp(X: Any = None, y: Any = None, environments: Any = None, *,
        target: str | None = None, environment: str | None = None, **kwargs: Any
        ) -> ICPResult:
    if target is not None or environment is not None or is_parquet_source(X) or (
            is_dask_collection(X) and hasattr(X, "columns")):
        if y is not None or environments is not None:
            raise TypeError("a table source takes column names: icp(source, target='y', "
                            "environment='env'), not y or environments arrays")
        if target is None or environment is None:
            raise TypeError("a table source needs target= and environment= column names")
        return icp_table(X, target=target, environment=environment, **kwargs)
    if is_dask_collection(X) or is_dask_collection(y):
        from .causal.glm_icp.block import icp_from_block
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


icp.__doc__ = (
    "Invariant causal prediction of ``y`` from the columns of ``X`` - or of a table's "
    "``target`` column.\n\n"
    "    ``icp_rl.icp(X, y, environments, ...)`` is\n"
    "    [`icp_rl.causal.icp`][icp_rl.causal.glm_icp.front.icp] (documented below). In "
    "addition,\n"
    "    ``icp_rl.icp(source, target='y', environment='env', predictors=None, "
    "covariates=None,\n    batch_rows=None, ...)`` accepts a Parquet file, "
    "directory or glob, a ``pyarrow.dataset.Dataset``,\n    a Dask DataFrame "
    "or a pandas DataFrame, read in one streamed pass (see\n"
    "    [`icp_table`][icp_rl._icp_front.icp_table]), and "
    "``icp_rl.icp(dask_X, dask_y, environments)``\n    takes Dask arrays chunked along the "
    "rows.\n" + (_rows_icp.__doc__ or "").split("\n", 1)[1])
