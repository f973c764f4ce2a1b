"""Old path of [`icp_from_block`][icp_rl.causal.glm_icp.block.icp_from_block] (now in
``icp_rl.causal.glm_icp.block``), kept so that existing imports work."""

from .glm_icp.block import icp_from_block

__all__ = ["icp_from_block"]
