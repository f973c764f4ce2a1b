"""ICP of generalised linear models: R's ``ICP`` (Peters, Buehlmann & Meinshausen, 2016).

- [`front`][icp_rl.causal.glm_icp.front]: the front door ``icp()`` (input checks, covariates,
  candidates, preselection, dispatch by family);
- [`search`][icp_rl.causal.glm_icp.search]: the subset search both engines share (accepted
  sets, intervals, the result);
- [`linear`][icp_rl.causal.glm_icp.linear]: ``icp_from_moments``, the Gaussian family on the
  Gram-matrix engine (``_engine``, ``_kernels``, ``_row_factors``, ``_diagnostics``);
- [`logistic`][icp_rl.causal.glm_icp.logistic]: ``classification_icp``, the binomial family;
- [`block`][icp_rl.causal.glm_icp.block]: ``icp_from_block``, ICP from the moments of a wider
  table;
- [`invariance_tests`][icp_rl.causal.glm_icp.invariance_tests] and
  [`robust_test`][icp_rl.causal.glm_icp.robust_test]: the tests of one set's residuals.
"""

from .block import icp_from_block
from .front import icp
from .linear import MAX_EXHAUSTIVE_SETS, icp_from_moments
from .logistic import classification_icp

__all__ = ["icp", "icp_from_moments", "icp_from_block", "classification_icp",
           "MAX_EXHAUSTIVE_SETS"]
