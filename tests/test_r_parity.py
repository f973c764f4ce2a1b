"""icp_rl reproduces R's InvariantCausalPrediction 0.8 on the shared reference datasets."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import icp_rl

FIXTURES = Path(__file__).parent / "fixtures" / "r_icp"
CASES = sorted(p.name.split(".")[0] for p in FIXTURES.glob("s*.r.json"))
RTOL = 1e-6
EPS = np.finfo(float).eps


def assert_matches_r(ours, theirs, n_environments: int) -> None:
    """Relative 1e-6 agreement, except below R's cancellation floor.

    R's var.test computes the upper tail as ``1 - pf(F)``, which cancels to exactly 0 once
    the true tail is below machine epsilon; icp_rl computes the tail directly. After the
    factors 2 (two-sided), 2 (min of two tests) and K - 1 (Bonferroni), any p-value below
    ``4 (K - 1) eps`` may come out of R as 0 or as a number with no correct digits. Such
    values are only required to be below that floor on both sides.
    """
    ours = np.atleast_1d(np.asarray(ours, dtype=float))
    theirs = np.atleast_1d(np.asarray(theirs, dtype=float))
    floor = 4 * max(n_environments - 1, 1) * EPS
    tiny = theirs <= floor
    assert np.all(ours[tiny] <= floor), (ours[tiny], theirs[tiny])
    np.testing.assert_allclose(ours[~tiny], theirs[~tiny], rtol=RTOL, atol=0)


def load_case(name: str):
    data = pd.read_csv(FIXTURES / f"{name}.csv.gz", dtype={"E": str})
    with open(FIXTURES / f"{name}.r.json") as fh:
        ref = json.load(fh)
    X = data[[c for c in data.columns if c.startswith("X")]]
    return X, data["Y"].to_numpy(), data["E"].to_numpy(), ref


def test_every_fixture_is_found():
    assert len(CASES) == 8


@pytest.fixture(scope="module", params=CASES)
def case(request):
    X, y, env, ref = load_case(request.param)
    result = icp_rl.icp(X, y, env, alpha=ref["settings"]["alpha"], progress=False)
    return result, ref


def test_environments_in_order_of_appearance(case):
    result, ref = case
    assert list(result.environments.labels) == [e["label"] for e in ref["environments"]]
    assert list(result.environments.sizes) == [e["n"] for e in ref["environments"]]


def test_every_set_pvalue(case):
    result, ref = case
    assert len(result.set_pvalues) == len(ref["tested_sets"])
    for entry in ref["tested_sets"]:
        s = frozenset(i - 1 for i in entry["indices"])
        assert_matches_r(result.set_pvalues[s], entry["pvalue"], len(ref["environments"]))
    assert_matches_r(result.set_pvalues[frozenset()], ref["empty_set_pvalue"],
                     len(ref["environments"]))


def test_accepted_sets_and_estimate(case):
    result, ref = case
    expected = {frozenset(i - 1 for i in s["indices"]) for s in ref["accepted_sets"]}
    assert set(result.accepted_sets) == expected
    assert result.causal_names == tuple(ref["intersection"]["names"])
    assert result.model_rejected == ref["modelReject"]
    assert_matches_r(result.best_pvalue, ref["bestModel"], len(ref["environments"]))


def test_per_variable_pvalues(case):
    result, ref = case
    expected = [ref["pvalues"][n] for n in result.feature_names]
    assert_matches_r(result.pvalues, expected, len(ref["environments"]))


def test_confidence_intervals_and_maximin(case):
    result, ref = case
    if ref["conf_int"] is None:
        assert result.conf_int is None and result.maximin is None
        return
    lower = [c["lower"] for c in ref["conf_int"]]
    upper = [c["upper"] for c in ref["conf_int"]]
    np.testing.assert_allclose(result.conf_int[:, 0], lower, rtol=RTOL, atol=1e-12)
    np.testing.assert_allclose(result.conf_int[:, 1], upper, rtol=RTOL, atol=1e-12)
    mm = [ref["maximin_coefficients"][n] for n in result.feature_names]
    np.testing.assert_allclose(result.maximin, mm, rtol=RTOL, atol=1e-12)


def test_coefficients_in_accepted_sets(case):
    result, ref = case
    for j, name in enumerate(result.feature_names):
        est, se = result.coefficients.for_variable(j)
        ref_est = ref["coefficients_in_accepted_sets"][name]["estimate"]
        ref_se = ref["coefficients_in_accepted_sets"][name]["std_error"]
        ref_est = [ref_est] if np.isscalar(ref_est) else ref_est
        ref_se = [ref_se] if np.isscalar(ref_se) else ref_se
        np.testing.assert_allclose(np.sort(est), np.sort(ref_est), rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(np.sort(se), np.sort(ref_se), rtol=RTOL, atol=1e-12)
