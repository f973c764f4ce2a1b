"""A scikit-learn estimator over the ICP engine."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
from sklearn.base import BaseEstimator
from sklearn.feature_selection import SelectorMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from .front import binary_target, icp_from_arrays
from .options import check_options

__all__ = ["ICP", "SingleEnvironmentWarning"]


class SingleEnvironmentWarning(UserWarning):
    """ICP was fitted without environments, so invariance could not be tested."""


class ICP(SelectorMixin, BaseEstimator):
    """Invariant causal prediction as a scikit-learn feature selector.

    ``fit(X, y, environments=...)`` runs [`icp_rl.icp`][icp_rl.icp];
    ``transform`` keeps the estimated causal columns. ``fit`` checks the parameters as
    ``icp`` does, with the same messages, before it fits.

    Parameters
    ----------
    alpha : float, default 0.05
        Level of the invariance tests and of the confidence intervals.
    test : {"approximate", "normal", "exact", "robust"} or callable, default "approximate"
        As in [`icp_rl.icp`][icp_rl.icp].
    max_set_size : int, optional
        Largest set size to test (default: all sizes).
    gof : float, optional
        The model is rejected when the best set's p-value is <= ``gof``; default
        ``max(0.01, alpha)``.
    stop_if_empty : bool, default False
        As in [`icp_rl.icp`][icp_rl.icp].
    progress : bool, default False
        Show a progress bar (tqdm, on stderr): True always, False never, None only for
        large searches. The default False (``icp``: None) because scikit-learn estimators
        are silent unless asked: a grid search or a pipeline fits many of them.
    preselection : {None, "lasso", "stability", "boosting"}, default None
        As in [`icp_rl.icp`][icp_rl.icp].
    max_preselected : int, default 8
        How many candidates a preselection keeps (it runs only when there are more
        candidates than this).

    Attributes
    ----------
    causal_set_ : frozenset of int
    accepted_sets_ : tuple of frozenset
    pvalues_ : ndarray of shape (n_features,)
    conf_int_ : ndarray of shape (n_features, 2) or None
    model_rejected_ : bool
    result_ : ICPResult or None
        None when fitted on a single environment.
    n_features_in_ : int

    Notes
    -----
    With ``environments=None`` all rows form one environment. Invariance cannot be tested
    then, so no set is rejected: the causal set is empty, every p-value is 1 and the
    intervals are unbounded. A
    [`SingleEnvironmentWarning`][icp_rl.causal.estimator.SingleEnvironmentWarning] says so.

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl import ICP
    >>> rng = np.random.default_rng(1)
    >>> env = np.repeat([0, 1, 2], 300)
    >>> x1 = rng.normal(size=900) + env
    >>> y = 2.0 * x1 + rng.normal(size=900)
    >>> x2 = y + rng.normal(size=900) + 2 * (env == 2)
    >>> X = np.column_stack([x1, x2])
    >>> ICP(alpha=0.05).fit(X, y, environments=env).transform(X).shape
    (900, 1)
    """

    def __init__(self, alpha=0.05, test="approximate", max_set_size=None, gof=None,
                 stop_if_empty=False, progress=False, preselection=None, max_preselected=8):
        self.alpha = alpha
        self.test = test
        self.max_set_size = max_set_size
        self.gof = gof
        self.stop_if_empty = stop_if_empty
        self.progress = progress
        self.preselection = preselection
        self.max_preselected = max_preselected

    def fit(self, X, y, environments=None):
        """Run ICP of ``y`` on ``X`` across ``environments`` (one label per row)."""
        check_options("ICP", model="logistic" if binary_target(y, "auto") else "linear",
                      **self._options())
        feature_names = getattr(X, "columns", None)
        X, y = validate_data(self, X, y, dtype=np.float64, y_numeric=True)
        if environments is None:
            warnings.warn(
                "environments=None: all rows are treated as one environment, so invariance "
                "cannot be tested; the causal set is empty. Pass environments= one label "
                "per row.", SingleEnvironmentWarning, stacklevel=2)
            self._fit_single_environment(X)
            return self
        Xf = X
        if feature_names is not None:
            Xf = pd.DataFrame(X, columns=[str(c) for c in feature_names])
        result = icp_from_arrays(Xf, y, environments, **self._options())
        self.result_ = result
        self.causal_set_ = result.causal_set
        self.accepted_sets_ = result.accepted_sets
        self.pvalues_ = np.array(result.pvalues)
        self.conf_int_ = None if result.conf_int is None else np.array(result.conf_int)
        self.model_rejected_ = result.model_rejected
        return self

    def _options(self) -> dict:
        """The parameters, as ``icp`` takes them."""
        return {name: getattr(self, name) for name in (
            "alpha", "test", "max_set_size", "gof", "stop_if_empty", "progress",
            "preselection", "max_preselected")}

    def _fit_single_environment(self, X: np.ndarray) -> None:
        p = X.shape[1]
        self.result_ = None
        self.causal_set_ = frozenset()
        self.accepted_sets_ = ()
        self.pvalues_ = np.ones(p)
        self.conf_int_ = np.column_stack([np.full(p, -np.inf), np.full(p, np.inf)])
        self.model_rejected_ = False

    def _get_support_mask(self) -> np.ndarray:
        check_is_fitted(self, "causal_set_")
        mask = np.zeros(self.n_features_in_, dtype=bool)
        mask[list(self.causal_set_)] = True
        return mask

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.required = True
        return tags
