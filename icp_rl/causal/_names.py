"""``feature_names=``: names for the columns of a plain array X, and columns named by
name or index."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import pandas as pd


def named_columns(X: object, feature_names: Sequence[str] | None) -> object:
    """``X`` as a DataFrame with columns ``feature_names`` (``X`` itself when None).

    A DataFrame already names its columns: ``feature_names`` must then repeat them (else a
    ValueError, rather than a silent choice of one of the two).

    Examples
    --------
    >>> named_columns(np.zeros((2, 2)), ["a", "b"]).columns.tolist()
    ['a', 'b']
    """
    if feature_names is None:
        return X
    if isinstance(feature_names, str) or not isinstance(feature_names, Sequence) and not \
            isinstance(feature_names, (np.ndarray, pd.Index)):
        raise TypeError("feature_names must be a sequence of strings (one per column of X), "
                        f"got {type(feature_names).__name__}")
    names = list(feature_names)
    bad = [n for n in names if not isinstance(n, str)]
    if bad:
        raise TypeError(f"feature_names must be strings, got {bad[:3]!r}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"feature_names must be distinct; repeated: {dup}")
    if isinstance(X, pd.DataFrame):
        if [str(c) for c in X.columns] != names:
            raise ValueError(
                f"X is a DataFrame whose columns {[str(c) for c in X.columns][:10]} already "
                "name the features; feature_names differs: pass one of the two")
        return X
    arr = np.asarray(X)
    if arr.ndim != 2:
        raise ValueError(f"X must be 2-D (n, p) to name its columns, got shape {arr.shape}")
    if arr.shape[1] != len(names):
        raise ValueError(f"feature_names has {len(names)} names for the {arr.shape[1]} "
                         "columns of X")
    return pd.DataFrame(arr, columns=names)


def column_indices(columns: Iterable[object], feature_names: Sequence[str],
                   argument: str) -> list[int]:
    """0-based indices of columns given by name or index, in the order given; each is
    checked, and an error names ``argument``.

    Examples
    --------
    >>> column_indices(["b", 0], ("a", "b"), "candidates")
    [1, 0]
    """
    p = len(feature_names)
    out = []
    for c in columns:
        if isinstance(c, str):
            if c not in feature_names:
                raise ValueError(f"{argument}: unknown column {c!r}; columns are "
                                 f"{list(feature_names)}")
            out.append(list(feature_names).index(c))
        elif isinstance(c, (int, np.integer)) and not isinstance(c, bool):
            if not 0 <= int(c) < p:
                raise ValueError(f"{argument}: index {int(c)} is outside 0..{p - 1}")
            out.append(int(c))
        else:
            raise TypeError(f"{argument}: {c!r} is neither a column name nor an index")
    return out
