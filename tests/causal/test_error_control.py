"""True discovery bounds and e-Closure FDR control from ICP's set p-values.

Exactness: the shortcuts equal the brute-force procedures (literal closed testing over all
I inside R and all J containing I; e-Closure over every intersection hypothesis) on random
and adversarial set p-values for 1..6 variables, every query, both treatments of untested
sets. Validity: on random linear SCMs (fixed seeds) the simultaneous bound is violated at a
rate within the upper 1 - 1e-3 binomial quantile at alpha, and the mean false discovery
proportion of the FDR procedure is at most alpha plus 3.09 standard errors.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy import integrate, stats

import icp_rl
from icp_rl.causal.error_control import (
    StepCalibrator,
    closed_testing_bound_bruteforce,
    fdr_discoveries,
    fdr_discoveries_bruteforce,
    icp_calibrator,
    icp_fdr_discoveries,
    icp_true_discovery_bound,
    is_fdr_admissible,
    power_calibrator,
    step_calibrator,
    true_discovery_bound,
)
from icp_rl.causal.scm import random_environments, random_scm

Z = 3.09  # one-sided 1e-3 normal quantile
CALIBRATORS = ("step", "icp", "power")


def all_sets(p):
    return [frozenset(c) for k in range(p + 1) for c in itertools.combinations(range(p), k)]


def adversarial_values(alpha):
    """p-values on and next to every threshold the procedures use."""
    return np.array([0.0, 1.0, alpha, alpha * (1 - 1e-12), alpha * (1 + 1e-12), alpha / 2,
                     alpha / 2 * (1 + 1e-12), 1.5 * alpha, 1.5 * alpha * (1 + 1e-12), 0.5])


def random_mapping(rng, p, alpha, kind):
    """Set p-values of every subset of range(p), some then removed (untested)."""
    sets = all_sets(p)
    if kind == "uniform":
        pv = rng.uniform(size=len(sets))
    elif kind == "adversarial":
        pv = rng.choice(adversarial_values(alpha), size=len(sets))
    elif kind == "near":  # everything close to the thresholds
        pv = rng.uniform(0, 3 * alpha, size=len(sets))
    elif kind == "monotone":  # larger sets fit better, as with ICP on real data
        pv = np.array([min(1.0, rng.uniform(0, 0.2) * (1 + len(s)) ** 2) for s in sets])
    else:  # few accepted
        pv = rng.beta(0.3, 1.0, size=len(sets))
    mapping = dict(zip(sets, pv.tolist()))
    cut = rng.integers(3)
    if cut == 1:  # a max_set_size search
        m = int(rng.integers(0, p + 1))
        mapping = {s: v for s, v in mapping.items() if len(s) <= m}
    elif cut == 2:  # arbitrary holes (a preselection removes whole columns, this is harsher)
        mapping = {s: v for s, v in mapping.items() if rng.random() < 0.75}
    return mapping


KINDS = ("uniform", "adversarial", "near", "monotone", "few")
CASES = [(p, kind, seed) for p in range(1, 7) for kind in KINDS
         for seed in range(3 if p <= 4 else 2)]


@pytest.fixture(scope="module")
def mappings():
    out = []
    for p, kind, seed in CASES:
        rng = np.random.default_rng([p, KINDS.index(kind), seed])
        alpha = float(rng.choice([0.05, 0.1, 0.3]))
        out.append((p, alpha, random_mapping(rng, p, alpha, kind)))
    return out


# ----------------------------------------------------------- true discovery bound
@pytest.mark.parametrize("untested", ["assume", "accept"])
def test_bound_equals_brute_force_closed_testing(mappings, untested):
    checked = 0
    for p, alpha, mapping in mappings:
        for query in all_sets(p):
            fast = true_discovery_bound(mapping, p, alpha, query, untested=untested)
            slow = closed_testing_bound_bruteforce(mapping, p, alpha, query, untested=untested)
            assert fast == slow, (p, alpha, sorted(query), untested, mapping)
            assert 0 <= fast <= len(query)
            checked += 1
    assert checked > 1000


def test_bound_shortcut_formula_and_icp_estimate(mappings):
    """min over accepted sets of |S & R|; equals |estimate| for ICP's estimate and is never
    below |R & estimate| (nothing ICP found is lost)."""
    for p, alpha, mapping in mappings:
        accepted = [s for s, v in mapping.items() if v > alpha]
        if not accepted:
            continue
        estimate = frozenset.intersection(*accepted)
        assert true_discovery_bound(mapping, p, alpha, estimate) == len(estimate)
        for query in all_sets(p):
            bound = true_discovery_bound(mapping, p, alpha, query)
            assert bound == min(len(s & query) for s in accepted)
            assert bound >= len(query & estimate)


def test_bound_untested_accept_is_conservative_and_capped():
    rng = np.random.default_rng(7)
    for _ in range(40):
        p, m = int(rng.integers(2, 7)), int(rng.integers(0, 5))
        mapping = {s: float(rng.uniform()) for s in all_sets(p) if len(s) <= m}
        for query in all_sets(p):
            assume = true_discovery_bound(mapping, p, 0.1, query)
            accept = true_discovery_bound(mapping, p, 0.1, query, untested="accept")
            assert accept <= assume
            if m < p and any(v > 0.1 for v in mapping.values()):
                assert accept <= max(0, m + 1 - (p - len(query)))


def test_rejected_model_gives_zero():
    mapping = {s: 0.04 for s in all_sets(4)}
    for query in all_sets(4):
        for f in (true_discovery_bound, closed_testing_bound_bruteforce):
            assert f(mapping, 4, 0.05, query) == 0
    assert fdr_discoveries(mapping, 4, 0.05) == frozenset()
    assert fdr_discoveries_bruteforce(mapping, 4, 0.05) == frozenset()
    assert not is_fdr_admissible(mapping, 4, 0.05, [0]) and is_fdr_admissible(mapping, 4,
                                                                               0.05, [])
    # ICP's gof rule: best p-value 0.008 is above alpha = 0.005 but at most gof = 0.01
    low = {s: (0.008 if s == frozenset({0, 1}) else 1e-6) for s in all_sets(3)}
    assert true_discovery_bound(low, 3, 0.005, [0, 1]) == 2
    assert true_discovery_bound(low, 3, 0.005, [0, 1], gof=0.01) == 0
    assert fdr_discoveries(low, 3, 0.005, gof=0.01) == frozenset()


def test_rejected_model_from_icp_gives_zero():
    rng = np.random.default_rng(3)
    env = np.repeat([0, 1, 2], 200)
    x = rng.normal(size=(600, 2))
    y = x[:, 0] + rng.normal(size=600) * (1 + 3 * (env == 2)) + 4 * (env == 1)  # do(Y)
    res = icp_rl.icp(x, y, env, alpha=0.05)
    assert res.model_rejected
    assert icp_true_discovery_bound(res) == 0 and icp_fdr_discoveries(res) == frozenset()


def test_hand_computed_bounds():
    sets = {frozenset(): 0.001, frozenset({0}): 0.01, frozenset({1}): 0.3,
            frozenset({2}): 0.2, frozenset({1, 2}): 0.5, frozenset({0, 1}): 0.02,
            frozenset({0, 2}): 0.03, frozenset({0, 1, 2}): 0.4}
    assert [true_discovery_bound(sets, 3, 0.05, q) for q in ([1, 2], [0], [0, 1, 2], [1])] \
        == [1, 0, 1, 0]
    assert true_discovery_bound(sets, 3, 0.25, [1, 2]) == 1  # {1} 0.3, {1,2}, {0,1,2}
    assert true_discovery_bound(sets, 3, 0.35, [1, 2]) == 2  # only {1,2} and {0,1,2}
    assert true_discovery_bound(sets, 3, 0.45, [1, 2]) == 2
    # untested {0,1,2} counted as accepted: it holds 2 of {1,2}; {1} still gives 1
    assert true_discovery_bound({s: v for s, v in sets.items() if len(s) < 3}, 3, 0.35,
                                [1, 2], untested="accept") == 2
    singles = {s: v for s, v in sets.items() if len(s) < 2}
    assert true_discovery_bound(singles, 3, 0.25, [1, 2], untested="accept") == 1  # {0,1}
    assert true_discovery_bound(singles, 3, 0.25, [1, 2]) == 1  # {1} the only accepted set
    assert true_discovery_bound(singles, 3, 0.35, [1, 2], untested="accept") == 0  # rejected


def test_bad_input():
    sets = {frozenset(): 0.5}
    with pytest.raises(ValueError, match="alpha"):
        true_discovery_bound(sets, 2, 1.5)
    with pytest.raises(ValueError, match="untested"):
        true_discovery_bound(sets, 2, 0.05, untested="ignore")
    with pytest.raises(ValueError, match="variables"):
        true_discovery_bound(sets, 2, 0.05, [2])
    with pytest.raises(ValueError, match="outside"):
        true_discovery_bound({frozenset({3}): 0.5}, 2, 0.05)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        true_discovery_bound({frozenset(): float("nan")}, 2, 0.05)
    with pytest.raises(TypeError):
        true_discovery_bound([0.5], 2, 0.05)
    with pytest.raises(ValueError, match="calibrator"):
        fdr_discoveries(sets, 2, 0.05, calibrator="bh")
    with pytest.raises(ValueError, match="integral"):
        StepCalibrator((0.05, 0.2), (20.0, 10.0))


# ------------------------------------------------------------------------ e-Closure
def admissible_by_definition(mapping, p, alpha, query, f, untested):
    """|R & I| <= alpha |R| E_I for every non-empty I, E_I = min f(p_S) over S missing I."""
    query = frozenset(query)
    if not query:
        return True
    for inter in all_sets(p)[1:]:
        evals = [float(f(np.array([mapping[s]]))[0]) if s in mapping else
                 (float(f(np.ones(1))[0]) if untested == "accept" else None)
                 for s in all_sets(p) if not s & inter]
        e_inter = min((e for e in evals if e is not None), default=np.inf)
        if len(query & inter) > alpha * len(query) * e_inter * (1 + 1e-12):
            return False
    return True


def calibrator_of(name, alpha):
    return {"step": step_calibrator(alpha), "icp": icp_calibrator(alpha),
            "power": power_calibrator(0.5)}[name]


@pytest.mark.parametrize("untested", ["assume", "accept"])
def test_fdr_shortcut_equals_e_closure_definition(mappings, untested):
    for p, alpha, mapping in mappings:
        if p > 5 or max(mapping.values(), default=0) <= alpha:
            continue
        for name in CALIBRATORS:
            f = calibrator_of(name, alpha)
            for query in all_sets(p):
                assert is_fdr_admissible(mapping, p, alpha, query, calibrator=f,
                                         untested=untested) == \
                    admissible_by_definition(mapping, p, alpha, query, f, untested), \
                    (p, alpha, name, sorted(query), mapping)


@pytest.mark.parametrize("untested", ["assume", "accept"])
def test_fdr_search_equals_brute_force(mappings, untested):
    for p, alpha, mapping in mappings:
        for name in CALIBRATORS:
            brute = fdr_discoveries_bruteforce(mapping, p, alpha, calibrator=name,
                                               untested=untested)
            exact = fdr_discoveries(mapping, p, alpha, calibrator=name, untested=untested,
                                    search="exact")
            assert exact == brute, (p, alpha, name, untested, mapping)
            greedy = fdr_discoveries(mapping, p, alpha, calibrator=name, untested=untested,
                                     search="greedy")
            assert len(greedy) <= len(exact)
            assert is_fdr_admissible(mapping, p, alpha, greedy, calibrator=name,
                                     untested=untested)


def test_fdr_keeps_icp_discoveries(mappings):
    """icp calibrator: exactly ICP's estimate. Step calibrator (1/alpha up to gamma alpha):
    every largest admissible set holds ICP's estimate at level gamma alpha."""
    for p, alpha, mapping in mappings:
        if max(mapping.values(), default=0) <= alpha:
            continue
        estimate = frozenset.intersection(*[s for s, v in mapping.items() if v > alpha])
        assert fdr_discoveries(mapping, p, alpha, calibrator="icp") == estimate
        for gamma in (0.5, 0.8):
            f = step_calibrator(alpha, gamma=gamma, lam=0.4)
            kept = frozenset.intersection(*[s for s, v in mapping.items()
                                            if v > gamma * alpha])
            for search in ("exact", "greedy"):
                assert kept <= fdr_discoveries(mapping, p, alpha, calibrator=f, search=search)
            assert kept <= fdr_discoveries_bruteforce(mapping, p, alpha, calibrator=f)


def test_fdr_hand_computed():
    sets = {frozenset(): 0.001, frozenset({0}): 0.06, frozenset({1}): 0.06,
            frozenset({0, 1}): 0.6}
    # step(0.05): e = 10 on (0.025, 0.075]: |{0,1} - {0}| = 1 <= 0.05 * 2 * 10, equality
    assert fdr_discoveries(sets, 2, 0.05) == frozenset({0, 1})
    # lam = 0.4: e = 8 on (0.025, 0.0875]: 1 > 0.8, and {0} alone: 1 > 0.05 * 1 * 8
    assert fdr_discoveries(sets, 2, 0.05, calibrator=step_calibrator(0.05, lam=0.4)) \
        == frozenset()
    assert fdr_discoveries(sets, 2, 0.05, calibrator="icp") == frozenset()  # ICP: empty
    # p-value of {0} above 0.075: e = 0 forces R inside {0}; {1} then excludes all of it
    assert fdr_discoveries({**sets, frozenset({0}): 0.08}, 2, 0.05) == frozenset()
    # ties: {0} and {1} both admissible alone; the smaller per-variable p-value wins
    tie = {frozenset(): 0.001, frozenset({0}): 0.5, frozenset({1}): 0.001,
           frozenset({0, 1}): 0.001}
    assert fdr_discoveries(tie, 2, 0.05) == frozenset({0})


def test_calibrators_are_valid():
    for alpha in (0.01, 0.05, 0.2, 0.6):
        for f in (icp_calibrator(alpha), step_calibrator(alpha),
                  step_calibrator(alpha, gamma=0.3, lam=0.2), step_calibrator(alpha, 1.0)):
            assert f.integral <= 1 + 1e-12
            grid = np.linspace(0, 1, 200001)
            values = f(grid)
            assert np.all(np.diff(values) <= 0) and values[0] == pytest.approx(1 / alpha)
            assert values.mean() <= 1 + 1e-3  # Riemann sum of the integral
    for kappa in (0.2, 0.5, 0.9):  # substitute t = u^(1/kappa): the integrand is 1 exactly
        f = power_calibrator(kappa)
        value, _ = integrate.quad(
            lambda u, f=f, k=kappa: float(f(np.array([u ** (1 / k)]))[0]) * u ** (1 / k - 1)
            / k, 1e-9, 1)
        assert value == pytest.approx(1.0, abs=1e-6)
        assert np.all(np.diff(f(np.linspace(0, 1, 1001))) <= 0)


def test_icp_result_helpers_and_partial_results():
    rng = np.random.default_rng(1)
    env = np.repeat([0, 1, 2], 300)
    x1 = rng.normal(size=900) + env
    y = 2.0 * x1 + rng.normal(size=900)
    x2 = y + rng.normal(size=900) + 2 * (env == 2)
    X = np.column_stack([x1, x2, rng.normal(size=900)])
    res = icp_rl.icp(X, y, env)
    assert icp_true_discovery_bound(res) >= len(res.causal_set) == 1
    assert icp_fdr_discoveries(res, calibrator="icp") == res.causal_set
    small = icp_rl.icp(X, y, env, max_set_size=1)
    assert small.n_sets_tested == 4
    assert icp_true_discovery_bound(small, [0]) == true_discovery_bound(
        small.set_pvalues, 3, 0.05, [0])
    assert icp_true_discovery_bound(small, [0, 1, 2], untested="accept") <= 2  # m + 1 - 0
    partial = icp_rl.icp(X, y, env, stop_if_empty=True)
    if not partial.complete:
        with pytest.raises(ValueError, match="partial"):
            icp_true_discovery_bound(partial)


# ------------------------------------------------------------- random linear SCMs
ALPHA = 0.1
REPLICATES = 400


def scm_problem(i):
    """A random linear SCM (5 predictors: 2 parents, 1 child of Y, 2 others on a random
    DAG); 3 environments of 150 rows, the parents shifted in environments 1 and 2."""
    gen = np.random.default_rng(np.random.SeedSequence([2024, i]))
    scm = random_scm(6, 1.5, n_parents_of_target=2, n_children_of_target=2, rng=gen)
    ivs = random_environments(scm, 3, rng=gen, variables=sorted(scm.parents()),
                              kinds=("shift",), shift_range=(3.0, 6.0))
    X, y, env = scm.sample_environments(dict.fromkeys(ivs, 150), ivs, rng=gen)
    res = icp_rl.icp(X.to_numpy(), y, env, alpha=ALPHA, test="exact", progress=False)
    return res, frozenset(scm.feature_indices(scm.parents()))


@pytest.fixture(scope="module")
def scm_runs():
    return [scm_problem(i) for i in range(REPLICATES)]


def binomial_limit(n, rate):
    """Upper 1 - 1e-3 quantile of Binomial(n, rate)."""
    return int(stats.binom.ppf(1 - 1e-3, n, rate))


def test_bound_is_simultaneously_valid_on_random_scms(scm_runs):
    violations = 0
    for i, (res, truth) in enumerate(scm_runs):
        p = len(res.feature_names)
        # one query decides: the bound of the complement of S* is >= 1 iff no accepted set
        # lies inside S* iff some query's bound exceeds its causal count (all checked on
        # the first 100 problems)
        outside = frozenset(range(p)) - truth
        violated = true_discovery_bound(res.set_pvalues, p, ALPHA, outside) >= 1
        if i < 100:
            assert violated == any(true_discovery_bound(res.set_pvalues, p, ALPHA, q)
                                   > len(q & truth) for q in all_sets(p))
        assert true_discovery_bound(res.set_pvalues, p, ALPHA, res.causal_set) \
            == len(res.causal_set) or res.model_rejected
        violations += violated
    assert violations <= binomial_limit(REPLICATES, ALPHA), violations
    assert violations > 0  # the design does reach the boundary (it is not vacuous)


def step_e(pvalue, alpha):
    """The default step calibrator, written out: 1/alpha, 1/(2 alpha), 0."""
    return 1 / alpha if pvalue <= alpha / 2 else (0.5 / alpha if pvalue <= 1.5 * alpha else 0)


def test_fdr_is_controlled_on_random_scms(scm_runs):
    fdp, e_true, excess, lost, found = [], [], [], 0, 0
    for res, truth in scm_runs:
        p = len(res.feature_names)
        chosen = fdr_discoveries(res.set_pvalues, p, ALPHA, gof=res.gof)
        fdp.append(len(chosen - truth) / max(len(chosen), 1))
        e_true.append(step_e(res.set_pvalues[truth], ALPHA))
        excess.append(fdp[-1] - ALPHA * e_true[-1])  # e-Closure: FDP <= alpha e(S*)
        if not res.model_rejected:  # ICP's estimate at level alpha / 2 is kept
            lost += not frozenset.intersection(*[s for s, v in res.set_pvalues.items()
                                                 if v > ALPHA / 2]) <= chosen
        found += len(chosen)
    fdp, e_true = np.array(fdp), np.array(e_true)
    assert fdp.mean() <= ALPHA + Z * fdp.std(ddof=1) / np.sqrt(len(fdp)), fdp.mean()
    # the bound FDR <= alpha E[e(S*)] rests on E[e(S*)] <= 1: a valid p-to-e calibration
    assert e_true.mean() <= 1 + Z * e_true.std(ddof=1) / np.sqrt(len(e_true)), e_true.mean()
    assert max(excess) <= 1e-12, max(excess)  # case by case, what the mean rests on
    assert lost == 0
    assert found > REPLICATES / 4  # it does discover


def test_icp_result_true_discovery_bound_by_name_and_index():
    """``ICPResult.true_discovery_bound`` is the closed-testing bound of the result's own
    set p-values, by feature name or column index, never below |query & estimate|.
    Mutation: returning the bound of all variables whatever the query fails the
    single-variable cases."""
    rng = np.random.default_rng(3)
    env = np.repeat([0, 1, 2], 400)
    x1 = rng.normal(size=1200) + env
    x2 = 0.8 * x1 + rng.normal(size=1200) + (env == 1)
    y = x1 + x2 + rng.normal(size=1200)
    x3 = y + rng.normal(size=1200) + 2 * (env == 2)
    res = icp_rl.icp(np.column_stack([x1, x2, x3]), y, env)
    for query in ([0], [1], [2], [0, 1], [0, 1, 2]):
        expected = true_discovery_bound(res.set_pvalues, 3, res.alpha, query)
        assert res.true_discovery_bound(query) == expected
        assert res.true_discovery_bound([res.feature_names[j] for j in query]) == expected
        assert expected >= len(set(query) & res.causal_set)
    assert res.true_discovery_bound() == true_discovery_bound(res.set_pvalues, 3, res.alpha)
    assert res.true_discovery_bound("X3") == 0  # an effect of y is never certified here
    with pytest.raises(ValueError, match="variables: unknown column 'X9'"):
        res.true_discovery_bound(["X9"])
    with pytest.raises(ValueError, match=r"variables: index 3 is outside 0\.\.2"):
        res.true_discovery_bound([3])
