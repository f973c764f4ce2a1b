"""The result of linear MISA: a causal state abstraction and the graph behind it."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..causal.results.ancestry import IASResult
from ..causal.results.base import ResultBase, json_float, json_label
from ..causal.results.icp import ICPResult

if TYPE_CHECKING:  # networkx is imported only when a graph is built
    import networkx as nx

__all__ = ["CausalStateResult", "REWARD"]

#: Name of the reward node in the graph and in ``per_target``.
REWARD = "reward"


def _array_like(data: Any) -> bool:
    return isinstance(data, (np.ndarray, list, tuple)) or hasattr(data, "__array__")


@dataclass(frozen=True)
class CausalStateResult(ResultBase):
    """Outcome of
    [`icp_rl.select_causal_state`][icp_rl.select_causal_state].

    Attributes
    ----------
    state_indices : tuple of int
        Sorted indices of the selected state variables: the causal ancestors of the reward
        found by iterated ICP. ``transform`` keeps these columns.
    state_names : tuple of str
    graph : networkx.DiGraph
        Nodes: ``"reward"``, every state variable (attribute ``selected``) and, with
        ``actions="candidate"``, the action variables. An edge ``u -> v`` means ICP found
        ``u`` (at time t) among the causal parents of ``v`` (the reward at t or the state
        variable at t+1); its attributes are the per-variable ``pvalue`` and the
        confidence interval ``conf_int``.
    per_target : mapping str -> ICPResult or NonlinearICPResult
        The ICP run of each target: ``"reward"`` and the names of the state variables
        whose next value was explained.
    alpha, alpha_per_test : float
        The overall level and the Bonferroni-adjusted level of each ICP call
        (``alpha / (state_dim + 1)``; ``alpha / state_dim`` with ``bonferroni="paper"``).
    unresolved : mapping str -> str
        The targets whose parents ICP could not give, with the reason and what
        ``on_rejected`` did: the invariant model was rejected (no set is invariant), or the
        estimate was empty although the empty set was rejected (the target has parents
        that the environments do not identify). Parents of these targets come from the
        fallback (edges with ``source`` other than ``"icp"``) or are missing (``skip``).
    complete : bool
        False when any target is unresolved (see ``complete``).
    on_rejected : str
        The fallback used for unresolved targets.
    fallback_pvalues : mapping str -> mapping str -> float
        For targets resolved by ``on_rejected="significant"``: the p-value of every
        candidate in the regression with environment-specific coefficients (leave-one-out
        gains with a nonlinear model). Keys ``"<target> [forward <k>]"``: the k-th forward
        step of a target the check still flags, each excluded variable's p-value given the
        selected state (edges it adds have ``source="forward"``).
    model_irrelevance : ModelIrrelevanceResult or None
        [`model_irrelevance_test`][icp_rl.model_irrelevance_test]
        of the selected state on the same data (None when it was not run).
    model : str
        ``"linear"``, ``"nonlinear"`` or the regressor's repr.
    method : {"icp", "ias"}
        How each linear target was searched. With ``"ias"``, ``per_target`` holds
        [`IASResult`][icp_rl.IASResult] objects, an edge ``u -> v``
        (``source="ias"``) means ``u`` is among the estimated ancestors of ``v`` and its
        ``pvalue`` is the largest p-value of a minimally invariant set holding ``u``, and
        ``alpha_per_test`` is ``alpha / (state_dim + 1)``.
    notes : tuple of str
        What the selection wants the reader to know (constant columns, fallbacks, ...).

    The result follows the contract of
    [`ResultBase`][icp_rl.causal.results.base.ResultBase]: ``to_frame`` has one row per
    ``(target, variable)``, and ``plot`` draws the graph.

    Notes
    -----
    What the selected state guarantees, under the ICP assumptions for every target (an
    invariant linear mechanism, no hidden confounders, independent transitions): with
    probability at least ``1 - alpha`` it holds **no variable that is not an ancestor of
    the reward**. It does **not** guarantee completeness: ICP's estimate is a subset of the
    parents, and an empty estimate means "not identified", not "no parents", so an
    ancestor can be missing whenever the environments do not intervene enough. The
    ``unresolved`` targets are where that is known to have happened; ``complete=True``
    only says that no such target was detected, and ``model_irrelevance`` tests the
    answer on the data.
    """

    state_indices: tuple[int, ...]
    state_names: tuple[str, ...]
    graph: nx.DiGraph
    per_target: Mapping[str, ICPResult]
    alpha: float
    alpha_per_test: float
    all_state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    actions: str
    environments: tuple
    n_transitions: int
    accounting: Mapping[str, int] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    unresolved: Mapping[str, str] = field(default_factory=dict)
    on_rejected: str = "significant"
    fallback_pvalues: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    model_irrelevance: Any = None
    model: str = "linear"
    method: str = "icp"

    @property
    def complete(self) -> bool:
        """True when every target's parents were resolved by ICP (none ``unresolved``).

        This is not a proof of completeness (see the class notes), only the absence of a
        detected gap.
        """
        return not self.unresolved

    def _headline(self) -> str:
        if self.complete:
            return "complete: yes (every target resolved by ICP)"
        return (f"complete: NO - {len(self.unresolved)} unresolved target(s): "
                + ", ".join(self.unresolved))

    def transform(self, data: Any) -> np.ndarray:
        """The abstraction phi: the selected state columns of ``data``.

        ``data`` is an array of observations of shape ``(n, state_dim)``, a
        [`TransitionTable`][icp_rl.rl.TransitionTable], or any source
        [`as_transition_table`][icp_rl.rl.as_transition_table] reads (its
        current observations are used). A table's state names must be those of the
        selection.
        """
        from ..rl.transitions import TransitionTable

        if not isinstance(data, TransitionTable) and not _array_like(data):
            from ..rl.adapters import as_transition_table

            data = as_transition_table(data, environment="_")
        if isinstance(data, TransitionTable):
            if tuple(data.state_names) != tuple(self.all_state_names):
                raise ValueError(
                    f"the table's state variables {list(data.state_names)} are not those the "
                    f"state was selected from {list(self.all_state_names)}")
            data = data.observations
        obs = np.asarray(data)
        if obs.ndim != 2 or obs.shape[1] != len(self.all_state_names):
            raise ValueError(
                f"observations must have shape (n, {len(self.all_state_names)}), got "
                f"{obs.shape}"
            )
        return obs[:, list(self.state_indices)]

    def generalization_report(self, train: Any, heldout: Any, **kwargs: Any) -> Any:
        """J_R, J_D, W1 and the paper's bounds of the selected state on held-out data; see
        [`generalization_report`][icp_rl.abstractions.bounds.generalization_report]
        (keyword arguments)."""
        from .bounds import generalization_report

        return generalization_report(self.transform, train, heldout, **kwargs)

    def summary(self) -> str:
        """A readable account of the selection, target by target."""
        d = len(self.all_state_names)
        how = ("iterated invariant causal prediction" if self.method == "icp" else
               "iterated invariant ancestry search")
        share = (f"per ICP call: {self.alpha_per_test:.4g} (Bonferroni over {d} state "
                 "variables)" if self.method == "icp" else
                 f"per IAS search: {self.alpha_per_test:.4g} (Bonferroni over {d + 1} "
                 "targets, then over each search's sets)")
        lines = [
            f"Linear MISA: causal state abstraction ({how})",
            f"  transitions: {self.n_transitions}   environments: {list(self.environments)}",
            f"  alpha: {self.alpha:g}   {share}   actions: {self.actions}",
            f"  model: {self.model}   on_rejected: {self.on_rejected}",
            f"  selected state: {', '.join(self.state_names) or '(none)'}",
            f"  {self._headline()}",
        ]
        for target, reason in self.unresolved.items():
            label = "reward" if target == REWARD else f"next {target}"
            lines.append(f"    UNRESOLVED {label}: {reason}")
        mi = self.model_irrelevance
        if mi is not None:
            verdict = "REJECTED" if mi.rejected else "not rejected"
            lines.append(f"  model-irrelevance check of the selected state: p = "
                         f"{mi.pvalue:.4g} ({verdict} at {mi.alpha:g})")
        labels = {t: "reward" if t == REWARD else f"next {t}" for t in self.per_target}
        width = max([16, *map(len, labels.values())])
        for target, res in self.per_target.items():
            parents = sorted((u for u, _ in self.graph.in_edges(target)),
                             key=lambda u: list(self.graph).index(u))
            flag = "   [model rejected]" if getattr(res, "model_rejected", False) else ""
            if target in self.unresolved:
                flag += f"   [unresolved: {self.on_rejected}]"
            lines.append(f"  {labels[target]:<{width}} <- {', '.join(parents) or '(none)'}"
                         f"{flag}")
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)

    def summary_frame(self):
        """Every target's ICP results as one pandas DataFrame.

        Indexed by ``(target, variable)``: the target is ``"reward"`` or a state variable
        whose next value was explained, the variable a candidate parent. Columns as in
        [`ICPResult.summary_frame`][icp_rl.ICPResult.summary_frame]
        (``pvalue``, ``lower``, ``upper``, ``maximin``, ``causal``), plus
        ``model_rejected`` (of the target's ICP run), ``unresolved`` (the target is in
        ``unresolved``) and ``selected`` (the variable is in the selected state; with a
        nonlinear model the interval columns are NaN; with ``method="ias"`` the columns of
        [`IASResult.summary_frame`][icp_rl.IASResult.summary_frame]).
        ``to_frame()`` is the same table.
        """
        import pandas as pd

        frames = []
        for target, res in self.per_target.items():
            frame = res.summary_frame()   # nonlinear ICP: the same columns, NaN intervals
            frame["model_rejected"] = bool(getattr(res, "model_rejected", False))
            frame["unresolved"] = target in self.unresolved
            frame["selected"] = [v in self.state_names for v in frame.index]
            frames.append(frame)
        if not frames:
            return pd.DataFrame(columns=["pvalue", "lower", "upper", "maximin", "causal",
                                         "model_rejected", "unresolved", "selected"])
        return pd.concat(frames, keys=list(self.per_target), names=["target", "variable"])

    def to_frame(self):
        """Same as ``summary_frame()``."""
        return self.summary_frame()

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dictionary."""
        return {
            "state_indices": list(self.state_indices),
            "state_names": list(self.state_names),
            "alpha": self.alpha,
            "alpha_per_test": self.alpha_per_test,
            "actions": self.actions,
            "environments": [json_label(e) for e in self.environments],
            "n_transitions": self.n_transitions,
            "complete": self.complete,
            "unresolved": dict(self.unresolved),
            "on_rejected": self.on_rejected,
            "model": self.model,
            "method": self.method,
            "fallback_pvalues": {k: {n: json_float(p) for n, p in v.items()}
                                 for k, v in self.fallback_pvalues.items()},
            "model_irrelevance": None if self.model_irrelevance is None
            else self.model_irrelevance.to_dict(),
            "edges": [{"source": u, "target": v, "pvalue": json_float(a["pvalue"]),
                       "via": a.get("source", "icp")}
                      for u, v, a in self.graph.edges(data=True)],
            "per_target": {k: (r.to_dict(include_set_pvalues=False)
                               if isinstance(r, (ICPResult, IASResult)) else r.to_dict())
                           for k, r in self.per_target.items()},
            "accounting": {k: int(v) for k, v in self.accounting.items()},
            "notes": list(self.notes),
        }

    def plot(self, ax=None, path: str | None = None):
        """Draw the causal graph with the selected state highlighted (needs matplotlib).

        Returns the matplotlib Axes; with ``path`` the figure is also saved there.
        """
        from ..plotting import plot_causal_graph

        title = "causal state (teal = selected state); " + (
            "complete" if self.complete else
            "INCOMPLETE: red = unresolved target, dashed = fallback edge")
        return plot_causal_graph(self.graph, ax=ax, path=path, title=title)
