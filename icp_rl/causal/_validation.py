"""Input validation shared by the ICP entry points.

The data (``validate_icp_data``, ``encode_environments``, ``validate_covariates``), the
levels and flags (``check_alpha``, ``check_flag``, ``check_int``, ``check_max_set_size``) and
the regressor of nonlinear ICP and nonlinear MISA (``check_regressor``, which supplies
``default_regressor`` when none is given). Every check raises a ``ValueError`` or
``TypeError`` that names the argument, says what was wrong and how to fix it. The options
of the entry points are checked with these by ``icp_rl.causal.options.check_options``,
the one place that says which check each option gets.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from numbers import Integral, Real
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

if TYPE_CHECKING:
    from sklearn.ensemble import RandomForestRegressor

__all__ = ["ValidatedData", "check_alpha", "validate_icp_data", "check_int", "check_regressor",
           "default_regressor"]


@dataclass(frozen=True)
class ValidatedData:
    """Numeric arrays ready for the engine.

    Attributes
    ----------
    X : ndarray of shape (n, p), float64
    y : ndarray of shape (n,), float64
    codes : ndarray of shape (n,), int64
        Environment index per row, 0..K-1 in order of first appearance.
    labels : tuple
        The environment labels, in order of first appearance.
    feature_names : tuple of str
    """

    X: np.ndarray
    y: np.ndarray
    codes: np.ndarray
    labels: tuple
    feature_names: tuple[str, ...]

    @property
    def sizes(self) -> np.ndarray:
        return np.bincount(self.codes, minlength=len(self.labels))


def check_alpha(alpha: object, name: str = "alpha") -> float:
    """Return ``alpha`` as a float after checking that it lies in (0, 1)."""
    if isinstance(alpha, bool) or not isinstance(alpha, Real):
        raise TypeError(f"{name} must be a real number in (0, 1), got {type(alpha).__name__}")
    value = float(alpha)
    if not (0.0 < value < 1.0):
        raise ValueError(f"{name} must lie strictly between 0 and 1, got {alpha!r}")
    return value


def check_flag(value: object, name: str, *, allow_none: bool = False) -> bool | None:
    """Return ``value`` as a bool after checking it is one (numpy bools count).

    Strings such as ``"no"`` are truthy in Python, so they are refused rather than read.
    """
    if value is None and allow_none:
        return None
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    allowed = "True, False or None" if allow_none else "True or False"
    raise TypeError(f"{name} must be {allowed}, got {value!r} ({type(value).__name__})")


def check_max_set_size(max_set_size: object, p: int | None = None) -> int | None:
    """The largest set size of a search over ``p`` predictors (None: all of them); without
    ``p``, ``max_set_size`` checked but not capped (None stays None)."""
    if max_set_size is None:
        return p
    if isinstance(max_set_size, bool) or not isinstance(max_set_size, Integral):
        raise TypeError(
            f"max_set_size must be an integer or None, got {type(max_set_size).__name__}"
        )
    m = int(max_set_size)
    if m < 0:
        raise ValueError(f"max_set_size must be >= 0, got {m}")
    return m if p is None else min(m, p)


def _reject_masked(arr: object, name: str) -> None:
    if isinstance(arr, np.ma.MaskedArray) and np.ma.count_masked(arr):
        raise ValueError(
            f"{name} is a masked array with {int(np.ma.count_masked(arr))} masked value(s); "
            f"ICP would ignore the mask: drop those rows or fill them (e.g. {name}.filled(...))"
        )


def _as_2d_float(X: object) -> tuple[np.ndarray, tuple[str, ...]]:
    _reject_masked(X, "X")
    if isinstance(X, pd.DataFrame):
        names = tuple(str(c) for c in X.columns)
        if len(set(names)) != len(names):
            dup = sorted({c for c in names if names.count(c) > 1})
            raise ValueError(f"X has duplicate column names {dup}; give every column a unique "
                             "name (e.g. X.columns = [...])")
        complex_cols = [str(c) for c in X.columns
                        if pd.api.types.is_complex_dtype(X[c].dtype)]
        if complex_cols:
            raise TypeError(f"X has complex-valued column(s) {complex_cols}; ICP needs "
                            "real-valued predictors (use .real, .imag or abs() explicitly)")
        bad = [
            str(c)
            for c in X.columns
            if not (
                pd.api.types.is_numeric_dtype(X[c].dtype) or pd.api.types.is_bool_dtype(X[c])
            )
        ]
        if bad:
            raise TypeError(
                f"X has non-numeric column(s) {bad}; ICP needs numeric predictors: encode "
                "categories as dummy columns (e.g. pandas.get_dummies) or drop them"
            )
        arr = X.to_numpy(dtype=np.float64, na_value=np.nan)
    else:
        if isinstance(X, (str, bytes)) or X is None:
            raise TypeError(f"X must be a 2-D array or DataFrame, got {type(X).__name__}")
        try:
            raw = np.asarray(X)
        except Exception as exc:  # pragma: no cover - exotic containers
            raise TypeError(f"X could not be converted to an array: {exc}") from exc
        if raw.dtype == object and any(isinstance(v, complex) for v in raw.ravel()[:10000]):
            raise TypeError("X is complex-valued; ICP needs real-valued predictors")
        if raw.dtype == object or raw.dtype.kind in "USV":
            try:
                arr = raw.astype(np.float64)
            except (TypeError, ValueError) as exc:
                raise TypeError(
                    "X contains non-numeric values; ICP needs numeric predictors "
                    "(encode categories as dummy columns)"
                ) from exc
        elif raw.dtype.kind in "biuf":
            arr = raw.astype(np.float64, copy=False)
        elif raw.dtype.kind == "c":
            raise TypeError("X is complex-valued; ICP needs real-valued predictors")
        else:
            raise TypeError(f"X has unsupported dtype {raw.dtype}; pass real numbers")
        if arr.ndim == 1:
            raise ValueError(
                "X must be 2-D (rows x predictors), got a 1-D array; use X.reshape(-1, 1) "
                "for a single predictor"
            )
        if arr.ndim != 2:
            raise ValueError(f"X must be 2-D (rows x predictors), got {arr.ndim} dimensions")
        names = tuple(f"X{j + 1}" for j in range(arr.shape[1]))
    if arr.shape[1] == 0:
        raise ValueError("X has no columns; pass at least one predictor")
    return np.ascontiguousarray(arr), names


def _as_1d_float(y: object) -> np.ndarray:
    _reject_masked(y, "y")
    if isinstance(y, (pd.Series, pd.DataFrame)):
        if isinstance(y, pd.DataFrame):
            if y.shape[1] != 1:
                raise ValueError(f"y must be 1-D, got a DataFrame with {y.shape[1]} columns")
            y = y.iloc[:, 0]
        if not (pd.api.types.is_numeric_dtype(y.dtype) or pd.api.types.is_bool_dtype(y.dtype)):
            raise TypeError(f"y must be numeric, got dtype {y.dtype}")
        if pd.api.types.is_complex_dtype(y.dtype):
            raise TypeError("y is complex-valued; ICP needs a real-valued response")
        arr = y.to_numpy(dtype=np.float64, na_value=np.nan)
    else:
        raw = np.asarray(y)
        if raw.dtype.kind == "c" or (raw.dtype == object and any(
                isinstance(v, complex) for v in raw.ravel()[:10000])):
            raise TypeError("y is complex-valued; ICP needs a real-valued response")
        if raw.dtype.kind not in "biuf":
            try:
                arr = raw.astype(np.float64)
            except (TypeError, ValueError) as exc:
                raise TypeError("y must be numeric") from exc
        else:
            arr = raw.astype(np.float64, copy=False)
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim != 1:
        raise ValueError(f"y must be 1-D (one value per row), got shape {arr.shape}")
    return arr


def _check_finite(X: np.ndarray, y: np.ndarray, names: Sequence[str]) -> None:
    bad_cols = ~np.isfinite(X)
    if bad_cols.any():
        counts = bad_cols.sum(axis=0)
        parts = [f"{names[j]} ({int(c)} value(s))" for j, c in enumerate(counts) if c]
        raise ValueError(
            "X contains NaN or infinite values in column(s) " + ", ".join(parts) +
            "; drop or impute those rows before calling ICP"
        )
    bad_y = ~np.isfinite(y)
    if bad_y.any():
        raise ValueError(
            f"y contains {int(bad_y.sum())} NaN or infinite value(s); drop or impute those rows"
        )


def _unhashable(v: object) -> bool:
    try:
        hash(v)
    except TypeError:
        return True
    return False


def encode_environments(environments: object, n: int) -> tuple[np.ndarray, tuple]:
    """Map environment labels to codes 0..K-1 in order of first appearance."""
    if environments is None:
        raise TypeError("environments is required: pass one label per row")
    if isinstance(environments, (str, bytes)):
        raise TypeError("environments must be a sequence of labels (one per row), not a string")
    if isinstance(environments, (pd.Series, pd.Index, pd.Categorical)):
        values = pd.Series(environments).to_numpy()
    else:
        values = np.asarray(environments, dtype=object) if not isinstance(
            environments, np.ndarray) else environments
    if values.ndim != 1:
        raise ValueError(
            f"environments must be 1-D (one label per row), got shape {np.shape(values)}"
        )
    if len(values) != n:
        raise ValueError(
            f"environments has {len(values)} labels but X has {n} rows; pass one label per row"
        )
    if values.dtype.kind in "biu":
        pass  # integer labels cannot be missing
    elif values.dtype.kind == "f":
        if np.isnan(values).any():
            raise ValueError("environments contains missing labels (NaN); give every row one")
    elif pd.isna(pd.Series(values, dtype=object)).any():
        raise ValueError("environments contains missing labels (NaN/None); give every row one")
    if isinstance(environments, np.ma.MaskedArray) and np.ma.count_masked(environments):
        raise ValueError("environments is a masked array with masked labels; give every row "
                         "a label")
    try:
        codes, uniques = pd.factorize(values, sort=False)
    except TypeError:
        for i, v in enumerate(values):
            if not isinstance(v, Hashable) or _unhashable(v):
                raise TypeError(
                    f"environment labels must be hashable (ints, strings, ...), got "
                    f"{type(v).__name__} {v!r} at row {i}; pass one label per row, e.g. a "
                    "tuple instead of a list") from None
        raise
    labels = tuple(u.item() if isinstance(u, np.generic) else u for u in uniques)
    return codes.astype(np.int64), labels


def validate_icp_data(
    X: object,
    y: object,
    environments: object,
    *,
    min_environments: int = 2,
    min_rows_per_environment: int = 3,
    check_finite: bool = True,
) -> ValidatedData:
    """Validate and convert ``X``, ``y`` and ``environments`` for ICP.

    With ``check_finite=False`` the caller promises to call
    [`check_finite_moments`][icp_rl.causal._validation.check_finite_moments] on statistics computed
    from the data (a NaN or inf in the rows propagates into them), which saves one pass over the
    rows.
    """
    Xa, names = _as_2d_float(X)
    ya = _as_1d_float(y)
    if Xa.shape[0] != ya.shape[0]:
        raise ValueError(
            f"X has {Xa.shape[0]} rows but y has {ya.shape[0]} values; they must match"
        )
    if check_finite:
        _check_finite(Xa, ya, names)
    codes, labels = encode_environments(environments, Xa.shape[0])
    if len(labels) < min_environments:
        raise ValueError(
            f"environments has {len(labels)} distinct label(s); ICP needs at least "
            f"{min_environments} environments to test invariance"
        )
    check_environment_sizes(labels, np.bincount(codes, minlength=len(labels)),
                            min_rows_per_environment)
    if check_finite and np.ptp(ya) == 0:
        raise ValueError("y is constant; ICP needs a response that varies")
    return ValidatedData(Xa, ya, codes, labels, names)


def check_environment_sizes(labels: Sequence, sizes: np.ndarray, minimum: int) -> None:
    """Raise a ValueError naming every environment with fewer than ``minimum`` rows."""
    small = [(labels[k], int(sizes[k])) for k in range(len(labels)) if sizes[k] < minimum]
    if small:
        raise ValueError(
            f"every environment needs at least {minimum} rows; too small: "
            + ", ".join(f"{lab!r} ({m} rows)" for lab, m in small)
            + "; merge or drop these environments"
        )


def check_finite_moments(data: ValidatedData, moments) -> None:
    """Raise the NaN/inf error for ``data`` if its moments are not finite."""
    finite = all(np.isfinite(m.comoment).all() and np.isfinite(m.mean).all()
                 for m in moments.per_environment)
    if finite:
        return
    _check_finite(data.X, data.y, data.feature_names)
    raise ValueError(
        "the data overflow in squared sums (values near 1e150 or beyond); rescale X and y"
    )


def validate_covariates(covariates: object, n: int) -> np.ndarray:
    """Check the always-included covariate columns: numeric, 2-D, finite, n rows."""
    try:
        arr, _ = _as_2d_float(covariates)
    except (TypeError, ValueError) as exc:
        raise type(exc)(str(exc).replace("X ", "covariates ", 1)) from exc
    if arr.shape[0] != n:
        raise ValueError(f"covariates has {arr.shape[0]} rows but X has {n}; they must match")
    bad = ~np.isfinite(arr)
    if bad.any():
        raise ValueError(
            f"covariates contains {int(bad.sum())} NaN or infinite value(s); drop or impute "
            "those rows"
        )
    return arr


def check_int(value: object, name: str, minimum: int) -> int:
    """``value`` as an int >= ``minimum`` (bools are rejected)."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def default_regressor(seed: int = 0) -> RandomForestRegressor:
    """The default regressor: ``RandomForestRegressor(n_estimators=100, min_samples_leaf=5)``.

    A random forest needs no tuning or scaling, is deterministic given ``seed``, runs
    single-threaded (no OpenMP pool to oversubscribe on a shared machine) and is the forest
    option of R's tests (``nodesize = 5``).

    Examples
    --------
    >>> default_regressor(3).get_params()["min_samples_leaf"]
    5
    """
    from sklearn.ensemble import RandomForestRegressor

    return RandomForestRegressor(n_estimators=100, min_samples_leaf=5, random_state=seed)


def check_regressor(regressor: object, seed: int) -> object:
    """The regressor to clone for every fit (the default when ``regressor`` is None)."""
    if regressor is None:
        return default_regressor(seed)
    if isinstance(regressor, type):
        raise TypeError(
            f"regressor must be an estimator instance, got the class {regressor.__name__}; "
            f"pass {regressor.__name__}()"
        )
    if not (hasattr(regressor, "fit") and hasattr(regressor, "predict")
            and hasattr(regressor, "get_params")):
        raise TypeError(
            "regressor must be a scikit-learn style regressor with fit, predict and "
            f"get_params (e.g. RandomForestRegressor()), got {type(regressor).__name__}"
        )
    return regressor
