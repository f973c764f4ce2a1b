"""Compiled per-set kernels of the Gram-matrix engine (optional: needs numba).

The numpy engine (``icp_rl.causal.engines._gram``, ``icp_rl.causal._linalg``) vectorises
over stacks of small matrices; most of its time goes to temporaries, gathers and casts,
not arithmetic. These kernels do the same arithmetic set by set in compiled loops: the
in-order Cholesky of the scaled Gram block with R's aliasing rule, the forward and
backward solves, and each environment's residual mean and sum of squares from the
per-environment moments, with no temporaries; the approximate test's screening (which of
the 2K statistics of a set need an exact tail, listed compactly) and its last step; the
per-variable p-values of a whole-lattice search. The numpy engine stays the reference;
the tests check that both give the same statistics and p-values. Without numba (``pip
install numba``, the ``fast`` extra) the numpy path is used.
"""

from __future__ import annotations

import atexit
import importlib.util
import logging
import os
import shutil
import tempfile
from typing import NamedTuple

import numpy as np

__all__ = ["available", "active", "load_compiled_kernels", "load_for",
           "LOAD_MIN_SETS", "gram_statistics", "gram_inverse_diagonal", "screen_candidates",
           "combine_candidates", "ScreenedCandidates", "max_excluding",
           "max_excluding_levels",
           "PARALLEL_MIN"]

_DISABLED = os.environ.get("ICP_RL_NO_NUMBA", "") not in ("", "0")
_compiled = None
_LOG = logging.getLogger("icp_rl")

#: What the first compiled search in a new environment costs, measured by
#: ``benchmarks/first_compile.py`` (numba compiles the kernels and caches their machine
#: code; later processes load the cache in about a second). Shown while it happens.
FIRST_COMPILE_NOTE = ("loading the compiled kernels: about 1 s, or about 15 s on 2 cores the "
                      "first time after install while numba compiles and caches them")


#: Searches of at least this many sets load the compiled kernels (importing numba and
#: its cached machine code costs about a second, once per process); smaller searches
#: use them only once they are loaded (by an earlier large search, or ``load_compiled_kernels()``).
LOAD_MIN_SETS = 1 << 17


def available() -> bool:
    """Whether the compiled kernels can be used (numba installed, not disabled)."""
    return not _DISABLED and importlib.util.find_spec("numba") is not None


def active() -> bool:
    """Whether the compiled kernels are available and already loaded in this process."""
    return _compiled is not None and available()


def load_compiled_kernels() -> bool:
    """Load the compiled ICP kernels now, so that every later search uses them.

    Searches of at least ``LOAD_MIN_SETS`` (2^17) sets load them by themselves; smaller
    ones use them only once loaded, because importing numba and its cached machine code
    costs about a second once per process. Call this first when a process will run many
    small searches (select_causal_state, a simulation study).

    Returns
    -------
    bool
        Whether the kernels are active: False without numba (the ``fast`` extra) or with
        ``ICP_RL_NO_NUMBA=1``; the numpy engine then runs, with the same results.

    Examples
    --------
    >>> from icp_rl.causal import load_compiled_kernels
    >>> isinstance(load_compiled_kernels(), bool)
    True
    """
    if available():
        _kernels()
    return active()


def load_for(n_sets: int) -> bool:
    """Whether a search of ``n_sets`` sets should run compiled: loads the kernels for a
    large search, else uses them only if they are loaded already."""
    if n_sets >= LOAD_MIN_SETS:
        return load_compiled_kernels()
    return active()


def will_load(n_sets: int) -> bool:
    """Whether a search of ``n_sets`` sets will load (and, the first time after install,
    compile) the kernels: large enough, numba available, not loaded yet."""
    return n_sets >= LOAD_MIN_SETS and _compiled is None and available()


def _import_compiled_module():
    """Import the numba module. Its functions cache their machine code (``cache=True``) next
    to the source or in the user's cache directory; where neither is writable (a wheel in a
    read-only site-packages, a read-only home), numba refuses to decorate them, so they are
    cached in a private temporary directory for this process instead (removed at exit:
    such an install compiles once per process)."""
    try:
        from . import _kernels_numba as k
    except RuntimeError as exc:
        if "cannot cache function" not in str(exc):
            raise
        import numba

        private = tempfile.mkdtemp(prefix="icp_rl-numba-")
        atexit.register(shutil.rmtree, private, ignore_errors=True)
        _LOG.info("icp_rl: no writable numba cache next to the package or in the user's "
                  "cache directory; compiling the kernels into %s for this process "
                  "(set NUMBA_CACHE_DIR to keep them)", private)
        previous, numba.config.CACHE_DIR = numba.config.CACHE_DIR, private
        try:  # the cache location is chosen when a function is decorated
            from . import _kernels_numba as k
        finally:
            numba.config.CACHE_DIR = previous
    return k


def _kernels():
    global _compiled
    if _compiled is None:
        k = _import_compiled_module()
        _compiled = {"statistics": (k.statistics, k.statistics_serial),
                     "inverse_diagonal": (k.inverse_diagonal, k.inverse_diagonal_serial),
                     "screen": (k.screen, k.screen_serial),
                     "combine": k.combine, "max_excluding": k.max_excluding}
    return _compiled


#: Batches with fewer sets than this run on the calling thread: waking numba's threads
#: costs more than the arithmetic (and much more when another process is busy).
PARALLEL_MIN = 16384


def _n_chunks(B: int) -> int:
    import numba

    return max(1, min(B, 8 * numba.get_num_threads()))


def _run(name: str, B: int, inputs: tuple, outputs: tuple, n_chunks: int | None = None
         ) -> None:
    """Kernel ``name`` over a batch of ``B`` sets, writing into ``outputs``: on this thread
    for small batches, else split into ``n_chunks`` chunks over numba's threads."""
    parallel, serial = _kernels()[name]
    if B < PARALLEL_MIN:
        serial(*inputs, *outputs)
        return
    parallel(*inputs, _n_chunks(B) if n_chunks is None else n_chunks, *outputs)


def _sizes(idx: np.ndarray, sizes: np.ndarray | None) -> np.ndarray:
    if sizes is None:
        return np.full(len(idx), idx.shape[1], dtype=np.int64)
    return np.ascontiguousarray(sizes, dtype=np.int64)


def gram_statistics(G: np.ndarray, Gk: np.ndarray, dmean: np.ndarray, idx: np.ndarray,
                    tol: float, sizes: np.ndarray | None = None):
    """Fits and per-environment residual statistics of a batch of sets.

    ``idx`` is ``(B, m)``; with ``sizes`` the set in row ``b`` is ``idx[b, :sizes[b]]``
    (the rest of the row is padding), else every row is a set of ``m`` columns. Sets in
    lexicographic order share their common prefixes' factor rows. Returns ``beta (B, m)``
    and ``kept (B, m)`` (0 / False beyond a set's size), ``rss (B,)``, ``min_pivot
    (B,)``, ``means (B, K)`` and ``ss (B, K)``, as the numpy engine computes them.
    """
    B, m = idx.shape
    K = Gk.shape[0]
    beta = np.empty((B, m))
    kept = np.empty((B, m), dtype=bool)
    rss = np.empty(B)
    min_pivot = np.empty(B)
    means = np.empty((B, K))
    ss = np.empty((B, K))
    _run("statistics", B, (np.ascontiguousarray(G), np.ascontiguousarray(Gk),
                           np.ascontiguousarray(dmean), np.ascontiguousarray(idx, dtype=np.int64),
                           _sizes(idx, sizes), float(tol)),
         (beta, kept, rss, min_pivot, means, ss))
    return beta, kept, rss, min_pivot, means, ss


def gram_inverse_diagonal(G: np.ndarray, idx: np.ndarray, tol: float,
                          sizes: np.ndarray | None = None) -> np.ndarray:
    """Diagonal of the inverse scaled Gram block of each set's kept columns (0 if aliased
    or beyond the set's size)."""
    out = np.empty(idx.shape)
    _run("inverse_diagonal", len(idx), (np.ascontiguousarray(G),
                                         np.ascontiguousarray(idx, dtype=np.int64),
                                         _sizes(idx, sizes), float(tol)), (out,))
    return out


class ScreenedCandidates(NamedTuple):
    """The statistics the approximate test's screening leaves for an exact tail.

    ``t_*``: Welch tests (set, degrees of freedom, ``-|t|``); ``f_*``: variance-ratio tests
    (set, the two degrees of freedom, the ratio, and whether the upper tail is the smaller
    one); ``qmin (B,)``: the smallest p-value of each set's statistics that need no tail.
    """

    qmin: np.ndarray
    t_set: np.ndarray
    t_df: np.ndarray
    t_arg: np.ndarray
    f_set: np.ndarray
    f_d1: np.ndarray
    f_d2: np.ndarray
    f_ratio: np.ndarray
    f_upper: np.ndarray


def screen_candidates(means: np.ndarray, ss: np.ndarray, sizes: np.ndarray,
                      min_df: float) -> ScreenedCandidates:
    """The approximate test's screening in one compiled pass (the candidates that
    ``invariance.linear.approximate_pvalues`` with ``screen=True`` evaluates exactly)."""
    B, K = means.shape
    parallel = B >= PARALLEL_MIN
    n_chunks = _n_chunks(B) if parallel else 1
    qmin = np.empty(B)
    cand = [np.empty(B * K, dtype=np.int64), np.empty(B * K), np.empty(B * K),
            np.empty(B * K, dtype=np.int64), np.empty(B * K), np.empty(B * K),
            np.empty(B * K), np.empty(B * K, dtype=bool)]
    counts = np.zeros((n_chunks, 2), dtype=np.int64)
    _run("screen", B, (np.ascontiguousarray(means), np.ascontiguousarray(ss),
                       np.ascontiguousarray(sizes, dtype=np.float64), float(min_df)),
         (qmin, *cand, counts), n_chunks)
    # chunk c wrote its candidates from position (c B // n_chunks) K on
    starts = [c * B // n_chunks * K for c in range(n_chunks)]

    def compact(arrays, col):
        if n_chunks == 1:
            return [a[:counts[0, col]] for a in arrays]
        return [np.concatenate([a[s:s + counts[c, col]] for c, s in enumerate(starts)])
                for a in arrays]

    return ScreenedCandidates(qmin, *compact(cand[:3], 0), *compact(cand[3:], 1))


def combine_candidates(cand: ScreenedCandidates, pt: np.ndarray, pf: np.ndarray,
                       exact_fit: np.ndarray | None, factor: float) -> np.ndarray:
    """Each set's ``min(1, factor * 2 min p)`` over its candidates' tail p-values ``pt``,
    ``pf`` and ``cand.qmin``; 1 where ``exact_fit`` (the approximate test's last step).
    ``cand.qmin`` is updated in place (it becomes each set's smallest p-value)."""
    B = len(cand.qmin)
    exact = (np.zeros(B, dtype=bool) if exact_fit is None
             else np.ascontiguousarray(exact_fit, dtype=bool))
    out = np.empty(B)
    _kernels()["combine"](cand.qmin, cand.t_set, np.ascontiguousarray(pt, dtype=np.float64),
                          cand.f_set, np.ascontiguousarray(pf, dtype=np.float64), exact,
                          float(factor), out)
    return out


def max_excluding(idx: np.ndarray, sizes: np.ndarray, pvalues: np.ndarray, p: int
                  ) -> np.ndarray:
    """For each of ``p`` columns, the largest p-value of the sets without it (0 if none):
    ``SetPValues.max_excluding`` over padded sets (set ``b`` is ``idx[b, :sizes[b]]``;
    ``idx`` of any integer type, so the store's bytes need no widening)."""
    out = np.empty(p)
    _kernels()["max_excluding"](np.ascontiguousarray(idx),
                                np.ascontiguousarray(sizes, dtype=np.int64),
                                np.ascontiguousarray(pvalues, dtype=np.float64), out)
    return out


def max_excluding_levels(levels, p: int) -> np.ndarray:
    """``max_excluding`` over ``(idx (B, s), pvalues (B,))`` pairs, one per set size (the
    levels of a ``SetPValues`` store), as ``SetPValues.max_excluding`` computes it."""
    out = np.zeros(p)
    for idx, pv in levels:
        out = np.maximum(out, max_excluding(idx, np.full(len(idx), idx.shape[1]), pv, p))
    return out
