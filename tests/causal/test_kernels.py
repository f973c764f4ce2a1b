"""The compiled kernels (numba) give the numpy engine's statistics."""

from __future__ import annotations

import numpy as np
import pytest

import icp_rl
from icp_rl.causal import _kernels
from icp_rl.causal._linalg import ALIAS_TOLERANCE, inverse_diagonal
from icp_rl.causal.engines._gram import LinearEngine, pad_sets
from icp_rl.causal.moments import EnvironmentMoments
from icp_rl.causal.search.sets import combination_chunks

pytestmark = pytest.mark.skipif(not _kernels.available(), reason="numba not installed")


@pytest.fixture(autouse=True)
def _kernels_loaded():
    """Small searches use the kernels only once they are loaded: load them for every test."""
    _kernels.load_compiled_kernels()


def engine_for(seed: int, p: int = 7, K: int = 4):
    rng = np.random.default_rng(seed)
    env = np.repeat(np.arange(K), rng.integers(20, 200, size=K))
    X = rng.normal(size=(len(env), p)) + rng.normal(size=(K, p))[env]
    X[:, 3] = X[:, 1] - 2 * X[:, 0]  # an exact linear combination: aliased
    X[:, 5] = 7.0  # a constant column
    y = X[:, 0] - X[:, 2] + rng.normal(size=len(env))
    return LinearEngine(EnvironmentMoments.from_arrays(X, y, env, K))


@pytest.mark.parametrize("seed", range(3))
def test_kernel_statistics_match_numpy(seed):
    engine = engine_for(seed)
    for s in range(1, engine.p + 1):
        for idx in combination_chunks(engine.p, s, 10_000):
            beta, kept, rss, min_pivot, means, ss = _kernels.gram_statistics(
                engine.G, engine.Gk, engine.dmean, idx, ALIAS_TOLERANCE)
            ref_beta, ref_kept, ref_rss, L, _ = engine._gram_fit(engine.G, idx)
            ref_means, ref_ss = engine.residual_moments(idx, ref_beta)
            np.testing.assert_array_equal(kept, ref_kept)
            np.testing.assert_allclose(beta, ref_beta, rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(rss, ref_rss, rtol=1e-10, atol=1e-14)
            np.testing.assert_allclose(means, ref_means, rtol=1e-10, atol=1e-13)
            np.testing.assert_allclose(ss, ref_ss, rtol=1e-9, atol=1e-13)
            inv = _kernels.gram_inverse_diagonal(engine.G, idx, ALIAS_TOLERANCE)
            np.testing.assert_allclose(inv, inverse_diagonal(L, ref_kept), rtol=1e-9)


@pytest.mark.parametrize("near_collinear", [False, True])
def test_icp_results_do_not_depend_on_the_path(monkeypatch, near_collinear):
    """Compiled (whole lattice, and level by level as searches over 2^16 sets run) and
    numpy engines give the same result: sets, set and per-variable p-values, intervals."""
    from icp_rl.causal.engines import linear as linear_icp

    rng = np.random.default_rng(4)
    env = np.repeat([0, 1, 2], 400)
    X = rng.normal(size=(1200, 10)) + (env[:, None] == 1)
    y = X[:, 0] + 0.5 * X[:, 1] + rng.normal(size=1200)
    X[:, 9] = y + rng.normal(size=1200) + (env == 2)
    if near_collinear:
        X[:, 8] = X[:, 0] + 1e-7 * rng.normal(size=1200)  # refitted by QR
    lattice = icp_rl.icp(X, y, env, alpha=0.01)
    monkeypatch.setattr(linear_icp, "LATTICE_MAX", 0)
    per_level = icp_rl.icp(X, y, env, alpha=0.01)
    monkeypatch.setattr(_kernels, "_DISABLED", True)
    slow = icp_rl.icp(X, y, env, alpha=0.01)
    for fast in (lattice, per_level):
        assert set(fast.accepted_sets) == set(slow.accepted_sets)
        for S, p in slow.set_pvalues.items():
            assert fast.set_pvalues[S] == pytest.approx(p, rel=1e-8, abs=1e-300)
        np.testing.assert_allclose(fast.pvalues, slow.pvalues, rtol=1e-8, atol=1e-300)
        np.testing.assert_allclose(fast.conf_int, slow.conf_int, rtol=1e-8, atol=1e-12)
        assert fast.notes == slow.notes


def test_compiled_screening_gives_the_exhaustive_pvalues(monkeypatch):
    """The compiled screening picks candidates whose exact tails give the p-values of
    evaluating all 2K tails (as the numpy screening does)."""
    from icp_rl.causal.invariance.linear import approximate_pvalues

    rng = np.random.default_rng(5)
    sizes = np.array([60, 400, 3000, 25])
    means = rng.normal(size=(5000, 4)) * rng.choice([0.01, 0.2, 2.0], size=(5000, 1))
    ss = rng.chisquare(sizes - 1, size=(5000, 4)) * rng.choice([0.5, 1.0, 3.0], size=(5000, 4))
    # degenerate statistics: zero variances (equal and different means), an infinite F
    means[:3], ss[:3] = 0.0, 0.0
    means[3, 0], ss[3] = 1.0, 0.0
    ss[4, 1] = 0.0
    means[5], ss[5, 1:] = 0.0, 0.0  # the rest has variance 0: F = inf in environment 0
    exact = rng.random(5000) < 0.05
    fast = approximate_pvalues(means, ss, sizes, exact, screen=True)
    slow = approximate_pvalues(means, ss, sizes, exact, screen=False)
    # the compiled rest moments sum in another order: p-values of 1e-190 differ at 1e-12
    np.testing.assert_allclose(fast, slow, rtol=1e-9, atol=0)
    assert fast[0] == slow[0] and fast[3] == slow[3] == 0.0
    monkeypatch.setattr(_kernels, "PARALLEL_MIN", 1)  # chunks over numba's threads
    np.testing.assert_array_equal(approximate_pvalues(means, ss, sizes, exact), fast)
    monkeypatch.setattr(_kernels, "_DISABLED", True)
    np.testing.assert_allclose(approximate_pvalues(means, ss, sizes, exact), slow, rtol=1e-12,
                               atol=0)


def test_padded_batches_and_thread_split_match_per_size(monkeypatch):
    """Sets of mixed sizes in one padded batch (prefix rows reused between neighbours),
    on one thread or split over numba's threads, give the per-size statistics."""
    engine = engine_for(7, p=8, K=3)
    levels = [next(combination_chunks(engine.p, s, 1 << 10)) for s in range(engine.p + 1)]
    padded, sizes = pad_sets(levels)
    outputs = []
    for parallel_min in (1 << 30, 1):  # serial, then split over threads
        monkeypatch.setattr(_kernels, "PARALLEL_MIN", parallel_min)
        outputs.append(_kernels.gram_statistics(engine.G, engine.Gk, engine.dmean, padded,
                                                ALIAS_TOLERANCE, sizes)
                       + (_kernels.gram_inverse_diagonal(engine.G, padded, ALIAS_TOLERANCE,
                                                         sizes),))
    for a, b in zip(*outputs):
        np.testing.assert_array_equal(a, b)  # same arithmetic, whichever thread
    beta, kept, rss, min_pivot, means, ss, inv = outputs[0]
    at = 0
    for idx in levels:
        B, s = idx.shape
        part = slice(at, at + B)
        at += B
        ref_beta, ref_kept, ref_rss, L, _ = engine._gram_fit(engine.G, idx)
        ref_means, ref_ss = engine.residual_moments(idx, ref_beta)
        np.testing.assert_array_equal(kept[part, :s], ref_kept)
        assert not kept[part, s:].any() and not beta[part, s:].any()
        np.testing.assert_allclose(beta[part, :s], ref_beta, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(rss[part], ref_rss, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(means[part], ref_means, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(ss[part], ref_ss, rtol=1e-9, atol=1e-13)
        if s:
            np.testing.assert_allclose(inv[part, :s], inverse_diagonal(L, ref_kept),
                                       rtol=1e-9)


def test_prefix_reuse_matches_a_fresh_factor_per_set():
    """Rows in an order with long shared prefixes and with none give identical fits."""
    engine = engine_for(8, p=9, K=3)
    idx = next(combination_chunks(engine.p, 5, 1 << 10))
    shuffled = idx[np.random.default_rng(0).permutation(len(idx))]
    reused = _kernels.gram_statistics(engine.G, engine.Gk, engine.dmean, idx,
                                      ALIAS_TOLERANCE)
    order = {tuple(r): i for i, r in enumerate(idx.tolist())}
    back = np.array([order[tuple(r)] for r in shuffled.tolist()])
    fresh = _kernels.gram_statistics(engine.G, engine.Gk, engine.dmean, shuffled,
                                     ALIAS_TOLERANCE)
    for a, b in zip(reused, fresh):
        np.testing.assert_allclose(a[back], b, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("ill_conditioned", [False, True])
def test_whole_lattice_pass_gives_the_per_level_search(monkeypatch, ill_conditioned):
    """Small searches run every set in one compiled pass (accepted sets added at once,
    per-variable p-values from the compiled kernel; with refits from the rows, level by
    level); the result is the per-level search's."""
    from icp_rl.causal.engines import linear as linear_icp

    rng = np.random.default_rng(9)
    env = np.repeat([0, 1, 2], 300)
    X = rng.normal(size=(900, 8)) + (env[:, None] == 2)
    y = X[:, 0] - X[:, 1] + rng.normal(size=900)
    X[:, 7] = y + rng.normal(size=900) * (1 + env)
    if ill_conditioned:
        X[:, 6] = X[:, 1] + 1e-8 * rng.normal(size=900)  # refitted by QR
    Z = rng.normal(size=(900, 1))
    one_pass = []
    lattice_log = linear_icp._lattice_log
    for kwargs in ({}, {"covariates": Z}, {"max_set_size": 3}, {"alpha": 1e-9}):
        kwargs = {"alpha": 0.05, **kwargs}
        monkeypatch.setattr(linear_icp, "_lattice_log",
                            lambda *a: one_pass.append(1) or lattice_log(*a))
        batched = icp_rl.icp(X, y, env, **kwargs)
        monkeypatch.setattr(linear_icp, "LATTICE_MAX", 0)
        levels = icp_rl.icp(X, y, env, **kwargs)
        monkeypatch.undo()
        assert len(batched.accepted_sets) > 0
        assert list(batched.accepted_sets) == list(levels.accepted_sets)
        assert batched.causal_set == levels.causal_set
        for S, p in levels.set_pvalues.items():
            assert batched.set_pvalues[S] == pytest.approx(p, rel=1e-9, abs=1e-300)
        np.testing.assert_allclose(batched.pvalues, levels.pvalues, rtol=1e-9, atol=1e-300)
        np.testing.assert_allclose(batched.conf_int, levels.conf_int, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(batched.maximin, levels.maximin, rtol=1e-9, atol=1e-12)
        assert batched.notes == levels.notes
    assert len(one_pass) == (0 if ill_conditioned else 4)  # refits: level by level


@pytest.mark.parametrize("seed, best_accepted", [(1, True), (10, False)])
def test_whole_lattice_pass_gives_the_heavy_tail_note(monkeypatch, seed, best_accepted):
    """The whole-lattice pass hands its best set (and its coefficients, when accepted) to
    the heavy-tail note: the note is the per-level search's, covariates included."""
    from icp_rl.causal.engines import linear as linear_icp

    rng = np.random.default_rng(seed)
    env = np.repeat([0, 1, 2], 400)
    X = rng.normal(size=(1200, 5)) + (env[:, None] == 1)
    Z = rng.normal(size=(1200, 1))
    y = X[:, 0] + 0.5 * Z[:, 0] + rng.exponential(size=1200)  # skewed noise
    for kwargs in ({}, {"covariates": Z}):
        batched = icp_rl.icp(X, y, env, **kwargs)
        monkeypatch.setattr(linear_icp, "LATTICE_MAX", 0)
        levels = icp_rl.icp(X, y, env, **kwargs)
        monkeypatch.undo()
        assert (batched.best_pvalue > 0.05) == best_accepted
        assert any("far from normal" in note for note in batched.notes)
        assert batched.notes == levels.notes


def test_compiled_max_excluding_gives_the_store_s():
    """Per-variable p-values of padded sets (compiled) equal ``SetPValues.max_excluding``,
    ties, the empty set and a variable in every set included."""
    from icp_rl.causal.search.sets import SetPValues

    rng = np.random.default_rng(3)
    p = 9
    levels = [next(combination_chunks(p, s, 1 << 12)) for s in range(p + 1)]
    for trial in range(4):
        pvs = [np.round(rng.uniform(size=len(idx)), 2) for idx in levels]  # ties
        if trial == 3:
            pvs[4][7] = np.nan  # propagates to the variables outside that set, as in numpy
        use = levels if trial < 2 else [idx[(idx == 0).any(axis=1)] for idx in levels[1:]]
        pvs = pvs if trial < 2 else [pv[(idx == 0).any(axis=1)] for idx, pv in
                                     zip(levels[1:], pvs[1:])]
        padded, sizes = pad_sets(use)
        store = SetPValues(p, list(use), list(pvs))
        ref = store.max_excluding()
        got = _kernels.max_excluding(padded, sizes, np.concatenate(pvs), p)
        np.testing.assert_array_equal(got, ref)
        # level by level, on the store's own int8 index arrays (per-level searches)
        np.testing.assert_array_equal(_kernels.max_excluding_levels(store.levels(), p), ref)
        assert np.isnan(got).sum() == (p - 4 if trial == 3 else 0)
        if trial == 2:
            assert got[0] == 0.0  # every set holds column 0


def test_small_searches_do_not_load_numba_large_ones_do():
    """Loading numba costs about a second once per process: a small search stays on the
    numpy engine unless the kernels are loaded; a search of LOAD_MIN_SETS sets loads them;
    after load_compiled_kernels() small searches run compiled too."""
    import subprocess
    import sys

    code = (
        "import sys, numpy as np, icp_rl\n"
        "from icp_rl.causal import _kernels\n"
        "rng = np.random.default_rng(0); env = np.repeat([0, 1], 200)\n"
        "X = rng.normal(size=(400, 6)); y = X[:, 0] + rng.normal(size=400)\n"
        "icp_rl.icp(X, y, env); print('numba' in sys.modules, _kernels.active())\n"
        "_kernels.LOAD_MIN_SETS = 64; icp_rl.icp(X, y, env)\n"
        "print('numba' in sys.modules, _kernels.active())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split("\n")
    assert out[:2] == ["False False", "True True"]


def test_accepted_sets_added_at_once_or_level_by_level_agree():
    """``AcceptedSets.add_padded`` (the whole-lattice pass) keeps what ``add`` per size
    keeps: counts, intersection, interval hull, the sets and their coefficients."""
    from icp_rl.causal.search.walk import AcceptedSets

    rng = np.random.default_rng(11)
    p = 6
    levels = [next(combination_chunks(p, s, 1 << 10)) for s in range(p + 1)]
    picked = [idx[rng.random(len(idx)) < 0.4] for idx in levels]
    picked[0] = levels[0]  # the empty set is accepted
    picked[3] = levels[3][:0]  # no set of size 3 is
    coef = [rng.normal(size=idx.shape) for idx in picked]
    se = [rng.uniform(0.1, 1, size=idx.shape) for idx in picked]
    se[2][0, 0] = np.inf  # an aliased column
    icpt = [rng.normal(size=len(idx)) for idx in picked]
    one, many = AcceptedSets(p, 0.05), AcceptedSets(p, 0.05)
    for args in zip(picked, coef, se, icpt):
        if len(args[0]):
            one.add(*args)
    A = sum(map(len, picked))
    padded = np.zeros((A, p), dtype=np.int64)
    pc, ps = np.zeros((A, p)), np.zeros((A, p))
    at = 0
    for idx, c, e in zip(picked, coef, se):
        B, s = idx.shape
        padded[at:at + B, :s], pc[at:at + B, :s], ps[at:at + B, :s] = idx, c, e
        at += B
    sizes = np.concatenate([np.full(len(idx), idx.shape[1]) for idx in picked])
    many.add_padded(picked, padded, sizes, pc, ps, np.concatenate(icpt))
    assert many.n == one.n == A
    np.testing.assert_array_equal(many.count, one.count)
    np.testing.assert_array_equal(many.intersection, one.intersection)
    np.testing.assert_array_equal(many.lower, one.lower)
    np.testing.assert_array_equal(many.upper, one.upper)
    a, b = one.coefficients(), many.coefficients()
    assert list(a.sets) == list(b.sets)
    np.testing.assert_array_equal(a.intercept, b.intercept)
    np.testing.assert_array_equal(a.estimate, b.estimate)
    np.testing.assert_array_equal(a.std_error, b.std_error)
