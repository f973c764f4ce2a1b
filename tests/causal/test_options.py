"""One options contract: every ICP entry point checks its options with ``check_options``.

- every entry point rejects each bad option with the same message (entry points x options);
- ``ENTRY_POINTS``, the signatures (read with ``inspect``), the numpydoc headers and the
  defaults tables of ``docs/icp_more.md`` agree;
- one test per documented exception (a differing default, or valid values that depend on
  the model).
"""

from __future__ import annotations

import ast
import inspect
import re
from pathlib import Path

import numpy as np
import pytest
from sklearn.linear_model import LinearRegression

import icp_rl
from icp_rl.abstractions.linear_misa import select_causal_state
from icp_rl.abstractions.misa_settings import MisaSettings
from icp_rl.causal import (
    classification_icp,
    hidden_icp,
    icp_from_arrays,
    icp_from_moments,
    invariant_ancestry_search_from_arrays,
    invariant_ancestry_search_from_moments,
    nonlinear_icp,
)
from icp_rl.causal.engines.block import icp_from_block
from icp_rl.causal.estimator import ICP
from icp_rl.causal.moments import EnvironmentMoments
from icp_rl.causal.options import ENTRY_POINTS, OPTIONS, ICPOptions, check_options
from icp_rl.rl import TransitionTable

ROOT = Path(__file__).resolve().parents[2]

#: The callable behind each entry point of ``ENTRY_POINTS`` (its signature is the contract).
FUNCTIONS = {
    "icp": icp_from_arrays,
    "icp_from_moments": icp_from_moments,
    "icp_from_block": icp_from_block,
    "classification_icp": classification_icp,
    "hidden_icp": hidden_icp,
    "nonlinear_icp": nonlinear_icp,
    "invariant_ancestry_search": invariant_ancestry_search_from_arrays,
    "invariant_ancestry_search_from_moments": invariant_ancestry_search_from_moments,
    "ICP": ICP,
    "select_causal_state": select_causal_state,
}


# ------------------------------------------------------------------------------ the data
def _rows(seed=0, n=60):
    rng = np.random.default_rng(seed)
    env = np.repeat([0, 1, 2], n // 3)
    x1 = rng.normal(size=n) + env
    y = 2.0 * x1 + rng.normal(size=n)
    x2 = y + rng.normal(size=n) + (env == 2)
    return np.column_stack([x1, x2]), y, env


def _tables(n=40):
    rng = np.random.default_rng(0)
    tables = []
    for e, scale in enumerate((0.5, 1.0, 2.0)):
        x = rng.normal(size=(n, 2)) * scale
        nxt = x + rng.normal(size=(n, 2))
        tables.append(TransitionTable(x, np.zeros((n, 0)), x[:, 0], nxt, environment=e))
    return tables


def _call(entry, **options):
    """Run entry point ``entry`` on small valid data with ``options``."""
    X, y, env = _rows()
    if entry in ("icp_from_moments", "invariant_ancestry_search_from_moments",
                 "icp_from_block"):
        moments = EnvironmentMoments.from_arrays(X, y, env, 3)
        if entry == "icp_from_block":
            return icp_from_block(moments, [0, 1, 2], response=2, predictors=[0, 1],
                                  feature_names=["a", "b"], **options)
        return FUNCTIONS[entry](moments, ["a", "b"], [0, 1, 2], **options)
    if entry == "classification_icp":
        return classification_icp(X, (y > np.median(y)).astype(int), env, **options)
    if entry == "nonlinear_icp":
        return nonlinear_icp(X, y, env, regressor=LinearRegression(), **options)
    if entry == "ICP":
        return ICP(**options).fit(X, y, environments=env)
    if entry == "select_causal_state":
        return select_causal_state(_tables(), check=False, **options)
    return FUNCTIONS[entry](X, y, env, **options)


# ------------------------------------------------- one message per option, everywhere
#: option -> (bad value, exception, the message every entry point gives, as a regex).
BAD = {
    "alpha": [("0.05", TypeError, re.escape("alpha must be a real number in (0, 1), got str")),
              (1.5, ValueError, re.escape("alpha must lie strictly between 0 and 1, got 1.5"))],
    "family": [("poisson", ValueError,
                re.escape("family must be 'auto', 'gaussian' or 'binomial', got 'poisson'"))],
    # the valid tests are the model's own (registry): the list differs, the message not
    "test": [("bogus", ValueError,
              r"unknown test 'bogus'( for a binary target)?; valid tests are .+ or a "
              r"callable f\(.+\) -> p-value")],
    "max_set_size": [(-1, ValueError, re.escape("max_set_size must be >= 0, got -1")),
                     (1.5, TypeError,
                      re.escape("max_set_size must be an integer or None, got float"))],
    "gof": [(1.5, ValueError, re.escape("gof must lie strictly between 0 and 1, got 1.5")),
            ("x", TypeError, re.escape("gof must be a real number in (0, 1), got str"))],
    "stop_if_empty": [("no", TypeError,
                       re.escape("stop_if_empty must be True or False, got 'no' (str)"))],
    "progress": [("no", TypeError,
                  re.escape("progress must be True, False or None, got 'no' (str)"))],
    "preselection": [("bogus", ValueError,
                      r"unknown preselection 'bogus'; valid: \['[a-z_]+'(, '[a-z_]+')*\] "
                      r"or None")],
    "max_preselected": [(0, ValueError, re.escape("max_preselected must be >= 1, got 0")),
                        (2.5, TypeError,
                         re.escape("max_preselected must be an integer, got float"))],
    "seed": [(-1, ValueError, re.escape("seed must be >= 0, got -1")),
             (1.5, TypeError, r"seed must be an integer(, a numpy Generator or None)?, "
                              r"got float")],
    "n_folds": [(1, ValueError, re.escape("n_folds must be >= 2, got 1"))],
    "tolerance": [(-1.0, ValueError,
                   re.escape("tolerance must be a finite number >= 0, got -1.0")),
                  ("x", TypeError, re.escape("tolerance must be a finite number >= 0, got "
                                             "str"))],
    "n_bootstrap": [(1, ValueError, re.escape("n_bootstrap must be >= 2, got 1"))],
    "intercept": [("yes", TypeError,
                   re.escape("intercept must be True or False, got 'yes' (str)"))],
}

CASES = [pytest.param(entry, option, value, error, message,
                      id=f"{entry}-{option}-{type(value).__name__}")
         for entry, spec in ENTRY_POINTS.items() for option in spec.options
         for value, error, message in BAD[option]]


def test_every_option_has_bad_values():
    assert set(BAD) == set(OPTIONS)


@pytest.mark.parametrize(("entry", "option", "value", "error", "message"), CASES)
def test_every_entry_point_rejects_a_bad_option_with_the_same_message(entry, option, value,
                                                                      error, message):
    with pytest.raises(error) as caught:
        _call(entry, **{option: value})
    assert caught.type is error
    assert re.fullmatch(message, str(caught.value)), str(caught.value)


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
def test_the_options_are_checked_before_the_data(entry):
    """A bad option is reported even when the data are bad too (nothing is read first)."""
    if entry in ("icp_from_moments", "icp_from_block",
                 "invariant_ancestry_search_from_moments"):
        pytest.skip("takes moments, which are checked with the data they came from")
    X, y, env = _rows()
    X = X.copy()
    X[0, 0] = np.nan
    with pytest.raises(TypeError, match="alpha must be a real number"):
        if entry == "ICP":
            ICP(alpha="x").fit(X, y, environments=env)
        elif entry == "select_causal_state":
            select_causal_state([object()], alpha="x")
        else:
            FUNCTIONS[entry](X, y, env, alpha="x")


def test_check_options_refuses_an_option_the_entry_point_does_not_take():
    with pytest.raises(TypeError, match=r"check_options\('hidden_icp'\) got \['seed'\]"):
        check_options("hidden_icp", alpha=0.1, seed=0)


# ------------------------------------------------ the contract, the signatures, the docs
def _signature_options(entry):
    params = inspect.signature(FUNCTIONS[entry]).parameters
    return {name: p.default for name, p in params.items() if name in OPTIONS}


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
def test_the_contract_matches_the_signature(entry):
    spec = ENTRY_POINTS[entry]
    found = _signature_options(entry)
    assert set(found) == set(spec.options)
    for name, default in found.items():
        assert default == spec.default(name), name
        assert (spec.reason(name) is None) == (default == OPTIONS[name].default), name


def test_misa_settings_has_the_defaults_of_select_causal_state():
    settings = inspect.signature(MisaSettings.from_arguments).parameters
    for name, default in _signature_options("select_causal_state").items():
        assert settings[name].default == default, name


def test_icp_options_holds_every_option_but_the_level():
    from dataclasses import fields

    assert [f.name for f in fields(ICPOptions)] == [n for n in OPTIONS if n != "alpha"]
    assert all(f.default == OPTIONS[f.name].default for f in fields(ICPOptions))


def _markdown_table(text, header):
    """The rows of the markdown table whose header line starts with ``header``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header))
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip().strip("|").split(" | ")])
    return rows


def _code(cell):
    """The Python value of a markdown code span ``cell``."""
    return ast.literal_eval(cell.strip("`"))


DOCS = (ROOT / "docs" / "icp_more.md").read_text()


def test_the_docs_defaults_table_matches_the_signatures():
    rows = _markdown_table(DOCS, "| option | default |")
    differing = {(r[0].strip("`"), r[1].strip("`")): _code(r[2])
                 for r in _markdown_table(DOCS, "| entry point | option |")}
    assert [r[0].strip("`") for r in rows] == list(OPTIONS)
    for option, default, _, taken_by in rows:
        name = option.strip("`")
        takers = set(FUNCTIONS) if taken_by == "all ten" else set(
            re.findall(r"`([A-Za-z_]+)`", taken_by))
        assert takers == {e for e in FUNCTIONS if name in _signature_options(e)}, name
        for entry in takers:
            actual = _signature_options(entry)[name]
            assert actual == differing.get((entry, name), _code(default)), (entry, name)
    for (entry, name), value in differing.items():
        assert _signature_options(entry)[name] == value != OPTIONS[name].default


def test_the_docs_give_the_reasons_of_the_contract():
    rows = _markdown_table(DOCS, "| entry point | option |")
    assert {(r[0].strip("`"), r[1].strip("`")): r[3] for r in rows} == {
        (entry, name): why for entry, spec in ENTRY_POINTS.items()
        for name, _, why in spec.differences}


def _squash(text):
    return " ".join(text.split())


@pytest.mark.parametrize(("entry", "option"), [
    (entry, name) for entry, spec in ENTRY_POINTS.items() for name, _, _ in spec.differences])
def test_each_differing_default_is_explained_in_its_docstring(entry, option):
    why = ENTRY_POINTS[entry].reason(option)
    assert _squash(why) in _squash(inspect.getdoc(FUNCTIONS[entry])), (entry, option)


def _parameter_entries(doc):
    """``{name: (header type, description)}`` of a numpydoc Parameters section."""
    section = re.search(r"^Parameters\n-+\n(.*?)(?=^\w[\w ]*\n-+\n|\Z)", doc, re.S | re.M)
    entries, header, body = {}, None, []
    for line in (section.group(1) if section else "").splitlines():
        if line and not line.startswith(" "):
            if header is not None and header.rstrip().endswith(",") and not body:
                header += " " + line
                continue
            if header is not None:
                entries[header] = " ".join(body)
            header, body = line, []
        elif line.strip():
            body.append(line.strip())
    if header is not None:
        entries[header] = " ".join(body)
    out = {}
    for head, text in entries.items():
        names, _, kind = head.partition(" : ")
        for name in names.split(","):
            out[name.strip()] = (kind, text)
    return out


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
def test_the_docstring_headers_state_the_signature_defaults(entry):
    entries = _parameter_entries(inspect.getdoc(FUNCTIONS[entry]))
    for name, default in _signature_options(entry).items():
        kind, _ = entries[name]  # every option is documented
        stated = re.search(r", default (.+)$", kind)
        if stated:
            assert ast.literal_eval(stated.group(1)) == default, (entry, name)
        elif kind.endswith("optional"):
            assert default is None, (entry, name)


@pytest.mark.parametrize("entry", list(ENTRY_POINTS))
def test_docstrings_that_describe_a_shared_option_use_its_text(entry):
    entries = _parameter_entries(inspect.getdoc(FUNCTIONS[entry]))
    for name in ENTRY_POINTS[entry].options:
        shared = OPTIONS[name].doc
        kind, text = entries[name]
        if shared and text and not text.startswith("As in") and kind:
            assert _squash(shared) in _squash(text), (entry, name)


# ------------------------------------------------------- one test per documented exception
def test_hidden_icp_runs_at_alpha_0_1_by_default():
    X, y, env = _rows(n=300)
    default = hidden_icp(X, y, env)
    assert default.alpha == 0.1
    assert default.to_dict() == hidden_icp(X, y, env, alpha=0.1).to_dict()


def test_nonlinear_icp_defaults_to_its_own_residual_test():
    X, y, env = _rows()
    result = nonlinear_icp(X, y, env, regressor=LinearRegression())
    assert result.test == "residual_distribution"
    with pytest.raises(ValueError, match="unknown test 'approximate'; valid tests are "
                                         r"\['residual_distribution'"):
        nonlinear_icp(X, y, env, test="approximate")


def test_nonlinear_icp_prunes_by_default_and_keeps_the_estimate():
    X, y, env = _rows(n=300)
    X = np.column_stack([X, np.random.default_rng(5).normal(size=300)])
    pruned = nonlinear_icp(X, y, env, regressor=LinearRegression())
    full = nonlinear_icp(X, y, env, regressor=LinearRegression(), stop_if_empty=False)
    assert not pruned.complete and full.complete
    assert len(pruned.set_pvalues) < len(full.set_pvalues)  # fewer cross-fits
    assert pruned.causal_set == full.causal_set


def test_the_estimator_is_silent_by_default(monkeypatch):
    from icp_rl.causal import estimator

    seen = {}

    def spy(*args, **kwargs):
        seen.update(kwargs)
        return icp_from_arrays(*args, **kwargs)

    monkeypatch.setattr(estimator, "icp_from_arrays", spy)
    X, y, env = _rows()
    ICP().fit(X, y, environments=env)
    assert seen["progress"] is False


def test_select_causal_state_takes_the_models_own_test():
    assert MisaSettings.from_arguments().search.test == "approximate"
    nonlinear = MisaSettings.from_arguments(model="nonlinear")
    assert nonlinear.search.test == "prediction_gain"
    with pytest.raises(ValueError, match="unknown test 'exact'; valid tests are "
                                         r"\['residual_distribution'"):
        MisaSettings.from_arguments(model="nonlinear", test="exact")


def test_select_causal_state_cross_fits_on_two_folds():
    assert MisaSettings.from_arguments(model="nonlinear").search.n_folds == 2
    assert check_options("nonlinear_icp", alpha=0.05).options.n_folds is None  # 5 folds


def test_the_tests_are_the_models_own():
    X, y, env = _rows()
    binary = (y > np.median(y)).astype(int)
    assert icp_from_arrays(X, binary, env, test="bootstrap").test == "logistic:bootstrap"
    assert invariant_ancestry_search_from_arrays(X, binary, env, test="bootstrap").test == \
        "logistic:bootstrap"
    with pytest.raises(ValueError, match=r"unknown test 'bootstrap'; valid tests are "
                                         r"\['approximate', 'normal', 'exact', 'robust'\]"):
        icp_from_arrays(X, y, env, test="bootstrap")
    with pytest.raises(ValueError, match="test='robust' needs the rows"):
        _call("icp_from_block", test="robust")


@pytest.mark.parametrize(("entry", "kwargs", "message"), [
    ("icp_from_block", {"preselection": "stability"},
     "preselection 'stability' is not available from moments (it resamples the rows, "
     "which moments do not keep: run icp_rl.icp on the rows); valid: ['lasso', "
     "'boosting'] or None"),
    ("nonlinear_icp", {"preselection": "lasso"},
     "preselection 'lasso' is not available with nonlinear ICP; valid: ['random_forest'] "
     "or None"),
    ("icp", {"preselection": "random_forest"},
     "preselection 'random_forest' is not available with linear ICP; valid: ['lasso', "
     "'stability', 'boosting'] or None"),
    ("ICP", {"preselection": "random_forest"},
     "preselection 'random_forest' is not available with linear ICP; valid: ['lasso', "
     "'stability', 'boosting'] or None"),
    ("select_causal_state", {"preselection": "random_forest"},
     "preselection 'random_forest' is not available with model='linear'; valid: ['lasso', "
     "'stability', 'boosting'] or None"),
    ("select_causal_state", {"preselection": "lasso", "model": "nonlinear"},
     "preselection 'lasso' is not available with a nonlinear model; valid: "
     "['random_forest'] or None"),
])
def test_the_preselections_are_the_entry_points_own(entry, kwargs, message):
    with pytest.raises(ValueError) as caught:
        _call(entry, **kwargs)
    assert str(caught.value) == message


def test_numpy_seeds_where_the_draws_are_numpys_only():
    X, y, env = _rows()
    binary = (y > np.median(y)).astype(int)
    for seed in (None, np.random.default_rng(3)):
        classification_icp(X, binary, env, test="bootstrap", n_bootstrap=20, seed=seed)
        icp_from_arrays(X, y, env, seed=seed)
        invariant_ancestry_search_from_arrays(X, y, env, seed=seed)
    for entry in ("nonlinear_icp", "select_causal_state"):
        with pytest.raises(TypeError) as caught:
            _call(entry, seed=np.random.default_rng(3))
        assert str(caught.value) == "seed must be an integer, got Generator"
    with pytest.raises(TypeError) as caught:
        icp_from_arrays(X, y, env, seed="1")
    assert str(caught.value) == "seed must be an integer, a numpy Generator or None, got str"


def test_n_folds_none_only_in_nonlinear_icp():
    X, y, env = _rows()
    assert nonlinear_icp(X, y, env, regressor=LinearRegression(), n_folds=None).complete \
        is not None
    with pytest.raises(TypeError) as caught:
        MisaSettings.from_arguments(model="nonlinear", n_folds=None)
    assert str(caught.value) == "n_folds must be an integer, got NoneType"
    with pytest.raises(ValueError, match="n_folds applies to the residual tests"):
        nonlinear_icp(X, y, env, test="target_prediction", n_folds=5)


def test_a_binary_targets_stop_if_empty_only_stops():
    """Logistic ICP tests the supersets of the running intersection, linear ICP skips
    them: on data whose estimate stays {X1}, the logistic search stays complete."""
    rng = np.random.default_rng(3)
    env = np.repeat([0, 1, 2], 400)
    x1 = rng.normal(size=1200) + env
    X = np.column_stack([x1, rng.normal(size=1200)])
    binary = (rng.random(1200) < 1 / (1 + np.exp(-(2 * x1 - 2)))).astype(int)
    logistic = classification_icp(X, binary, env, stop_if_empty=True)
    assert logistic.causal_set == frozenset({0}) and logistic.complete
    assert frozenset({0, 1}) in logistic.set_pvalues
    linear = icp_from_arrays(X, 2.0 * x1 + rng.normal(size=1200), env, stop_if_empty=True)
    assert linear.causal_set == frozenset({0}) and not linear.complete
    assert frozenset({0, 1}) not in linear.set_pvalues


def test_icp_rl_icp_forwards_to_the_same_checks():
    X, y, env = _rows()
    with pytest.raises(ValueError) as caught:
        icp_rl.icp(X, y, env, max_preselected=0)
    assert str(caught.value) == "max_preselected must be >= 1, got 0"
