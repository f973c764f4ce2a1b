"""icp_rl reproduces R's InvariantCausalPrediction 0.8 on the shared reference datasets."""

from __future__ import annotations

import pytest
from r_fixtures import (
    FIXTURES,
    check_coefficients,
    check_decisions,
    check_environments,
    check_intervals,
    check_set_pvalues,
    load_case,
)

import icp_rl

CASES = sorted(p.name.split(".")[0] for p in (FIXTURES / "r_icp").glob("s*.r.json"))
RTOL = 1e-6


def test_every_fixture_is_found():
    assert len(CASES) == 8


@pytest.fixture(scope="module", params=CASES)
def case(request):
    X, y, env, ref = load_case("r_icp", request.param)
    result = icp_rl.icp(X, y, env, alpha=ref["settings"]["alpha"], progress=False)
    return result, ref


def test_environments_in_order_of_appearance(case):
    check_environments(*case)


def test_every_set_pvalue(case):
    check_set_pvalues(*case, RTOL)


def test_accepted_sets_estimate_pvalues_and_rejection(case):
    check_decisions(*case, RTOL)


def test_confidence_intervals_and_maximin(case):
    check_intervals(*case, RTOL)


def test_coefficients_in_accepted_sets(case):
    check_coefficients(*case, RTOL)
