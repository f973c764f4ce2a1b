"""Linear MISA (Zhang, Lyle et al. 2020, Algorithm 1): iterated ICP from the reward back
through its causal ancestors, over environment-tagged transitions.

[`select_causal_state`][icp_rl.select_causal_state] checks its
arguments ([`MisaSettings`][icp_rl.abstractions.misa_settings.MisaSettings]), reads the data
once and runs the search
([`CausalStateSearch`][icp_rl.abstractions.misa_search.CausalStateSearch]).
[`as_environment_table`][icp_rl.abstractions.as_environment_table],
[`ModelRejectedError`][icp_rl.abstractions.ModelRejectedError] and
[`default_nonlinear_regressor`][icp_rl.abstractions.linear_misa.default_nonlinear_regressor]
live in ``environment_table``, ``misa_search`` and ``misa_settings`` and are importable from
here too."""

from __future__ import annotations

from typing import Any

from ..causal.invariance.nonlinear import GAIN_TOLERANCE
from .causal_state import CausalStateResult
from .environment_table import as_environment_table
from .misa_data import check_misa_data, misa_data
from .misa_search import CausalStateSearch, ModelRejectedError
from .misa_settings import MisaSettings, default_nonlinear_regressor, per_test_level

__all__ = ["select_causal_state", "as_environment_table", "ModelRejectedError",
           "default_nonlinear_regressor"]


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
    layout: Any = None,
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
        See [`as_environment_table`][icp_rl.abstractions.as_environment_table].
        Table sources in the transition layout
        ([`TransitionLayout`][icp_rl.rl.TransitionLayout]: ``obs_<name>``,
        ``next_obs_<name>``, ``action_<name>``, ``reward``, ``environment``): a DataFrame,
        a Parquet file, directory or glob or a ``pyarrow.dataset.Dataset`` (streamed in
        record batches: memory is bounded by the batch size), a Dask DataFrame (moments
        per partition, merged by a tree reduction on the active scheduler), a mapping
        ``{environment label: any of these}`` (one Parquet file per environment, say), a
        mapping of Minari datasets or HDF5 episode files (episode by episode), or
        precomputed [`TransitionMoments`][icp_rl.rl.TransitionMoments]. Every
        input is recognised by [`icp_rl.io.open_source`][icp_rl.io.open_source], as
        in ``icp_rl.icp`` and ``model_irrelevance_test``. Every source is read
        once: the per-environment moments of ``[state, actions, reward, next state]`` are
        computed in one pass, and every linear search, the linear fallback and the
        model-irrelevance check run from sub-blocks of them. The nonlinear model, a
        callable or ``"robust"`` test and ``preselection="stability"`` need the rows: they
        use the in-memory table (a streamed source is refused for them).
    alpha : float, default 0.05
    environments : array-like, optional
        One environment label per transition, for a single source.
    max_set_size : int, optional
        Largest set size to test (default: all sizes). It bounds every ICP call.
    test : str or callable, optional
        The invariance test, passed to [`icp_rl.icp`][icp_rl.icp] or, for a
        nonlinear model, to
        [`icp_rl.nonlinear_icp`][icp_rl.causal.nonlinear_icp.nonlinear_icp]. The default
        None is the model's own test: ``"approximate"`` for ``model="linear"``,
        ``"prediction_gain"`` for a nonlinear model.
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
          ([coefficient test][icp_rl.causal.invariance.regression.environment_coefficient_pvalues]),
          each tested at ``alpha_per_test / n_candidates`` (Bonferroni, so the call keeps the
          ICP call's level). Valid when the environments change the weights or the noise
          of the target's mechanism but not its parents (different physics, the common
          case in RL families) and no state dimension is an instantaneous effect of
          another (so the regression on the current state is the mechanism itself).
        * ``"keep_all"``: every candidate state variable is kept as a possible parent (the
          most conservative choice, as the authors' code did).
        * ``"skip"``: no parents for that target (the state may miss ancestors).
        * ``"raise"``: raise
          [`ModelRejectedError`][icp_rl.abstractions.ModelRejectedError].

        Whatever the choice, the target is listed in ``result.unresolved``. With a
        nonlinear model, ``"significant"`` takes the candidates whose leave-one-out
        prediction gain, given all other candidates, the actions and the environment
        dummies (so the fit may differ between environments), exceeds the tolerance
        ([`relevance_pvalues`][icp_rl.causal.invariance.nonlinear.relevance_pvalues]), at the same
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
        [`icp_rl.invariant_ancestry_search`][icp_rl.invariant_ancestry_search]:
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
        Run [`model_irrelevance_test`][icp_rl.model_irrelevance_test]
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
        (see [`icp_rl.icp`][icp_rl.icp]);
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
        Folds of the nonlinear cross-fits. The default 2 (``nonlinear_icp``: 5) because
        MISA runs a nonlinear search per target and every set costs ``2 * n_folds``
        forest fits: two folds cost least.
    seed : int, default 0
        Seeds the nonlinear folds and regressor.
    layout : TransitionLayout, optional
        The column names of table sources (``TransitionLayout(environment="site",
        reward="r", ...)``); default the transition layout.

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
    settings = MisaSettings.from_arguments(
        alpha, max_set_size=max_set_size, test=test, actions=actions,
        on_rejected=on_rejected, model=model, method=method, check=check, progress=progress,
        preselection=preselection, max_preselected=max_preselected, tolerance=tolerance,
        n_folds=n_folds, seed=seed)
    data = misa_data(buffer, environments, every, settings.needs_rows, layout=layout)
    check_misa_data(data, settings.actions)
    alpha_per_test = per_test_level(settings.alpha, data.state_dim, bonferroni,
                                    settings.method)
    return CausalStateSearch(data, settings, alpha_per_test).run()
