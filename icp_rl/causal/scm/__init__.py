"""Structural causal model (SCM) simulator with known causal truth.

Mechanisms are ``X_j := c_j + sum_i w_ij * f_j(X_i) + sd_j * eps_j`` on a DAG of
named variables with a designated ``target``: ``f_j`` is the identity (linear
SCM) or a smooth nonlinearity chosen per node, and ``eps_j`` has mean 0 and
variance 1 (Gaussian, Laplace, uniform or Student t, rescaled). Environments
are sets of [`Intervention`][icp_rl.causal.scm.Intervention]; the model knows which predictor sets
``S`` make ``P(target | X_S)`` invariant across environments.

The package: ``model`` holds the SCM itself, ``interventions`` the interventions and noise
draws, and ``generators`` the random SCMs and environments.
"""

from .generators import random_environments, random_interventions, random_scm
from .interventions import (
    INTERVENTION_KINDS,
    NOISE_KINDS,
    NONLINEARITIES,
    Intervention,
    intervened_variables,
)
from .model import SCM, LinearSCM

__all__ = ["INTERVENTION_KINDS", "NOISE_KINDS", "NONLINEARITIES", "SCM", "Intervention",
           "LinearSCM", "intervened_variables", "random_environments", "random_interventions",
           "random_scm"]
