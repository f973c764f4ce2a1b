"""Linear MISA (Zhang, Lyle et al. 2020, Algorithm 1): iterated ICP from the reward back
through its causal ancestors, over environment-tagged transitions."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..causal._validation import check_alpha
from ..causal.nonlinear_tests import (
    GAIN_TOLERANCE,
    check_int,
    check_regressor,
)
from ..rl.transitions import TransitionTable
from ._misa_design import (
    _ancestor_support,
    _check_nonlinear_budget,
    _check_preselection,
    _Design,
    _forward_pvalues,
    _linear_search,
    _nonlinear_search,
    _significant_pvalues,
)
from .causal_state import REWARD, CausalStateResult
from .misa_data import accounting_of, labels_of, misa_data, n_transitions, needs_rows
from .model_irrelevance import irrelevance_from_moments, irrelevance_from_table

__all__ = ["select_causal_state", "as_environment_table", "ModelRejectedError"]

ACTION_MODES = ("covariate", "candidate", "ignore")
ON_REJECTED = ("significant", "keep_all", "skip", "raise")
MODELS = ("linear", "nonlinear")
METHODS = ("icp", "ias")


def default_nonlinear_regressor(seed: int = 0):
    """The regressor of ``model="nonlinear"``: ``RandomForestRegressor(n_estimators=30,
    min_samples_leaf=5, n_jobs=1)``: untuned, deterministic given ``seed``, single-threaded
    (see ``benchmarks/misa_real_envs.py`` for its cost). Extremely randomised trees are
    faster but unsuitable: their random thresholds fit much better once a binary
    environment column is added, which the prediction-gain test would read as a gain.

    Examples
    --------
    >>> default_nonlinear_regressor().get_params()["n_estimators"]
    30
    """
    from sklearn.ensemble import RandomForestRegressor

    return RandomForestRegressor(n_estimators=30, min_samples_leaf=5, n_jobs=1,
                                 random_state=seed)


class ModelRejectedError(ValueError):
    """Raised by ``select_causal_state(..., on_rejected="raise")`` for an unresolved target."""
_D4RL_KEYS = {"observations", "actions", "rewards"}


def _convert(source: Any, label: Any) -> TransitionTable:
    if isinstance(source, TransitionTable):
        return source if label is None else source.with_environment(label)
    from ..rl.adapters import as_transition_table

    return as_transition_table(source, environment=label)


def as_environment_table(buffer: Any, environments: Any = None) -> TransitionTable:
    """Turn any supported buffer layout into one environment-tagged TransitionTable.

    ``buffer`` is a TransitionTable; a mapping ``{environment label: source}``; a sequence
    of sources (labelled 0, 1, ...); or one source with ``environments`` giving one label
    per transition. A source is anything
    [`icp_rl.rl.adapters.as_transition_table`][icp_rl.rl.adapters.dispatch.as_transition_table]
    accepts (D4RL-style mappings, Stable-Baselines3, Minari, TorchRL, Tianshou, ...).
    """
    if isinstance(buffer, TransitionTable) or (
            isinstance(buffer, Mapping) and _D4RL_KEYS <= set(map(str, buffer))) or not (
            isinstance(buffer, (Mapping, Sequence)) and not isinstance(buffer, (str, bytes))):
        if environments is None:
            if isinstance(buffer, TransitionTable):
                return buffer
            raise TypeError(
                "a single buffer needs environments= (one label per transition); or pass "
                "{label: buffer} or a list of buffers, one per environment")
        table = _convert(buffer, None if isinstance(buffer, TransitionTable) else "_")
        labels = np.asarray(environments)
        if labels.ndim == 0:
            return table.with_environment(labels.item())
        if labels.shape != (len(table),):
            raise ValueError(
                f"environments has {labels.size} labels but the buffer holds {len(table)} "
                "transitions; pass one label per transition")
        return table.with_environment(labels)
    if environments is not None:
        raise TypeError("environments= is only for a single buffer; a mapping or sequence "
                        "already says which environment each buffer comes from")
    items = list(buffer.items()) if isinstance(buffer, Mapping) else list(enumerate(buffer))
    if not items:
        raise ValueError("buffer is empty; pass at least two environments' transitions")
    return TransitionTable.concatenate([_convert(src, label) for label, src in items])


def _check_names(table: TransitionTable, actions: str) -> None:
    clash = [n for n in table.state_names if n == REWARD]
    if actions == "candidate":
        clash += [n for n in table.action_names if n == REWARD]
    if clash:
        raise ValueError(
            f"buffer has a state or action variable named {REWARD!r}, the name of the reward "
            "node in the graph and in per_target; rename it (e.g. TransitionTable(..., "
            "state_names=...) or the obs_ column)")


def select_causal_state(
    buffer: Any,
    alpha: float = 0.05,
    *,
    environments: Any = None,
    max_set_size: int | None = None,
    test: Any = None,
    actions: str = "covariate",
    on_rejected: str = "significant",
    model: Any = "linear",
    method: str = "icp",
    bonferroni: str = "calls",
    check: bool = True,
    every: int = 1,
    progress: bool | None = None,
    preselection: str | None = None,
    max_preselected: int = 8,
    tolerance: float = GAIN_TOLERANCE,
    n_folds: int = 2,
    seed: int = 0,
) -> CausalStateResult:
    """Select the causal state variables of the reward (linear MISA, Algorithm 1).

    ICP of the reward on the current state; then, for every state variable found, ICP of
    that variable's next value on the current state, until no new variable appears. Each
    ICP call runs at level ``alpha / (state_dim + 1)``: up to ``state_dim + 1`` calls run
    (the reward and each state variable once), so the union bound holds at ``alpha``. The
    paper's ``alpha / state_dim`` (``bonferroni="paper"``) covers only ``state_dim`` of
    them; the authors' code dropped the correction after the first call.

    **What the answer guarantees.** Under the ICP assumptions for every target (linear
    invariant mechanisms, no hidden confounders, independent transitions) the selected
    state holds no non-ancestor of the reward with probability at least ``1 - alpha``.
    It is **not** guaranteed complete: ICP's estimate is a subset of the parents and an
    empty estimate means "not identified", not "no parents". Targets where a gap is
    detected are listed in ``result.unresolved`` (``result.complete`` is then False) and
    handled by ``on_rejected``; ``result.model_irrelevance`` tests the answer on the data.

    Parameters
    ----------
    buffer : TransitionTable, mapping, sequence, a single source, or a table source
        See [`as_environment_table`][icp_rl.abstractions.linear_misa.as_environment_table].
        Table sources in the transition layout
        ([`TransitionLayout`][icp_rl.rl.layout.TransitionLayout]: ``obs_<name>``,
        ``next_obs_<name>``, ``action_<name>``, ``reward``, ``environment``): a DataFrame,
        a Parquet file, directory or glob or a ``pyarrow.dataset.Dataset`` (streamed in
        record batches: memory is bounded by the batch size), a Dask DataFrame (moments
        per partition, merged by a tree reduction on the active scheduler), a mapping of
        Minari datasets or HDF5 episode files (episode by episode), or precomputed
        [`TransitionMoments`][icp_rl.rl.logged.TransitionMoments]. Every source is read
        once: the per-environment moments of ``[state, actions, reward, next state]`` are
        computed in one pass, and every linear search, the linear fallback and the
        model-irrelevance check run from sub-blocks of them. The nonlinear model, a
        callable or ``"robust"`` test and ``preselection="stability"`` need the rows: they
        use the in-memory table (a streamed source is refused for them).
    alpha : float, default 0.05
    environments : array-like, optional
        One environment label per transition, for a single source.
    max_set_size : int, optional
        Largest candidate set per ICP call (default: all subsets of the state).
    test : str or callable, optional
        The invariance test, passed to [`icp_rl.icp`][icp_rl.causal.glm_icp.front.icp] (default
        ``"approximate"``) or,
        for a nonlinear model, to
        [`icp_rl.nonlinear_icp`][icp_rl.causal.nonlinear_icp.nonlinear_icp] (default
        ``"prediction_gain"``).
    actions : {"covariate", "candidate", "ignore"}, default "covariate"
        ``"covariate"``: actions enter every regression and are never selected;
        ``"candidate"``: actions are searched over like state variables (and shown in the
        graph) but never become part of the state; ``"ignore"``: actions are left out.
    on_rejected : {"significant", "keep_all", "skip", "raise"}, default "significant"
        What to do with an unresolved target: one whose invariant model ICP rejects (for
        example the next value of a variable whose mechanism the environments change), or
        whose estimate is empty although the empty set is rejected (it has parents the
        environments do not identify).

        * ``"significant"``: its parents are the candidates with a non-zero coefficient in
          the regression with environment-specific coefficients and noise variances
          ([coefficient test][icp_rl.causal.regression_tests.environment_coefficient_pvalues]),
          each tested at ``alpha_per_test / n_candidates`` (Bonferroni, so the call keeps the
          ICP call's level). Valid when the environments change the weights or the noise
          of the target's mechanism but not its parents (different physics, the common
          case in RL families) and no state dimension is an instantaneous effect of
          another (so the regression on the current state is the mechanism itself).
        * ``"keep_all"``: every candidate state variable is kept as a possible parent (the
          most conservative choice, as the authors' code did).
        * ``"skip"``: no parents for that target (the state may miss ancestors).
        * ``"raise"``: raise
          [`ModelRejectedError`][icp_rl.abstractions.linear_misa.ModelRejectedError].

        Whatever the choice, the target is listed in ``result.unresolved``. With a
        nonlinear model, ``"significant"`` takes the candidates whose leave-one-out
        prediction gain, given all other candidates, the actions and the environment
        dummies (so the fit may differ between environments), exceeds the tolerance
        ([`relevance_pvalues`][icp_rl.causal.nonlinear_tests.relevance_pvalues]), at the same
        levels.
    model : {"linear", "nonlinear"} or scikit-learn regressor, default "linear"
        ``"linear"``: linear ICP per target (Algorithm 1). ``"nonlinear"`` or a regressor:
        [`icp_rl.nonlinear_icp`][icp_rl.causal.nonlinear_icp.nonlinear_icp] per target with the
        actions as covariates, the
        pruning of ``stop_if_empty`` and by default the ``"prediction_gain"`` test, which
        judges the environment's contribution against the regressor's own
        cross-validated error (the answer for deterministic simulators, whose residuals
        are approximation error); the default regressor is
        [`default_nonlinear_regressor`][icp_rl.abstractions.linear_misa.default_nonlinear_regressor].
    bonferroni : {"calls", "paper"}, default "calls"
        ``"calls"``: every search at ``alpha / (state_dim + 1)``, one share for each
        possible target, so the guarantee below holds at ``alpha``. ``"paper"``: the
        paper's ``alpha / state_dim`` for ICP (its level is then ``alpha (d + 1) / d``),
        to reproduce its numbers. IAS always uses ``alpha / (state_dim + 1)``.
    method : {"icp", "ias"}, default "icp"
        For ``model="linear"``: ``"icp"`` takes each target's parents by ICP (above);
        ``"ias"`` takes each target's ancestors among the current state by
        [`icp_rl.invariant_ancestry_search`][icp_rl.causal.ancestry.invariant_ancestry_search]:
        one search gives the reward's ancestors, and the iteration adds the ancestors of
        each selected variable's next value. Bonferroni accounting: at most d + 1 searches
        run (d = ``state_dim``: the reward and each state variable once), each at
        ``alpha_per_test = alpha / (d + 1)``, and each tests its C(m) = sum over i <= m of
        C(p, i) sets at ``alpha_per_test / C(m)`` (the empty set at the same level), so by
        the union bound the state holds a non-ancestor of the reward with asymptotic
        probability at most ``alpha``. IAS's guarantee is asymptotic (it needs power
        against every non-invariant set; see its docstring and ``benchmarks/RESULTS.md``).
        A target for which IAS accepts no set (the empty set rejected, nothing invariant)
        is unresolved and goes to ``on_rejected``. Without instantaneous effects within a
        step, the ancestors of a target among the current state are its parents, so both
        methods estimate parts of the same set: ICP the intersection of the invariant sets,
        IAS the union of the minimal ones. No preselection with ``"ias"``.
    check : bool, default True
        Run [`model_irrelevance_test`][icp_rl.abstractions.model_irrelevance.model_irrelevance_test]
        on the selected state
        (``result.model_irrelevance``; nonlinear with a nonlinear model). When it rejects,
        the targets the state fails to predict (at the check's Bonferroni level) are added
        to ``unresolved`` and resolved with ``on_rejected``, and the search goes on from
        any new variable, until the check passes or nothing changes. With
        ``"significant"``, when that adds nothing new, a **forward step** follows: for
        each target the check still flags, each excluded state variable is tested alone
        by the check's own test given the selected state and the actions (linear: pooled
        F-test with environment intercepts, one coefficient for every environment;
        nonlinear: prediction gain given the environment dummies, at ``tolerance``), and
        the most significant is added at ``alpha_per_test / m**2`` (m candidate state
        variables: up to m steps of m tests). Recorded as ``fallback_pvalues["<target>
        [forward <k>]"]``, edges with ``source="forward"`` and in ``unresolved``. It
        makes the state one the check accepts where it can, greedily; it does not carry
        ICP's no-non-ancestor guarantee (a non-parent standing in for several parents
        can be the best single predictor). Pooled rather than environment-specific fits,
        so that an environment-scaled copy of a variable, which predicts as well as the
        variable within each environment, is not preferred to it.
    every : int, default 1
        Keep every ``every``-th transition of each episode first. Under the Markov
        assumption the true sets' tests keep their level without thinning; it costs power
        and helps only against autocorrelated residuals (docs/rl.md, measured).
    progress : bool, optional
    preselection : {None, "lasso", "stability", "boosting", "random_forest"}, optional
        For high-dimensional states: each ICP call first preselects ``max_preselected``
        candidate state variables on the pooled data. ``"lasso"``, ``"stability"`` and
        ``"boosting"`` with ``model="linear"``
        (see [`icp_rl.icp`][icp_rl.causal.glm_icp.front.icp]);
        ``"random_forest"`` (impurity importance, R's ``varSelectionRF``) with a nonlinear
        model (see [`icp_rl.nonlinear_icp`][icp_rl.causal.nonlinear_icp.nonlinear_icp]): its
        search then costs ``2^max_preselected`` sets per target instead of ``2^p``. A
        nonlinear search of more than 2^8 sets per target with neither ``preselection``
        nor ``max_set_size`` is refused before any fit (pass ``max_set_size=p`` for the
        full search). **What it costs in guarantees**: the no-non-ancestor guarantee
        holds when every target's preselection keeps all of its parents (Peters,
        Buehlmann & Meinshausen 2016, on preselection); a dropped parent can make a set
        of non-parents look invariant (a false inclusion) or every set rejected (the
        target is then unresolved and the fallback searches all candidates).
        ``max_set_size`` likewise keeps the guarantee only for targets with at most that
        many parents. The model-irrelevance check runs on all variables either way, so
        an ancestor missed this way can show there.
    max_preselected : int, default 8
    tolerance : float, default 0.1
        Margin of the nonlinear prediction-gain tests (a gain below ``tolerance`` times
        the remaining cross-validated error counts as none).
    n_folds : int, default 2
        Folds of the nonlinear cross-fits.
    seed : int, default 0
        Seeds the nonlinear folds and regressor.

    Returns
    -------
    CausalStateResult

    Raises
    ------
    ModelRejectedError
        With ``on_rejected="raise"``, for the first unresolved target.

    Notes
    -----
    Candidate state variables that are constant within every environment (for example an
    observed environment id) are left out of every search and reported in ``notes``:
    conditioning on a function of the environment makes any set look invariant.

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.rl import TransitionTable
    >>> import icp_rl
    >>> rng = np.random.default_rng(0)
    >>> tables = []
    >>> for e, scale in enumerate([0.5, 1.0, 2.0]):   # soft interventions on x1 and x3
    ...     before = rng.normal(size=(600, 3)) * scale # the state one step earlier
    ...     noise = rng.normal(size=(600, 6))
    ...     x = np.column_stack([before[:, 0] + scale * noise[:, 0],
    ...                          before[:, 0] + noise[:, 1],
    ...                          before[:, 2] + scale * noise[:, 2]])
    ...     nxt = np.column_stack([x[:, 0] + scale * noise[:, 3],   # x1' = x1 + e1
    ...                            x[:, 0] + noise[:, 4],           # x2' = x1 + e2
    ...                            x[:, 2] + scale * noise[:, 5]])  # x3' = x3 + e3
    ...     tables.append(TransitionTable(x, np.zeros((600, 0)), x[:, 1], nxt,
    ...                                   environment=e))           # r = x2
    >>> result = icp_rl.select_causal_state(tables, alpha=0.05)
    >>> result.state_names
    ('x1', 'x2')
    >>> dict(result.unresolved)   # x1's noise changes: its mechanism is not invariant
    {'x1': "invariant model rejected; on_rejected='significant' took x1"}
    >>> result.complete, result.model_irrelevance.rejected
    (False, False)
    """
    alpha = check_alpha(alpha)
    if actions not in ACTION_MODES:
        raise ValueError(f"actions must be one of {list(ACTION_MODES)}, got {actions!r}")
    if on_rejected not in ON_REJECTED:
        raise ValueError(f"on_rejected must be one of {list(ON_REJECTED)}, got "
                         f"{on_rejected!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {list(METHODS)}, got {method!r}")
    seed = check_int(seed, "seed", 0)
    n_folds = check_int(n_folds, "n_folds", 2)
    if isinstance(model, str):
        if model not in MODELS:
            raise ValueError(f"model must be one of {list(MODELS)} or a scikit-learn "
                             f"regressor, got {model!r}")
        regressor = None if model == "linear" else default_nonlinear_regressor(seed)
        model_name = model
    else:
        regressor = check_regressor(model, seed)
        model_name = repr(model)
    if method == "ias" and regressor is not None:
        raise ValueError("method='ias' needs model='linear' (Invariant Ancestry Search "
                         "runs on the linear ICP tests)")
    if method == "ias" and preselection is not None:
        raise ValueError("preselection is not available with method='ias' (the Bonferroni "
                         "level counts the sets searched); pass max_set_size instead")
    _check_preselection(preselection, regressor is not None)
    if test is None:
        test = "approximate" if regressor is None else "prediction_gain"
    rows = regressor is not None or needs_rows(test, preselection)
    data = misa_data(buffer, environments, every, rows, as_environment_table)
    labels = labels_of(data)
    if len(labels) < 2:
        raise ValueError(
            f"the buffer holds {len(labels)} environment(s); ICP needs transitions from at "
            "least 2 environments")
    _check_names(data, actions)
    d, k = data.state_dim, data.action_dim
    if d == 0:
        raise ValueError("the transitions have no state variables (observations of shape "
                         f"({n_transitions(data)}, 0)); linear MISA selects among state "
                         "variables, so pass observations with at least one column")
    names = data.state_names
    # One share of alpha for each possible target: the reward and every state variable
    # (the paper's alpha / state_dim misses one; kept as bonferroni="paper" for ICP).
    if bonferroni not in ("calls", "paper"):
        raise ValueError(f"bonferroni must be 'calls' or 'paper', got {bonferroni!r}")
    paper = bonferroni == "paper" and method == "icp"
    alpha_per_test = alpha / d if paper else alpha / (d + 1)
    design = _Design.from_data(data)
    actions_cols = list(range(d, d + k))
    candidates = list(range(d)) + (actions_cols if actions == "candidate" else [])
    covariates = actions_cols if actions == "covariate" else []
    env_functions = [c for c in candidates if design.constant_within_environments(c)]
    candidates = [c for c in candidates if c not in env_functions]
    import networkx as nx

    graph = nx.DiGraph()
    graph.add_node(REWARD, kind="reward", selected=False)
    for j, name in enumerate(names):
        graph.add_node(name, kind="state", selected=False, index=j)
    if actions == "candidate":
        for name in data.action_names:
            graph.add_node(name, kind="action", selected=False)
    notes: list[str] = []
    for c in env_functions:
        graph.nodes[design.names[c]]["excluded"] = "constant within every environment"
        notes.append(f"{design.names[c]} is constant within every environment (a function of "
                     "the environment): left out of every search")
    if not candidates:
        raise ValueError("every state variable is constant within every environment; there "
                         "is nothing to search over")
    if regressor is not None:
        _check_nonlinear_budget(len(candidates), max_set_size, preselection, max_preselected)
    selected: set[int] = set()
    visited: set[str] = set()
    per_target: dict[str, Any] = {}
    unresolved: dict[str, str] = {}
    fallback_pvalues: dict[str, dict[str, float]] = {}
    stack: list[str] = [REWARD]

    def add_parents(target: str, parents: Sequence[int], pvalue_of: Mapping[int, float],
                    source: str, result: Any = None) -> None:
        for i in parents:
            parent = design.names[candidates[i]]
            ci = None
            if source == "icp" and getattr(result, "conf_int", None) is not None:
                ci = tuple(map(float, result.conf_int[i]))
            if not graph.has_edge(parent, target):
                graph.add_edge(parent, target, pvalue=pvalue_of[i], conf_int=ci,
                               source=source)
            j = candidates[i]
            if j < d and j not in selected:
                selected.add(j)
                stack.append(parent)

    def fall_back(target: str, column: int, reason: str) -> None:
        label = "the reward" if target == REWARD else f"next {target}"
        if on_rejected == "raise":
            raise ModelRejectedError(
                f"{reason} for {label}; its parents are unknown (pass "
                "on_rejected='significant' or 'keep_all' to fall back)")
        parents: list[int] = []
        pvalue_of: dict[int, float] = {}
        if on_rejected == "significant":
            pv = _significant_pvalues(design, column, candidates, covariates, regressor,
                                      n_folds, seed, tolerance)
            fallback_pvalues[target] = {design.names[c]: float(p)
                                        for c, p in zip(candidates, pv)}
            level = alpha_per_test / len(candidates)
            parents = [i for i, p in enumerate(pv) if p <= level]
            pvalue_of = {i: float(pv[i]) for i in parents}
        elif on_rejected == "keep_all":
            parents = [i for i, c in enumerate(candidates) if c < d]
            pvalue_of = {i: float("nan") for i in parents}
        took = ", ".join(design.names[candidates[i]] for i in parents) or "nothing"
        unresolved[target] = f"{reason}; on_rejected={on_rejected!r} took {took}"
        graph.nodes[target]["unresolved"] = True
        add_parents(target, parents, pvalue_of, on_rejected)

    def column_of(target: str) -> int:
        return design.reward if target == REWARD else design.next_state(names.index(target))

    state_candidates = [c for c in candidates if c < d]
    forward_level = alpha_per_test / max(1, len(state_candidates)) ** 2
    forward_steps: dict[str, int] = {}

    def step_forward(targets: Sequence[str]) -> None:
        # One step per target the check still flags: the excluded candidate that the
        # check's own test finds most predictive beyond the selected state (and actions).
        for target in targets:
            pool = [c for c in state_candidates if c not in selected]
            if not pool:
                return
            kept = sorted(selected) + (actions_cols if actions != "ignore" else [])
            pv = _forward_pvalues(design, column_of(target), kept, pool, regressor,
                                  n_folds, seed, tolerance)
            step = forward_steps[target] = forward_steps.get(target, 0) + 1
            fallback_pvalues[f"{target} [forward {step}]"] = {
                design.names[c]: float(p) for c, p in zip(pool, pv)}
            best = int(np.argmin(pv))
            if pv[best] > forward_level:
                unresolved[target] += (f"; forward step {step}: no excluded variable "
                                       f"significant (smallest p = {pv[best]:.3g} > "
                                       f"{forward_level:.3g})")
                continue
            unresolved[target] += (f"; forward step {step} (the check's test given the "
                                   f"selected state) took {design.names[pool[best]]} "
                                   f"(p = {pv[best]:.3g})")
            i = candidates.index(pool[best])
            add_parents(target, [i], {i: float(pv[best])}, "forward")

    irrelevance = None
    while True:
        while stack:
            target = stack.pop()
            if target in visited:
                continue
            visited.add(target)
            column = column_of(target)
            if design.is_constant(column):
                notes.append(f"{target} is constant in the data: it has no parents to find")
                continue
            if regressor is None:
                result = _linear_search(design, column, candidates, covariates, method,
                                        alpha=alpha_per_test, test=test,
                                        max_set_size=max_set_size, progress=progress,
                                        preselection=preselection,
                                        max_preselected=max_preselected)
            else:
                result = _nonlinear_search(design, column, candidates, covariates,
                                           alpha=alpha_per_test, test=test,
                                           regressor=regressor, max_set_size=max_set_size,
                                           progress=progress, preselection=preselection,
                                           max_preselected=max_preselected,
                                           n_folds=n_folds, seed=seed, tolerance=tolerance)
            per_target[target] = result
            if method == "ias":
                if result.empty_set_rejected and not result.minimal_invariant_sets:
                    fall_back(target, column, "no invariant set (IAS)")
                else:
                    add_parents(target, sorted(result.ancestors), _ancestor_support(result),
                                "ias", result)
                continue
            parents = sorted(result.causal_set)
            if result.model_rejected:
                fall_back(target, column, "invariant model rejected")
            elif not parents and result.set_pvalues.get(frozenset(), 1.0) <= alpha_per_test:
                fall_back(target, column,
                          "not identified (empty estimate, but the empty set is rejected)")
            else:
                add_parents(target, parents, {j: float(result.pvalues[j]) for j in parents},
                            "icp", result)
        if not check:
            break
        state_indices = tuple(sorted(selected))
        mode = "ignore" if actions == "ignore" else "covariate"
        if regressor is None:  # from the moments' sub-blocks
            irrelevance = irrelevance_from_moments(
                design.moments, names, k, state_indices, alpha, mode, design.n)
        else:
            irrelevance = irrelevance_from_table(
                data, state_indices, alpha, mode, regressor, n_folds=n_folds, seed=seed,
                tolerance=tolerance)
        if not irrelevance.rejected:
            break
        # Targets that the selected state fails to predict (at the check's Bonferroni level)
        # are known gaps: unresolved, with the fallback's parents; then search on.
        level = alpha / len(irrelevance.pvalues)
        flagged = [t for t, p in irrelevance.pvalues.items() if p <= level]
        flagged = [REWARD if t == REWARD else t[len("next "):] for t in flagged]
        before = set(selected)
        for target in [t for t in flagged if t not in unresolved]:
            fall_back(target, column_of(target), "the model-irrelevance check finds that "
                      "excluded variables predict it beyond the selected state")
        if selected == before and on_rejected == "significant":
            step_forward(flagged)   # the leave-one-out fallback added nothing new
        if selected == before:
            break
    for j in selected:
        graph.nodes[names[j]]["selected"] = True
    state_indices = tuple(sorted(selected))
    if irrelevance is not None and irrelevance.rejected:
        notes.append("the model-irrelevance check rejects the selected state: excluded "
                     "variables still predict the reward or the next state (missed "
                     "ancestors, or a nonlinear or non-invariant mechanism)")
    return CausalStateResult(
        state_indices=state_indices,
        state_names=tuple(names[j] for j in state_indices),
        graph=graph,
        per_target=per_target,
        alpha=alpha,
        alpha_per_test=alpha_per_test,
        all_state_names=names,
        action_names=data.action_names,
        actions=actions,
        environments=labels,
        n_transitions=n_transitions(data),
        accounting=accounting_of(data),
        notes=tuple(notes),
        unresolved=unresolved,
        on_rejected=on_rejected,
        fallback_pvalues=fallback_pvalues,
        model_irrelevance=irrelevance,
        model=model_name,
        method=method,
    )
