"""Tests of the hypothesis strategies in :mod:`icp_rl.testing`."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import networkx as nx
import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings

from icp_rl.causal.scm import SCM, intervened_variables
from icp_rl.testing import MultiEnvironmentData, multi_environment_data, scms

FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FAST
@given(scms())
def test_scms_are_valid_models(scm):
    assert isinstance(scm, SCM) and scm.is_linear
    assert 3 <= len(scm.variables) <= 6 and scm.target == "Y"
    assert nx.is_directed_acyclic_graph(scm.graph)
    assert scm.parents() and scm.children()
    assert all(0.5 <= abs(w) <= 2.0 for w in scm.weights.values())


@FAST
@given(scms(4, min_variables=2, nonlinear=None, noise=None))
def test_scms_respect_options(scm):
    assert 2 <= len(scm.variables) <= 4 and scm.parents()
    assert np.isfinite(scm.sample(20, rng=0).to_numpy()).all()


@FAST
@given(multi_environment_data())
def test_multi_environment_data_is_valid(data):
    assert isinstance(data, MultiEnvironmentData)
    scm = data.scm
    assert isinstance(data.X, pd.DataFrame) and list(data.X.columns) == list(scm.predictors)
    assert scm.target not in data.X.columns
    assert data.y.shape == (len(data.X),) and data.environments.shape == (len(data.X),)
    assert np.isfinite(data.X.to_numpy()).all() and np.isfinite(data.y).all()
    labels, counts = np.unique(data.environments, return_counts=True)
    assert 2 <= len(labels) <= 4 and data.n_environments == len(labels)
    assert set(labels) == set(data.interventions)
    assert all(50 <= c <= 300 for c in counts)
    assert 3 <= len(scm.variables) <= 6
    # observational environment 0, at most 2 intervened variables elsewhere, never the target
    assert data.interventions[0] == []
    for label, ivs in data.interventions.items():
        assert len(intervened_variables(ivs)) <= 2 and (label == 0 or ivs)
        assert scm.target not in intervened_variables(ivs)
    assert data.parents == frozenset(scm.parents()) and data.parents
    assert data.parent_indices == scm.feature_indices(data.parents)
    assert scm.is_invariant(data.parents, data.interventions)
    assert scm.oracle_icp(data.interventions) <= data.parents


@FAST
@given(multi_environment_data(max_variables=4, min_environments=3, max_environments=3,
                              min_rows=10, max_rows=20, max_intervened=1, kinds=("shift",),
                              include_observational=False, nonlinear=True, noise="laplace"))
def test_multi_environment_data_respects_bounds(data):
    assert len(data.scm.variables) <= 4 and not data.scm.is_linear
    assert set(data.scm.noise.values()) == {"laplace"}
    _, counts = np.unique(data.environments, return_counts=True)
    assert len(counts) == 3 and all(10 <= c <= 20 for c in counts)
    for ivs in data.interventions.values():
        assert len(ivs) == 1 and ivs[0].kind == "shift"


@pytest.mark.parametrize("make, match", [
    (lambda: scms(2, min_variables=3), "min_variables"),
    (lambda: scms(4, noise="cauchy"), "noise"),
    (lambda: scms(4, max_expected_degree=0.1), "max_expected_degree"),
    (lambda: multi_environment_data(min_environments=3, max_environments=2), "environments"),
    (lambda: multi_environment_data(min_rows=0), "min_rows"),
    (lambda: multi_environment_data(max_intervened=0), "max_intervened"),
    (lambda: multi_environment_data(kinds=("cut",)), "kinds"),
])
def test_strategy_arguments_are_validated_eagerly(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_missing_hypothesis_gives_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "hypothesis", None)
    monkeypatch.delitem(sys.modules, "icp_rl.testing")
    with pytest.raises(ImportError, match=r"pip install icp_rl\[dev\]"):
        importlib.import_module("icp_rl.testing")


def test_core_package_does_not_import_hypothesis():
    code = "import sys, icp_rl, icp_rl.causal.scm; assert 'hypothesis' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[1])
