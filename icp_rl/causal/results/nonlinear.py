"""The result object of nonlinear ICP."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..search.sets import SetList, SetPValues
from .icp import EnvironmentSummary, _json_float, json_label

__all__ = ["NonlinearICPResult"]


@dataclass(frozen=True)
class NonlinearICPResult:
    """Outcome of [`nonlinear_icp`][icp_rl.causal.nonlinear_icp.nonlinear_icp].

    Attributes
    ----------
    causal_set : frozenset of int
        Estimated causal predictors (0-based columns): the intersection of the accepted
        sets; empty when none (or the empty set) is accepted.
    accepted_sets : SetList
        The tested sets with p-value > alpha, in test order.
    set_pvalues : SetPValues
        p-value of every tested set (mapping frozenset -> float), the empty set included.
    pvalues : ndarray of shape (p,)
        Per variable, the largest p-value of a tested set without it; 1 for variables not
        preselected, and all 1 when no set is accepted (the invariance model is rejected).
    defining_sets : tuple of frozenset
        When the estimate is empty: the minimal sets meeting every accepted set (each holds
        at least one parent when the true parents are accepted). Empty otherwise.
    defining_sets_complete : bool
        False when the defining-set search hit
        [`MAX_HITTING_CANDIDATES`][icp_rl.causal.search.minimal.MAX_HITTING_CANDIDATES].
    preselected : tuple of int or None
        The columns kept by the preselection, None when all were searched.
    complete : bool
        False when ``stop_if_empty`` skipped sets (see
        [`nonlinear_icp`][icp_rl.causal.nonlinear_icp.nonlinear_icp]).
    """

    causal_set: frozenset
    accepted_sets: SetList
    set_pvalues: SetPValues
    pvalues: np.ndarray
    defining_sets: tuple[frozenset, ...]
    defining_sets_complete: bool
    preselected: tuple[int, ...] | None
    complete: bool
    feature_names: tuple[str, ...]
    environments: EnvironmentSummary
    alpha: float
    test: str
    regressor: str
    max_set_size: int
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        self.pvalues.setflags(write=False)

    @property
    def causal_names(self) -> tuple[str, ...]:
        """Names of the estimated causal predictors, in column order."""
        return self.names_of(self.causal_set)

    @property
    def defining_names(self) -> tuple[tuple[str, ...], ...]:
        """Feature names of each defining set."""
        return tuple(self.names_of(s) for s in self.defining_sets)

    @property
    def model_rejected(self) -> bool:
        """True when no tested set was accepted."""
        return len(self.accepted_sets) == 0

    @property
    def n_sets_tested(self) -> int:
        return len(self.set_pvalues)

    def names_of(self, subset: Iterable[int]) -> tuple[str, ...]:
        """Feature names of a set of column indices."""
        return tuple(self.feature_names[j] for j in sorted(subset))

    def summary(self) -> str:
        """A readable account of the search and the per-variable p-values."""
        envs = self.environments.describe()
        head = [
            "Nonlinear Invariant Causal Prediction",
            f"  test: {self.test}   alpha: {self.alpha:g}   environments: {envs}",
            f"  regressor: {self.regressor}",
            f"  sets tested: {self.n_sets_tested}   accepted: {len(self.accepted_sets)}",
        ]
        if self.preselected is not None:
            head.append("  preselected: " + ", ".join(self.names_of(self.preselected)))
        if self.model_rejected:
            head.append("  NO SET ACCEPTED: no set of predictors gives an invariant model "
                        "(hidden variables or an intervention on the target?)")
        head.append(f"  estimated causal predictors: {', '.join(self.causal_names) or '(empty)'}")
        if self.defining_sets:
            head.append("  defining sets (each holds a parent): " + "; ".join(
                "{" + ", ".join(names) + "}" for names in self.defining_names))
        head.extend(f"  note: {note}" for note in self.notes)
        width = max(8, *(len(n) for n in self.feature_names))
        lines = [f"  {'variable':<{width}}  {'p-value':>10}"]
        chosen = set(range(len(self.feature_names)) if self.preselected is None
                     else self.preselected)
        for j, name in enumerate(self.feature_names):
            mark = " *" if j in self.causal_set else (
                "  (not preselected)" if j not in chosen else "")
            lines.append(f"  {name:<{width}}  {self.pvalues[j]:>10.4g}{mark}")
        return "\n".join(head + lines)

    def __str__(self) -> str:
        return self.summary()

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dictionary (non-finite numbers become "inf"/"nan")."""
        labels = self.environments.labels
        return {
            "test": self.test,
            "alpha": self.alpha,
            "regressor": self.regressor,
            "max_set_size": self.max_set_size,
            "complete": self.complete,
            "feature_names": list(self.feature_names),
            "environments": [{"label": json_label(lab), "n": int(m)}
                             for lab, m in zip(labels, self.environments.sizes)],
            "causal_set": sorted(int(j) for j in self.causal_set),
            "causal_names": list(self.causal_names),
            "accepted_sets": [sorted(int(j) for j in s) for s in self.accepted_sets],
            "set_pvalues": [{"set": sorted(int(j) for j in s), "pvalue": _json_float(pv)}
                            for s, pv in self.set_pvalues.items()],
            "pvalues": {n: _json_float(v) for n, v in zip(self.feature_names, self.pvalues)},
            "defining_sets": [sorted(int(j) for j in s) for s in self.defining_sets],
            "defining_names": [list(names) for names in self.defining_names],
            "defining_sets_complete": self.defining_sets_complete,
            "preselected": None if self.preselected is None else list(self.preselected),
            "model_rejected": self.model_rejected,
            "n_sets_tested": self.n_sets_tested,
            "notes": list(self.notes),
        }
