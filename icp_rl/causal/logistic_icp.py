"""Old path of [`classification_icp`][icp_rl.causal.glm_icp.logistic.classification_icp] (now
in ``icp_rl.causal.glm_icp.logistic``), kept so that existing imports work."""

from .glm_icp.logistic import GLM_EPSILON, GLM_MAXIT, classification_icp

__all__ = ["classification_icp", "GLM_EPSILON", "GLM_MAXIT"]
