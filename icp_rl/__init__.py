"""icp_rl: Invariant Causal Prediction and causal state abstractions for block MDPs.

The top-level namespace holds the everyday entry points; see :mod:`icp_rl.causal` for the
statistics and :mod:`icp_rl.rl` for reinforcement-learning adapters.
"""

from .causal import ICPResult, icp
from .causal.estimator import ICP

__version__ = "0.1.0"

__all__ = ["icp", "ICP", "ICPResult", "__version__"]
