"""The numba-compiled kernels behind ``icp_rl.causal._kernels`` (imported on first use,
so that ``import icp_rl`` never pays for numba). Module-level functions, so that numba
caches their machine code on disk.

Each kernel works on a range of sets (``*_range``); a parallel entry point splits a batch
into chunks over numba's threads and a serial one runs the whole range on the calling
thread (small batches: waking threads would cost more than the arithmetic). Divisions
follow numpy's error model (no zero-division checks: every divisor is a kept pivot or a
positive count), which spares a branch per division.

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


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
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
def _factor_workspace(m):
    """One thread's arrays for ``_one`` on sets of up to ``m`` columns: the factor ``L``,
    the forward solve ``w``, the coefficients, kept flags, prefix pivot minima and prefix
    sums of ``w^2``."""
    return (np.zeros((m, m)), np.zeros(m), np.zeros(m), np.zeros(m, dtype=np.bool_),
            np.ones(m), np.zeros(m))


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _statistics_range(G, Gk, dmean, idx, sizes, tol, lo, hi, beta, kept, rss, min_pivot,
                      means, ss):
    m = idx.shape[1]
    K = Gk.shape[0]
    p = G.shape[0] - 1
    L, w, bet, ok, pm, fs = _factor_workspace(m)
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


@nb.njit(cache=True, parallel=True, error_model="numpy")
def statistics(G, Gk, dmean, idx, sizes, tol, n_chunks, beta, kept, rss, min_pivot, means,
               ss):
    B = idx.shape[0]
    for c in nb.prange(n_chunks):
        _statistics_range(G, Gk, dmean, idx, sizes, tol, c * B // n_chunks,
                          (c + 1) * B // n_chunks, beta, kept, rss, min_pivot, means, ss)


@nb.njit(cache=True, error_model="numpy")
def statistics_serial(G, Gk, dmean, idx, sizes, tol, beta, kept, rss, min_pivot, means, ss):
    _statistics_range(G, Gk, dmean, idx, sizes, tol, 0, idx.shape[0], beta, kept, rss,
                      min_pivot, means, ss)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _inverse_diagonal_range(G, idx, sizes, tol, lo, hi, out):
    m = idx.shape[1]
    L, w, bet, ok, pm, fs = _factor_workspace(m)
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


@nb.njit(cache=True, parallel=True, error_model="numpy")
def inverse_diagonal(G, idx, sizes, tol, n_chunks, out):
    B = idx.shape[0]
    for c in nb.prange(n_chunks):
        _inverse_diagonal_range(G, idx, sizes, tol, c * B // n_chunks,
                                (c + 1) * B // n_chunks, out)


@nb.njit(cache=True, error_model="numpy")
def inverse_diagonal_serial(G, idx, sizes, tol, out):
    _inverse_diagonal_range(G, idx, sizes, tol, 0, idx.shape[0], out)


@nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _one_statistic(mean_k, ss_k, ssum, grand, total, t2, nk, nr, min_df, inv):
    """Environment ``k``'s two statistics of one set: the Welch test of its residual mean
    against the rest's and the F-test of the variances. Returns their normal scores
    (Wallace, Paulson; inf where the test is always evaluated exactly), the Welch tail's
    arguments (df, -|t|), the F ratio, and the p-values of the cases without a tail
    (-1 where the tail is needed): as ``welch_pvalues`` and ``variance_ratio_pvalues``.
    ``inv`` holds the environment's constants (``_constants``): divisions by the counts
    become products (the same values to an ulp; a division costs several products)."""
    ck = mean_k - grand
    mr_c = (total - ck * nk) * inv[1]
    between = t2 - nk * ck * ck - nr * mr_c * mr_c
    ss_rest = ssum - ss_k + (between if between > 0.0 else 0.0)
    m_r = mr_c + grand
    v_k = ss_k * inv[2]
    v_r = ss_rest * inv[3]
    a = v_k * inv[0]
    bb = v_r * inv[1]
    se2 = a + bb
    t = abs(mean_k - m_r) / np.sqrt(se2)
    df = se2 * se2 / (a * a * inv[2] + bb * bb * inv[3])
    F = v_k / v_r
    zt = (8 * df + 1) / (8 * df + 3) * np.sqrt(df * np.log1p(t * t / df))
    ca, cb = inv[4], inv[5]
    cr = np.cbrt(F)
    zf = abs(((1 - cb) * cr - (1 - ca)) / np.sqrt(ca + cb * cr * cr))
    if not (np.isfinite(zt) and df >= min_df):
        zt = np.inf
    if not (np.isfinite(zf) and min(nk, nr) - 1.0 >= min_df):
        zf = np.inf
    direct_t = -1.0 if se2 > 0 else (1.0 if mean_k == m_r else 0.0)
    both_zero = v_k == 0.0 and v_r == 0.0
    ratio = 1.0 if both_zero else F
    direct_f = 1.0 if both_zero else (-1.0 if np.isfinite(ratio) else 0.0)
    return (zt, zf, df if np.isfinite(df) else 1.0, -(0.0 if np.isnan(t) else t), direct_t,
            ratio, direct_f)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _constants(nk, n):
    """Per environment: 1/n_k, 1/n_rest, 1/(n_k - 1), 1/(n_rest - 1) and Paulson's
    2/(9 d1), 2/(9 d2)."""
    K = nk.shape[0]
    out = np.empty((K, 6))
    for k in range(K):
        nr = n - nk[k]
        out[k, 0], out[k, 1] = 1.0 / nk[k], 1.0 / nr
        out[k, 2], out[k, 3] = 1.0 / (nk[k] - 1.0), 1.0 / (nr - 1.0)
        out[k, 4], out[k, 5] = 2.0 / (9.0 * (nk[k] - 1.0)), 2.0 / (9.0 * (nr - 1.0))
    return out


@nb.njit(cache=True, nogil=True, error_model="numpy")
def _screen_range(means, ss, nk, min_df, lo, hi, qmin, t_set, t_df, t_arg, f_set, f_d1,
                  f_d2, f_ratio, f_upper, counts, c):
    """The screening step of ``invariance.linear.approximate_pvalues`` in one pass per set:
    the statistics within the margin of the most extreme one (on the normal scale) become
    candidates for an exact tail, written compactly from position ``lo * K`` on (set,
    degrees of freedom, argument; the F test's tail side), their numbers to
    ``counts[c]``. Statistics without a tail (zero variances, an infinite F) put their
    p-value into ``qmin``, the running minimum of each set's p-values, directly."""
    K = means.shape[1]
    n = 0.0
    for k in range(K):
        n += nk[k]
    stat = np.empty((K, 7))
    inv = _constants(nk, n)
    nt = lo * K
    nf = lo * K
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
            stat[k] = _one_statistic(means[b, k], ss[b, k], ssum, grand, total, t2, nk[k],
                                     n - nk[k], min_df, inv[k])
            for z in (stat[k, 0], stat[k, 1]):
                if z < np.inf and z > zmax:
                    zmax = z
        threshold = zmax - (0.05 * abs(zmax) + 0.25)
        q = np.inf
        for k in range(K):
            zt, zf, df, x, direct_t, ratio, direct_f = stat[k]
            if zt >= threshold and direct_t >= 0.0:
                q = _nan_min(q, direct_t)
            elif zt >= threshold:
                t_set[nt], t_df[nt], t_arg[nt] = b, df, x
                nt += 1
            if zf >= threshold and direct_f >= 0.0:
                q = _nan_min(q, direct_f)
            elif zf >= threshold:
                f_set[nf], f_d1[nf], f_d2[nf] = b, nk[k] - 1.0, n - nk[k] - 1.0
                f_ratio[nf], f_upper[nf] = ratio, ratio >= 1.0
                nf += 1
        qmin[b] = q
    counts[c, 0] = nt - lo * K
    counts[c, 1] = nf - lo * K


@nb.njit(cache=True, nogil=True, inline="always")
def _nan_min(a, b):
    """``np.minimum`` of two floats (NaN wins)."""
    if a != a or b != b:
        return np.nan
    return a if a <= b else b


@nb.njit(cache=True, parallel=True, error_model="numpy")
def screen(means, ss, nk, min_df, n_chunks, qmin, t_set, t_df, t_arg, f_set, f_d1, f_d2,
           f_ratio, f_upper, counts):
    B = means.shape[0]
    for c in nb.prange(n_chunks):
        _screen_range(means, ss, nk, min_df, c * B // n_chunks, (c + 1) * B // n_chunks,
                      qmin, t_set, t_df, t_arg, f_set, f_d1, f_d2, f_ratio, f_upper, counts,
                      c)


@nb.njit(cache=True, error_model="numpy")
def screen_serial(means, ss, nk, min_df, qmin, t_set, t_df, t_arg, f_set, f_d1, f_d2,
                  f_ratio, f_upper, counts):
    _screen_range(means, ss, nk, min_df, 0, means.shape[0], qmin, t_set, t_df, t_arg, f_set,
                  f_d1, f_d2, f_ratio, f_upper, counts, 0)


@nb.njit(cache=True)
def combine(qmin, t_set, pt, f_set, pf, exact, factor, out):
    """``out[b] = min(1, factor * 2 min(qmin[b], candidates' p-values of set b))``, 1 where
    ``exact[b]`` (``approximate_pvalues``' last step; NaN propagates as in numpy)."""
    for j in range(t_set.shape[0]):
        qmin[t_set[j]] = _nan_min(qmin[t_set[j]], pt[j])
    for j in range(f_set.shape[0]):
        qmin[f_set[j]] = _nan_min(qmin[f_set[j]], pf[j])
    for b in range(qmin.shape[0]):
        out[b] = 1.0 if exact[b] else _nan_min(1.0, factor * (2.0 * qmin[b]))


@nb.njit(cache=True)
def max_excluding(idx, sizes, pv, out):
    """``out[j]``: the largest p-value of the sets without column ``j`` (0 if none), as
    ``SetPValues.max_excluding`` computes it (NaN propagates as in numpy). The inner loop
    over the columns is branch-free (it vectorises)."""
    p = out.shape[0]
    best = np.full(p, -np.inf)
    nan = np.zeros(p, dtype=np.bool_)
    member = np.zeros(p, dtype=np.bool_)
    for b in range(idx.shape[0]):
        for i in range(sizes[b]):
            member[idx[b, i]] = True
        v = pv[b]
        if v != v:
            for j in range(p):
                nan[j] |= not member[j]
        else:
            for j in range(p):
                c = -np.inf if member[j] else v
                best[j] = c if c > best[j] else best[j]
        for i in range(sizes[b]):
            member[idx[b, i]] = False
    for j in range(p):
        out[j] = np.nan if nan[j] else _nan_max(best[j], 0.0)


@nb.njit(cache=True, nogil=True, inline="always")
def _nan_max(a, b):
    """``np.maximum`` of two floats (NaN wins)."""
    if a != a or b != b:
        return np.nan
    return a if a >= b else b
