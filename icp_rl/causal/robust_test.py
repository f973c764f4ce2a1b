"""Old path of [`icp_rl.causal.glm_icp.robust_test`][icp_rl.causal.glm_icp.robust_test], kept
so that existing imports work."""

from .glm_icp.robust_test import brown_forsythe_pvalues, robust_pvalues

__all__ = ["brown_forsythe_pvalues", "robust_pvalues"]
