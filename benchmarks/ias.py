"""Invariant Ancestry Search vs ICP: error rate and ancestors found on random SCMs, and
the state linear MISA recovers with each on block-MDP families.

Random SCMs. For every (p, max_set_size m, rows) setting, `--reps` random linear-Gaussian
SCMs (`random_scm(p + 1, 2.0)`, target "Y"; 3 environments: environment 0 observational,
each other one shift or do interventions of medium strength on 1..p//2 random
predictors, never on Y) are drawn and sampled (300 and 3000 rows per environment, and
30,000 for p = 6, 10, 20), and on the same data we run

* IAS: `icp_rl.invariant_ancestry_search(X, y, env, alpha, max_set_size=m)` (per-set level
  alpha / C(m), the empty set at the same level: the default);
* IAS, alpha0 = 1e-6: the empty set at the level of the paper's experiments;
* IAS, no Bonferroni: every set at alpha (`max_minimal_sets=1`, valid only when there is
  one minimally invariant set), to see what the correction costs;
* ICP: `icp_rl.icp(X, y, env, alpha, max_set_size=m, stop_if_empty=True)` (the estimate is
  exact with the pruning).

Measured against the SCM's truth: the error rate P(output not within an(Y)) with a 95%
Clopper-Pearson interval (a violation of alpha only when the interval's lower bound
exceeds alpha); for ICP also P(output not within pa(Y)), its own guarantee; the share of
ancestors found, mean |output & an(Y)| / |an(Y)| over problems with ancestors; and, for
p <= 10, the share found by the population IAS (the union of the minimally invariant sets
of the d-separation oracle), the most any invariance-based method can reach. m = p for
p <= 12 (exhaustive), m = 3 beyond. Replicate i of a setting with p predictors uses
SeedSequence([seed, p, i]) for all sample sizes (common random numbers: the same graphs).

MISA. `select_causal_state(tables, alpha, method="icp" | "ias")` on `--misa-seeds` runs of
each family of `icp_rl.rl.envs.LinearBlockMDP` environments (3 environments, `--misa-steps`
transitions each, 20-step episodes): the paper's linear family (truth {x1, x2}); random
6-variable block MDPs whose environments scale the noise of 2 random variables; and the
same with a hidden parent x6 of the reward left out of the observations, the environments
acting anywhere or only off its ancestors. Truth: the observed ancestors of the reward in
the transition graph.

    .venv/bin/python benchmarks/ias.py                 # full run, updates RESULTS.md
    .venv/bin/python benchmarks/ias.py --quick         # 20 problems per setting, prints only
"""

from __future__ import annotations

import argparse
import itertools
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import machine_line, write_section  # noqa: E402

import icp_rl  # noqa: E402
from icp_rl.causal.scm import random_environments, random_scm  # noqa: E402
from icp_rl.causal.search.minimal import minimal_accepted_sets  # noqa: E402
from icp_rl.causal.search.sets import SetPValues, combination_chunks  # noqa: E402

DEGREE = 2.0
KINDS = ("shift", "do")
STRENGTH = dict(shift_range=(1.0, 2.0), do_mean_range=(-2.0, 2.0), do_sd_range=(0.5, 2.0))
#: (p, max_set_size or None): exhaustive up to 12 predictors, IAS_3 / ICP_3 beyond.
SETTINGS = ((6, None), (8, None), (10, None), (12, None), (16, 3), (20, 3))
ROWS = (300, 3000, 30000)
#: 30,000 rows per environment only for these p (sampling them dominates the run time).
LARGE_ROWS_P = (6, 10, 20)
ORACLE_MAX_P = 10
METHODS = ("IAS", "IAS, alpha0=1e-6", "IAS, no Bonferroni", "ICP")


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="20 problems per setting, prints only")
    ap.add_argument("--reps", type=int, default=None, help="problems per setting (default 100)")
    ap.add_argument("--alpha", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None, metavar="OUT", help="also write results as JSON")
    ap.add_argument("--no-results", action="store_true", help="do not update RESULTS.md")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    ap.add_argument("--misa-seeds", type=int, default=30, help="MISA runs per family")
    ap.add_argument("--misa-steps", type=int, default=2000,
                    help="transitions per environment in the MISA runs")
    ap.add_argument("--no-misa", action="store_true", help="skip the MISA part")
    ap.add_argument("--reuse-scm", default=None, metavar="IN",
                    help="take the random-SCM part from a saved --json run, run MISA only")
    ap.add_argument("--from-json", default=None, metavar="IN",
                    help="rewrite the RESULTS.md section from a saved --json run")
    args = ap.parse_args(argv)
    args.reps = args.reps or (20 if args.quick else 100)
    return args


def clopper_pearson(k, n, level=0.95):
    a = (1 - level) / 2
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a, k + 1, n - k))
    return lo, hi


def draw(p, rows, i, seed):
    g_scm, g_iv, g_data = (np.random.default_rng(s) for s in
                           np.random.SeedSequence([seed, p, i]).spawn(3))
    scm = random_scm(p + 1, DEGREE, rng=g_scm)
    ivs = random_environments(scm, 3, rng=g_iv, kinds=KINDS, **STRENGTH)
    X, y, env = scm.sample_environments(dict.fromkeys(ivs, rows), ivs, rng=g_data)
    return scm, ivs, X.to_numpy(), y, env


def population_ias(scm, ivs):
    """Union of the minimally invariant sets of the d-separation oracle (column indices)."""
    p = len(scm.predictors)
    invariant = {frozenset(scm.feature_indices(S)) for S in scm.invariant_sets(ivs)}
    if frozenset() in invariant:
        return frozenset()
    idx, pv = [], []
    for s in range(p + 1):
        for chunk in combination_chunks(p, s, 1 << 14):
            idx.append(chunk)
            pv.append(np.array([float(frozenset(r) in invariant) for r in chunk.tolist()]))
    found, _ = minimal_accepted_sets(SetPValues(p, idx, pv), p, p, 0.5)
    return frozenset(int(j) for a in found for row in a for j in row)


def run_setting(p, m, rows, args):
    rec = {k: {"err": [], "err_pa": [], "share": [], "size": [], "sec": []} for k in METHODS}
    pop_share = []
    for i in tqdm(range(args.reps), desc=f"p={p} m={m} rows={rows}", disable=args.quiet,
                  leave=False):
        scm, ivs, X, y, env = draw(p, rows, i, args.seed)
        anc = frozenset(scm.feature_indices(scm.ancestors()))
        pa = frozenset(scm.feature_indices(scm.parents()))
        t0 = time.perf_counter()
        ias = icp_rl.invariant_ancestry_search(X, y, env, alpha=args.alpha, max_set_size=m)
        t1 = time.perf_counter()
        ias0 = icp_rl.invariant_ancestry_search(X, y, env, alpha=args.alpha, max_set_size=m,
                                                alpha0=1e-6)
        t2 = time.perf_counter()
        plain = icp_rl.invariant_ancestry_search(X, y, env, alpha=args.alpha, max_set_size=m,
                                                 max_minimal_sets=1)
        t2b = time.perf_counter()
        icp = icp_rl.icp(X, y, env, alpha=args.alpha, max_set_size=m, stop_if_empty=True,
                         progress=False)
        t3 = time.perf_counter()
        outs = {"IAS": (ias.ancestors, t1 - t0), "IAS, alpha0=1e-6": (ias0.ancestors, t2 - t1),
                "IAS, no Bonferroni": (plain.ancestors, t2b - t2),
                "ICP": (frozenset(icp.causal_set), t3 - t2b)}
        for k, (out, sec) in outs.items():
            r = rec[k]
            r["err"].append(not out <= anc)
            r["err_pa"].append(not out <= pa)
            if anc:
                r["share"].append(len(out & anc) / len(anc))
            r["size"].append(len(out))
            r["sec"].append(sec)
        if p <= ORACLE_MAX_P and anc:
            pop_share.append(len(population_ias(scm, ivs) & anc) / len(anc))
    out = {"p": p, "max_set_size": m, "rows": rows, "reps": args.reps,
           "population_ias_share": float(np.mean(pop_share)) if pop_share else None}
    for k, r in rec.items():
        e = int(np.sum(r["err"]))
        lo, hi = clopper_pearson(e, args.reps)
        out[k] = {"errors": e, "error_rate": e / args.reps, "error_ci": [lo, hi],
                  "violation": lo > args.alpha,
                  "error_rate_parents": float(np.mean(r["err_pa"])),
                  "share_found": float(np.mean(r["share"])) if r["share"] else None,
                  "mean_size": float(np.mean(r["size"])),
                  "mean_seconds": float(np.mean(r["sec"]))}
    return out


def pct(x):
    return "-" if x is None else f"{100 * x:.1f}%"


def table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(map(str, r)) + " |" for r in rows])


def scm_table(results, alpha):
    header = ["p", "m", "rows/env", "method", "error rate (out not in an(Y)) [95% CP]",
              "share of an(Y) found", "population IAS share", "mean size", "ms/problem"]
    rows = []
    for res in results:
        for k in METHODS:
            r = res[k]
            lo, hi = r["error_ci"]
            flag = " **violation**" if r["violation"] else ""
            err = f"{pct(r['error_rate'])} [{pct(lo)}, {pct(hi)}]{flag}"
            if k == "ICP":
                err += f"; not in pa(Y): {pct(r['error_rate_parents'])}"
            rows.append([res["p"], res["max_set_size"] or res["p"], res["rows"], k, err,
                         pct(r["share_found"]),
                         pct(res["population_ias_share"]) if k == "IAS" else "",
                         f"{r['mean_size']:.2f}", f"{1000 * r['mean_seconds']:.0f}"])
    return table(header, rows)


def overhead(p=16, rows=300, repeats=3, seed=0):
    """Wall time of IAS against one ICP search over the same 2^p sets (same data), and of
    the minimality pass alone: IAS is one ICP search plus that pass."""
    _, _, X, y, env = draw(p, rows, 0, seed)
    t_icp, t_ias, t_min = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = icp_rl.icp(X, y, env, alpha=0.05 / 2**p, progress=False)
        t1 = time.perf_counter()
        icp_rl.invariant_ancestry_search(X, y, env, progress=False)
        t2 = time.perf_counter()
        minimal_accepted_sets(res.set_pvalues, p, p, 0.05 / 2**p)
        t3 = time.perf_counter()
        t_icp.append(t1 - t0)
        t_ias.append(t2 - t1)
        t_min.append(t3 - t2)
    return {"p": p, "sets": 2**p, "icp_s": min(t_icp), "ias_s": min(t_ias),
            "minimality_s": min(t_min)}


def overhead_line(o):
    return (f"Cost: on one problem with p = {o['p']} ({o['sets']:,} sets, exhaustive), IAS takes "
            f"{o['ias_s']:.2f} s against {o['icp_s']:.2f} s for ICP over the same sets "
            f"(ratio {o['ias_s'] / o['icp_s']:.2f}); the minimality pass alone "
            f"{o['minimality_s']:.2f} s ({100 * o['minimality_s'] / o['icp_s']:.0f}% of the "
            "search; best of 3 on the same machine, when this section was written).")


def _canonical(command):
    """The command line without the flags that only say where the output went."""
    words, out, skip = shlex.split(command), [], False
    for w in words:
        if skip:
            skip = False
        elif w in ("--json", "--from-json", "--reuse-scm"):
            skip = True
        elif w not in ("--no-results", "--quiet"):
            out.append(w)
    return shlex.join(out)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.from_json:
        saved = json.loads(Path(args.from_json).read_text())
        results, seconds, args.reps = saved["scm"], saved["seconds"], saved["scm"][0]["reps"]
        misa, misa_seconds = saved.get("misa"), saved.get("misa_seconds")
        command = _canonical(saved["command"])
    else:
        command = shlex.join(["python", "benchmarks/ias.py"] + sys.argv[1:])
        if args.reuse_scm:
            saved = json.loads(Path(args.reuse_scm).read_text())
            results, seconds, args.reps = saved["scm"], saved["seconds"], saved["scm"][0][
                "reps"]
            command = saved["command"] + "; " + command
        else:
            start = time.perf_counter()
            results = [run_setting(p, m, rows, args) for (p, m), rows in
                       itertools.product(SETTINGS, ROWS) if rows < 30000 or p in LARGE_ROWS_P]
            seconds = time.perf_counter() - start
        misa = misa_seconds = None
        if not args.no_misa:
            start = time.perf_counter()
            misa = run_misa(args)
            misa_seconds = time.perf_counter() - start
    cost = overhead()
    text = scm_table(results, args.alpha)
    print(text)
    print(overhead_line(cost))
    print(f"{len(results) * args.reps} problems in {seconds:.0f} s")
    if misa:
        print(misa_table(misa))
        print(f"MISA runs in {misa_seconds:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"alpha": args.alpha, "seconds": seconds, "command": command, "scm": results,
             "misa": misa, "misa_seconds": misa_seconds}, indent=1))
    if not (args.quick or args.no_results):
        parts = [
            "## Invariant Ancestry Search vs ICP", "",
            f"`{command}`, alpha = {args.alpha}. {machine_line()}", "",
            f"### Random SCMs ({len(results) * args.reps} problems, {args.reps} per setting, "
            f"{seconds:.0f} s under `nice`)", "", text, "", overhead_line(cost), "",
            READING.strip(), ""]
        if misa:
            parts += [f"### Linear MISA with each method ({misa[0]['seeds']} runs per family, "
                      f"{misa_seconds:.0f} s)", "", misa_table(misa), "",
                      MISA_READING.strip(), ""]
        write_section("ias", "\n".join(parts))
    return 0


# ------------------------------------------------------------------ MISA on block MDPs
MISA_FAMILIES = ("paper block MDP", "random block MDP",
                 "hidden parent of r, environments upstream of it",
                 "hidden parent of r, environments elsewhere")
MISA_METHODS = ("icp", "ias")


def _ancestors(A, targets):
    """Ancestors of ``targets`` (and themselves) in the summary graph: x_i -> x_j when
    A[j, i] != 0."""
    anc, frontier = set(), set(targets)
    while frontier:
        anc |= frontier
        frontier = {i for j in frontier for i in range(len(A)) if A[j, i] and i not in anc}
    return anc


def random_block_mdp(seed, hidden=None):
    """A random linear block MDP: 6 state variables x1..x6, 3 environments that each scale
    the noise of 2 random variables by 2..3 or its inverse. With ``hidden`` x6 is a parent
    of the reward with an observed parent and is left out of the observations;
    ``hidden="upstream"`` lets the environments act anywhere (often upstream of x6),
    ``hidden="elsewhere"`` only on variables that are not ancestors of x6.
    Returns (envs, observed ancestors of the reward, observed columns)."""
    from icp_rl.rl.envs import LinearBlockMDP, LinearBlockMDPConfig

    rng = np.random.default_rng([seed, 17, {None: 0, "upstream": 1, "elsewhere": 2}[hidden]])
    d = 6
    A = np.diag(np.full(d, 0.5))
    for i, j in itertools.permutations(range(d), 2):
        if rng.random() < 1.5 / d:
            A[j, i] = rng.uniform(0.4, 0.9) * rng.choice([-1.0, 1.0])
    w = np.zeros(d)
    for j in rng.choice(d, size=int(rng.integers(1, 3)), replace=False):
        w[j] = rng.uniform(0.5, 1.5) * rng.choice([-1.0, 1.0])
    if hidden:
        w[d - 1] = rng.uniform(0.5, 1.5) * rng.choice([-1.0, 1.0])
        if not A[d - 1, :d - 1].any():
            A[d - 1, int(rng.integers(d - 1))] = rng.uniform(0.4, 0.9)
    radius = np.abs(np.linalg.eigvals(A)).max()
    if radius > 0.9:
        A *= 0.9 / radius
    names = tuple(f"x{i + 1}" for i in range(d))
    base = LinearBlockMDPConfig(transition=A, state_names=names, reward_weights=w,
                                reward_noise_scale=0.5, max_episode_steps=20)
    envs = {"e0": LinearBlockMDP(base, label="e0")}
    pool = np.arange(d)
    if hidden == "elsewhere":
        pool = np.array(sorted(set(range(d)) - _ancestors(A, {d - 1})))
    for k in (1, 2):
        mult = np.ones(d)
        for j in rng.choice(pool, size=min(2, len(pool)), replace=False):
            mult[j] = rng.uniform(2.0, 3.0) ** rng.choice([-1.0, 1.0])
        envs[f"e{k}"] = LinearBlockMDP(base, label=f"e{k}", noise_multipliers=mult)
    anc = _ancestors(A, {j for j in range(d) if w[j]})
    keep = list(range(d - 1)) if hidden else list(range(d))
    return envs, frozenset(names[j] for j in anc if j in keep), keep


def collect_family(envs, steps, seed, keep):
    from icp_rl.rl import TransitionTable
    from icp_rl.rl.adapters import collect_transitions

    tables = []
    for i, (label, env) in enumerate(envs.items()):
        t = collect_transitions(env, None, steps, seed=seed + i, environment=label)
        tables.append(TransitionTable(
            t.observations[:, keep], t.actions, t.rewards, t.next_observations[:, keep],
            t.environment, t.episode, t.terminated, t.truncated,
            tuple(t.state_names[j] for j in keep), t.action_names, t.accounting))
    return tables


def misa_variants():
    """The searches alone, and (where select_causal_state has them) with its defaults: the
    fallback for unresolved targets and the model-irrelevance check, which add parents
    whatever the method."""
    import inspect

    params = inspect.signature(icp_rl.select_causal_state).parameters
    if "on_rejected" not in params:
        return {"search only": {}}
    return {"search only": dict(on_rejected="skip", check=False), "defaults": {}}


def run_misa(args):
    from icp_rl.rl.envs import paper_linear_family

    seeds = 5 if args.quick else args.misa_seeds
    variants = misa_variants()
    methods = [(m, v) for v in variants for m in MISA_METHODS]
    rec = {(f, m, v): {"recall": [], "wrong": [], "exact": [], "size": []}
           for f in MISA_FAMILIES for m, v in methods}
    for f in MISA_FAMILIES:
        for s in tqdm(range(seeds), desc=f"MISA {f}", disable=args.quiet, leave=False):
            if f == "paper block MDP":
                envs, truth, keep = paper_linear_family(), frozenset({"x1", "x2"}), [0, 1, 2]
            else:
                hidden = None if not f.startswith("hidden") else (
                    "upstream" if "upstream" in f else "elsewhere")
                envs, truth, keep = random_block_mdp(s, hidden)
            tables = collect_family(envs, args.misa_steps, 1000 * s, keep)
            for m, v in methods:
                res = icp_rl.select_causal_state(tables, alpha=args.alpha, method=m,
                                                 progress=False, **variants[v])
                got = frozenset(res.state_names)
                r = rec[f, m, v]
                r["recall"].append(len(got & truth) / len(truth) if truth else 1.0)
                r["wrong"].append(not got <= truth)
                r["exact"].append(got == truth)
                r["size"].append(len(got))
    out = []
    for (f, m, v), r in rec.items():
        k = int(np.sum(r["wrong"]))
        out.append({"family": f, "method": m, "variant": v, "seeds": seeds,
                    "recall": float(np.mean(r["recall"])), "wrong": k,
                    "wrong_ci": list(clopper_pearson(k, seeds)),
                    "exact": float(np.mean(r["exact"])), "size": float(np.mean(r["size"]))})
    return out


def misa_table(rows):
    header = ["family", "select_causal_state", "method", "share of the true state found",
              "state with a non-ancestor [95% CP]", "exact recovery", "mean size"]
    return table(header, [[r["family"], r.get("variant", "search only"), r["method"],
                           pct(r["recall"]),
                           f"{r['wrong']}/{r['seeds']} [{pct(r['wrong_ci'][0])}, "
                           f"{pct(r['wrong_ci'][1])}]", pct(r["exact"]), f"{r['size']:.2f}"]
                          for r in rows])


READING = """
**Reading.** ICP keeps its guarantee everywhere (0-3% of outputs outside an(Y), the same
outside pa(Y)). IAS does not, at any of these sample sizes except the smallest p at 30,000
rows per environment: 36-57% of its outputs hold a non-ancestor at 300 rows, 16-36% at 3000
rows, and 7.0% [2.9%, 13.9%] (p = 6, consistent with alpha), 20% (p = 10) and 12% (p = 20, m
= 3) at 30,000 rows. The guarantee is asymptotic and needs power against every non-invariant
set at the strict per-set level alpha / C(m): a non-ancestor that nearly blocks the
environment's influence (a child of Y that is close to a copy of it, a proxy of an
intervened ancestor) is accepted and, its subsets rejected, becomes a minimally invariant
set. In a check of 150 problems with 5 predictors (300 and 3000 rows, alpha = 0.1) every
minimal set holding a non-ancestor was non-invariant under the d-separation oracle, i.e. a
power failure, not a level failure of the tests. Testing the empty set at alpha0 = 1e-6 (the
paper's experiments) changes the rate by at most 4 points: the errors do not come from a
falsely rejected empty set. Dropping the Bonferroni correction lowers the error at small n
for p >= 8 (accepting fewer nearly invariant sets: 38% vs 49% at p = 8, 300 rows) and raises
it where power is ample (13% vs 7% at p = 6, 30,000 rows, where it protects the minimally
invariant sets). What IAS buys: it finds about 45-64% of the ancestors against ICP's 12-47%,
and already at 300 rows the share of the population IAS (50-62% for p <= 10; ancestors off
the paths from the environments to Y, such as those upstream of the intervened variables,
are in no minimally invariant set and out of reach of any invariance method). Use it as a
list of candidate ancestors, with many rows per environment, and ICP where a false inclusion
is costly.
"""

MISA_READING = """
**Reading.** The searches alone (`on_rejected="skip", check=False`): in a block MDP without
instantaneous effects the ancestors of a target (the reward at t, a state variable at t+1)
among the state at t are its parents, so both methods estimate parts of the same set and
differ only through the union of the minimally invariant sets (IAS) against their
intersection (ICP). IAS recovers the paper's {x1, x2} in every run (ICP 93%), and a few more
true variables in the random and hidden-parent families (42% vs 37%, 10% vs 4%, 22% vs 16%),
at the price of a state with a non-ancestor in 2 of 30 runs per family where ICP had none. A
hidden parent of the reward hides the ancestors behind it from both (they can only be
reached through its next value, which is not observed), and environments acting upstream of
it leave no invariant set for the reward. With `select_causal_state`'s defaults (the
`on_rejected="significant"` fallback for unresolved targets and the model-irrelevance check)
the fallback dominates: both methods find (almost) the whole true state in every family, and
the method matters little (IAS: a non-ancestor in 4 of 30 random block MDPs, ICP in none).
With a hidden parent both include a non-ancestor in 16-18 of 30 runs: the fallback's
regression with environment-specific coefficients is the mechanism only when no parent is
hidden (its documented assumption), so variables correlated with the hidden parent get
non-zero coefficients. Where one step's observation mixes state variables (x2 = x1 + noise
within the step, `tests/abstractions/test_linear_misa_ias.py`), {x1} and {x2} are both minimally
invariant for the reward: ICP's search returns nothing and IAS's returns both.
"""

if __name__ == "__main__":
    sys.exit(main())
