"""The numba-compiled kernels behind ``icp_rl.causal.glm_icp._kernels`` (imported on first use,
so that ``import icp_rl`` never pays for numba). Module-level functions, so that numba
caches their machine code on disk.

Each kernel works on a range of sets (``*_range``); a parallel entry point splits a batch
into chunks over numba's threads and a serial one runs the whole range on the calling
thread (small batches: waking threads would cost more than the arithmetic).

Sets are rows of ``idx`` (column indices, increasing), the first ``sizes[b]`` entries of
row ``b`` used. Consecutive sets in lexicographic order share prefixes; the in-order
Cholesky factor's row ``j`` (and the forward solve's ``w[j]``) depend only on the first
``j + 1`` columns, so a set reuses the rows of its predecessor's factor up to their
common prefix and computes only the rest: O(s^2) per set instead of O(s^3) on average.
"""

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True, inline="always")
def _common_prefix(idx, b, size, prev, prev_size):
    """Length of the common prefix of set ``b`` and set ``prev`` (-1: none)."""
    if prev < 0:
        return 0
    r = 0
    top = min(size, prev_size)
    while r < top and idx[b, r] == idx[prev, r]:
        r += 1
    return r


@nb.njit(cache=True, nogil=True)
def _one(G, idx_row, s, start, tol, L, w, bet, ok, pm, fs):
    """Factor rows ``start..s-1`` of the in-order Cholesky of ``G[S, S]`` (R's aliasing
    rule), the forward solve, then the back-substitution of the whole set. Rows below
    ``start`` (with ``ok``, ``w``, prefix minima ``pm`` of the relative pivots and prefix
    sums ``fs`` of ``w^2``) are the previous set's. Returns (rss, min relative pivot)."""
    p = G.shape[0] - 1
    for j in range(start, s):
        cj = idx_row[j]
        for i in range(j):
            if ok[i]:
                acc = G[cj, idx_row[i]]
                for k in range(i):
                    acc -= L[j, k] * L[i, k]
                L[j, i] = acc / L[i, i]
            else:
                L[j, i] = 0.0
        ajj = G[cj, cj]
        d = ajj
        for k in range(j):
            d -= L[j, k] * L[j, k]
        low = pm[j - 1] if j > 0 else 1.0
        if ajj > 0.0:
            rel = d / ajj
            if rel < low:
                low = rel
        pm[j] = low
        ok[j] = d > tol * ajj
        L[j, j] = np.sqrt(d) if ok[j] else 0.0
        if ok[j]:
            acc = G[cj, p]
            for k in range(j):
                acc -= L[j, k] * w[k]
            w[j] = acc / L[j, j]
        else:
            w[j] = 0.0
        fs[j] = (fs[j - 1] if j > 0 else 0.0) + w[j] * w[j]
    for j in range(s - 1, -1, -1):
        if ok[j]:
            acc = w[j]
            for k in range(j + 1, s):
                acc -= L[k, j] * bet[k]
            bet[j] = acc / L[j, j]
        else:
            bet[j] = 0.0
    if s == 0:
        return G[p, p], 1.0
    rss = G[p, p] - fs[s - 1]
    return (rss if rss > 0.0 else 0.0), pm[s - 1]


@nb.njit(cache=True, nogil=True)
def _statistics_range(G, Gk, dmean, idx, sizes, tol, lo, hi, beta, kept, rss, min_pivot,
                      means, ss):
    m = idx.shape[1]
    K = Gk.shape[0]
    p = G.shape[0] - 1
    L = np.zeros((m, m))
    w = np.zeros(m)
    bet = np.zeros(m)
    ok = np.zeros(m, dtype=np.bool_)
    pm = np.ones(m)
    fs = np.zeros(m)
    cols = np.zeros(m, dtype=np.int64)
    prev = -1
    for b in range(lo, hi):
        s = sizes[b]
        start = _common_prefix(idx, b, s, prev, sizes[prev] if prev >= 0 else 0)
        r, mp = _one(G, idx[b], s, start, tol, L, w, bet, ok, pm, fs)
        prev = b
        rss[b] = r
        min_pivot[b] = mp
        for j in range(s):
            beta[b, j] = bet[j]
            kept[b, j] = ok[j]
            cols[j] = idx[b, j]
        for j in range(s, m):
            beta[b, j] = 0.0
            kept[b, j] = False
        # ss_k = G_k[y, y] - 2 beta' G_k[S, y] + beta' G_k[S, S] beta, the quadratic form
        # from the lower triangle (G_k is symmetric): half the products.
        for k in range(K):
            mk = dmean[k, p]
            q = Gk[k, p, p]
            for i in range(s):
                bi = bet[i]
                if bi == 0.0:
                    continue
                ci = cols[i]
                mk -= dmean[k, ci] * bi
                inner = 0.5 * Gk[k, ci, ci] * bi
                for j in range(i):
                    inner += Gk[k, ci, cols[j]] * bet[j]
                q += 2.0 * bi * (inner - Gk[k, ci, p])
            means[b, k] = mk
            ss[b, k] = q if q > 0.0 else 0.0


@nb.njit(cache=True, parallel=True)
def statistics(G, Gk, dmean, idx, sizes, tol, n_chunks, beta, kept, rss, min_pivot, means,
               ss):
    B = idx.shape[0]
    for c in nb.prange(n_chunks):
        _statistics_range(G, Gk, dmean, idx, sizes, tol, c * B // n_chunks,
                          (c + 1) * B // n_chunks, beta, kept, rss, min_pivot, means, ss)


@nb.njit(cache=True)
def statistics_serial(G, Gk, dmean, idx, sizes, tol, beta, kept, rss, min_pivot, means, ss):
    _statistics_range(G, Gk, dmean, idx, sizes, tol, 0, idx.shape[0], beta, kept, rss,
                      min_pivot, means, ss)


@nb.njit(cache=True, nogil=True)
def _inverse_diagonal_range(G, idx, sizes, tol, lo, hi, out):
    m = idx.shape[1]
    L = np.zeros((m, m))
    w = np.zeros(m)
    bet = np.zeros(m)
    ok = np.zeros(m, dtype=np.bool_)
    pm = np.ones(m)
    fs = np.zeros(m)
    inv = np.zeros((m, m))
    prev = -1
    for b in range(lo, hi):
        s = sizes[b]
        start = _common_prefix(idx, b, s, prev, sizes[prev] if prev >= 0 else 0)
        _one(G, idx[b], s, start, tol, L, w, bet, ok, pm, fs)
        prev = b
        # Rows of L^-1 by forward substitution; diag((L L')^-1) = column sums of
        # squares of L^-1, over the kept columns.
        for j in range(s):
            for c in range(s):
                inv[j, c] = 0.0
            if not ok[j]:
                continue
            for c in range(j):
                acc = 0.0
                for k in range(c, j):
                    acc -= L[j, k] * inv[k, c]
                inv[j, c] = acc / L[j, j]
            inv[j, j] = 1.0 / L[j, j]
        for c in range(s):
            acc = 0.0
            for j in range(c, s):
                acc += inv[j, c] * inv[j, c]
            out[b, c] = acc if ok[c] else 0.0
        for c in range(s, m):
            out[b, c] = 0.0


@nb.njit(cache=True, parallel=True)
def inverse_diagonal(G, idx, sizes, tol, n_chunks, out):
    B = idx.shape[0]
    for c in nb.prange(n_chunks):
        _inverse_diagonal_range(G, idx, sizes, tol, c * B // n_chunks,
                                (c + 1) * B // n_chunks, out)


@nb.njit(cache=True)
def inverse_diagonal_serial(G, idx, sizes, tol, out):
    _inverse_diagonal_range(G, idx, sizes, tol, 0, idx.shape[0], out)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _screen_range(means, ss, nk, min_df, lo, hi, mr, vk, vr, cand_t, cand_f):
    """The screening step of ``invariance_tests.approximate_pvalues`` in one pass per set:
    rest moments, variances, Wallace and Paulson normal approximations, and the masks of
    the statistics within the margin of the most extreme one (same formulas)."""
    K = means.shape[1]
    n = 0.0
    for k in range(K):
        n += nk[k]
    zt = np.empty(K)
    zf = np.empty(K)
    at = np.empty(K, dtype=np.bool_)
    af = np.empty(K, dtype=np.bool_)
    for b in range(lo, hi):
        grand = 0.0
        ssum = 0.0
        for k in range(K):
            grand += means[b, k] * nk[k]
            ssum += ss[b, k]
        grand /= n
        total = 0.0
        t2 = 0.0
        for k in range(K):
            ck = means[b, k] - grand
            total += ck * nk[k]
            t2 += ck * ck * nk[k]
        zmax = -np.inf
        for k in range(K):
            nr = n - nk[k]
            ck = means[b, k] - grand
            mr_c = (total - ck * nk[k]) / nr
            between = t2 - nk[k] * ck * ck - nr * mr_c * mr_c
            ss_rest = ssum - ss[b, k] + (between if between > 0.0 else 0.0)
            m_r = mr_c + grand
            v_k = ss[b, k] / (nk[k] - 1.0)
            v_r = ss_rest / (nr - 1.0)
            mr[b, k], vk[b, k], vr[b, k] = m_r, v_k, v_r
            a = v_k / nk[k]
            bb = v_r / nr
            se2 = a + bb
            t = abs(means[b, k] - m_r) / np.sqrt(se2)
            df = se2 * se2 / (a * a / (nk[k] - 1.0) + bb * bb / (nr - 1.0))
            F = v_k / v_r
            zt[k] = (8 * df + 1) / (8 * df + 3) * np.sqrt(df * np.log1p(t * t / df))
            d1, d2 = nk[k] - 1.0, nr - 1.0
            ca, cb = 2.0 / (9.0 * d1), 2.0 / (9.0 * d2)
            cr = np.cbrt(F)
            zf[k] = abs(((1 - cb) * cr - (1 - ca)) / np.sqrt(ca + cb * cr * cr))
            at[k] = not (np.isfinite(zt[k]) and df >= min_df)
            af[k] = not (np.isfinite(zf[k]) and min(nk[k], nr) - 1.0 >= min_df)
            if not at[k] and zt[k] > zmax:
                zmax = zt[k]
            if not af[k] and zf[k] > zmax:
                zmax = zf[k]
        threshold = zmax - (0.05 * abs(zmax) + 0.25)
        for k in range(K):
            cand_t[b, k] = at[k] or zt[k] >= threshold
            cand_f[b, k] = af[k] or zf[k] >= threshold


@nb.njit(cache=True, parallel=True, error_model="numpy")
def screen(means, ss, nk, min_df, n_chunks, mr, vk, vr, cand_t, cand_f):
    B = means.shape[0]
    for c in nb.prange(n_chunks):
        _screen_range(means, ss, nk, min_df, c * B // n_chunks, (c + 1) * B // n_chunks,
                      mr, vk, vr, cand_t, cand_f)


@nb.njit(cache=True, error_model="numpy")
def screen_serial(means, ss, nk, min_df, mr, vk, vr, cand_t, cand_f):
    _screen_range(means, ss, nk, min_df, 0, means.shape[0], mr, vk, vr, cand_t, cand_f)
