"""Every result object follows one contract (icp_rl.causal.results.base.ResultBase).

One small instance of every result class, built with the public API on tiny data, and per
instance: it is a ``ResultBase``; ``summary()`` is text and is ``str()``; ``to_dict()``
round-trips through strict JSON (``allow_nan=False``) and ``to_json()`` is that text;
``to_frame()`` has one row per variable / target / environment (and the right labels);
``summary_frame()`` is a DataFrame of its documented rows; ``notes`` is a tuple of str;
``plot(ax=None, path=None)`` exists (and draws) exactly on the classes the contract names;
``causal_set`` / ``model_rejected`` read as plain attributes of the documented types. Also
the public JSON helpers, that no module imports a private copy of them, that every
``ResultBase`` subclass of the package is covered here, and that the base class refuses a
result missing a method.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import json
import pkgutil
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sklearn.ensemble import RandomForestRegressor
from sklearn.linear_model import LinearRegression

import icp_rl
from icp_rl.abstractions.bounds import generalization_report
from icp_rl.causal import hidden_icp, nonlinear_icp
from icp_rl.causal.invariance.regression import nested_f_test
from icp_rl.causal.results import ResultBase, json_float, json_label
from icp_rl.experiments.linear_misa import LinearExperimentConfig, run_linear_experiment
from icp_rl.rl import TransitionTable

ROOT = Path(__file__).resolve().parents[1]
#: Where no module may import a private JSON helper.
SCAN_ROOTS = [ROOT / d for d in ("icp_rl", "benchmarks", "tests", "tools")]
#: The classes with a ``plot`` (the list in ResultBase's docstring).
PLOTTING = {"ICPResult", "HiddenICPResult", "NonlinearICPResult", "CausalStateResult",
            "LinearExperimentResult"}
#: The classes with ``causal_set``/``causal_names``, and with ``model_rejected``.
CAUSAL_SET = {"ICPResult", "HiddenICPResult", "NonlinearICPResult"}
MODEL_REJECTED = {"ICPResult", "NonlinearICPResult"}


# --------------------------------------------------------------------------- tiny data
def icp_data(seed=0, n=150):
    """x1 -> y -> x2 over three environments (x1 shifted; x2's mechanism shifted in 2)."""
    rng = np.random.default_rng(seed)
    env = np.repeat([0, 1, 2], n)
    x1 = rng.normal(size=3 * n) + env
    y = 2.0 * x1 + rng.normal(size=3 * n)
    x2 = y + rng.normal(size=3 * n) + 2.0 * (env == 2)
    return np.column_stack([x1, x2]), y, env


def transition_tables(seed=0, n=200):
    """x1' = 0.8 x1 + e, x2' = x1 + a + e, x3 a correlate of x1, r = x2 + 0.5 a + eta."""
    rng = np.random.default_rng(seed)
    out = []
    for e, s in enumerate((0.5, 1.0, 2.0)):
        x1, x2 = s * rng.normal(size=n), rng.normal(size=n)
        x = np.column_stack([x1, x2, x1 + 0.5 * rng.normal(size=n)])
        a = rng.normal(size=(n, 1))
        nxt = np.column_stack([0.8 * x1 + rng.normal(size=n), x1 + a[:, 0] + rng.normal(size=n),
                               rng.normal(size=n)])
        out.append(TransitionTable(x, a, x2 + 0.5 * a[:, 0] + 0.3 * rng.normal(size=n), nxt,
                                   environment=f"e{e}"))
    return out


def build(name):
    X, y, env = icp_data()
    tables = transition_tables()
    if name == "icp":
        return icp_rl.icp(X, y, env, feature_names=["dose", "proxy"])
    if name == "icp_rejected":   # the mechanism of y changes: no set is invariant
        return icp_rl.icp(X, y + 3.0 * env * X[:, 0], env)
    if name == "hidden_icp":
        return hidden_icp(X, y, env)
    if name == "nonlinear_icp":
        forest = RandomForestRegressor(n_estimators=10, min_samples_leaf=5, random_state=0)
        return nonlinear_icp(X, np.tanh(y), env, regressor=forest, n_folds=2)
    if name == "ias":
        return icp_rl.invariant_ancestry_search(X, y, env)
    if name == "causal_state":
        return icp_rl.select_causal_state(tables, progress=False)
    if name == "model_irrelevance":
        return icp_rl.model_irrelevance_test(tables, [0, 1])
    if name == "model_irrelevance_nonlinear":
        return icp_rl.model_irrelevance_test(tables, [0, 1], model=LinearRegression())
    if name == "f_test":
        return nested_f_test(X[:, 0], X[:, 1], y, env)
    if name == "generalization_report":
        return generalization_report([0, 1], tables[:2], {"seen": tables[0], "new": tables[2]})
    if name == "linear_experiment":
        cfg = LinearExperimentConfig(n_seeds=2, steps_per_environment=300, test_steps=100,
                                     test_values=(0.0, 100.0))
        return run_linear_experiment(cfg, progress=False)
    raise KeyError(name)


#: The linear experiment runs the paper's block MDP, a gymnasium environment: without the
#: ``rl`` extra (the core suite) that one instance is left out.
HAS_GYMNASIUM = importlib.util.find_spec("gymnasium") is not None
CASES = ["icp", "icp_rejected", "hidden_icp", "nonlinear_icp", "ias", "causal_state",
         "model_irrelevance", "model_irrelevance_nonlinear", "f_test",
         "generalization_report"] + (["linear_experiment"] if HAS_GYMNASIUM else [])


@pytest.fixture(scope="module")
def results():
    return {name: build(name) for name in CASES}


@pytest.fixture(params=CASES)
def result(request, results):
    return results[request.param]


def frame_rows(r):
    """The rows ``to_frame()`` must have: their count and, where they are named, labels."""
    kind = type(r).__name__
    if kind in ("ICPResult", "HiddenICPResult", "NonlinearICPResult", "IASResult"):
        return len(r.feature_names), list(r.feature_names)
    if kind == "CausalStateResult":
        labels = [(t, v) for t, res in r.per_target.items() for v in res.feature_names]
        return len(labels), labels
    if kind == "ModelIrrelevanceResult":
        return len(r.pvalues), list(r.pvalues)
    if kind == "FTestResult":
        return 1, None
    if kind == "GeneralizationReport":
        return len(r.environments), None
    if kind == "LinearExperimentResult":
        return len(r.selected) * len(r.errors) * len(r.config.test_values), None
    raise AssertionError(f"no expected rows for {kind}")


def summary_rows(r):
    if type(r).__name__ == "LinearExperimentResult":   # over seeds: per abstraction and x3
        return len(r.errors) * len(r.config.test_values)
    return frame_rows(r)[0]


# --------------------------------------------------------------------------- the contract
def test_is_a_result(result):
    assert isinstance(result, ResultBase)


def test_summary_is_text_and_is_str(result):
    text = result.summary()
    assert isinstance(text, str) and text.strip()
    assert str(result) == text


def as_lists(obj):
    """``obj`` with its tuples as lists (JSON has one kind of array)."""
    if isinstance(obj, dict):
        return {k: as_lists(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [as_lists(v) for v in obj]
    return obj


def test_to_dict_round_trips_through_strict_json(result):
    d = result.to_dict()
    assert isinstance(d, dict)
    text = json.dumps(d, allow_nan=False)
    assert json.loads(text) == as_lists(d)
    assert result.to_json() == text
    assert json.loads(result.to_json(indent=1)) == json.loads(text)


def test_to_frame_has_one_row_per_variable_or_target(result):
    frame = result.to_frame()
    assert isinstance(frame, pd.DataFrame)
    n, labels = frame_rows(result)
    assert len(frame) == n > 0
    if labels is not None:
        assert list(frame.index) == labels


def test_summary_frame_is_a_frame(result):
    frame = result.summary_frame()
    assert isinstance(frame, pd.DataFrame)
    assert len(frame) == summary_rows(result) > 0


def test_notes_are_a_tuple_of_strings(result):
    assert isinstance(result.notes, tuple)
    assert all(isinstance(n, str) for n in result.notes)


def test_plot_exactly_where_the_contract_names_one(result, tmp_path):
    if type(result).__name__ not in PLOTTING:
        assert not hasattr(result, "plot")
        return
    assert {"ax", "path"} <= set(inspect.signature(result.plot).parameters)
    path = tmp_path / "r.png"
    from icp_rl.causal.plots import pyplot

    try:
        assert result.plot(path=str(path)) is not None
    finally:
        pyplot().close("all")
    assert path.stat().st_size > 0


def test_causal_set_and_model_rejected_read_alike(result):
    kind = type(result).__name__
    assert hasattr(result, "causal_set") == (kind in CAUSAL_SET)
    assert hasattr(result, "model_rejected") == (kind in MODEL_REJECTED)
    if kind in CAUSAL_SET:
        assert isinstance(result.causal_set, frozenset)
        assert all(type(j) is int and 0 <= j < len(result.feature_names)
                   for j in result.causal_set)
        assert result.causal_names == tuple(result.feature_names[j]
                                            for j in sorted(result.causal_set))
        assert result.to_dict()["causal_set"] == sorted(result.causal_set)
    if kind in MODEL_REJECTED:
        assert type(result.model_rejected) is bool
        assert result.to_dict()["model_rejected"] is result.model_rejected


def test_the_rejected_model_case_is_rejected(results):
    """The cases above cover a rejected model (intervals absent) as well as a fitted one."""
    assert results["icp_rejected"].model_rejected and not results["icp"].model_rejected
    assert results["icp_rejected"].to_frame()[["lower", "upper"]].isna().all().all()


def test_every_result_class_is_covered(results):
    for info in pkgutil.walk_packages(icp_rl.__path__, "icp_rl."):
        if ".neural" in info.name or ".agents" in info.name:
            continue   # optional torch parts: they define no result class
        try:
            importlib.import_module(info.name)
        except ImportError:   # an adapter of an optional library that is not installed
            continue
    def subclasses(cls):
        for sub in cls.__subclasses__():
            yield sub
            yield from subclasses(sub)

    package = {c for c in subclasses(ResultBase) if c.__module__.startswith("icp_rl.")}
    if not HAS_GYMNASIUM:
        package = {c for c in package if c.__name__ != "LinearExperimentResult"}
    assert package <= {type(r) for r in results.values()}


def test_a_result_missing_a_method_cannot_be_made():
    class Partial(ResultBase):
        notes = ()

        def summary(self):
            return "partial"

        def to_dict(self):
            return {}

    with pytest.raises(TypeError, match="to_frame"):
        Partial()


# --------------------------------------------------------------------------- JSON helpers
def test_json_float_writes_non_finite_numbers_as_strings():
    assert [json_float(v) for v in (1, np.float32(0.25), np.inf, -np.inf, np.nan)] == [
        1.0, 0.25, "inf", "-inf", "nan"]
    assert type(json_float(np.float64(2.0))) is float


def test_json_label_keeps_numbers_and_strings():
    labels = (np.int64(2), 3, 1.5, np.inf, "a", True, None, ("lab", 1))
    out = [json_label(v) for v in labels]
    assert out == [2, 3, 1.5, "inf", "a", True, "None", "('lab', 1)"]
    assert type(out[0]) is int
    json.dumps(out, allow_nan=False)


def test_no_module_imports_a_private_json_helper():
    private = re.compile(r"(?<!\w)_json" + "_float\\b")   # apart: this file must not match
    found = [f"{path.relative_to(ROOT)}:{i}" for base in SCAN_ROOTS
             for path in sorted(base.rglob("*.py"))
             for i, line in enumerate(path.read_text().splitlines(), 1)
             if private.search(line)]
    assert not found, found
