"""The subset search: which candidate sets are tested, in what order, and what is kept.

- [`sets`][icp_rl.causal.search.sets]: the ground floor, importing nothing from
  ``icp_rl.causal``: enumeration of the sets by size in lexicographic chunks, their ranks,
  and the compact store of their p-values (``SetPValues``, ``SetList``);
- [`walk`][icp_rl.causal.search.walk]: the chunked walk that the linear and the logistic
  engines share (accepted sets, intersection, interval hull, progress bar) and the
  assembly of its ``ICPResult``;
- [`one_by_one`][icp_rl.causal.search.one_by_one]: the set-by-set walk of nonlinear ICP,
  with R's pruning;
- [`minimal`][icp_rl.causal.search.minimal]: minimal sets over what a walk tested: the
  minimally accepted sets of invariant ancestry search and the minimal hitting sets (the
  defining sets) of nonlinear ICP.

The engines decide how a chunk of sets is tested; this package decides everything else
about the walk. Its ``__init__`` imports nothing (``results`` builds on ``sets``, and
``walk`` on ``results``).
"""
