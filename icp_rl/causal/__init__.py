"""Statistics: invariant causal prediction, invariance tests, sufficient statistics."""

from .linear_icp import icp, icp_from_moments
from .moments import EnvironmentMoments, Moments
from .result import EnvironmentSummary, ICPResult, SetCoefficients

__all__ = [
    "icp",
    "icp_from_moments",
    "ICPResult",
    "SetCoefficients",
    "EnvironmentSummary",
    "EnvironmentMoments",
    "Moments",
]
