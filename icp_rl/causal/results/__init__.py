"""The result objects, with their summaries, tables, JSON and plots.

- [`base`][icp_rl.causal.results.base]: the contract every result follows
  (``ResultBase``: ``summary``, ``to_dict``, ``to_json``, ``to_frame``, ``summary_frame``,
  ``notes``, ``plot`` where one makes sense) and the public JSON helpers ``json_float``
  and ``json_label``; a ground-floor module;
- [`icp`][icp_rl.causal.results.icp]: ``ICPResult``, ``SetCoefficients`` and
  ``EnvironmentSummary`` (linear and logistic ICP);
- [`ancestry`][icp_rl.causal.results.ancestry]: ``IASResult`` (invariant ancestry search);
- [`hidden`][icp_rl.causal.results.hidden]: ``HiddenICPResult`` (ICP under hidden
  variables);
- [`nonlinear`][icp_rl.causal.results.nonlinear]: ``NonlinearICPResult``.

They build on [`search.sets`][icp_rl.causal.search.sets] (the stores of sets and p-values)
and ``base``, and nothing else of ``icp_rl.causal`` (plots are imported when drawn). The
public result classes are exported by [`icp_rl.causal`][icp_rl.causal]. This package's
``__init__`` imports only ``base``, so that importing any result module (or ``base`` from
another floor) loads no other.
"""

from .base import ResultBase, json_float, json_label

__all__ = ["ResultBase", "json_float", "json_label"]
