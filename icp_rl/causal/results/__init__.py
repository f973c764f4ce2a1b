"""The result objects, with their summaries, tables, JSON and plots.

- [`icp`][icp_rl.causal.results.icp]: ``ICPResult``, ``SetCoefficients`` and
  ``EnvironmentSummary`` (linear and logistic ICP), and the JSON helpers of every result;
- [`ancestry`][icp_rl.causal.results.ancestry]: ``IASResult`` (invariant ancestry search);
- [`hidden`][icp_rl.causal.results.hidden]: ``HiddenICPResult`` (ICP under hidden
  variables);
- [`nonlinear`][icp_rl.causal.results.nonlinear]: ``NonlinearICPResult``.

They build on [`search.sets`][icp_rl.causal.search.sets] (the stores of sets and p-values)
and nothing else of ``icp_rl.causal`` (plots are imported when drawn). The public names are
exported by [`icp_rl.causal`][icp_rl.causal]. This package's ``__init__`` imports nothing.
"""
