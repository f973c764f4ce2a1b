"""State abstractions: linear MISA (here) and neural MISA (``icp_rl.abstractions.neural``,
needs torch)."""

from .causal_state import CausalStateResult
from .linear_misa import as_environment_table, select_causal_state

__all__ = ["CausalStateResult", "select_causal_state", "as_environment_table"]
