"""The result object of ICP under hidden variables (R's ``hiddenICP``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .base import ResultBase, json_float, json_label
from .icp import EnvironmentSummary

__all__ = ["HiddenICPResult"]


@dataclass(frozen=True)
class HiddenICPResult(ResultBase):
    """Outcome of [`hidden_icp`][icp_rl.causal.hidden_icp.hidden_icp].

    Attributes
    ----------
    pvalues : ndarray of shape (p,)
        p-value for "variable j has a non-zero causal effect" (Bonferroni over the
        environment comparisons).
    conf_int : ndarray of shape (p, 2)
        ``[lower, upper]``: the intersection over the environment comparisons of
        ``betahat +- qnorm(1 - alpha / (2K)) sigma``; when these intervals do not overlap
        the pair of bounds is sorted (as R does), so the interval runs between them.
    maximin : ndarray of shape (p,)
        ``sign(beta) max(0, |beta| - half-width)``, the largest in absolute value over the
        comparisons.
    betahat : ndarray of shape (p,)
        The moment-difference estimate, averaged over the comparisons.
    feature_names : tuple of str
    alpha : float
    environments : EnvironmentSummary
    intercept : bool
        Whether a constant column was included in the moments (and then dropped).
    notes : tuple of str
        What the method wants the reader to know (empty unless given).

    The result follows the contract of
    [`ResultBase`][icp_rl.causal.results.base.ResultBase]; ``causal_set`` is a property
    (the variables with p-value <= alpha) and there is no ``model_rejected``: hiddenICP
    has no test of the invariance model as a whole.
    """

    pvalues: np.ndarray
    conf_int: np.ndarray
    maximin: np.ndarray
    betahat: np.ndarray
    feature_names: tuple[str, ...]
    alpha: float
    environments: EnvironmentSummary
    intercept: bool = False
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        for a in (self.pvalues, self.conf_int, self.maximin, self.betahat):
            a.setflags(write=False)

    @property
    def causal_set(self) -> frozenset:
        """Variables (0-based column indices) whose p-value is at most ``alpha``.

        R's ``hiddenICP`` reports no set; this is the set of variables with a significant
        effect at level alpha (the intervals of these variables exclude 0 up to the
        difference between the t and normal quantiles).
        """
        return frozenset(int(j) for j in np.flatnonzero(self.pvalues <= self.alpha))

    @property
    def causal_names(self) -> tuple[str, ...]:
        """Names of the variables in
        [`causal_set`][icp_rl.causal.HiddenICPResult.causal_set], in column order."""
        return tuple(self.feature_names[j] for j in sorted(self.causal_set))

    def summary(self) -> str:
        """A readable table of the per-variable results."""
        envs = self.environments.describe()
        head = ["Invariant Causal Prediction under hidden variables (hiddenICP)",
                f"  alpha: {self.alpha:g}   environments: {envs}",
                f"  variables with p-value <= alpha: {', '.join(self.causal_names) or '(none)'}"]
        width = max(8, *(len(n) for n in self.feature_names))
        lines = [f"  {'variable':<{width}}  {'p-value':>10}  {'betahat':>11}  {'lower':>11}"
                 f"  {'upper':>11}  {'maximin':>11}"]
        for j, name in enumerate(self.feature_names):
            vals = (self.betahat[j], *self.conf_int[j], self.maximin[j])
            cells = "  ".join(f"{v:>11.4g}" for v in vals)
            star = " *" if j in self.causal_set else ""
            lines.append(f"  {name:<{width}}  {self.pvalues[j]:>10.4g}  {cells}{star}")
        return "\n".join(head + lines)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dictionary (non-finite numbers become "inf"/"-inf"/"nan")."""
        names = self.feature_names
        return {
            "method": "hiddenICP",
            "alpha": self.alpha,
            "intercept": bool(self.intercept),
            "feature_names": list(names),
            "environments": [{"label": json_label(lab), "n": int(m)}
                             for lab, m in zip(self.environments.labels,
                                               self.environments.sizes)],
            "causal_set": sorted(self.causal_set),
            "causal_names": list(self.causal_names),
            "pvalues": {n: json_float(v) for n, v in zip(names, self.pvalues)},
            "conf_int": {n: [json_float(lo), json_float(hi)]
                         for n, (lo, hi) in zip(names, self.conf_int)},
            "maximin": {n: json_float(v) for n, v in zip(names, self.maximin)},
            "betahat": {n: json_float(v) for n, v in zip(names, self.betahat)},
        }

    def summary_frame(self):
        """The per-variable results as a pandas DataFrame, indexed by feature name.

        Columns: ``betahat`` (the estimate), ``pvalue``, ``lower`` and ``upper`` (the
        confidence interval), ``maximin`` and ``causal`` (p-value <= alpha, in
        [`causal_set`][icp_rl.causal.HiddenICPResult.causal_set]).
        [`to_frame`][icp_rl.causal.HiddenICPResult.to_frame] is the same table.

        Examples
        --------
        >>> import numpy as np, icp_rl
        >>> rng = np.random.default_rng(0)
        >>> env = np.repeat([0, 1, 2], 300)
        >>> x = rng.normal(size=(900, 2)) + np.column_stack([env, 2 * (env == 2)])
        >>> res = icp_rl.hidden_icp(x, 3 * x[:, 0] + rng.normal(size=900), env)
        >>> res.summary_frame()["causal"].tolist()
        [True, False]
        """
        import pandas as pd

        p = len(self.feature_names)
        ci = np.asarray(self.conf_int, dtype=float).reshape(p, 2)
        return pd.DataFrame({
            "betahat": np.asarray(self.betahat, dtype=float),
            "pvalue": np.asarray(self.pvalues, dtype=float),
            "lower": ci[:, 0], "upper": ci[:, 1],
            "maximin": np.asarray(self.maximin, dtype=float),
            "causal": [j in self.causal_set for j in range(p)],
        }, index=pd.Index(list(self.feature_names), name="variable"))

    def to_frame(self):
        """Same as [`summary_frame`][icp_rl.causal.HiddenICPResult.summary_frame]."""
        return self.summary_frame()

    def plot(self, ax=None, path: str | None = None):
        """Per-variable p-values and confidence intervals, as for ICP (needs matplotlib).

        ``ax``: two Axes (p-values, intervals), or None for a new figure. Returns the Axes;
        with ``path`` the figure is also saved there.
        """
        from ..plots import plot_icp_result

        return plot_icp_result(self, ax=ax, path=path)
