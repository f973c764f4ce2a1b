"""Old path of [`icp_rl.causal.glm_icp.invariance_tests`][icp_rl.causal.glm_icp.invariance_tests],
kept so that existing imports work."""

from .glm_icp.invariance_tests import (
    TEST_NAMES,
    approximate_pvalues,
    callable_pvalues,
    exact_pvalues,
    resolve_test,
    variance_ratio_pvalues,
    welch_pvalues,
)

__all__ = ["TEST_NAMES", "approximate_pvalues", "callable_pvalues", "exact_pvalues", "resolve_test",
           "variance_ratio_pvalues", "welch_pvalues"]
