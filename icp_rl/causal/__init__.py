"""Statistics: invariant causal prediction, invariance tests, sufficient statistics."""

from .ancestry import (
    IASResult,
    invariant_ancestry_search,
    invariant_ancestry_search_from_moments,
)
from .glm_icp import classification_icp, icp, icp_from_moments
from .hidden_icp import HiddenICPResult, hidden_icp
from .moments import EnvironmentMoments, Moments
from .nonlinear_icp import NonlinearICPResult, nonlinear_icp
from .result import EnvironmentSummary, ICPResult, SetCoefficients

__all__ = [
    "icp",
    "icp_from_moments",
    "invariant_ancestry_search",
    "invariant_ancestry_search_from_moments",
    "IASResult",
    "classification_icp",
    "hidden_icp",
    "HiddenICPResult",
    "nonlinear_icp",
    "NonlinearICPResult",
    "ICPResult",
    "SetCoefficients",
    "EnvironmentSummary",
    "EnvironmentMoments",
    "Moments",
]
