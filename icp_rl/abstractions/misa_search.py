"""The search of linear MISA (Zhang, Lyle et al. 2020, Algorithm 1) as an object.

[`CausalStateSearch`][icp_rl.abstractions.misa_search.CausalStateSearch] holds the state
of the search in plain attributes (the frontier of targets still to search, the targets
visited, the state variables selected, the graph, the per-target results, the unresolved
targets and their fallbacks' p-values, the forward steps, the notes) and runs it in
methods that can be called one at a time: search one target, add parents, fall back, run
the model-irrelevance self-check, take a forward step, build the result.
[`select_causal_state`][icp_rl.select_causal_state] checks its
arguments and runs it.

Every test names its level where it is called: ``alpha_per_test`` for each target's search
(ICP, IAS or nonlinear ICP), ``alpha_per_test / len(candidates)`` for each candidate of the
``"significant"`` fallback, ``alpha_per_test / m**2`` for each forward step (``m``
candidate state variables), ``alpha`` for the self-check, whose flagged targets are those
at ``alpha / T`` (``T`` targets).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ._misa_design import (
    _ancestor_support,
    _check_nonlinear_budget,
    _Design,
    _forward_pvalues,
    _significant_pvalues,
    _target_search,
)
from .causal_state import REWARD, CausalStateResult
from .misa_data import MisaData, accounting_of, labels_of, n_transitions
from .misa_settings import MisaSettings
from .model_irrelevance import (
    ModelIrrelevanceResult,
    irrelevance_from_moments,
    irrelevance_from_table,
)

__all__ = ["CausalStateSearch", "ModelRejectedError"]

#: Why a target the model-irrelevance check flags is unresolved.
CHECK_REASON = ("the model-irrelevance check finds that excluded variables predict it "
                "beyond the selected state")
#: The note of a result whose self-check still rejects the selected state.
CHECK_REJECTS_NOTE = ("the model-irrelevance check rejects the selected state: excluded "
                      "variables still predict the reward or the next state (missed "
                      "ancestors, or a nonlinear or non-invariant mechanism)")


class ModelRejectedError(ValueError):
    """Raised by ``select_causal_state(..., on_rejected="raise")`` for an unresolved target."""


def _new_graph(data: MisaData, actions: str):
    """The graph before any edge: the reward, every state variable and, with
    ``actions="candidate"``, every action, none selected."""
    import networkx as nx

    graph = nx.DiGraph()
    graph.add_node(REWARD, kind="reward", selected=False)
    for j, name in enumerate(data.state_names):
        graph.add_node(name, kind="state", selected=False, index=j)
    if actions == "candidate":
        for name in data.action_names:
            graph.add_node(name, kind="action", selected=False)
    return graph


class CausalStateSearch:
    """Linear MISA on one data set: from the reward back through its causal ancestors.

    The search pops a target from ``frontier`` (the reward first), searches it once
    (``search_target``: ICP, IAS or nonlinear ICP of the reward or of a state variable's
    next value on the candidates, at ``alpha_per_test``), takes the parents found
    (``take_parents``, ``add_parents``: each newly selected state variable joins the
    frontier) or falls back (``fall_back``, by ``settings.on_rejected``) when the search
    cannot vouch for any, until the frontier is empty. Then, with ``settings.check``, the
    model-irrelevance check of the selected state (``check_state``, at ``settings.alpha``)
    flags the targets it fails to predict (``flagged_targets``); those are resolved with
    the fallback and, when that adds nothing, with a forward step (``close_gaps``,
    ``forward_step``); the search goes on from any new variable (``run``). ``result``
    builds the [`CausalStateResult`][icp_rl.CausalStateResult].

    Parameters
    ----------
    data : TransitionTable or TransitionMoments
        Checked by [`check_misa_data`][icp_rl.abstractions.misa_data.check_misa_data]:
        the rows (for what needs them) or their per-environment moments.
    settings : MisaSettings
    alpha_per_test : float
        The level of each target's search
        ([`per_test_level`][icp_rl.abstractions.misa_settings.per_test_level]).

    Attributes
    ----------
    design : _Design
        The columns ``[state (d), actions (k), reward, next state (d)]`` the searches read.
    names : tuple of str
        The state variables.
    candidates : list of int
        Columns of the design searched over as parents (the state and, with
        ``actions="candidate"``, the actions), without those constant within every
        environment. Parent indices (``add_parents``) index this list.
    state_candidates : list of int
        The candidates that are state variables (``m`` of them).
    covariates : list of int
        Columns in every regression (the actions with ``actions="covariate"``).
    frontier : list of str
        Targets still to search, a stack: ``"reward"`` or a state variable's name.
    visited : set of str
        Targets searched (each at most once).
    selected : set of int
        Indices of the selected state variables.
    graph : networkx.DiGraph
    per_target : dict
        Target -> the search's result.
    unresolved : dict
        Target -> why it is unresolved and what the fallback took.
    fallback_pvalues : dict
        Target (or ``"<target> [forward <k>]"``) -> candidate name -> p-value.
    forward_steps : dict
        Target -> forward steps taken for it.
    notes : list of str
    irrelevance : ModelIrrelevanceResult or None
        The last self-check.

    Raises
    ------
    ValueError
        When every candidate is constant within every environment, or a nonlinear search
        nobody bounded would test too many sets.
    """

    def __init__(self, data: MisaData, settings: MisaSettings, alpha_per_test: float):
        self.data = data
        self.settings = settings
        self.alpha_per_test = alpha_per_test
        self.design = design = _Design.from_data(data)
        self.names = data.state_names
        d, k, actions = data.state_dim, data.action_dim, settings.actions
        self.actions_cols = list(range(d, d + k))
        candidates = list(range(d)) + (self.actions_cols if actions == "candidate" else [])
        self.covariates = self.actions_cols if actions == "covariate" else []
        env_functions = [c for c in candidates if design.constant_within_environments(c)]
        self.candidates = [c for c in candidates if c not in env_functions]
        self.state_candidates = [c for c in self.candidates if c < d]
        self.graph = _new_graph(data, actions)
        self.notes: list[str] = []
        for c in env_functions:
            self.graph.nodes[design.names[c]]["excluded"] = "constant within every environment"
            self.notes.append(f"{design.names[c]} is constant within every environment (a "
                              "function of the environment): left out of every search")
        if not self.candidates:
            raise ValueError("every state variable is constant within every environment; "
                             "there is nothing to search over")
        o = settings.search
        if o.regressor is not None:
            _check_nonlinear_budget(len(self.candidates), o.max_set_size, o.preselection,
                                    o.max_preselected)
        self.frontier: list[str] = [REWARD]
        self.visited: set[str] = set()
        self.selected: set[int] = set()
        self.per_target: dict[str, Any] = {}
        self.unresolved: dict[str, str] = {}
        self.fallback_pvalues: dict[str, dict[str, float]] = {}
        self.forward_steps: dict[str, int] = {}
        self.irrelevance: ModelIrrelevanceResult | None = None

    def column_of(self, target: str) -> int:
        """The design column of ``target``: the reward, or a state variable's next value."""
        if target == REWARD:
            return self.design.reward
        return self.design.next_state(self.names.index(target))

    def run(self) -> CausalStateResult:
        """Search until the frontier is empty and, with ``settings.check``, until the
        self-check accepts the selected state or closing its gaps adds nothing; then build
        the result."""
        alpha = self.settings.alpha
        while True:
            self.search_frontier()
            if not self.settings.check:
                break
            self.irrelevance = self.check_state(alpha=alpha)
            if not self.irrelevance.rejected:
                break
            flagged = self.flagged_targets(self.irrelevance,
                                           level=alpha / len(self.irrelevance.pvalues))
            if not self.close_gaps(flagged):
                break
        return self.result()

    def search_frontier(self) -> None:
        """Search every target on the frontier that has not been searched yet, each once,
        until the frontier is empty (the parents found join it)."""
        while self.frontier:
            target = self.frontier.pop()
            if target in self.visited:
                continue
            self.visited.add(target)
            self.search_target(target)

    def search_target(self, target: str) -> None:
        """Search one target at ``alpha_per_test`` and take its parents (a target constant
        in the data has none to find: noted, not searched)."""
        column = self.column_of(target)
        if self.design.is_constant(column):
            self.notes.append(f"{target} is constant in the data: it has no parents to find")
            return
        result = _target_search(self.design, column, self.candidates, self.covariates,
                                self.settings.search, alpha=self.alpha_per_test)
        self.per_target[target] = result
        self.take_parents(target, result, level=self.alpha_per_test)

    def take_parents(self, target: str, result: Any, *, level: float) -> None:
        """The parents a search of ``target`` at ``level`` found: IAS's ancestors, unless it
        accepts no set; ICP's estimate, unless its model is rejected or the estimate is
        empty while the empty set is rejected at ``level``. Otherwise ``fall_back``."""
        if self.settings.method == "ias":
            if result.empty_set_rejected and not result.minimal_invariant_sets:
                self.fall_back(target, "no invariant set (IAS)")
            else:
                self.add_parents(target, sorted(result.ancestors), _ancestor_support(result),
                                 "ias", result)
            return
        parents = sorted(result.causal_set)
        if result.model_rejected:
            self.fall_back(target, "invariant model rejected")
        elif not parents and result.set_pvalues.get(frozenset(), 1.0) <= level:
            self.fall_back(target,
                           "not identified (empty estimate, but the empty set is rejected)")
        else:
            self.add_parents(target, parents, {j: float(result.pvalues[j]) for j in parents},
                             "icp", result)

    def add_parents(self, target: str, parents: Sequence[int], pvalue_of: Mapping[int, float],
                    source: str, result: Any = None) -> None:
        """Add the edges ``candidate -> target`` (``parents`` index ``candidates``) with their
        p-value, ICP's confidence interval and ``source``; select each new state variable
        and put it on the frontier (actions are never selected)."""
        d = self.data.state_dim
        for i in parents:
            j = self.candidates[i]
            parent = self.design.names[j]
            ci = None
            if source == "icp" and getattr(result, "conf_int", None) is not None:
                ci = tuple(map(float, result.conf_int[i]))
            if not self.graph.has_edge(parent, target):
                self.graph.add_edge(parent, target, pvalue=pvalue_of[i], conf_int=ci,
                                    source=source)
            if j < d and j not in self.selected:
                self.selected.add(j)
                self.frontier.append(parent)

    def fall_back(self, target: str, reason: str) -> None:
        """Resolve an unresolved ``target`` by ``settings.on_rejected``: raise, take the
        significant candidates (each at ``alpha_per_test / len(candidates)``), every state
        candidate (``"keep_all"``) or nothing (``"skip"``); record it in ``unresolved``."""
        on_rejected = self.settings.on_rejected
        if on_rejected == "raise":
            label = "the reward" if target == REWARD else f"next {target}"
            raise ModelRejectedError(
                f"{reason} for {label}; its parents are unknown (pass "
                "on_rejected='significant' or 'keep_all' to fall back)")
        parents: list[int] = []
        pvalue_of: dict[int, float] = {}
        if on_rejected == "significant":
            parents, pvalue_of = self.significant_parents(
                target, level=self.alpha_per_test / len(self.candidates))
        elif on_rejected == "keep_all":
            parents = [i for i, c in enumerate(self.candidates) if c < self.data.state_dim]
            pvalue_of = {i: float("nan") for i in parents}
        took = ", ".join(self.design.names[self.candidates[i]] for i in parents) or "nothing"
        self.unresolved[target] = f"{reason}; on_rejected={on_rejected!r} took {took}"
        self.graph.nodes[target]["unresolved"] = True
        self.add_parents(target, parents, pvalue_of, on_rejected)

    def significant_parents(self, target: str, *, level: float
                            ) -> tuple[list[int], dict[int, float]]:
        """The candidates (indices into ``candidates``) whose p-value in the fallback's test
        of ``target`` (environment-specific regression, or leave-one-out prediction gain)
        is at most ``level``, with their p-values; every candidate's p-value goes to
        ``fallback_pvalues[target]``."""
        o = self.settings.search
        pv = _significant_pvalues(self.design, self.column_of(target), self.candidates,
                                  self.covariates, o.regressor, o.n_folds, o.seed,
                                  o.tolerance)
        self.fallback_pvalues[target] = {self.design.names[c]: float(p)
                                         for c, p in zip(self.candidates, pv)}
        parents = [i for i, p in enumerate(pv) if p <= level]
        return parents, {i: float(pv[i]) for i in parents}

    def check_state(self, *, alpha: float) -> ModelIrrelevanceResult:
        """The model-irrelevance test of the selected state at level ``alpha`` (linear from
        the moments' sub-blocks, or nonlinear on the rows with the search's regressor)."""
        state_indices = tuple(sorted(self.selected))
        mode = "ignore" if self.settings.actions == "ignore" else "covariate"
        o = self.settings.search
        if o.regressor is None:
            return irrelevance_from_moments(self.design.moments, self.names,
                                            self.data.action_dim, state_indices, alpha, mode,
                                            self.design.n)
        return irrelevance_from_table(self.data, state_indices, alpha, mode, o.regressor,
                                      n_folds=o.n_folds, seed=o.seed, tolerance=o.tolerance)

    @staticmethod
    def flagged_targets(irrelevance: ModelIrrelevanceResult, *, level: float) -> list[str]:
        """The targets (``"reward"`` or a state variable's name) whose check p-value is at
        most ``level``."""
        flagged = [t for t, p in irrelevance.pvalues.items() if p <= level]
        return [REWARD if t == REWARD else t[len("next "):] for t in flagged]

    def close_gaps(self, flagged: Sequence[str]) -> bool:
        """Fall back for each flagged target not yet unresolved; when that selects nothing
        new and ``on_rejected="significant"``, a forward step for the flagged targets at
        ``alpha_per_test / m**2``. Whether the selected state grew."""
        before = set(self.selected)
        for target in [t for t in flagged if t not in self.unresolved]:
            self.fall_back(target, CHECK_REASON)
        if self.selected == before and self.settings.on_rejected == "significant":
            # up to m steps of m tests each (m candidate state variables)
            m = max(1, len(self.state_candidates))
            self.forward_step(flagged, level=self.alpha_per_test / m ** 2)
        return self.selected != before

    def forward_step(self, targets: Sequence[str], *, level: float) -> None:
        """One step per (unresolved) target: of the excluded state candidates, the one the
        check's own test finds most predictive beyond the selected state (and the
        actions) is added when its p-value is at most ``level``. Each step's p-values go
        to ``fallback_pvalues["<target> [forward <k>]"]`` and its outcome to
        ``unresolved[target]``."""
        o = self.settings.search
        for target in targets:
            pool = [c for c in self.state_candidates if c not in self.selected]
            if not pool:
                return
            kept = sorted(self.selected) + (self.actions_cols
                                            if self.settings.actions != "ignore" else [])
            pv = _forward_pvalues(self.design, self.column_of(target), kept, pool,
                                  o.regressor, o.n_folds, o.seed, o.tolerance)
            step = self.forward_steps[target] = self.forward_steps.get(target, 0) + 1
            self.fallback_pvalues[f"{target} [forward {step}]"] = {
                self.design.names[c]: float(p) for c, p in zip(pool, pv)}
            best = int(np.argmin(pv))
            if pv[best] > level:
                self.unresolved[target] += (f"; forward step {step}: no excluded variable "
                                            f"significant (smallest p = {pv[best]:.3g} > "
                                            f"{level:.3g})")
                continue
            self.unresolved[target] += (f"; forward step {step} (the check's test given the "
                                        f"selected state) took {self.design.names[pool[best]]}"
                                        f" (p = {pv[best]:.3g})")
            i = self.candidates.index(pool[best])
            self.add_parents(target, [i], {i: float(pv[best])}, "forward")

    def result(self) -> CausalStateResult:
        """The [`CausalStateResult`][icp_rl.CausalStateResult] of
        the search so far (marks the selected nodes of the graph)."""
        names = self.names
        for j in self.selected:
            self.graph.nodes[names[j]]["selected"] = True
        state_indices = tuple(sorted(self.selected))
        notes = list(self.notes)
        if self.irrelevance is not None and self.irrelevance.rejected:
            notes.append(CHECK_REJECTS_NOTE)
        s = self.settings
        return CausalStateResult(
            state_indices=state_indices,
            state_names=tuple(names[j] for j in state_indices),
            graph=self.graph,
            per_target=self.per_target,
            alpha=s.alpha,
            alpha_per_test=self.alpha_per_test,
            all_state_names=names,
            action_names=self.data.action_names,
            actions=s.actions,
            environments=labels_of(self.data),
            n_transitions=n_transitions(self.data),
            accounting=accounting_of(self.data),
            notes=tuple(notes),
            unresolved=self.unresolved,
            on_rejected=s.on_rejected,
            fallback_pvalues=self.fallback_pvalues,
            model_irrelevance=self.irrelevance,
            model=s.model_name,
            method=s.method,
        )
