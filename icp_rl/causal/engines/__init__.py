"""The engines of linear and logistic ICP: every candidate set's fit and p-value.

- [`linear`][icp_rl.causal.engines.linear]: ``icp_from_moments``, the Gaussian family of R's
  ``ICP``, on the Gram-matrix engine ``_gram`` (every set's least-squares fit from the
  per-environment moments), with row-accurate refits of ill-conditioned sets from
  ``_row_factors`` and the notes of ``_diagnostics``; the whole lattice of a small search in
  one compiled pass;
- [`logistic`][icp_rl.causal.engines.logistic]: ``classification_icp``, the binomial family
  (batched logistic fits, R's ``glm.fit`` step by step);
- [`block`][icp_rl.causal.engines.block]: ``icp_from_block``, linear ICP of any column on any
  others from the moments of a wider table;
- ``_restrict``: a search on some of the columns, its result mapped back to all of them.

Both engines walk the subsets with [`search.walk`][icp_rl.causal.search.walk], test them
with [`invariance`][icp_rl.causal.invariance] and run the compiled kernels of
``icp_rl.causal._kernels`` when numba is there. The front door on rows is
[`icp_rl.icp`][icp_rl.icp] (``front``). This package's ``__init__`` imports
nothing: import the module you need.
"""
