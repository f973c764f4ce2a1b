"""More than ICP's estimate: true discovery bounds and FDR control from the set p-values.

After Li & Goeman, "On the error control of invariant causal prediction" (arXiv:2401.03834).
ICP tests, for every candidate set S of predictors, the invariance hypothesis H_S with a
p-value p_S (``ICPResult.set_pvalues``). Read as a multiple testing problem, the elementary
hypotheses are

    H_j: "variable j is not a causal predictor" (j not in S*),  j = 1..p,

and the intersection hypothesis of a set I of variables, H_I = "no member of I is causal"
(S* and I are disjoint), says that S* is one of the sets S with S and I disjoint. Under H_I
the largest p-value over those sets,

    p_I = max {p_S : S tested, S and I disjoint},

is at least p_{S*}, hence a valid p-value for H_I (the local test). Everything here is a
function of the set p-values alone (numpy only, no refitting):

- [`true_discovery_bound`][icp_rl.causal.error_control.true_discovery_bound]: closed testing
  with these local tests. For every query R at once, with probability >= 1 - alpha, at least
  ``min {|S & R| : p_S > alpha}`` members of R are causal predictors; for ICP's estimate this
  is its size, so nothing ICP found is lost.
  [`closed_testing_bound_bruteforce`][icp_rl.causal.error_control.closed_testing_bound_bruteforce]
  is the literal closed testing procedure (the tests' reference).
- [`fdr_discoveries`][icp_rl.causal.error_control.fdr_discoveries]: the e-Closure principle
  (Xu, Solari, Fischer, de Heide, Ramdas & Goeman 2025, arXiv:2509.02517) with e-values
  ``E_I = f(p_I)`` from a p-to-e calibrator f. Every set R in its family satisfies
  ``FDP(R) <= alpha f(p_{S*})``, so FDR <= alpha even for a set chosen from the family after
  looking (simultaneous FDR control).
  [`is_fdr_admissible`][icp_rl.causal.error_control.is_fdr_admissible] checks one set;
  [`fdr_discoveries_bruteforce`][icp_rl.causal.error_control.fdr_discoveries_bruteforce]
  enumerates every intersection hypothesis (the reference).
- Calibrators: [`icp_calibrator`][icp_rl.causal.error_control.icp_calibrator] (whose family is
  exactly the subsets of ICP's estimate),
  [`step_calibrator`][icp_rl.causal.error_control.step_calibrator] (the default) and
  [`power_calibrator`][icp_rl.causal.error_control.power_calibrator].

Assumptions are ICP's own: S* (the causal parents) is invariant and p_{S*} is a valid
p-value. ``untested="assume"`` (default) ignores sets that were not tested (a
``max_set_size`` search, a preselection): the results are then valid if S* is among the
tested sets (at most ``max_set_size`` members, inside the candidates), the condition under
which ICP's own estimate is valid (the authors' R code assumes an exhaustive search).
``untested="accept"`` counts every untested set as accepted with p-value 1: valid without
that condition, and much more conservative.

Provenance: the bound and its shortcut agree with the authors' public R code
(github.com/Jinzhou-Li/ICPsimultaneousBounds, ``get_simul_FDbound.R``, which computes the
false discovery bound ``max {|I| : I inside R, p_I > alpha}``). The FDR procedure is the
e-Closure principle applied to the same local p-values; the calibrators offered here
(the indicator, a two-step one and Vovk & Wang's power calibrator) are standard or derived
below, and are not claimed to be the "tailored" calibrators of the paper's latest version,
whose definitions were not available when this was written.

Examples
--------
>>> sets = {frozenset(): 0.001, frozenset({0}): 0.2, frozenset({1}): 0.3,
...         frozenset({0, 1}): 0.6}
>>> true_discovery_bound(sets, 2, 0.05, [0, 1])   # ICP's estimate is empty, yet
1
"""

from __future__ import annotations

from .bounds import closed_testing_bound_bruteforce, icp_true_discovery_bound, true_discovery_bound
from .calibrators import StepCalibrator, icp_calibrator, power_calibrator, step_calibrator
from .fdr import fdr_discoveries, fdr_discoveries_bruteforce, icp_fdr_discoveries, is_fdr_admissible

__all__ = [
    "StepCalibrator",
    "closed_testing_bound_bruteforce",
    "fdr_discoveries",
    "fdr_discoveries_bruteforce",
    "icp_calibrator",
    "icp_fdr_discoveries",
    "icp_true_discovery_bound",
    "is_fdr_admissible",
    "power_calibrator",
    "step_calibrator",
    "true_discovery_bound",
]
