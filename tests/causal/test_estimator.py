"""The scikit-learn estimator over the ICP engine."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
from sklearn.pipeline import make_pipeline
from sklearn.utils.estimator_checks import check_estimator

import icp_rl
from icp_rl import ICP
from icp_rl.causal.estimator import SingleEnvironmentWarning


def test_check_estimator():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SingleEnvironmentWarning)
        check_estimator(ICP())


def example():
    rng = np.random.default_rng(1)
    env = np.repeat([0, 1, 2], 300)
    x1 = rng.normal(size=900) + env
    y = 2.0 * x1 + rng.normal(size=900)
    x2 = y + rng.normal(size=900) + 2 * (env == 2)
    return pd.DataFrame({"cause": x1, "effect": x2}), y, env


def test_fit_sets_attributes_like_icp():
    X, y, env = example()
    est = ICP(alpha=0.05).fit(X, y, environments=env)
    ref = icp_rl.icp(X, y, env, alpha=0.05)
    assert est.causal_set_ == ref.causal_set == frozenset({0})
    assert est.accepted_sets_ == ref.accepted_sets
    np.testing.assert_array_equal(est.pvalues_, ref.pvalues)
    np.testing.assert_array_equal(est.conf_int_, ref.conf_int)
    assert est.model_rejected_ is False
    assert est.result_.feature_names == ("cause", "effect")
    np.testing.assert_array_equal(est.get_feature_names_out(), ["cause"])
    assert est.transform(X).shape == (900, 1)


def test_single_environment_warns_and_selects_nothing():
    X, y, _ = example()
    with pytest.warns(SingleEnvironmentWarning, match="one environment"):
        est = ICP().fit(X, y)
    assert est.causal_set_ == frozenset()
    assert np.all(est.pvalues_ == 1)


def test_in_a_pipeline():
    X, y, env = example()
    from sklearn.linear_model import LinearRegression

    pipe = make_pipeline(ICP(), LinearRegression())
    pipe.fit(X, y, icp__environments=env)
    assert pipe[-1].coef_.shape == (1,)
    assert abs(pipe[-1].coef_[0] - 2.0) < 0.2


def test_import_icp_rl_leaves_heavy_libraries_unloaded():
    """scikit-learn, networkx, matplotlib and numba load only when used (import time)."""
    import subprocess
    import sys

    code = ("import sys, icp_rl; heavy = [m for m in ('sklearn', 'networkx', 'matplotlib', "
            "'numba', 'torch', 'dask', 'statsmodels') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"
