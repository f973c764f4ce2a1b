"""The result object of Invariant Ancestry Search."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..search.sets import SetPValues
from .base import ResultBase, json_float
from .icp import EnvironmentSummary, ICPResult

__all__ = ["IASResult"]


def _label(label: Any) -> Any:
    """An environment label as ``IASResult.to_dict`` has always written it: Python numbers,
    strings and booleans as they are, anything else (numpy scalars included) as its
    ``str()``; a non-finite float as ``"inf"``/``"-inf"``/``"nan"`` (strict JSON)."""
    if isinstance(label, float):
        return json_float(label)
    return label if isinstance(label, (int, str, bool)) else str(label)


@dataclass(frozen=True)
class IASResult(ResultBase):
    """Outcome of Invariant Ancestry Search,
    [`icp_rl.invariant_ancestry_search`][icp_rl.invariant_ancestry_search].

    Attributes
    ----------
    ancestors : frozenset of int
        Estimated ancestors of y (0-based column indices): the union of the minimally
        invariant sets; empty when the empty set is not rejected or no set is accepted.
    minimal_invariant_sets : tuple of frozenset
        The sets accepted at ``level`` none of whose strict subsets is accepted, by size
        then lexicographically; ``(frozenset(),)`` when the empty set was not rejected.
    minimal_pvalues : ndarray
        The invariance p-value of each minimally invariant set.
    empty_set_pvalue : float
    empty_set_rejected : bool
        Whether the empty set was rejected at ``alpha0`` (the search ran).
    set_pvalues : SetPValues
        p-value of every tested set (mapping frozenset -> float).
    alpha, alpha0, level : float
        The guarantee's level, the empty set's level and the level of every other set
        (``alpha / correction``).
    correction : int
        The Bonferroni divisor: ``n_sets`` unless a bound ``max_minimal_sets`` was given.
    n_sets : int
        ``C(m) = sum_{i <= m} C(p, i)``, the number of sets searched.
    max_set_size : int
    searched : tuple of int or None
        The columns searched when restricted by ``candidates``; None for all.
    icp_result : ICPResult
        [`icp_rl.icp`][icp_rl.icp] at ``level`` on the same p-values
        (its estimate is a subset of ``ancestors`` whenever ``empty_set_rejected``).
    notes : tuple of str
        Why the output is empty, when it is.

    The result follows the contract of
    [`ResultBase`][icp_rl.causal.results.base.ResultBase]; it has no ``plot`` (and no
    ``causal_set``: its estimate is ``ancestors``).
    """

    ancestors: frozenset
    minimal_invariant_sets: tuple[frozenset, ...]
    minimal_pvalues: np.ndarray
    empty_set_pvalue: float
    empty_set_rejected: bool
    set_pvalues: SetPValues
    feature_names: tuple[str, ...]
    environments: EnvironmentSummary
    alpha: float
    alpha0: float
    level: float
    correction: int
    n_sets: int
    max_set_size: int
    test: str
    searched: tuple[int, ...] | None
    icp_result: ICPResult
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        self.minimal_pvalues.setflags(write=False)

    @property
    def ancestor_names(self) -> tuple[str, ...]:
        """Names of the estimated ancestors, in column order."""
        return self.names_of(self.ancestors)

    @property
    def icp_estimate(self) -> frozenset:
        """ICP's estimate at the per-set level (``icp_result.causal_set``)."""
        return self.icp_result.causal_set

    @property
    def n_sets_tested(self) -> int:
        return len(self.set_pvalues)

    def names_of(self, subset: frozenset) -> tuple[str, ...]:
        """Feature names of a set of column indices, in column order."""
        return tuple(self.feature_names[j] for j in sorted(subset))

    def summary(self) -> str:
        """A readable account of the search."""
        envs = self.environments.describe()
        lines = [
            "Invariant Ancestry Search",
            f"  test: {self.test}   alpha: {self.alpha:g}   environments: {envs}",
            f"  sets tested: {self.n_sets_tested} (sizes <= {self.max_set_size}; C(m) = "
            f"{self.n_sets})   per-set level: alpha / {self.correction} = {self.level:.4g}",
            f"  empty set: p = {self.empty_set_pvalue:.4g} at alpha0 = {self.alpha0:.4g} -> "
            + ("rejected, search ran" if self.empty_set_rejected else
               "NOT rejected: the output is empty"),
            f"  estimated ancestors: {', '.join(self.ancestor_names) or '(empty)'}",
            "  ICP estimate at the same level: "
            f"{', '.join(self.names_of(self.icp_estimate)) or '(empty)'}",
        ]
        if self.searched is not None:
            lines.append("  candidates searched: " + (", ".join(
                self.feature_names[j] for j in self.searched) or "(none)"))
        lines.append(f"  minimally invariant sets ({len(self.minimal_invariant_sets)}):")
        for S, pv in zip(self.minimal_invariant_sets, self.minimal_pvalues):
            lines.append(f"    {{{', '.join(self.names_of(S))}}}   p = {pv:.4g}")
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)

    def summary_frame(self):
        """One row per variable: ancestor?, in how many minimally invariant sets, in ICP's
        estimate (a pandas DataFrame indexed by variable name). ``to_frame()`` is the same."""
        import pandas as pd

        counts = [sum(j in S for S in self.minimal_invariant_sets)
                  for j in range(len(self.feature_names))]
        return pd.DataFrame({
            "ancestor": [j in self.ancestors for j in range(len(self.feature_names))],
            "minimal_sets": counts,
            "icp": [j in self.icp_estimate for j in range(len(self.feature_names))],
        }, index=pd.Index(self.feature_names, name="variable"))

    def to_frame(self):
        """Same as ``summary_frame()``."""
        return self.summary_frame()

    def to_dict(self, include_set_pvalues: bool | None = None) -> dict[str, Any]:
        """A JSON-serialisable dictionary.

        ``include_set_pvalues`` defaults to True when at most 65,536 sets were tested.
        """
        if include_set_pvalues is None:
            include_set_pvalues = self.n_sets_tested <= 65536
        out: dict[str, Any] = {
            "method": "invariant_ancestry_search",
            "test": self.test,
            "alpha": self.alpha,
            "alpha0": self.alpha0,
            "level": self.level,
            "correction": self.correction,
            "n_sets": self.n_sets,
            "max_set_size": self.max_set_size,
            "feature_names": list(self.feature_names),
            "environments": [{"label": _label(lab), "n": int(m)}
                             for lab, m in zip(self.environments.labels,
                                               self.environments.sizes)],
            "ancestors": sorted(int(j) for j in self.ancestors),
            "ancestor_names": list(self.ancestor_names),
            "minimal_invariant_sets": [
                {"set": sorted(int(j) for j in S), "pvalue": json_float(pv)}
                for S, pv in zip(self.minimal_invariant_sets, self.minimal_pvalues)],
            "empty_set_pvalue": json_float(self.empty_set_pvalue),
            "empty_set_rejected": self.empty_set_rejected,
            "icp_estimate": sorted(int(j) for j in self.icp_estimate),
            "searched": None if self.searched is None else list(self.searched),
            "n_sets_tested": self.n_sets_tested,
            "notes": list(self.notes),
        }
        if include_set_pvalues:
            out["set_pvalues"] = [{"set": sorted(s), "pvalue": json_float(p)}
                                  for s, p in self.set_pvalues.items()]
        return out
