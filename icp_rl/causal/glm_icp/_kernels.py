"""Compiled per-set kernels of the Gram-matrix engine (optional: needs numba).

The numpy engine (``icp_rl.causal._engine``, ``icp_rl.causal._linalg``) vectorises
over stacks of small matrices; most of its time goes to temporaries, gathers and casts,
not arithmetic. These kernels do the same arithmetic set by set in compiled loops: the
in-order Cholesky of the scaled Gram block with R's aliasing rule, the forward and
backward solves, and each environment's residual mean and sum of squares from the
per-environment moments, with no temporaries. The numpy engine stays the reference; the
tests check that both give the same statistics. Without numba (``pip install numba``,
the ``fast`` extra) the numpy path is used.
"""

from __future__ import annotations

import importlib.util
import os

import numpy as np

__all__ = ["available", "active", "load_compiled_kernels", "load_for",
           "LOAD_MIN_SETS", "gram_statistics", "gram_inverse_diagonal", "screen_statistics",
           "MIN_SETS", "PARALLEL_MIN"]

#: Batches smaller than this stay on the numpy path (compilation is cached on disk, but a
#: small search gains nothing).
MIN_SETS = 2048
_DISABLED = os.environ.get("ICP_RL_NO_NUMBA", "") not in ("", "0")
_compiled = None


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


def _kernels():
    global _compiled
    if _compiled is None:
        from . import _kernels_numba as k

        _compiled = {"statistics": (k.statistics, k.statistics_serial),
                     "inverse_diagonal": (k.inverse_diagonal, k.inverse_diagonal_serial),
                     "screen": (k.screen, k.screen_serial)}
    return _compiled


#: Batches with fewer sets than this run on the calling thread: waking numba's threads
#: costs more than the arithmetic (and much more when another process is busy).
PARALLEL_MIN = 16384


def _run(name: str, B: int, inputs: tuple, outputs: tuple) -> None:
    """Kernel ``name`` over a batch of ``B`` sets, writing into ``outputs``: on this thread
    for small batches, else split into chunks over numba's threads."""
    parallel, serial = _kernels()[name]
    if B < PARALLEL_MIN:
        serial(*inputs, *outputs)
        return
    import numba

    n_chunks = max(1, min(B, 8 * numba.get_num_threads()))
    parallel(*inputs, n_chunks, *outputs)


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


def screen_statistics(means: np.ndarray, ss: np.ndarray, sizes: np.ndarray, min_df: float):
    """``(mr, vk, vr, cand_t, cand_f)`` of the approximate test's screening, as
    ``invariance_tests.approximate_pvalues`` computes them with ``screen=True``."""
    B, K = means.shape
    out = [np.empty((B, K)) for _ in range(3)] + [np.empty((B, K), dtype=bool)
                                                   for _ in range(2)]
    _run("screen", B, (np.ascontiguousarray(means), np.ascontiguousarray(ss),
                       np.ascontiguousarray(sizes, dtype=np.float64), float(min_df)),
         tuple(out))
    return tuple(out)
