"""icp_rl: Invariant Causal Prediction and causal state abstractions for block MDPs.

The top-level namespace holds the everyday entry points; see [`icp_rl.causal`][icp_rl.causal] for
the statistics, [`icp_rl.rl`][icp_rl.rl] for reinforcement-learning adapters and environments, and
[`icp_rl.abstractions`][icp_rl.abstractions] for state abstractions.
"""

# icp and invariant_ancestry_search on arrays (icp_rl.causal.icp_from_arrays,
# invariant_ancestry_search_from_arrays) and tables (Parquet, Dask, DataFrames)
from ._icp_front import icp, invariant_ancestry_search
from .abstractions import CausalStateResult, model_irrelevance_test, select_causal_state
from .causal import IASResult, ICPResult, hidden_icp, nonlinear_icp


def __getattr__(name: str):
    # The scikit-learn estimator is imported on first use: scikit-learn costs ~0.3 s.
    if name == "ICP":
        from .causal.estimator import ICP

        return ICP
    raise AttributeError(f"module 'icp_rl' has no attribute {name!r}")


__version__ = "0.1.0"

__all__ = ["icp", "ICP", "ICPResult", "hidden_icp", "nonlinear_icp",
           "invariant_ancestry_search", "IASResult", "select_causal_state",
           "CausalStateResult", "model_irrelevance_test", "__version__"]
