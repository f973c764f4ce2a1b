"""Invariant causal prediction for a binary target: R's classification path.

For every candidate set S an unpenalised logistic regression of y on ``[1, X_S]`` is fitted
to the pooled rows and its residuals ``r = 1{y = second level} - p_hat`` are compared
between each environment and the rest. The logistic fits follow R's ``glm.fit`` step by
step (same start, same stopping rule ``glm.control(maxit = 10, epsilon = 1e-6)`` that R's
ICP uses, same clamping of the logit link), batched over many sets at once, so the
p-values agree with R's ``ICP`` to the precision of its output.

Degenerate fits, defined here (R either warns and returns numbers without meaning or errors):

- *Rank deficiency*: a column of ``X_S`` that is (numerically) a linear combination of the
  intercept and the earlier columns of S is dropped from the fit, as R's QR drops aliased
  columns in order; it gets estimate 0 and standard error ``inf`` and the set has the same
  p-value as the set without it.
- *Complete separation*: when the fitted linear predictor of a set puts every row of one
  class strictly above every row of the other, the maximum-likelihood fit does not exist
  and its limit predicts y exactly. Such a set gets p-value 1 (as an exact fit in the
  linear ICP) and standard errors ``inf`` for all members (no finite interval); a note in
  the result counts them.
- *Quasi-separation* (some rows predicted with probability numerically 0 or 1) keeps R's
  fit after its 10 iterations: the p-value is computed as usual, and the diverging
  coefficients get very large standard errors; a note counts such sets.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import pandas as pd
from scipy import special

from .._linalg import backward_solve, batched_cholesky, forward_solve, inverse_diagonal
from .._validation import ValidatedData, check_max_set_size, validate_icp_data
from ..invariance.linear import callable_pvalues, welch_pvalues
from ..moments import power_of_two_scale
from ..options import check_options
from ..results.icp import ICPResult
from ..search.sets import combination_chunks, count_subsets
from ..search.walk import (
    MAX_EXHAUSTIVE_SETS,
    AcceptedSets,
    assemble_result,
    describe_test,
    progress_bar,
    walk_subsets,
)

__all__ = ["classification_icp", "GLM_EPSILON", "GLM_MAXIT"]

#: Relative deviance change at which the logistic fit stops (R's ICP: ``epsilon = 1e-6``).
GLM_EPSILON = 1e-6
#: Aliasing tolerance of the weighted normal equations (1 - R^2 of a column on the earlier
#: ones), as matched against R's fixtures.
LOGIT_ALIAS_TOLERANCE = 1e-10
#: Most IRLS iterations per fit (R's ICP: ``maxit = 10``).
GLM_MAXIT = 10
_EPS = np.finfo(float).eps
_THRESH = 30.0  # R's logit link clamps |eta| > 30


def _linkinv(eta: np.ndarray) -> np.ndarray:
    """R's ``binomial()$linkinv`` (logit link, with its clamping at |eta| > 30)."""
    with np.errstate(over="ignore"):
        t = np.where(eta < -_THRESH, _EPS,
                     np.where(eta > _THRESH, 1.0 / _EPS, np.exp(np.clip(eta, -_THRESH, _THRESH))))
    return t / (1.0 + t)


def _mu_eta(eta: np.ndarray) -> np.ndarray:
    """R's ``binomial()$mu.eta``: d mu / d eta, at least machine epsilon."""
    e = np.exp(np.clip(eta, -_THRESH, _THRESH))
    return np.where(np.abs(eta) > _THRESH, _EPS, e / ((1.0 + e) * (1.0 + e)))


def _deviance(y: np.ndarray, mu: np.ndarray) -> np.ndarray:
    return 2.0 * np.where(y > 0, -np.log(mu), -np.log(1.0 - mu)).sum(axis=-1)


@dataclasses.dataclass
class _LogitFits:
    coef: np.ndarray  # (B, s) original units, 0 where aliased
    se: np.ndarray  # (B, s), inf where aliased or separated
    intercept: np.ndarray  # (B,)
    resid: np.ndarray  # (B, n)
    separated: np.ndarray  # (B,) complete separation
    boundary: np.ndarray  # (B,) fitted probabilities numerically 0 or 1


class _LogitEngine:
    """Batched IRLS fits of y on ``[1, X_S]``, on centred and scaled predictors.

    Newton's method is affine invariant, so the iterates on the standardised columns map
    exactly onto R's iterates on the raw columns; the scaling only makes the normal
    equations well conditioned and the aliasing tolerance scale-free.
    """

    def __init__(self, X: np.ndarray, y01: np.ndarray):
        # Shift by the first row (exact) and divide by a power of two before any square, so
        # offsets of 1e13 and columns of 1e-160 or 1e155 are standardised without loss.
        shifted = X - X[:1]
        peak = power_of_two_scale(np.abs(shifted).max(axis=0))
        shifted /= peak
        centre = shifted.mean(axis=0)
        sd_scaled = shifted.std(axis=0)
        constant = ~(np.ptp(X, axis=0) > 0)
        inv_sd = np.where(constant, 0.0, 1.0 / np.where(constant, 1.0, sd_scaled))
        self.Z = (shifted - centre) * inv_sd
        with np.errstate(over="ignore"):
            self.scale = inv_sd / peak  # original units -> standardised
        self.mean = X[0] + centre * peak
        self.y = y01
        self.positive = y01 > 0

    def fit(self, idx: np.ndarray) -> _LogitFits:
        B, s = idx.shape
        n = len(self.y)
        D = np.empty((B, n, s + 1))
        D[:, :, 0] = 1.0
        if s:
            D[:, :, 1:] = self.Z[:, idx.astype(np.intp)].transpose(1, 0, 2)
        y = self.y
        mu0 = (y + 0.5) / 2.0
        eta = np.broadcast_to(np.log(mu0 / (1.0 - mu0)), (B, n)).copy()
        mu = _linkinv(eta)
        devold = _deviance(y, mu)
        beta = np.zeros((B, s + 1))
        L = np.zeros((B, s + 1, s + 1))
        kept = np.ones((B, s + 1), dtype=bool)
        active = np.arange(B)
        for _ in range(GLM_MAXIT):
            full = len(active) == B
            e, m = (eta, mu) if full else (eta[active], mu[active])
            Da = D if full else D[active]
            g = _mu_eta(e)
            w = g * g / (m * (1.0 - m))
            z = e + (y - m) / g
            Dw = Da * w[:, :, None]
            A = np.matmul(Dw.transpose(0, 2, 1), Da)
            rhs = np.matmul(Dw.transpose(0, 2, 1), z[:, :, None])[:, :, 0]
            La, ka = batched_cholesky(A, LOGIT_ALIAS_TOLERANCE)
            new = backward_solve(La, ka, forward_solve(La, ka, rhs))
            e_new = np.matmul(Da, new[:, :, None])[:, :, 0]
            m_new = _linkinv(e_new)
            dev = _deviance(y, m_new)
            beta[active], eta[active], mu[active] = new, e_new, m_new
            L[active], kept[active] = La, ka
            done = np.abs(dev - devold[active]) / (np.abs(dev) + 0.1) < GLM_EPSILON
            devold[active] = dev
            active = active[~done]
            if not len(active):
                break
        inv = inverse_diagonal(L, kept)
        with np.errstate(invalid="ignore"):
            se_std = np.where(kept, np.sqrt(np.maximum(inv, 0.0)), np.inf)
        eta_pos = np.where(self.positive, eta, np.inf).min(axis=1)
        eta_neg = np.where(self.positive, -np.inf, eta).max(axis=1)
        separated = eta_pos > eta_neg
        boundary = ((mu < 10 * _EPS) | (mu > 1 - 10 * _EPS)).any(axis=1)
        ratio = self.scale[idx.astype(np.intp)]
        coef = np.where(kept[:, 1:], beta[:, 1:], 0.0) * ratio
        se = np.where(kept[:, 1:] & (ratio > 0), se_std[:, 1:] * np.where(ratio > 0, ratio, 1.0),
                      np.inf)
        se = np.where(separated[:, None], np.inf, se)
        intercept = beta[:, 0] - np.einsum("bs,bs->b", coef, self.mean[idx.astype(np.intp)])
        return _LogitFits(coef, se, intercept, y[None, :] - mu, separated, boundary)


def _welch_env_pvalues(resid: np.ndarray, onehot: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Welch t-test p-values of each environment's residuals against the rest, (B, K)."""
    nk = sizes.astype(np.float64)
    n = nk.sum()
    nr = n - nk
    means = resid @ onehot / nk
    codes = onehot.argmax(axis=1)
    centred = resid - means[:, codes]
    ss = (centred * centred) @ onehot
    mr = ((means @ nk)[:, None] - means * nk) / nr
    off = 1.0 - np.eye(len(nk))
    diff = means[:, None, :] - mr[:, :, None]
    ss_rest = np.einsum("bkj,kj->bk", ss[:, None, :] + nk * diff * diff, off)
    return welch_pvalues(means, ss / (nk - 1), nk, mr, ss_rest / (nr - 1), nr)


class _Resampler:
    """Bootstrap resampling counts of the pooled rows, the same for every set.

    The counts are regenerated block by block from one seed for every batch of sets, so
    memory stays at ``block x n`` whatever the number of rows.
    """

    def __init__(self, n: int, n_boot: int, seed: int | np.random.Generator | None):
        if isinstance(seed, np.random.Generator):
            seed = int(seed.integers(2**63))
        self.entropy = np.random.SeedSequence(seed).entropy
        self.n, self.n_boot = n, n_boot
        self.block = int(max(1, min(n_boot, (1 << 22) // max(n, 1))))

    def blocks(self):
        rng = np.random.default_rng(np.random.SeedSequence(self.entropy))
        n = self.n
        for start in range(0, self.n_boot, self.block):
            b = min(self.block, self.n_boot - start)
            rows = rng.integers(0, n, size=(b, n)) + (np.arange(b) * n)[:, None]
            yield np.bincount(rows.ravel(), minlength=b * n).reshape(b, n).astype(np.float64)


def _bootstrap_env_pvalues(resid: np.ndarray, onehot: np.ndarray,
                           resampler: _Resampler) -> np.ndarray:
    """R's bootstrap test: ``2 (1 - pt(|mud| / sd(mud*), df = n_boot))``, (B, K).

    ``mud`` is the difference of the residual means of environment k and the rest, ``mud*``
    the same on a resample (with replacement) of the pooled rows; a resample without rows
    of one side is left out of ``sd``.
    """
    B, n = resid.shape
    K = onehot.shape[1]
    nk = onehot.sum(axis=0)
    tot_r = resid.sum(axis=1)
    sum_k = resid @ onehot
    mud = sum_k / nk - (tot_r[:, None] - sum_k) / (n - nk)
    star = []
    for counts in resampler.blocks():
        cnt_k = counts @ onehot  # (b, K)
        boot_tot = counts @ resid.T  # (b, B)
        boot_k = np.stack([counts @ (resid.T * onehot[:, k:k + 1]) for k in range(K)], axis=2)
        n_in = cnt_k[:, None, :]
        valid = (n_in > 0) & (n_in < n)
        with np.errstate(divide="ignore", invalid="ignore"):
            d = boot_k / n_in - (boot_tot[:, :, None] - boot_k) / (n - n_in)
        star.append(np.where(valid, d, np.nan))
    stars = np.concatenate(star)
    m = np.isfinite(stars).sum(axis=0)
    centred = stars - np.nanmean(stars, axis=0)
    sd = np.sqrt(np.nansum(centred * centred, axis=0) / np.maximum(m - 1, 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.abs(mud) / sd
    p = 2.0 * special.stdtr(float(resampler.n_boot), -np.where(np.isnan(t), 0.0, t))
    p = np.where(sd > 0, p, np.where(np.abs(mud) > 0, 0.0, 1.0))
    return np.minimum(p, 1.0)


def _binary_response(y: object) -> tuple[object, tuple]:
    """0/1 coding of a two-valued y (1 = the larger value / second factor level)."""
    if isinstance(y, pd.DataFrame) and y.shape[1] == 1:
        y = y.iloc[:, 0]
    cat = y.cat if isinstance(y, pd.Series) and isinstance(y.dtype, pd.CategoricalDtype) \
        else (y if isinstance(y, pd.Categorical) else None)
    if cat is not None:
        codes = np.asarray(cat.codes)
        if (codes < 0).any():
            raise ValueError("y contains missing values; drop those rows")
        present = [c for c in range(len(cat.categories)) if (codes == c).any()]
        levels = tuple(cat.categories[c] for c in present)
        values = np.asarray(codes, dtype=np.float64)
    else:
        raw = np.asarray(y)
        if raw.ndim == 2 and raw.shape[1] == 1:
            raw = raw[:, 0]
        if raw.dtype.kind in "biuf" or raw.ndim != 1:
            return y, ()  # numeric: validated, then coded after sorting
        if pd.isna(pd.Series(raw, dtype=object)).any():
            raise ValueError("y contains missing values (NaN/None); drop those rows")
        try:
            levels = tuple(sorted(set(raw.tolist())))
        except TypeError as exc:
            raise TypeError("y mixes labels that cannot be sorted; pass two labels of one "
                            "type") from exc
        values = np.searchsorted(np.array(levels, dtype=object), raw).astype(np.float64) \
            if len(levels) == 2 else np.zeros(len(raw))
    if len(levels) != 2:
        raise ValueError(_levels_message(len(levels)))
    return np.where(values == values.max(), 1.0, 0.0), levels


def _levels_message(k: int) -> str:
    return (f"classification_icp needs a binary y (exactly 2 distinct values), got {k}; for a "
            "numeric response use icp_rl.icp (linear regression ICP)")


def classification_icp(
    X: object,
    y: object,
    environments: object,
    *,
    alpha: float = 0.05,
    test: str | Callable = "approximate",
    max_set_size: int | None = None,
    gof: float | None = None,
    stop_if_empty: bool = False,
    progress: bool | None = None,
    n_bootstrap: int = 500,
    seed: int | np.random.Generator | None = 0,
) -> ICPResult:
    """Invariant causal prediction of a binary ``y`` by logistic regression (R's ICP).

    Every subset S of the predictors (up to ``max_set_size`` members, the empty set
    included) is tested for invariance of the logistic model of y on X_S across the
    environments; the estimated causal set is the intersection of the accepted sets. The
    result has the same form and meaning as that of [`icp_rl.icp`][icp_rl.icp].

    Parameters
    ----------
    X : array-like or DataFrame of shape (n, p)
        Numeric predictors.
    y : array-like of shape (n,)
        Exactly two distinct values. Numbers, booleans and strings are sorted and the larger
        value is the modelled class ("1", as the second level of R's ``factor(y)``); for a
        pandas categorical the category order decides.
    environments : array-like of shape (n,)
        One label per row; at least 2 environments of at least 3 rows each.
    alpha : float, default 0.05
        Level of the invariance tests and of the confidence intervals.
    test : {"approximate", "normal", "bootstrap"} or callable, default "approximate"
        ``"approximate"`` (alias ``"normal"``): Welch t-test of the residuals of each
        environment against the rest, ``p(S) = min(1, (K - 1) min_k p_k)``.
        ``"bootstrap"``: R's bootstrap, ``p_k = 2 (1 - pt(|mud| / sd(mud*), n_bootstrap))``
        with ``mud`` the difference of the residual means and ``mud*`` its value on
        resamples (with replacement) of the pooled rows. A callable
        ``f(residuals_in, residuals_out) -> p`` is applied per environment.
    max_set_size : int, optional
        Largest set size to test (default: all sizes).
    gof : float, optional
        The model is rejected when the best set's p-value is <= ``gof``; default
        ``max(0.01, alpha)``.
    stop_if_empty : bool, default False
        Stop as soon as the intersection of the accepted sets is empty (supersets of the
        intersection are not skipped, unlike linear ICP's search); the estimate is exact,
        the rest partial (``result.complete`` is False).
    progress : bool, optional
        Show a progress bar (tqdm, on stderr): True always, False never, None only for
        large searches.
    n_bootstrap : int, default 500
        Resamples of the bootstrap test (at least 2; checked whatever the test).
    seed : int, Generator or None, default 0
        Seed of the bootstrap resampling (the same resamples serve every set): an integer
        >= 0, a numpy Generator or None.

    Returns
    -------
    ICPResult
        Coefficients, standard errors and intervals are on the log-odds scale. See the
        module docstring for rank-deficient and separated sets.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(3)
    >>> env = np.repeat([0, 1, 2], 400)
    >>> x1 = rng.normal(size=1200) + env              # intervened on
    >>> y = (rng.random(1200) < 1 / (1 + np.exp(-(2 * x1 - 2)))).astype(int)
    >>> x2 = y + rng.normal(size=1200) + (env == 2)   # child of y, intervened on
    >>> result = classification_icp(np.column_stack([x1, x2]), y, env)
    >>> result.causal_names
    ('X1',)
    """
    alpha, opts = check_options(
        "classification_icp", alpha=alpha, test=test, max_set_size=max_set_size, gof=gof,
        stop_if_empty=stop_if_empty, progress=progress, n_bootstrap=n_bootstrap, seed=seed)
    test_spec = opts.test
    data, levels = _binary_data(X, y, environments)
    y01 = (data.y == data.y.max()).astype(np.float64)
    p = data.X.shape[1]
    m = check_max_set_size(opts.max_set_size, p)
    n = len(y01)
    total = count_subsets(p, m)
    if total > MAX_EXHAUSTIVE_SETS:
        raise ValueError(f"an exhaustive search over {p} predictors would test {total:,} sets; "
                         "pass max_set_size (e.g. max_set_size=4)")
    if n - m - 1 < 1:
        raise ValueError(f"{n} rows cannot fit sets of {m} predictors and an intercept; pass "
                         f"max_set_size <= {max(n - 2, 0)}")
    sizes = data.sizes
    resampler = (_Resampler(n, opts.n_bootstrap, opts.seed) if test_spec == "bootstrap"
                 else None)
    accepted = AcceptedSets(p, alpha)
    tester = _ChunkTester(_LogitEngine(data.X, y01), test_spec, data.codes, sizes, resampler,
                          accepted, alpha)
    chunk = int(max(1, min(4096, (1 << 22) // (n * (m + 2)))))
    bar = progress_bar(total, opts.progress, "ICP (logistic)")
    try:
        log = walk_subsets(m, lambda s: combination_chunks(p, s, chunk), tester, accepted,
                           total, bar, stop_if_empty=opts.stop_if_empty)
    finally:
        bar.close()
    result = assemble_result(log.store(p), accepted, alpha, opts.gof_level(alpha),
                             "logistic:" + describe_test(test_spec), m, log.complete,
                             data.feature_names, data.labels, sizes)
    return dataclasses.replace(result, notes=tester.notes(levels) + result.notes)


def _binary_data(X: object, y: object, environments: object) -> tuple[ValidatedData, tuple]:
    """The validated data of a binary ``y`` and its two levels, in order."""
    y_coded, levels = _binary_response(y)
    data = validate_icp_data(X, y_coded, environments)
    if not levels:
        uniq = np.unique(data.y)
        if len(uniq) != 2:
            raise ValueError(_levels_message(len(uniq)))
        levels = tuple(v.item() for v in uniq)
    return data, levels


class _ChunkTester:
    """P-values of a chunk of sets from their logistic fits; adds the accepted ones and
    counts the separated and quasi-separated sets."""

    def __init__(self, engine: _LogitEngine, test_spec: str | Callable, codes: np.ndarray,
                 sizes: np.ndarray, resampler: _Resampler | None, accepted: AcceptedSets,
                 alpha: float):
        n, K = len(codes), len(sizes)
        self.onehot = np.zeros((n, K))
        self.onehot[np.arange(n), codes] = 1.0
        self.engine, self.test_spec, self.codes, self.sizes = engine, test_spec, codes, sizes
        self.resampler, self.accepted, self.alpha = resampler, accepted, alpha
        self.n_separated = self.n_boundary = 0

    def __call__(self, idx: np.ndarray) -> np.ndarray:
        fits = self.engine.fit(idx)
        K = len(self.sizes)
        if callable(self.test_spec):
            pv = np.array([callable_pvalues(self.test_spec, r, self.codes, K)
                           for r in fits.resid])
        else:
            pk = (_welch_env_pvalues(fits.resid, self.onehot, self.sizes)
                  if self.test_spec == "approximate"
                  else _bootstrap_env_pvalues(fits.resid, self.onehot, self.resampler))
            pv = np.minimum(1.0, (K - 1) * pk.min(axis=1))
        pv = np.where(fits.separated, 1.0, pv)
        self.n_separated += int(fits.separated.sum())
        self.n_boundary += int((fits.boundary & ~fits.separated).sum())
        keep = pv > self.alpha
        if keep.any():
            self.accepted.add(idx[keep], fits.coef[keep], fits.se[keep], fits.intercept[keep])
        return pv

    def notes(self, levels: tuple) -> tuple[str, ...]:
        notes = [f"binary target: logistic regression of 1{{y = {levels[1]!r}}} (levels "
                 f"{levels[0]!r} < {levels[1]!r}); coefficients on the log-odds scale"]
        if self.n_separated:
            notes.append(f"{self.n_separated} set(s) separate the classes completely: "
                         "p-value 1, infinite standard errors")
        if self.n_boundary:
            notes.append(f"{self.n_boundary} set(s) have fitted probabilities numerically 0 or "
                         "1 (quasi-separation): their coefficients and standard errors are "
                         "unreliable")
        return tuple(notes)
