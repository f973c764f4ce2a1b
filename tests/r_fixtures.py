"""Shared checks of icp_rl results against R's InvariantCausalPrediction fixtures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

FIXTURES = Path(__file__).parent / "fixtures"
EPS = np.finfo(float).eps


def load_case(folder: str, name: str):
    """(X DataFrame, y, environment labels, R's output) of one fixture."""
    data = pd.read_csv(FIXTURES / folder / f"{name}.csv.gz", dtype={"E": str})
    with open(FIXTURES / folder / f"{name}.r.json") as fh:
        ref = json.load(fh)
    X = data[[c for c in data.columns if c.startswith("X")]]
    return X, data["Y"].to_numpy(), data["E"].to_numpy(), ref


def assert_matches_r(ours, theirs, n_environments: int, rtol: float) -> None:
    """Relative agreement, except below R's cancellation floor.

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
    np.testing.assert_allclose(ours[~tiny], theirs[~tiny], rtol=rtol, atol=0)


def check_environments(result, ref) -> None:
    assert list(result.environments.labels) == [e["label"] for e in ref["environments"]]
    assert list(result.environments.sizes) == [e["n"] for e in ref["environments"]]


def check_set_pvalues(result, ref, rtol: float) -> None:
    K = len(ref["environments"])
    assert len(result.set_pvalues) == len(ref["tested_sets"])
    for entry in ref["tested_sets"]:
        s = frozenset(i - 1 for i in entry["indices"])
        assert_matches_r(result.set_pvalues[s], entry["pvalue"], K, rtol)
    assert_matches_r(result.set_pvalues[frozenset()], ref["empty_set_pvalue"], K, rtol)


def check_decisions(result, ref, rtol: float) -> None:
    """Accepted sets, estimate, model rejection, best p-value, per-variable p-values."""
    K = len(ref["environments"])
    expected = {frozenset(i - 1 for i in s["indices"]) for s in ref["accepted_sets"]}
    assert set(result.accepted_sets) == expected
    assert result.causal_names == tuple(ref["intersection"]["names"])
    assert result.model_rejected == ref["modelReject"]
    assert_matches_r(result.best_pvalue, ref["bestModel"], K, rtol)
    assert_matches_r(result.pvalues, [ref["pvalues"][n] for n in result.feature_names], K,
                     rtol)


def check_intervals(result, ref, rtol: float) -> None:
    if ref["conf_int"] is None:
        assert result.conf_int is None and result.maximin is None
        return
    lower = [c["lower"] for c in ref["conf_int"]]
    upper = [c["upper"] for c in ref["conf_int"]]
    np.testing.assert_allclose(result.conf_int[:, 0], lower, rtol=rtol, atol=1e-12)
    np.testing.assert_allclose(result.conf_int[:, 1], upper, rtol=rtol, atol=1e-12)
    mm = [ref["maximin_coefficients"][n] for n in result.feature_names]
    np.testing.assert_allclose(result.maximin, mm, rtol=rtol, atol=1e-12)


def check_coefficients(result, ref, rtol: float) -> None:
    for j, name in enumerate(result.feature_names):
        est, se = result.coefficients.for_variable(j)
        r = ref["coefficients_in_accepted_sets"][name]
        np.testing.assert_allclose(np.sort(est), np.sort(np.atleast_1d(r["estimate"])),
                                   rtol=rtol, atol=1e-12)
        np.testing.assert_allclose(np.sort(se), np.sort(np.atleast_1d(r["std_error"])),
                                   rtol=rtol, atol=1e-12)
