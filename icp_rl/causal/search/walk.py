"""The subset search that the linear and the logistic ICP share.

Both engines walk the subsets of the predictors by size in chunks
([`walk_subsets`][icp_rl.causal.search.walk.walk_subsets]); each chunk's p-values come from
the engine, its accepted sets go to an [`AcceptedSets`][icp_rl.causal.search.walk.AcceptedSets]
(intersection, interval hull, coefficients) and
[`assemble_result`][icp_rl.causal.search.walk.assemble_result] turns both into an
[`ICPResult`][icp_rl.ICPResult]. This module belongs to neither engine: both import
it and it imports neither.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import special
from tqdm.auto import tqdm

from ..._progress import show_progress
from .. import _kernels
from ..results.icp import EnvironmentSummary, ICPResult, SetCoefficients
from .sets import SetList, SetPValues

__all__ = ["MAX_EXHAUSTIVE_SETS", "PROGRESS_THRESHOLD", "AcceptedSets", "SearchLog",
           "assemble_result", "progress_bar", "describe_test", "walk_subsets"]

#: An exhaustive search above this many sets needs an explicit ``max_set_size``.
MAX_EXHAUSTIVE_SETS = 2**25
#: Searches with at least this many sets show a progress bar unless ``progress=False``.
PROGRESS_THRESHOLD = 100_000


def describe_test(test_spec: str | Callable) -> str:
    """The name of a test in the result: the string, or ``callable:<name>``."""
    return test_spec if isinstance(test_spec, str) else (
        "callable:" + getattr(test_spec, "__name__", type(test_spec).__name__))


class _NoBar:
    """What a hidden bar needs to do: nothing (a disabled tqdm still costs ~0.2 ms)."""

    def update(self, n: int = 1) -> None:
        pass

    def set_description(self, desc: str) -> None:
        pass

    def close(self) -> None:
        pass


class NoteUntilFirstUpdate:
    """A bar that shows ``note`` in its description until its first update (the first
    chunk of sets tested), then its own description again."""

    def __init__(self, bar, desc: str, note: str):
        self.bar, self.desc = bar, desc
        self.pending = True
        bar.set_description(f"{desc} ({note})")

    def update(self, n: int = 1) -> None:
        if self.pending:
            self.pending = False
            self.bar.set_description(self.desc)
        self.bar.update(n)

    def set_description(self, desc: str) -> None:
        self.desc = desc
        self.bar.set_description(desc)

    def close(self) -> None:
        self.bar.close()


def progress_bar(total: int, progress: bool | None, desc: str) -> tqdm | _NoBar:
    """A tqdm bar over ``total`` sets on stderr; shown by default for large searches."""
    show = (total >= PROGRESS_THRESHOLD) if progress is None else bool(progress)
    if not show_progress(show):
        return _NoBar()
    return tqdm(total=total, unit="sets", desc=desc, file=sys.stderr, leave=False)


class AcceptedSets:
    """Accumulates accepted sets chunk by chunk: coefficients, intersection, interval hull."""

    def __init__(self, p: int, alpha: float, recompute=None):
        self.p = p
        # recompute(idx_levels) -> (estimate_levels, std_error_levels, intercept): with it,
        # the per-set coefficients are not stored but recomputed when first read.
        self.recompute = recompute
        self.z = float(special.ndtri(1.0 - alpha / 4.0))  # stats.norm.ppf, 1 ms cheaper
        self.index_chunks: list[np.ndarray] = []
        self.estimate: list[np.ndarray] = []  # (B, s) per chunk
        self.std_error: list[np.ndarray] = []
        self.intercept: list[np.ndarray] = []
        self.intersection = np.ones(p, dtype=bool)
        self.lower = np.full(p, np.inf)
        self.upper = np.full(p, -np.inf)
        self.count = np.zeros(p, dtype=np.int64)  # accepted sets holding each variable
        self.n = 0

    def __len__(self) -> int:
        return self.n

    def add(self, acc: np.ndarray, coef: np.ndarray, se: np.ndarray,
            intercept: np.ndarray) -> None:
        """Add a chunk of accepted sets of one size: ``acc (B, s)``, their coefficients and
        standard errors ``(B, s)`` and intercepts ``(B,)``."""
        B = len(acc)
        self.index_chunks.append(acc)
        if self.recompute is None:
            self.estimate.append(np.ascontiguousarray(coef))
            self.std_error.append(np.ascontiguousarray(se))
            self.intercept.append(intercept)
        with np.errstate(invalid="ignore"):
            lo = (coef - self.z * se).ravel()
            hi = (coef + self.z * se).ravel()
        self._update(acc.astype(np.intp).ravel(), lo, hi, B)

    def add_padded(self, acc_levels: list[np.ndarray], idx: np.ndarray, sizes: np.ndarray,
                   coef: np.ndarray, se: np.ndarray, intercept: np.ndarray) -> None:
        """Add accepted sets of several sizes at once (the same as ``add`` per size).

        ``acc_levels`` holds them by size (one ``(B_s, s)`` array each, in order); ``idx``,
        ``coef`` and ``se`` are the same sets padded to ``(A, m)`` (set ``b`` is
        ``idx[b, :sizes[b]]``), ``intercept`` is ``(A,)``.
        """
        at = 0
        for acc in acc_levels:
            B, width = acc.shape
            if not B:
                continue
            self.index_chunks.append(acc)
            if self.recompute is None:
                self.estimate.append(np.ascontiguousarray(coef[at:at + B, :width]))
                self.std_error.append(np.ascontiguousarray(se[at:at + B, :width]))
                self.intercept.append(intercept[at:at + B])
            at += B
        valid = np.arange(idx.shape[1]) < np.asarray(sizes)[:, None]
        c, e = coef[valid], se[valid]
        with np.errstate(invalid="ignore"):
            lo, hi = c - self.z * e, c + self.z * e
        self._update(idx[valid].astype(np.intp), lo, hi, len(idx))

    def _update(self, cols: np.ndarray, lo: np.ndarray, hi: np.ndarray, B: int) -> None:
        """Count, intersection and interval hull after ``B`` more accepted sets whose
        members are ``cols`` with intervals ``[lo, hi]`` (flat, one entry per member)."""
        self.n += B
        held = np.bincount(cols, minlength=self.p)
        self.count += held
        self.intersection &= self.count == self.n
        low = np.full(self.p, np.inf)
        high = np.full(self.p, -np.inf)
        np.minimum.at(low, cols, lo)
        np.maximum.at(high, cols, hi)
        # {0} for variables outside a set: the hull then contains 0.
        outside = held < B
        low = np.where(outside, np.minimum(low, 0.0), low)
        high = np.where(outside, np.maximum(high, 0.0), high)
        self.lower = np.minimum(self.lower, low)
        self.upper = np.maximum(self.upper, high)

    def intersection_is_empty(self) -> bool:
        return bool(self.n) and not self.intersection.any()

    def supersets_of_intersection(self, idx: np.ndarray) -> np.ndarray:
        """Which sets of the chunk ``idx`` contain the current intersection."""
        required = np.flatnonzero(self.intersection)
        member = np.zeros((len(idx), self.p), dtype=bool)
        np.put_along_axis(member, idx.astype(np.intp), True, axis=1)
        return member[:, required].all(axis=1)

    def coefficients(self) -> SetCoefficients:
        sets = SetList(self.index_chunks)
        if not self.index_chunks:
            return SetCoefficients.from_levels(sets, self.p, [], [], np.zeros(0))
        if self.recompute is not None:
            levels = sets.index_levels()
            return SetCoefficients.from_levels(sets, self.p, None, None, None,
                                               compute=lambda: self.recompute(levels))
        keep = [i for i, a in enumerate(self.index_chunks) if len(a)]
        return SetCoefficients.from_levels(
            sets, self.p, [self.estimate[i] for i in keep], [self.std_error[i] for i in keep],
            np.concatenate(self.intercept))

    def intervals(self) -> tuple[np.ndarray, np.ndarray]:
        """Hull of ``coef +- z se`` over accepted sets and the maximin effects."""
        if not self.n:
            return np.zeros((self.p, 2)), np.zeros(self.p)
        conf = np.column_stack([self.lower, self.upper])
        L, U = self.lower, self.upper
        same_side = np.sign(L) * np.sign(U) >= 0
        maximin = np.where(same_side, np.sign(U) * np.minimum(np.abs(L), np.abs(U)), 0.0)
        return conf, maximin


@dataclass
class SearchLog:
    """The sets a search tested and their p-values, one array per chunk."""

    idx_levels: list[np.ndarray] = field(default_factory=list)
    pv_levels: list[np.ndarray] = field(default_factory=list)
    complete: bool = True
    skipped: int = 0
    #: per-variable p-values when the search computed them itself (else from the store)
    max_excluding: np.ndarray | None = None
    #: the set with the largest p-value and its coefficients ``(1, s)`` or None, when the
    #: search knows them (else found in the store)
    best: tuple[np.ndarray, np.ndarray | None] | None = None

    def store(self, p: int, consume: bool = False) -> SetPValues:
        """The tested sets' p-values (``consume``: see ``SetPValues``)."""
        return SetPValues(p, self.idx_levels, self.pv_levels, consume=consume)


def walk_subsets(m: int, chunks: Callable[[int], Iterable[np.ndarray]],
                 test_chunk: Callable[[np.ndarray], np.ndarray], accepted: AcceptedSets,
                 total: int, bar: tqdm, *, stop_if_empty: bool,
                 skip_supersets: bool = False) -> SearchLog:
    """Test the sets of size 0..m chunk by chunk (``chunks(s)`` yields the index arrays).

    ``test_chunk(idx)`` returns the chunk's p-values and adds its accepted sets to
    ``accepted``. With ``stop_if_empty`` the walk ends once the intersection of the accepted
    sets is empty; with ``skip_supersets`` as well, sets containing the current intersection
    are not tested (accepting them cannot change the estimate). A walk that skipped or
    stopped early is not ``complete``.
    """
    log = SearchLog()
    for s in range(m + 1):
        for idx in chunks(s):
            if skip_supersets and len(accepted) and s:
                superset = accepted.supersets_of_intersection(idx)
                if superset.any():
                    log.skipped += int(superset.sum())
                    bar.update(int(superset.sum()))
                    idx = idx[~superset]
                    if not len(idx):
                        continue
            pv = test_chunk(idx)
            log.idx_levels.append(idx)
            log.pv_levels.append(pv)
            bar.update(len(pv))
            if stop_if_empty and accepted.intersection_is_empty():
                log.complete = bool(sum(len(v) for v in log.pv_levels) == total)
                log.complete = log.complete and not log.skipped
                return log
    log.complete = not log.skipped
    return log


def assemble_result(store: SetPValues, accepted: AcceptedSets, alpha: float, gof: float,
                    test_name: str, m: int, complete: bool, feature_names: Sequence[str],
                    labels: Sequence, sizes: np.ndarray,
                    max_excluding: np.ndarray | None = None) -> ICPResult:
    """The [`ICPResult`][icp_rl.ICPResult] of a finished search
    (``max_excluding``: the per-variable p-values, if the search computed them; else
    they come from the store, compiled once the kernels are loaded)."""
    p = len(feature_names)
    best = max((float(pv.max()) for _, pv in store.levels() if len(pv)), default=0.0)
    rejected = best <= gof
    coefficients = accepted.coefficients()
    notes: list[str] = []
    causal = frozenset(int(j) for j in np.flatnonzero(accepted.intersection)) if len(
        accepted) else frozenset()
    if rejected:
        notes.append(f"model rejected: best set p-value {best:.3g} <= gof {gof:g}")
        causal = frozenset()
        pvalues = np.ones(p)
        conf_int = None
        maximin = None
    else:
        pvalues = max_excluding if max_excluding is not None else (
            _kernels.max_excluding_levels(store.levels(), p) if _kernels.active()
            else store.max_excluding())  # the compiled kernel, or numpy's reference
        conf_int, maximin = accepted.intervals()
    if not complete:
        notes.append("stop_if_empty: supersets of the running estimate were skipped or the "
                     "search stopped once the estimate was empty; p-values, accepted sets "
                     "and intervals cover only the sets tested")
    return ICPResult(
        causal_set=causal,
        accepted_sets=coefficients.sets,
        set_pvalues=store,
        pvalues=pvalues,
        conf_int=conf_int,
        maximin=maximin,
        coefficients=coefficients,
        model_rejected=bool(rejected),
        best_pvalue=best,
        feature_names=feature_names,
        environments=EnvironmentSummary(tuple(labels), tuple(int(v) for v in sizes)),
        alpha=alpha,
        gof=gof,
        test=test_name,
        max_set_size=m,
        complete=complete,
        notes=tuple(notes),
    )
