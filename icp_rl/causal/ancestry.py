"""Invariant Ancestry Search (Mogensen, Thams & Peters, ICML 2022, arXiv:2202.00913).

A set S of predictors is *invariant* when the invariance hypothesis H0,S (the conditional
distribution of y given X_S is the same in every environment, tested here by ICP's tests)
is not rejected, and *minimally invariant* when it is invariant and no strict subset is.
IAS returns the union of the minimally invariant sets. In the population every minimally
invariant set consists of ancestors of y (if S separates the environment E from y, so does
S intersected with an(y), because E has no parents), and ICP's estimate, the intersection
of all invariant sets, lies in every minimally invariant set, so ICP's output is a subset
of IAS's.

The statistics run on the p-values of
[`icp_rl.icp`][icp_rl.icp] /
[`icp_rl.icp_from_moments`][icp_rl.causal.icp_from_moments] (one pass over
the sets; ``result.set_pvalues``); the minimality check
([`minimal_accepted_sets`][icp_rl.causal.search.minimal.minimal_accepted_sets]) is a single
pass over the tested sets by size, each set's children looked up by their rank in the
combinatorial number system. The result is an [`IASResult`][icp_rl.IASResult].
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from numbers import Integral

import numpy as np

from ._validation import check_alpha, check_max_set_size
from .engines._restrict import resolve_candidates
from .engines.linear import icp_from_moments
from .front import binary_target, icp_from_arrays
from .moments import EnvironmentMoments
from .options import check_options
from .results.ancestry import IASResult
from .results.icp import ICPResult
from .search.minimal import minimal_accepted_sets
from .search.sets import SetPValues, count_subsets

__all__ = ["invariant_ancestry_search_from_arrays", "invariant_ancestry_search_from_moments",
           "ancestry_from_search", "minimal_accepted_sets", "IASResult"]


def _levels(alpha: float, alpha0: object, max_minimal_sets: object, n_sets: int
            ) -> tuple[float, float, int]:
    """(per-set level, level of the empty set, Bonferroni divisor)."""
    if max_minimal_sets is None:
        divisor = n_sets
    else:
        if isinstance(max_minimal_sets, bool) or not isinstance(max_minimal_sets, Integral):
            raise TypeError("max_minimal_sets must be a positive integer or None, got "
                            f"{type(max_minimal_sets).__name__}")
        divisor = int(max_minimal_sets)
        if divisor < 1:
            raise ValueError(f"max_minimal_sets must be >= 1, got {divisor}")
        if divisor > n_sets:
            raise ValueError(f"max_minimal_sets={divisor} exceeds the {n_sets} sets searched "
                             "(no more sets can be minimally invariant); pass None for the "
                             f"Bonferroni bound C(m) = {n_sets}")
    level = alpha / divisor
    if alpha0 is None:
        level0 = level
    else:
        level0 = check_alpha(alpha0, "alpha0")
        if level0 > alpha:
            raise ValueError(
                f"alpha0={level0:g} exceeds alpha={alpha:g}: when the empty set is invariant, "
                "IAS errs with probability up to alpha0, so the 1 - alpha guarantee needs "
                "alpha0 <= alpha (the paper tests the empty set at a stricter level)")
    return level, level0, divisor


def _search_size(X: object, candidates: object) -> int:
    shape = np.shape(X)
    if len(shape) != 2:
        raise ValueError(f"X must be 2-dimensional (n rows, p columns), got shape {shape}; "
                         "reshape a single predictor with X.reshape(-1, 1)")
    names = [str(c) for c in X.columns] if hasattr(X, "columns") else [
        f"X{j + 1}" for j in range(shape[1])]
    return len(resolve_candidates(candidates, names))


def invariant_ancestry_search_from_arrays(
    X: object,
    y: object,
    environments: object,
    *,
    alpha: float = 0.05,
    test: str | Callable = "approximate",
    max_set_size: int | None = None,
    alpha0: float | None = None,
    max_minimal_sets: int | None = None,
    covariates: object = None,
    candidates: object = None,
    progress: bool | None = None,
    seed: int = 0,
    family: str = "auto",
) -> IASResult:
    """Invariant Ancestry Search: ancestors of ``y`` among the columns of ``X``, arrays in
    memory.

    The array form of
    [`icp_rl.invariant_ancestry_search`][icp_rl.invariant_ancestry_search], which also
    takes table sources by column name.

    Every set S of at most ``m = max_set_size`` predictors is tested for invariance with
    the tests of [`icp_rl.icp`][icp_rl.icp]; the estimate is the union
    of the *minimally invariant* sets: sets accepted (p-value > the per-set level) none
    of whose strict subsets is accepted (Mogensen, Thams & Peters, "Invariant Ancestry
    Search", ICML 2022, arXiv:2202.00913: minimal invariance and the procedures IAS and
    IAS_m).

    Levels, as in the paper and its code (``RestrictedSearch``): the non-empty sets are
    tested at ``alpha / C(m)`` with ``C(m) = sum_{i <= m} C(p, i)``, the number of sets
    searched, a Bonferroni bound on the number of minimally invariant sets (or at
    ``alpha / max_minimal_sets`` when such a bound is known); the empty set is tested
    first at ``alpha0`` (default: the same ``alpha / C(m)``). If the empty set is not
    rejected it is the unique minimally invariant set and the output is empty.

    Guarantee. Assume the environments act as an exogenous variable E (no parents, not a
    parent of y) and the test has asymptotic level and asymptotic power 1 against every
    non-invariant set. The output contains a non-ancestor only if (i) the empty set is
    invariant and rejected (probability <= alpha0), or (ii) the empty set is not invariant
    and some minimally invariant set of size <= m is rejected (probability <= its number
    times the per-set level, <= alpha with the Bonferroni divisor) or some non-invariant
    set is accepted (probability -> 0). Hence
    ``liminf P(output is a subset of an(y)) >= 1 - alpha`` when ``alpha0 <= alpha``, the
    asymptotic statement of the paper for IAS and IAS_m (the decomposition above is
    ours). The population output of IAS_m is a subset of that of IAS (equal once m is at
    least the size of the largest minimally invariant set). The
    argument uses only d-separation of E and y in the full graph, so hidden variables are
    allowed. The paper's experiments use a much smaller ``alpha0`` (1e-6) so that the
    search runs only on clear evidence that the environments change y.

    Finite samples. Unlike ICP's, the guarantee is only asymptotic: it needs power
    against every non-invariant set, at the strict level ``alpha / C(m)``. A non-ancestor
    that nearly blocks the environment's influence (a child of y that is almost a copy of
    it, a close proxy of an intervened ancestor) is accepted and, its subsets rejected,
    minimal. On random linear SCMs with a few hundred rows per environment the error rate
    is several times ``alpha`` and grows with p; see ``benchmarks/ias.py``.

    ICP. ``result.icp_result`` is [`icp_rl.icp`][icp_rl.icp] run at
    the per-set level on the same p-values; whenever the empty set is rejected at
    ``alpha0``, its estimate is a subset of ``result.ancestors`` (every accepted set
    contains the intersection of all accepted sets). ICP at the unadjusted ``alpha`` need
    not be a subset: a set accepted only at the stricter level can be minimal without
    containing ICP's estimate.

    Parameters
    ----------
    X : array-like or DataFrame of shape (n, p)
    y : array-like of shape (n,)
    environments : array-like of shape (n,)
        One hashable label per row; any number (>= 2) of environments.
    alpha : float, default 0.05
        Level of the guarantee.
    test : {"approximate", "exact", "robust"} or callable, default "approximate"
        Passed to [`icp_rl.icp`][icp_rl.icp] (any test it accepts).
    max_set_size : int, optional
        Largest set size to test (default: all sizes). This is ``m`` (IAS_m when it is
        less than p).
    alpha0 : float, optional
        Level of the empty set's test, at most ``alpha``; default ``alpha / C(m)``.
    max_minimal_sets : int, optional
        A known upper bound on the number of minimally invariant sets (the paper's
        experiments with 6 predictors use 9); the per-set level is then
        ``alpha / max_minimal_sets``. Default ``C(m)`` (always valid).
    covariates : array-like of shape (n, c), optional
        Columns in every regression, never selected (as in
        [`icp_rl.icp`][icp_rl.icp]).
    candidates : sequence of names or indices, optional
        Search only these columns (p = their number in ``C(m)``).
    progress : bool, optional
        Show a progress bar (tqdm, on stderr): True always, False never, None only for
        large searches.
    seed : int, default 0
        As in [`icp_rl.icp`][icp_rl.icp] (a numpy Generator or None also serve).
    family : {"auto", "gaussian", "binomial"}, default "auto"
        As in [`icp_rl.icp`][icp_rl.icp].

    Returns
    -------
    IASResult

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.causal import invariant_ancestry_search_from_arrays
    >>> rng = np.random.default_rng(0)
    >>> env = np.repeat([0, 1, 2], 400)
    >>> x1 = rng.normal(size=1200) + 1.5 * env      # intervened on; an ancestor of y
    >>> x2 = x1 + rng.normal(size=1200)             # the parent of y
    >>> y = x2 + rng.normal(size=1200)
    >>> x3 = y + rng.normal(size=1200)              # a child of y
    >>> result = invariant_ancestry_search_from_arrays(np.column_stack([x1, x2, x3]), y, env)
    >>> result.ancestor_names, result.icp_result.causal_names
    (('X1', 'X2'), ())
    >>> [result.names_of(S) for S in result.minimal_invariant_sets]  # {X1} and {X2} block E
    [('X1',), ('X2',)]
    """
    alpha, opts = check_options(
        "invariant_ancestry_search", model="logistic" if binary_target(y, family) else "linear",
        alpha=alpha, family=family, test=test, max_set_size=max_set_size, progress=progress,
        seed=seed)
    p_search = _search_size(X, candidates)
    m = check_max_set_size(opts.max_set_size, p_search)
    n_sets = count_subsets(p_search, m)
    level, level0, divisor = _levels(alpha, alpha0, max_minimal_sets, n_sets)
    search = icp_from_arrays(X, y, environments, alpha=level, test=opts.test, max_set_size=m,
                             progress=opts.progress, covariates=covariates, candidates=candidates,
                 seed=opts.seed, family=opts.family)
    searched = tuple(search.preselected) if search.preselected is not None else tuple(
        range(len(search.feature_names)))
    return _from_search(search, searched, alpha, level, level0, divisor, n_sets)


def invariant_ancestry_search_from_moments(
    moments: EnvironmentMoments,
    feature_names: Sequence[str],
    labels: Sequence,
    *,
    alpha: float = 0.05,
    test: str | Callable = "approximate",
    max_set_size: int | None = None,
    alpha0: float | None = None,
    max_minimal_sets: int | None = None,
    progress: bool | None = None,
    rows: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    n_covariates: int = 0,
) -> IASResult:
    """IAS from per-environment moments of ``[X, (covariates,) y]`` (e.g. streamed chunks).

    The moments-based counterpart of
    [`invariant_ancestry_search_from_arrays`][icp_rl.causal.invariant_ancestry_search_from_arrays],
    on [`icp_rl.icp_from_moments`][icp_rl.causal.icp_from_moments].

    Parameters
    ----------
    moments : EnvironmentMoments
        Of ``[X, (covariates,) y]``, one entry per environment.
    feature_names : sequence of str
        The names of the columns of X.
    labels : sequence
        The environment labels, one per entry of ``moments.per_environment``.
    alpha, test, max_set_size, alpha0, max_minimal_sets, progress
        As in [`invariant_ancestry_search`][icp_rl.invariant_ancestry_search]
        (checked as there).
    rows, n_covariates
        As in [`icp_rl.icp_from_moments`][icp_rl.causal.icp_from_moments].

    Returns
    -------
    IASResult

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.causal import EnvironmentMoments, invariant_ancestry_search_from_moments
    >>> rng = np.random.default_rng(0)
    >>> env = np.repeat([0, 1], 500)
    >>> x1 = rng.normal(size=1000) + 2.0 * env
    >>> y = x1 + rng.normal(size=1000)
    >>> x2 = y + rng.normal(size=1000)
    >>> mom = EnvironmentMoments.from_arrays(np.column_stack([x1, x2]), y, env, 2)
    >>> invariant_ancestry_search_from_moments(mom, ["x1", "x2"], [0, 1]).ancestor_names
    ('x1',)
    """
    alpha, opts = check_options("invariant_ancestry_search_from_moments", alpha=alpha,
                                test=test, max_set_size=max_set_size, progress=progress)
    return ancestry_from_search(
        lambda **kw: icp_from_moments(moments, feature_names, labels, test=opts.test,
                                      progress=opts.progress, rows=rows,
                                      n_covariates=n_covariates, **kw),
        len(tuple(feature_names)), opts.max_set_size, alpha, alpha0, max_minimal_sets)


def ancestry_from_search(search: Callable[..., ICPResult], p: int,
                         max_set_size: int | None, alpha: float = 0.05,
                         alpha0: float | None = None,
                         max_minimal_sets: int | None = None) -> IASResult:
    """IAS on any exhaustive ICP search over ``p`` columns (for example from a block of
    moments): ``search(alpha=..., max_set_size=...)`` must return an ``ICPResult`` with
    every set's p-value; the levels are those of
    [`invariant_ancestry_search`][icp_rl.invariant_ancestry_search].
    """
    alpha = check_alpha(alpha)
    m = check_max_set_size(max_set_size, p)
    n_sets = count_subsets(p, m)
    level, level0, divisor = _levels(alpha, alpha0, max_minimal_sets, n_sets)
    result = search(alpha=level, max_set_size=m)
    if len(result.feature_names) != p:
        raise ValueError(f"the search returned {len(result.feature_names)} columns, not {p}")
    return _from_search(result, tuple(range(p)), alpha, level, level0, divisor, n_sets)


def _from_search(search: ICPResult, searched: tuple[int, ...], alpha: float, level: float,
                 level0: float, divisor: int, n_sets: int) -> IASResult:
    if not search.complete:
        raise RuntimeError("the ICP search was incomplete; IAS needs every set's p-value")
    p_all = len(search.feature_names)
    m = int(search.max_set_size)
    store = search.set_pvalues
    p_empty = float(store[frozenset()])
    empty_rejected = p_empty <= level0
    notes: list[str] = []
    if empty_rejected:
        if len(searched) < p_all:
            # Work in the searched columns' own numbering, then map back.
            pos = {c: i for i, c in enumerate(searched)}
            local = SetPValues(len(searched), [
                np.vectorize(pos.__getitem__, otypes=[np.int64])(idx) if idx.size
                else idx.astype(np.int64) for idx, _ in store.levels()],
                [pv for _, pv in store.levels()])
            found_idx, found_pv = minimal_accepted_sets(local, len(searched), m, level)
            back = np.asarray(searched, dtype=np.int64)
            found_idx = tuple(back[a] if a.size else a for a in found_idx)
        else:
            found_idx, found_pv = minimal_accepted_sets(store, p_all, m, level)
        minimal = tuple(frozenset(int(j) for j in row) for a in found_idx for row in a)
        minimal_pv = np.concatenate([np.zeros(0), *found_pv])
        if not minimal:
            notes.append("no set was accepted: no minimally invariant set, the output is "
                         "empty (the model may not fit: hidden confounding of y, an "
                         "intervention on y or nonlinearity?)")
    else:
        minimal = (frozenset(),)
        minimal_pv = np.array([p_empty])
        notes.append(f"the empty set was not rejected (p = {p_empty:.4g} > alpha0 = "
                     f"{level0:.4g}): it is the only minimally invariant set and the output "
                     "is empty")
    ancestors = frozenset().union(*minimal) if minimal else frozenset()
    return IASResult(
        ancestors=ancestors,
        minimal_invariant_sets=minimal,
        minimal_pvalues=minimal_pv,
        empty_set_pvalue=p_empty,
        empty_set_rejected=bool(empty_rejected),
        set_pvalues=store,
        feature_names=tuple(search.feature_names),
        environments=search.environments,
        alpha=alpha,
        alpha0=level0,
        level=level,
        correction=divisor,
        n_sets=n_sets,
        max_set_size=m,
        test=search.test,
        searched=None if len(searched) == p_all else searched,
        icp_result=search,
        notes=tuple(notes),
    )
