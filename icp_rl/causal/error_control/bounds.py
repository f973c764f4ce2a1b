"""Simultaneous true discovery bounds by closed testing (the shortcut and the brute-force
reference)."""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping

import numpy as np

from ._sets import _from_result, _min_untested_overlap, _model_rejected, _overlap, _prepare, _query


# ------------------------------------------------------------------ discovery bound
def true_discovery_bound(set_pvalues: Mapping, n_variables: int, alpha: float,
                         variables: Iterable[int] | None = None, *, untested: str = "assume",
                         gof: float | None = None) -> int:
    """Lower bound on the number of causal predictors in ``variables``, simultaneous over
    all queries at level 1 - alpha, by closed testing of "j is not a causal predictor".

    The bound is ``min {|S & R| : S tested, p_S > alpha}`` for the query R: every accepted
    set must hold that many members of R, and with probability >= 1 - alpha the causal set
    S* is accepted. It is a function of the accepted sets only.

    Parameters
    ----------
    set_pvalues : mapping frozenset -> float
        p-value of the invariance hypothesis H_S of every tested set S (0-based indices),
        e.g. ``ICPResult.set_pvalues``.
    n_variables : int
        Number of predictors p.
    alpha : float
        Level: ``P(bound(R) <= |R & S*| for every R) >= 1 - alpha``.
    variables : iterable of int, optional
        The query R (default: all predictors).
    untested : {"assume", "accept"}, default "assume"
        Sets missing from ``set_pvalues``. "assume" ignores them: valid if S* was tested
        (with ``max_set_size = m``: if S* has at most m members), the condition ICP's own
        estimate needs. "accept" counts each as accepted (p-value 1): valid without that
        condition; with ``max_set_size = m < p`` the bound is then at most
        ``max(0, m + 1 - (p - |R|))``.
    gof : float, optional
        Also return 0 when the best p-value is <= ``gof`` (ICP's model rejection rule).

    Returns
    -------
    int
        0 <= bound <= |R|.

    Notes
    -----
    *Closed testing* (Li & Goeman, the section on simultaneous true discovery bounds). The
    local test of H_I ("no member of I is causal") rejects when ``p_I <= alpha``, with
    ``p_I = max {p_S : S tested, S & I empty}``. H_I is rejected by closed testing iff the
    local test rejects every H_J with J containing I. Shortcut:

    1. *Closure is automatic.* J containing I leaves fewer sets disjoint from J, so
       ``p_J <= p_I``: the local p-value is monotone, and H_I is rejected by closed testing
       iff ``p_I <= alpha``, i.e. iff every tested set disjoint from I is rejected.
    2. The false discovery bound of R is the largest non-rejected I inside R: I survives iff
       some accepted S misses it, so it is ``max over accepted S of |R - S|`` and the true
       discovery bound is ``|R| - that = min over accepted S of |S & R|``.
    3. Validity: if S* is accepted (probability >= 1 - alpha, S* tested), the minimum is at
       most ``|S* & R|`` for every R simultaneously. For ICP's estimate (the intersection
       of the accepted sets) the bound is its size; for any R it is >= ``|R & estimate|``.

    *Model rejected* (no tested set has p > alpha): closed testing would then reject every
    H_I and claim all of R causal. That is valid only as a statement of probability <=
    alpha under a model the data just refuted (hidden confounding, an intervention on the
    target, nonlinearity); like ICP, which reports the empty estimate, the function returns
    0, which is trivially valid.

    Cost: O(total size of the tested sets) time, O(largest level) memory; "accept" adds a
    count of the same order.

    Examples
    --------
    >>> sets = {frozenset(): 0.001, frozenset({0}): 0.01, frozenset({1}): 0.3,
    ...         frozenset({2}): 0.2, frozenset({1, 2}): 0.5, frozenset({0, 1}): 0.02,
    ...         frozenset({0, 2}): 0.03, frozenset({0, 1, 2}): 0.4}
    >>> true_discovery_bound(sets, 3, 0.05, [1, 2])   # each accepted set has 1 or 2
    1
    >>> true_discovery_bound(sets, 3, 0.05, [0])
    0
    >>> true_discovery_bound({frozenset(): 0.01, frozenset({0}): 0.02}, 1, 0.05, [0])
    0
    """
    p, levels = _prepare(set_pvalues, n_variables, alpha, untested)
    query = _query(variables, p)
    if not query.size or _model_rejected(levels, alpha, gof):
        return 0
    member = np.zeros(p, dtype=bool)
    member[query] = True
    bound = len(query)
    for idx, pv in levels:
        accepted = pv > alpha
        if accepted.any():
            bound = min(bound, int(_overlap(idx[accepted], member).min()))
    if untested == "accept":
        k = _min_untested_overlap(levels, p, member)
        if k is not None:
            bound = min(bound, k)
    return bound


def closed_testing_bound_bruteforce(set_pvalues: Mapping, n_variables: int, alpha: float,
                                    variables: Iterable[int] | None = None, *,
                                    untested: str = "assume",
                                    gof: float | None = None) -> int:
    """The true discovery bound by literal closed testing, without the shortcut.

    For every I inside the query R it tests every J containing I with the local test
    ``p_J = max {p_S : S disjoint from J} <= alpha`` (each local p-value found by
    enumerating the subsets of the complement of J), rejects H_I iff all of them reject,
    and returns ``|R| - max {|I| : I inside R, H_I not rejected}``. Same conventions as
    [`true_discovery_bound`][icp_rl.causal.error_control.true_discovery_bound] (model
    rejected: 0; ``untested``), which must agree with it exactly.

    Cost: O(2^|R| 2^p) closure checks and O(3^p) set look-ups for the (memoised) local
    tests; meant for p <= 10.

    Examples
    --------
    >>> sets = {frozenset(): 0.001, frozenset({0}): 0.2, frozenset({1}): 0.3,
    ...         frozenset({0, 1}): 0.6}
    >>> closed_testing_bound_bruteforce(sets, 2, 0.05, [0, 1])
    1
    """
    p, levels = _prepare(set_pvalues, n_variables, alpha, untested)
    query = [int(j) for j in _query(variables, p)]
    if not query or _model_rejected(levels, alpha, gof):
        return 0
    table = {frozenset(row): float(v) for idx, pv in levels
             for row, v in zip(idx.tolist(), pv.tolist())}
    memo: dict[frozenset, float] = {}

    def local_p(J: frozenset) -> float:
        if J not in memo:
            rest = [j for j in range(p) if j not in J]
            found = [table.get(frozenset(S), 1.0 if untested == "accept" else None)
                     for k in range(len(rest) + 1) for S in itertools.combinations(rest, k)]
            memo[J] = max((v for v in found if v is not None), default=0.0)
        return memo[J]

    for size in range(len(query), 0, -1):
        for inter in itertools.combinations(query, size):
            others = [j for j in range(p) if j not in inter]
            closed = all(local_p(frozenset(inter + extra)) <= alpha
                         for k in range(len(others) + 1)
                         for extra in itertools.combinations(others, k))
            if not closed:
                return len(query) - size
    return len(query)




def icp_true_discovery_bound(result, variables: Iterable[int] | None = None, *,
                             untested: str = "assume") -> int:
    """[`true_discovery_bound`][icp_rl.causal.error_control.true_discovery_bound] of an
    ``ICPResult`` at its own alpha, with its ``gof`` model-rejection rule.

    Examples
    --------
    >>> import icp_rl
    >>> rng = np.random.default_rng(1)
    >>> env = np.repeat([0, 1, 2], 300)
    >>> x1 = rng.normal(size=900) + env
    >>> y = 2.0 * x1 + rng.normal(size=900)
    >>> x2 = y + rng.normal(size=900) + 2 * (env == 2)
    >>> res = icp_rl.icp(np.column_stack([x1, x2]), y, env)
    >>> icp_true_discovery_bound(res) == len(res.causal_set) == 1
    True
    """
    sets, p, alpha, gof = _from_result(result)
    return true_discovery_bound(sets, p, alpha, variables, untested=untested, gof=gof)
