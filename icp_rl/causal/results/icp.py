"""The result of linear and logistic ICP: ``ICPResult``, ``SetCoefficients`` and
``EnvironmentSummary``.

``json_label`` is re-exported here for the callers that import it from this module; its
home is [`results.base`][icp_rl.causal.results.base], with ``json_float``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._names import column_indices
from ..error_control.bounds import icp_true_discovery_bound
from ..search.sets import SetList, SetPValues
from .base import ResultBase, json_float, json_label

__all__ = ["ICPResult", "SetCoefficients", "EnvironmentSummary"]


def _frozen(a: np.ndarray | None) -> np.ndarray | None:
    if a is not None:
        a.setflags(write=False)
    return a


@dataclass(frozen=True)
class EnvironmentSummary:
    """Environment labels in order of first appearance and their row counts."""

    labels: tuple
    sizes: tuple[int, ...]

    def __len__(self) -> int:
        return len(self.labels)

    def describe(self) -> str:
        """``"'a' (n=100), 'b' (n=80)"``: the labels with their row counts, for summaries."""
        return ", ".join(f"{lab!r} (n={m})" for lab, m in zip(self.labels, self.sizes))


class SetCoefficients:
    """Pooled least-squares coefficients of every accepted set.

    Row ``i`` belongs to ``sets[i]``; ``estimate[i, j]`` and ``std_error[i, j]`` are 0 for
    variables outside the set (``included[i, j]`` is False). An aliased variable (a linear
    combination of the other members) has estimate 0 and standard error ``inf``.

    The coefficients are stored per set size as ``(B, s)`` arrays next to the sets' member
    indices; the dense ``(n_sets, p)`` arrays are built (once) when first read, so a search
    that accepts a million sets does not hold three million-row dense matrices.

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.causal.search.sets import SetList
    >>> idx = np.array([[0], [1]], dtype=np.int8)
    >>> c = SetCoefficients.from_levels(SetList([idx]), 2, [np.array([[2.0], [3.0]])],
    ...                                 [np.array([[0.1], [0.2]])], np.array([0.0, 1.0]))
    >>> c.estimate.tolist(), c.for_variable(1)[0].tolist()
    ([[2.0, 0.0], [0.0, 3.0]], [3.0])
    """

    def __init__(self, sets: SetList, estimate: np.ndarray, std_error: np.ndarray,
                 intercept: np.ndarray, included: np.ndarray):
        self.sets = sets
        self._intercept = _frozen(np.asarray(intercept))
        self._dense = {"estimate": _frozen(estimate), "std_error": _frozen(std_error),
                       "included": _frozen(included)}
        self._levels: tuple | None = None
        self._compute = None
        self._p = estimate.shape[1]

    @classmethod
    def from_levels(cls, sets: SetList, p: int, estimate_levels: list[np.ndarray] | None,
                    std_error_levels: list[np.ndarray] | None,
                    intercept: np.ndarray | None, compute=None) -> SetCoefficients:
        """Compact form: per chunk of ``sets`` (``sets.index_levels()``) a ``(B, s)`` array.

        With ``compute`` (a function returning ``(estimate_levels, std_error_levels,
        intercept)``) nothing is stored: the coefficients are computed when first read.
        """
        out = cls.__new__(cls)
        out.sets = sets
        out._intercept = None if intercept is None else _frozen(np.asarray(intercept))
        out._dense = {}
        out._levels = None if compute is not None else (
            list(sets.index_levels()), estimate_levels, std_error_levels)
        out._compute = compute
        out._p = p
        return out

    def _compact(self) -> tuple:
        if self._levels is None and self._compute is not None:
            est, se, intercept = self._compute()
            self._levels = (list(self.sets.index_levels()), est, se)
            self._intercept = _frozen(np.asarray(intercept))
            self._compute = None
        return self._levels  # type: ignore[return-value]

    @property
    def intercept(self) -> np.ndarray:
        if self._intercept is None:
            self._compact()
        return self._intercept  # type: ignore[return-value]

    def _build(self, name: str) -> np.ndarray:
        if name not in self._dense:
            idx_levels, est_levels, se_levels = self._compact()
            n = sum(len(a) for a in idx_levels)
            dtype = bool if name == "included" else np.float64
            out = np.zeros((n, self._p), dtype=dtype)
            row = 0
            for idx, est, se in zip(idx_levels, est_levels, se_levels):
                if idx.shape[1]:
                    values = {"estimate": est, "std_error": se, "included": True}[name]
                    np.put_along_axis(out[row:row + len(idx)], idx.astype(np.intp), values,
                                      axis=1)
                row += len(idx)
            self._dense[name] = _frozen(out)
        return self._dense[name]

    @property
    def estimate(self) -> np.ndarray:
        return self._build("estimate")

    @property
    def std_error(self) -> np.ndarray:
        return self._build("std_error")

    @property
    def included(self) -> np.ndarray:
        return self._build("included")

    def for_variable(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Estimates and standard errors of variable ``j`` over the accepted sets holding it."""
        if "estimate" in self._dense:
            rows = self.included[:, j]
            return self.estimate[rows, j].copy(), self.std_error[rows, j].copy()
        est, err = [np.zeros(0)], [np.zeros(0)]
        for idx, e, s in zip(*self._compact()):
            hit = idx == j  # at most one member per set is j, so rows keep their order
            est.append(e[hit])
            err.append(s[hit])
        return np.concatenate(est), np.concatenate(err)


@dataclass(frozen=True)
class ICPResult(ResultBase):
    """Outcome of [`icp_rl.icp`][icp_rl.icp].

    Attributes
    ----------
    causal_set : frozenset of int
        Estimated causal predictors (0-based column indices): the intersection of all
        accepted sets, empty when none is accepted.
    accepted_sets : SetList
        Sequence of frozensets: the sets whose invariance test gave p-value > alpha, in test order.
    set_pvalues : SetPValues
        p-value of every tested set (mapping frozenset -> float), the empty set included.
    pvalues : ndarray of shape (p,)
        Per-variable p-values for "j is a causal predictor": the largest p-value of a
        tested set without j. All 1 when the model is rejected.
    conf_int : ndarray of shape (p, 2) or None
        Confidence intervals ``[lower, upper]`` for the causal coefficients at level
        1 - alpha (the hull of the per-set intervals over accepted sets); None when the
        model is rejected.
    maximin : ndarray of shape (p,) or None
        ``sign(U) min(|L|, |U|)`` when the interval excludes 0 in its interior, else 0.
    coefficients : SetCoefficients
    model_rejected : bool
        True when even the best set has p-value <= gof: no set fits invariantly (with the
        default ``gof = alpha``: no set is accepted).
    best_pvalue : float
        The largest p-value over all tested sets.
    preselected : tuple of int or None
        The candidate columns the search was restricted to (by ``candidates=`` or a
        preselection), or None when every column was a candidate. Columns outside it have
        p-value 1 and interval [0, 0].
    complete : bool
        False when ``stop_if_empty`` ended the search early (quantities are then partial).
    notes : tuple of str
        What the search wants the reader to know (columns dropped or refitted, ...).

    The result follows the contract of
    [`ResultBase`][icp_rl.causal.results.base.ResultBase] (``to_json``, ``str()``).
    """

    causal_set: frozenset
    accepted_sets: SetList
    set_pvalues: SetPValues
    pvalues: np.ndarray
    conf_int: np.ndarray | None
    maximin: np.ndarray | None
    coefficients: SetCoefficients
    model_rejected: bool
    best_pvalue: float
    feature_names: tuple[str, ...]
    environments: EnvironmentSummary
    alpha: float
    gof: float
    test: str
    max_set_size: int
    complete: bool = True
    notes: tuple[str, ...] = field(default=())
    preselected: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        _frozen(self.pvalues)
        _frozen(self.conf_int)
        _frozen(self.maximin)

    @property
    def causal_names(self) -> tuple[str, ...]:
        """Names of the estimated causal predictors, in column order."""
        return tuple(self.feature_names[j] for j in sorted(self.causal_set))

    @property
    def n_sets_tested(self) -> int:
        return len(self.set_pvalues)

    def names_of(self, subset: frozenset) -> tuple[str, ...]:
        """Feature names of a set of column indices."""
        return tuple(self.feature_names[j] for j in sorted(subset))

    def true_discovery_bound(self, variables: Any = None, *, untested: str = "assume") -> int:
        """At least how many of ``variables`` are causal predictors, at level 1 - alpha
        simultaneously over every query (closed testing on this result's set p-values,
        after Li & Goeman; see
        [`true_discovery_bound`][icp_rl.causal.error_control.true_discovery_bound]).

        The bound is the smallest overlap of ``variables`` with an accepted set; for the
        estimated causal set it is its size, so nothing ICP found is lost, and it can be
        positive where ICP's estimate is empty (every accepted set holds one of two
        correlated parents, say). A rejected model gives 0.

        Parameters
        ----------
        variables : sequence of str or int, optional
            Feature names or 0-based column indices; default: every predictor.
        untested : {"assume", "accept"}, default "assume"
            Sets the search did not test (``max_set_size``, candidates, preselection):
            ``"assume"`` ignores them (valid when the causal set was among the tested
            sets, as for ICP's own estimate); ``"accept"`` counts them as accepted.

        Returns
        -------
        int

        Examples
        --------
        >>> import numpy as np, icp_rl
        >>> rng = np.random.default_rng(1)
        >>> env = np.repeat([0, 1, 2], 300)
        >>> x1 = rng.normal(size=900) + env
        >>> y = 2.0 * x1 + rng.normal(size=900)
        >>> x2 = y + rng.normal(size=900) + 2 * (env == 2)
        >>> res = icp_rl.icp(np.column_stack([x1, x2]), y, env)
        >>> res.true_discovery_bound(), res.true_discovery_bound(["X1"])
        (1, 1)
        """
        return icp_true_discovery_bound(self, self._column_indices(variables),
                                        untested=untested)

    def _column_indices(self, variables: Any) -> list[int] | None:
        """0-based indices of one or several feature names or indices."""
        if variables is None:
            return None
        if isinstance(variables, (str, int, np.integer)):
            variables = [variables]
        return column_indices(variables, self.feature_names, "variables")

    def summary(self) -> str:
        """A readable table of the per-variable results."""
        envs = self.environments.describe()
        head = [
            "Invariant Causal Prediction",
            f"  test: {self.test}   alpha: {self.alpha:g}   environments: {envs}",
            f"  sets tested: {self.n_sets_tested}   accepted: {len(self.accepted_sets)}"
            f"   best p-value: {self.best_pvalue:.4g}",
        ]
        if self.model_rejected:
            head.append(
                f"  MODEL REJECTED: no set has p-value > gof = {self.gof:g}; the "
                "invariance model does not fit (hidden variables, nonlinearity or an "
                "intervention on the target?)"
            )
        est = ", ".join(self.causal_names) or "(empty)"
        head.append(f"  estimated causal predictors: {est}")
        if self.preselected is not None:
            head.append("  candidates searched: " + (", ".join(
                self.feature_names[j] for j in self.preselected) or "(none)"))
        if not self.complete:
            head.append("  note: stop_if_empty skipped sets; p-values and intervals are partial")
        width = max(8, *(len(n) for n in self.feature_names))
        lines = [f"  {'variable':<{width}}  {'p-value':>10}  {'lower':>11}  {'upper':>11}"
                 f"  {'maximin':>11}"]
        for j, name in enumerate(self.feature_names):
            if self.conf_int is None or self.maximin is None:
                lo = hi = mm = "-"
            else:
                lo, hi, mm = (f"{v:.4g}" for v in (*self.conf_int[j], self.maximin[j]))
            star = " *" if j in self.causal_set else ""
            lines.append(f"  {name:<{width}}  {self.pvalues[j]:>10.4g}  {lo:>11}  {hi:>11}"
                         f"  {mm:>11}{star}")
        return "\n".join(head + lines)

    def summary_frame(self):
        """The per-variable results as a pandas DataFrame, indexed by feature name.

        Columns: ``pvalue``, ``lower`` and ``upper`` (the confidence interval, NaN when the
        model is rejected), ``maximin`` and ``causal`` (in the estimated causal set).
        [`to_frame`][icp_rl.ICPResult.to_frame] is the same table.

        Examples
        --------
        >>> import numpy as np, icp_rl
        >>> rng = np.random.default_rng(0)
        >>> env = np.repeat([0, 1], 200)
        >>> x = rng.normal(size=400) + env
        >>> res = icp_rl.icp(x[:, None], 2 * x + rng.normal(size=400), env,
        ...                  feature_names=["dose"])
        >>> res.summary_frame().loc["dose", ["causal"]].tolist()
        [True]
        """
        import pandas as pd

        p = len(self.feature_names)
        ci = np.full((p, 2), np.nan) if self.conf_int is None else np.asarray(self.conf_int)
        mm = np.full(p, np.nan) if self.maximin is None else np.asarray(self.maximin)
        frame = pd.DataFrame({
            "pvalue": np.asarray(self.pvalues, dtype=float),
            "lower": ci[:, 0].astype(float), "upper": ci[:, 1].astype(float),
            "maximin": mm.astype(float),
            "causal": [j in self.causal_set for j in range(p)],
        }, index=pd.Index(list(self.feature_names), name="variable"))
        return frame

    def to_frame(self):
        """Same as [`summary_frame`][icp_rl.ICPResult.summary_frame]."""
        return self.summary_frame()

    def plot(self, ax=None, path: str | None = None):
        """Per-variable p-values and confidence intervals (needs matplotlib).

        Returns the matplotlib Axes; with ``path`` the figure is also saved there.
        """
        from ..plots import plot_icp_result

        return plot_icp_result(self, ax=ax, path=path)

    def to_dict(self, include_set_pvalues: bool | None = None,
                include_accepted: bool | None = None) -> dict[str, Any]:
        """A JSON-serialisable dictionary (non-finite numbers become "inf"/"-inf").

        ``include_set_pvalues`` (every tested set's p-value) defaults to True when at most
        65,536 sets were tested; ``include_accepted`` (the accepted sets and their
        coefficients) when at most 65,536 sets were accepted, so the output stays bounded:
        otherwise ``n_accepted`` says how many there were.
        """
        if include_set_pvalues is None:
            include_set_pvalues = self.n_sets_tested <= 65536
        if include_accepted is None:
            include_accepted = len(self.accepted_sets) <= 65536
        names = self.feature_names
        out: dict[str, Any] = {
            "test": self.test,
            "alpha": self.alpha,
            "gof": self.gof,
            "max_set_size": self.max_set_size,
            "complete": self.complete,
            "feature_names": list(names),
            "environments": [{"label": json_label(lab), "n": int(m)}
                             for lab, m in zip(self.environments.labels,
                                               self.environments.sizes)],
            "causal_set": sorted(int(j) for j in self.causal_set),
            "causal_names": list(self.causal_names),
            "n_accepted": len(self.accepted_sets),
            "accepted_sets": [sorted(int(j) for j in s) for s in self.accepted_sets]
            if include_accepted else None,
            "model_rejected": bool(self.model_rejected),
            "best_pvalue": json_float(self.best_pvalue),
            "pvalues": {n: json_float(v) for n, v in zip(names, self.pvalues)},
            "conf_int": None if self.conf_int is None else {
                n: [json_float(lo), json_float(hi)] for n, (lo, hi) in
                zip(names, self.conf_int)},
            "maximin": None if self.maximin is None else {
                n: json_float(v) for n, v in zip(names, self.maximin)},
            "coefficients": [
                {"set": sorted(int(j) for j in s),
                 "intercept": json_float(self.coefficients.intercept[i]),
                 "estimate": {names[j]: json_float(self.coefficients.estimate[i, j])
                              for j in sorted(s)},
                 "std_error": {names[j]: json_float(self.coefficients.std_error[i, j])
                               for j in sorted(s)}}
                for i, s in enumerate(self.coefficients.sets)] if include_accepted else None,
            "n_sets_tested": self.n_sets_tested,
            "preselected": None if self.preselected is None else list(self.preselected),
            "notes": list(self.notes),
        }
        if include_set_pvalues:
            out["set_pvalues"] = [{"set": sorted(s), "pvalue": json_float(p)}
                                  for s, p in self.set_pvalues.items()]
        return out
