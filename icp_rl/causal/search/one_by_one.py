"""The set-by-set walk of nonlinear ICP, with R's pruning.

Each set costs several regression fits, so
[`walk_one_by_one`][icp_rl.causal.search.one_by_one.walk_one_by_one] tests the subsets of
the candidate columns by size one at a time (not in chunks, as the linear walk of
[`walk`][icp_rl.causal.search.walk] does) and, with ``stop_if_empty``, skips the sets whose
outcome cannot change the estimate or the defining sets
([`OneByOneWalk.prunable`][icp_rl.causal.search.one_by_one.OneByOneWalk.prunable]). The
accepted sets are kept as bit masks ([`to_mask`][icp_rl.causal.search.minimal.to_mask]).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from ..._progress import show_progress
from .minimal import to_mask
from .sets import _index_dtype, combination_chunks

__all__ = ["OneByOneWalk", "walk_one_by_one", "PROGRESS_THRESHOLD"]

#: Searches with at least this many sets show a progress bar unless ``progress=False``.
PROGRESS_THRESHOLD = 64


@dataclass
class OneByOneWalk:
    """What the search tested: per size, the sets, their p-values and the accepted ones;
    the accepted sets as bit masks and their intersection."""

    idx_levels: list[np.ndarray] = field(default_factory=list)
    pv_levels: list[np.ndarray] = field(default_factory=list)
    acc_levels: list[np.ndarray] = field(default_factory=list)
    accepted: list[int] = field(default_factory=list)
    inter: int = 0
    n_tested: int = 0

    def prunable(self, mask: int) -> bool:
        """R's pruning: a set whose outcome cannot change the estimate or defining sets."""
        if len(self.accepted) < 2:
            return False
        inter = self.inter
        return bool((inter and mask & inter == inter)
                    or (not inter and any(mask & a == a for a in self.accepted)))


def walk_one_by_one(pvalue_of: Callable[[np.ndarray], float], candidates: np.ndarray, p: int,
                    m: int, total: int, alpha: float, stop_if_empty: bool,
                    progress: bool | None) -> OneByOneWalk:
    """Test the sets of the candidates by size, one at a time (``pvalue_of(columns)``);
    a set is accepted when its p-value exceeds ``alpha``."""
    q = len(candidates)
    dtype = _index_dtype(p)
    walk = OneByOneWalk()
    show = (total >= PROGRESS_THRESHOLD) if progress is None else bool(progress)
    bar = tqdm(total=total, disable=not show_progress(show), unit="sets",
               desc="nonlinear ICP",
               file=sys.stderr, leave=False)
    try:
        for s in range(m + 1):
            rows: list[np.ndarray] = []
            pvs: list[float] = []
            for chunk in combination_chunks(q, s, 256):
                for combo in chunk:
                    cols = candidates[combo.astype(np.intp)]
                    mask = to_mask(cols)
                    bar.update(1)
                    if stop_if_empty and walk.prunable(mask):
                        continue
                    pv = pvalue_of(cols)
                    rows.append(cols)
                    pvs.append(pv)
                    if pv > alpha:
                        walk.inter = mask if not walk.accepted else walk.inter & mask
                        walk.accepted.append(mask)
            if rows:
                idx = np.array(rows, dtype=dtype).reshape(len(rows), s)
                pv_arr = np.array(pvs)
                walk.idx_levels.append(idx)
                walk.pv_levels.append(pv_arr)
                walk.acc_levels.append(idx[pv_arr > alpha])
                walk.n_tested += len(rows)
    finally:
        bar.close()
    return walk
