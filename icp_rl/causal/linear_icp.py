"""Old path of [`icp`][icp_rl.causal.glm_icp.front.icp] and
[`icp_from_moments`][icp_rl.causal.glm_icp.linear.icp_from_moments] (now in
``icp_rl.causal.glm_icp``), kept so that existing imports work."""

from .glm_icp.front import icp
from .glm_icp.linear import MAX_EXHAUSTIVE_SETS, icp_from_moments

__all__ = ["icp", "icp_from_moments", "MAX_EXHAUSTIVE_SETS"]
