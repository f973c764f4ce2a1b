"""Statistics: invariant causal prediction, invariance tests, sufficient statistics.

The tree, by floor, from the top down: a module imports only from its own floor and the
floors below it (the two leaves ``plots`` and ``preselection`` import nothing from
``icp_rl.causal``, so any floor may use them).

- the methods (the front doors): ``front``
  ([`icp_from_arrays`][icp_rl.causal.icp_from_arrays] on rows: input
  checks, covariates, candidates, preselection, dispatch to the linear or the logistic
  engine), ``ancestry``
  ([`invariant_ancestry_search_from_arrays`][icp_rl.causal.invariant_ancestry_search_from_arrays]),
  ``hidden_icp`` (ICP under hidden variables), ``nonlinear_icp`` (nonlinear ICP),
  ``estimator`` (the scikit-learn selector ``ICP``), and the leaves ``preselection`` (lasso,
  stability, boosting) and ``plots``;
- ``engines/``: linear and logistic ICP (``linear.icp_from_moments`` on the Gram-matrix
  engine ``_gram``, its row-accurate refits ``_row_factors`` and notes ``_diagnostics``;
  ``logistic.classification_icp``; ``block.icp_from_block`` from the moments of a wider
  table; ``_restrict``, a search on some of the columns);
- ``search/``: the subset search (``walk``, the chunked walk both engines share, and its
  result; ``one_by_one``, nonlinear ICP's walk; ``minimal``, the minimal accepted sets of
  ancestry search and the minimal hitting sets of nonlinear ICP);
- ``invariance/``: the invariance tests (``registry``, the one resolver of ``test=`` for
  linear, logistic and nonlinear ICP; ``linear``, the approximate and exact tests;
  ``robust``; ``nonlinear``; ``regression``, the regression tests from moments) and
  ``results/``: the result objects (``icp``: ``ICPResult``, ``SetCoefficients``,
  ``EnvironmentSummary``; ``ancestry``: ``IASResult``; ``hidden``: ``HiddenICPResult``;
  ``nonlinear``: ``NonlinearICPResult``);
- ``options``, on the floor of ``invariance/`` (it resolves ``test=`` with the registry):
  the options of every entry point, declared once and checked by one function,
  ``check_options``, that every method and engine calls first;
- the ground floor, importing nothing from ``icp_rl.causal`` but each other: ``moments``
  (sufficient statistics), ``search/sets`` (the enumeration of candidate sets and the store
  of their p-values), ``results/base`` (the contract every result object follows, and the
  JSON helpers ``json_float`` and ``json_label``), the compiled kernels ``_kernels``
  (numba, optional) and
  ``_kernels_numba``, ``_linalg`` (batched small linear algebra), ``_validation`` (argument
  checks) and ``_names``;
- ``scm/``, on its own: the simulator with known causal truth (``model.SCM``,
  ``interventions``, random ``generators``).

The public names are those below (most also as ``icp_rl.<name>``); the modules behind them
may move. [`icp_rl.icp`][icp_rl.icp] and
[`icp_rl.invariant_ancestry_search`][icp_rl.invariant_ancestry_search], which also take
table sources (``icp_rl.io``, which this package may not import), live above it and run
``icp_from_arrays`` and ``invariant_ancestry_search_from_arrays`` on arrays.
"""

from ._kernels import load_compiled_kernels
from .ancestry import (
    IASResult,
    invariant_ancestry_search_from_arrays,
    invariant_ancestry_search_from_moments,
)
from .engines.linear import icp_from_moments
from .engines.logistic import classification_icp
from .front import icp_from_arrays
from .hidden_icp import HiddenICPResult, hidden_icp
from .moments import EnvironmentMoments, Moments
from .nonlinear_icp import NonlinearICPResult, nonlinear_icp
from .results.icp import EnvironmentSummary, ICPResult, SetCoefficients

__all__ = [
    "icp_from_arrays",
    "icp_from_moments",
    "load_compiled_kernels",
    "invariant_ancestry_search_from_arrays",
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
