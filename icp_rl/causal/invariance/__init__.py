"""Invariance tests: one p-value per candidate set for "y given X_S is the same in every
environment", and the regression tests built on the same statistics.

- [`registry`][icp_rl.causal.invariance.registry]: the tests each model offers and the one
  resolver of the ``test=`` argument (linear, logistic and nonlinear ICP);
- [`linear`][icp_rl.causal.invariance.linear]: the approximate and exact tests of linear
  ICP, vectorised over sets, from the Gram-matrix engine's statistics (and a callable test
  on the rows);
- [`robust`][icp_rl.causal.invariance.robust]: the Welch/Brown-Forsythe test, whose level
  holds under heavy-tailed or skewed noise (needs the residuals);
- [`nonlinear`][icp_rl.causal.invariance.nonlinear]: the tests of nonlinear ICP, from a
  flexible regression (residual distributions, target prediction, prediction gain);
- [`regression`][icp_rl.causal.invariance.regression]: which regressors matter for a
  response, from per-environment moments (used by MISA and the model-irrelevance check).

This package's ``__init__`` imports nothing: import the module you need.
"""
