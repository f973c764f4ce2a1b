"""Statistics: invariant causal prediction, invariance tests, sufficient statistics.

Layout:

- ``glm_icp/``: ICP of (generalised) linear models, R's ``ICP``: the front door
  ``front.icp``, the subset search both engines share (``search``), the engines per model
  (``linear.icp_from_moments`` on the Gram-matrix engine ``_engine``/``_kernels``,
  ``logistic.classification_icp``), ``block.icp_from_block`` and the invariance tests of one
  set (``invariance_tests``, ``robust_test``);
- ``nonlinear_icp``, ``nonlinear_tests``: nonlinear ICP; ``hidden_icp``: ICP with hidden
  variables; ``ancestry``, ``ancestry_result``: invariant ancestry search (built on ICP);
- ``scm/``: the simulator with known causal truth (``model.SCM``, ``interventions``,
  random ``generators``);
- shared by all of them: ``moments`` (sufficient statistics), ``result`` (``ICPResult``),
  ``preselection``, ``regression_tests``, ``estimator`` (the scikit-learn ``ICP``), ``plots``
  and the private ``_validation``, ``_names``, ``_subsets``, ``_linalg``.

``linear_icp``, ``logistic_icp``, ``block_icp``, ``invariance_tests``, ``robust_test`` and
``scm_random`` are the old module paths, kept as aliases of their new homes.
"""

from .ancestry import (
    IASResult,
    invariant_ancestry_search,
    invariant_ancestry_search_from_moments,
)
from .glm_icp import classification_icp, icp, icp_from_moments
from .glm_icp._kernels import load_compiled_kernels
from .hidden_icp import HiddenICPResult, hidden_icp
from .moments import EnvironmentMoments, Moments
from .nonlinear_icp import NonlinearICPResult, nonlinear_icp
from .result import EnvironmentSummary, ICPResult, SetCoefficients

__all__ = [
    "icp",
    "icp_from_moments",
    "load_compiled_kernels",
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
