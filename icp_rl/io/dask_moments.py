"""Moments of a Dask DataFrame (or Dask arrays) per partition, merged by a tree reduction.

Each partition's per-environment moments are computed where the partition lives
(``to_delayed`` on the partitions, one task each), and merged pairwise, neighbours first,
in a balanced tree of ``merge`` tasks; ``dask.compute`` runs the graph on whatever
scheduler is active: threads, processes or a ``distributed`` cluster (a ``Client``
created beforehand). The merge is exact, so the result equals the in-memory and
streamed paths up to rounding. Only this module imports dask, and only when called.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from .accumulate import FROM_COLUMN, Accumulation, PartialMoments, SourceMoments, from_partial

__all__ = ["is_dask_collection", "dask_frame_moments", "dask_array_moments"]


def is_dask_collection(obj: Any) -> bool:
    """Whether ``obj`` is a Dask collection (checked without importing dask)."""
    return type(obj).__module__.split(".")[0] in ("dask", "dask_expr") and hasattr(
        obj, "__dask_graph__")


def _dask():
    try:
        import dask
        from dask import delayed
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError("Dask sources need dask: pip install 'icp_rl[dask]'") from exc
    return dask, delayed


def partition_moments(part: pd.DataFrame, columns: Sequence[str], environment: str,
                      index: int, label: Any = FROM_COLUMN, where: str = "partition"
                      ) -> PartialMoments:
    """Moments of one partition (runs on a worker); ``label``: the environment of every
    row, when the partition has no environment column."""
    from .accumulate import frame_moments

    acc = frame_moments(part, list(columns), environment, where=f"{where} {index}",
                        label=label)
    return acc.partial()


def array_block_moments(X: np.ndarray, y: np.ndarray, env: np.ndarray, index: int
                        ) -> PartialMoments:
    """Moments of ``[X, y]`` of one block of rows (runs on a worker)."""
    where = f"block {index}"
    X = np.asarray(X)
    y = np.asarray(y).reshape(-1)
    env = np.asarray(env).reshape(-1)
    if X.ndim != 2 or len(y) != len(X) or len(env) != len(X):
        raise ValueError(f"{where}: X, y and environments must have the same rows, got "
                         f"{X.shape}, {y.shape}, {env.shape}")
    for name, arr in (("X", X), ("y", y)):
        if arr.dtype.kind not in "biuf":
            raise TypeError(f"{where}: {name} must be numeric, got dtype {arr.dtype}")
    acc = Accumulation([f"X{j + 1}" for j in range(X.shape[1])] + ["y"])
    Z = np.column_stack([X.astype(np.float64, copy=False), y.astype(np.float64, copy=False)])
    acc.add(Z, acc.labels.encode(env, where, "environments"), where)
    return acc.partial()


def merge_partials(a: PartialMoments, b: PartialMoments) -> PartialMoments:
    return a.merge(b)


def _tree(parts: list, delayed, split_every: int = 2):
    merge = delayed(merge_partials, pure=True)
    while len(parts) > 1:
        parts = [merge(parts[i], parts[i + 1]) if i + 1 < len(parts) else parts[i]
                 for i in range(0, len(parts), split_every)]
    return parts[0]


def dask_frame_moments(frame: Any, columns: Sequence[str], environment: str, *,
                       label: Any = FROM_COLUMN, name: str = "the Dask DataFrame",
                       where: str = "partition") -> SourceMoments:
    """Per-environment moments of ``columns`` of a ``dask.dataframe.DataFrame``.

    ``label``, when given, is the environment of every row (no environment column is read);
    ``name`` and ``where`` name the frame and its partitions in messages.

    Examples
    --------
    >>> import numpy as np, pandas as pd
    >>> import dask, dask.dataframe as dd
    >>> df = pd.DataFrame({"x": np.arange(8.0), "y": np.arange(8.0) ** 2, "e": [0, 1] * 4})
    >>> with dask.config.set(scheduler="threads"):
    ...     stats = dask_frame_moments(dd.from_pandas(df, npartitions=3), ["x", "y"], "e")
    >>> stats.moments.sizes.tolist(), stats.accounting["partitions"]
    ([4, 4], 3)
    """
    dask, delayed = _dask()
    columns = list(columns)
    names = list(map(str, frame.columns))
    read = [*columns, environment] if label is FROM_COLUMN else columns
    missing = [c for c in read if c not in names]
    if missing:
        raise ValueError(f"{name} has no column(s) {missing}; its columns are "
                         f"{names[:30]}")
    dtypes = frame.dtypes
    for c in columns:
        if not (pd.api.types.is_numeric_dtype(dtypes[c]) or pd.api.types.is_bool_dtype(
                dtypes[c])):
            raise TypeError(f"{name}'s column {c!r} must be numeric, got dtype "
                            f"{dtypes[c]}")
    parts = frame[read].to_delayed()
    task = delayed(partition_moments, pure=True)
    tree = _tree([task(p, columns, environment, i, label, where)
                  for i, p in enumerate(parts)], delayed)
    (total,) = dask.compute(tree)
    return from_partial(total, columns, partitions=len(parts))


def dask_array_moments(X: Any, y: Any, environments: Any) -> SourceMoments:
    """Per-environment moments of ``[X, y]`` from Dask arrays chunked along the rows
    (``environments`` a Dask array or a NumPy array of one label per row)."""
    dask, delayed = _dask()
    import dask.array as da

    X = da.asarray(X)
    if X.ndim == 1:
        X = X[:, None]
    if X.ndim != 2:
        raise ValueError(f"X must be 2-D (rows, predictors), got shape {X.shape}")
    y = da.asarray(y).reshape(-1)
    env = environments if is_dask_collection(environments) else np.asarray(environments)
    n = X.shape[0]
    if y.shape[0] != n or len(env) != n:
        raise ValueError(f"X has {n} rows, y {y.shape[0]} values and environments "
                         f"{len(env)} labels; they must match")
    X = X.rechunk({1: -1})
    bounds = np.cumsum((0,) + X.chunks[0])
    y = y.rechunk((X.chunks[0],))
    env = da.from_array(env, chunks=(X.chunks[0],)) if not is_dask_collection(env) \
        else env.rechunk((X.chunks[0],))
    task = delayed(array_block_moments, pure=True)
    xs, ys, es = X.to_delayed().ravel(), y.to_delayed().ravel(), env.to_delayed().ravel()
    tree = _tree([task(a, b, c, i) for i, (a, b, c) in enumerate(zip(xs, ys, es))], delayed)
    (total,) = dask.compute(tree)
    cols = [f"X{j + 1}" for j in range(X.shape[1])] + ["y"]
    return from_partial(total, cols, partitions=len(bounds) - 1)
