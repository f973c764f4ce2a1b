"""The result object of nonlinear ICP."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..search.sets import SetList, SetPValues
from .base import ResultBase, json_float, json_label
from .icp import EnvironmentSummary

__all__ = ["NonlinearICPResult"]


@dataclass(frozen=True)
class NonlinearICPResult(ResultBase):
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
    notes : tuple of str
        What the search wants the reader to know (preselection, skipped sets, ...).

    The result follows the contract of
    [`ResultBase`][icp_rl.causal.results.base.ResultBase]; ``model_rejected`` is a
    property (no tested set accepted), read like ``ICPResult.model_rejected``.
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
        """True when no tested set was accepted: no set fits invariantly."""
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

    def summary_frame(self):
        """The per-variable results as a pandas DataFrame, indexed by feature name.

        The columns of [`ICPResult.summary_frame`][icp_rl.ICPResult.summary_frame],
        so that tables of linear and nonlinear runs stack: ``pvalue``, ``lower``, ``upper``
        and ``maximin`` (NaN: nonlinear ICP estimates no coefficients, hence no intervals)
        and ``causal`` (in the estimated causal set).
        [`to_frame`][icp_rl.causal.NonlinearICPResult.to_frame] is the same table.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn.linear_model import LinearRegression
        >>> from icp_rl.causal import nonlinear_icp
        >>> rng = np.random.default_rng(0)
        >>> env = np.repeat([0, 1], 200)
        >>> x = rng.normal(size=400) + 2 * env
        >>> res = nonlinear_icp(x[:, None], np.tanh(x) + 0.2 * rng.normal(size=400), env,
        ...                     regressor=LinearRegression())
        >>> res.summary_frame().columns.tolist()
        ['pvalue', 'lower', 'upper', 'maximin', 'causal']
        """
        import pandas as pd

        nan = np.full(len(self.feature_names), np.nan)
        return pd.DataFrame(
            {"pvalue": np.asarray(self.pvalues, dtype=float), "lower": nan, "upper": nan,
             "maximin": nan,
             "causal": [j in self.causal_set for j in range(len(self.feature_names))]},
            index=pd.Index(self.feature_names, name="variable"))

    def to_frame(self):
        """Same as [`summary_frame`][icp_rl.causal.NonlinearICPResult.summary_frame]."""
        return self.summary_frame()

    def plot(self, ax=None, path: str | None = None):
        """Per-variable p-values against ``alpha`` (bars, log scale; needs matplotlib).

        ``ax``: one Axes, or None for a new figure. Returns the Axes; with ``path`` the
        figure is also saved there.
        """
        from ..plots import finish, pyplot

        if ax is None:
            fig, ax = pyplot().subplots(figsize=(5, 3.5))
        else:
            fig = ax.figure
        x = np.arange(len(self.feature_names))
        colours = ["#2a9d8f" if j in self.causal_set else "#adb5bd" for j in x]
        ax.bar(x, np.maximum(self.pvalues, 1e-300), color=colours)
        ax.set_yscale("log")
        ax.axhline(self.alpha, color="#e76f51", ls="--", label=f"alpha = {self.alpha:g}")
        ax.set_xticks(x, self.feature_names, rotation=45, ha="right")
        ax.set_ylabel("p-value (j is a causal predictor)")
        ax.set_title(f"nonlinear ICP (test: {self.test})", fontsize=9)
        ax.legend(fontsize=8)
        return finish(fig, ax, path)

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
            "set_pvalues": [{"set": sorted(int(j) for j in s), "pvalue": json_float(pv)}
                            for s, pv in self.set_pvalues.items()],
            "pvalues": {n: json_float(v) for n, v in zip(self.feature_names, self.pvalues)},
            "defining_sets": [sorted(int(j) for j in s) for s in self.defining_sets],
            "defining_names": [list(names) for names in self.defining_names],
            "defining_sets_complete": self.defining_sets_complete,
            "preselected": None if self.preselected is None else list(self.preselected),
            "model_rejected": self.model_rejected,
            "n_sets_tested": self.n_sets_tested,
            "notes": list(self.notes),
        }
