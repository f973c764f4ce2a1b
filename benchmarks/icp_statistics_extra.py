"""ICP statistics, extra methods: FWER and power of preselection, binary-target, hidden and
nonlinear ICP on random SCMs with known truth.

Random DAGs of expected degree 2 (`random_scm`, weights +-U(0.5, 2)), 3 environments of 300
rows, environment 0 observational; unless said otherwise every other environment applies
shift (|shift| ~ U(1, 2)) or Gaussian do (mean ~ U(-2, 2), sd ~ U(0.5, 2)) interventions to
1..p//2 random predictors, never to the target. Four families of problems (the methods of a
family share the data):

* **preselection**: linear-Gaussian, p = 30, 2-3 parents; `icp_rl.icp(X, y, env,
  preselection=lasso|stability|boosting, max_preselected=8)`.
* **binary**: logistic SCM, p = 6, Y ~ Bernoulli(sigmoid(c + sum w X_pa)), children of Y
  linear in its 0/1 value; `icp_rl.icp` with the 0/1 y (`classification_icp`), tests
  approximate and bootstrap (500 resamples; all 64 sets, no reduction of p needed).
* **hidden**: linear-Gaussian, p = 6, plus a hidden H -> Y and H -> one predictor (a parent
  in about half of the problems); environments 1 and 2 each multiply the noise sd of one
  random half of the predictors by U(1.5, 3) (noise interventions, i.e. random additive
  shifts; never on Y or H); `icp_rl.hidden_icp(X, y, env, alpha=0.1)`, causal set =
  p-values <= alpha; also on 20000 rows per environment of the same SCMs, and plain
  `icp_rl.icp` on the same data (reference, same alpha).
* **nonlinear**: additive Gaussian noise, each node applies tanh, sin or x^2/(1+x^2) to its
  parents, p = 4; `icp_rl.nonlinear_icp(X, y, env, test=..., regressor=...)`, tests
  residual_distribution, ks and target_prediction, regressor
  `RandomForestRegressor(n_estimators=50, min_samples_leaf=5, n_jobs=1)` (`--trees` sets
  n_estimators), 5 folds, default stop_if_empty pruning.

FWER = P(estimate not a subset of the true parents), 95% Clopper-Pearson interval; a
violation only if its lower bound exceeds alpha. *Parents found* = mean |estimate & parents|
/ |parents|; *exact recovery* = P(estimate == parents); *oracle* = intersection of the truly
invariant sets (d-separation; for preselection, of the subsets of the preselected
candidates; none with a hidden variable); time = mean wall time per call. Replicate i of
family f is seeded by `SeedSequence(seed, spawn_key=(f, i))`.

    .venv/bin/python benchmarks/icp_statistics_extra.py           # full run, RESULTS.md
    .venv/bin/python benchmarks/icp_statistics_extra.py --quick   # < 1 min, prints only
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import shlex
import sys
import time
from pathlib import Path

import networkx as nx
import numpy as np
from scipy import stats
from sklearn.ensemble import RandomForestRegressor
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import ROOT, machine_line, write_section  # noqa: E402

import icp_rl  # noqa: E402
from icp_rl.causal.scm import SCM, Intervention, random_environments, random_scm  # noqa: E402

ALPHA, HIDDEN_ALPHA = 0.05, 0.1
DEGREE, ENVS, ROWS, BIG_ROWS = 2.0, 3, 300, 20_000
MEDIUM = dict(kinds=("shift", "do"), shift_range=(1.0, 2.0), do_mean_range=(-2.0, 2.0),
              do_sd_range=(0.5, 2.0))
P = {"preselection": 30, "binary": 6, "hidden": 6, "nonlinear": 4}
BIG = f"hidden_icp, {BIG_ROWS} rows"
METHODS = {"preselection": ("lasso", "stability", "boosting"),
           "binary": ("approximate", "bootstrap"),
           "hidden": ("hidden_icp", BIG, "icp (reference)"),
           "nonlinear": ("residual_distribution", "ks", "target_prediction")}
FAMILIES = tuple(METHODS)
FIG = ROOT / "benchmarks" / "figures" / "icp_statistics_extra.png"


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="few problems, under a minute")
    ap.add_argument("--reps", type=int, default=None,
                    help="random problems per family (default 200, --quick 8)")
    ap.add_argument("--seed", type=int, default=0, help="master seed")
    ap.add_argument("--families", default=",".join(FAMILIES),
                    help=f"comma-separated subset of {','.join(FAMILIES)}")
    ap.add_argument("--trees", type=int, default=None,
                    help="trees of the nonlinear ICP forest (default 50, --quick 10)")
    ap.add_argument("--no-results", action="store_true",
                    help="do not update RESULTS.md and the figure (implied by --quick)")
    ap.add_argument("--json", default=None, metavar="OUT", help="also write results as JSON")
    ap.add_argument("--from-json", default=None, metavar="IN",
                    help="re-render the report of an earlier --json run, without simulating")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)
    args.families = args.families.split(",")
    if set(args.families) - set(FAMILIES):
        ap.error(f"--families: choose from {', '.join(FAMILIES)}")
    args.reps = args.reps or (8 if args.quick else 200)
    args.trees = args.trees or (10 if args.quick else 50)
    args.write = not (args.quick or args.no_results)
    return args


# ------------------------------------------------------------------------- simulation
def generators(seed, family, i):
    """Three independent generators (graph, interventions, data) of replicate i."""
    ss = np.random.SeedSequence(seed, spawn_key=(FAMILIES.index(family), i))
    return [np.random.default_rng(s) for s in ss.spawn(3)]


def draw_linear(family, i, seed):
    """Random (non)linear SCM, shift/do environments on predictors, sampled data."""
    g_scm, g_iv, g_data = generators(seed, family, i)
    n_par = int(g_scm.integers(2, 4)) if family == "preselection" else None
    scm = random_scm(P[family] + 1, DEGREE, n_parents_of_target=n_par,
                     nonlinear=family == "nonlinear", rng=g_scm)
    ivs = random_environments(scm, ENVS, rng=g_iv, **MEDIUM)
    X, y, env = scm.sample_environments(dict.fromkeys(ivs, ROWS), ivs, rng=g_data)
    return scm, ivs, X.to_numpy(), y, env


def sample_logistic(scm, ivs, rng):
    """Rows of a logistic SCM: the linear SCM's mechanisms, with Y ~ Bernoulli(sigmoid(.))."""
    order = list(nx.topological_sort(scm.graph))
    X, y, env = [], [], []
    for label, environment in ivs.items():
        data, todo = {}, {v: iv for iv in environment for v in iv.variables}
        for node in order:
            iv = todo.get(node)
            if iv is not None and iv.kind == "do":
                _, mean, sd = iv.distribution
                data[node] = rng.normal(mean, sd, ROWS)
                continue
            lin = scm.intercept[node] + (iv.shift if iv is not None else 0.0) + sum(
                scm.weights[(u, node)] * data[u] for u in scm.graph.predecessors(node))
            if node == scm.target:
                data[node] = (rng.random(ROWS) < 1.0 / (1.0 + np.exp(-lin))).astype(float)
            else:
                data[node] = lin + scm.noise_scale[node] * rng.normal(size=ROWS)
        X.append(np.column_stack([data[v] for v in scm.predictors]))
        y.append(data[scm.target])
        env.append(np.full(ROWS, label))
    return np.vstack(X), np.concatenate(y), np.concatenate(env)


def draw_binary(i, seed):
    g_scm, g_iv, g_data = generators(seed, "binary", i)
    scm = random_scm(P["binary"] + 1, DEGREE, rng=g_scm)
    ivs = random_environments(scm, ENVS, rng=g_iv, **MEDIUM)
    while True:  # a sample with both classes (practically always the first)
        X, y, env = sample_logistic(scm, ivs, g_data)
        if 0 < y.sum() < len(y):
            return scm, ivs, X, y, env


def draw_hidden(i, seed, rows):
    """Linear SCM + hidden H -> (Y, one predictor); environment k >= 1 scales the noise sd
    of its share of the predictors (a random partition), never of Y or H."""
    g_scm, g_iv, g_data = generators(seed, "hidden", i)
    base = random_scm(P["hidden"] + 1, DEGREE, rng=g_scm)
    parents = sorted(base.parents())
    others = sorted(set(base.predictors) - set(parents))
    confounded = str(g_scm.choice(parents if g_scm.random() < 0.5 or not others else others))
    graph = nx.DiGraph(base.graph)
    for v in ("Y", confounded):
        graph.add_edge("H", v, weight=float(g_scm.uniform(0.5, 2.0) * g_scm.choice([-1, 1])))
    scm = SCM(graph, "Y", noise_scale={**base.noise_scale, "H": 1.0},
              intercept={**base.intercept, "H": 0.0})
    groups = np.array_split(g_iv.permutation(list(base.predictors)), ENVS - 1)
    ivs = {0: []} | {k + 1: [Intervention("noise", str(v), scale=float(g_iv.uniform(1.5, 3.0)))
                             for v in grp] for k, grp in enumerate(groups)}
    X, y, env = scm.sample_environments(dict.fromkeys(ivs, rows), ivs, rng=g_data)
    beta = np.array([base.weights.get((v, "Y"), 0.0) for v in base.predictors])
    return base, (X[list(base.predictors)].to_numpy(), y, env), beta, confounded in parents


def candidate_oracle(scm, ivs, candidates):
    """Intersection of the truly invariant subsets of the candidate columns."""
    names = [scm.predictors[j] for j in candidates]
    inv = [set(c) for r in range(len(names) + 1) for c in itertools.combinations(names, r)
           if scm.is_invariant(c, ivs)]
    return frozenset(scm.feature_indices(set.intersection(*inv))) if inv else frozenset()


# --------------------------------------------------------------------------- per family
def record(rec, est, parents, seconds, **extra):
    est = frozenset(est)
    extra.update(miss=not est <= parents, frac=len(est & parents) / len(parents),
                 exact=est == parents, sec=seconds)
    for k, v in extra.items():
        rec.setdefault(k, []).append(v)


def timed(f, *a, **kw):
    t0 = time.perf_counter()
    out = f(*a, **kw)
    return out, time.perf_counter() - t0


def run_family(family, args):
    """All methods of one family on args.reps problems: {method: {quantity: list}}."""
    recs = {m: {} for m in METHODS[family]}
    forest = RandomForestRegressor(n_estimators=args.trees, min_samples_leaf=5, n_jobs=1)
    for i in tqdm(range(args.reps), desc=family, disable=args.quiet, leave=False):
        if family == "hidden":
            scm, data, beta, conf_parent = draw_hidden(i, args.seed, ROWS)
            big = draw_hidden(i, args.seed, BIG_ROWS)[1]
        else:
            scm, ivs, X, y, env = (draw_binary(i, args.seed) if family == "binary"
                                   else draw_linear(family, i, args.seed))
        parents = frozenset(scm.feature_indices(scm.parents()))
        if family in ("binary", "nonlinear"):
            orc = frozenset(scm.feature_indices(scm.oracle_icp(ivs)))
            oracle = {"oracle_frac": len(orc) / len(parents), "oracle_exact": orc == parents}
        for m in METHODS[family]:
            if family == "preselection":
                res, sec = timed(icp_rl.icp, X, y, env, alpha=ALPHA, preselection=m,
                                 max_preselected=8, progress=False)
                cand = range(X.shape[1]) if res.preselected is None else res.preselected
                kept, orc = parents <= set(cand), candidate_oracle(scm, ivs, cand)
                record(recs[m], res.causal_set, parents, sec, kept=kept,
                       miss_kept=not res.causal_set <= parents if kept else np.nan,
                       oracle_frac=len(orc & parents) / len(parents),
                       oracle_exact=orc == parents)
            elif family in ("binary", "nonlinear"):
                f, kw = ((icp_rl.icp, {}) if family == "binary"
                         else (icp_rl.nonlinear_icp, {"regressor": forest}))
                res, sec = timed(f, X, y, env, alpha=ALPHA, test=m, progress=False, **kw)
                record(recs[m], res.causal_set, parents, sec, rejected=res.model_rejected,
                       **oracle)
            elif m == "icp (reference)":
                res, sec = timed(icp_rl.icp, *data, alpha=HIDDEN_ALPHA, progress=False)
                record(recs[m], res.causal_set, parents, sec, conf_parent=conf_parent)
            else:
                res, sec = timed(icp_rl.hidden_icp, *(big if m == BIG else data),
                                 alpha=HIDDEN_ALPHA)
                cover = (res.conf_int[:, 0] <= beta) & (beta <= res.conf_int[:, 1])
                par = np.isin(np.arange(len(beta)), sorted(parents))
                record(recs[m], res.causal_set, parents, sec, conf_parent=conf_parent,
                       cov_par_k=cover[par].sum(), cov_par_n=par.sum(),
                       cov_non_k=cover[~par].sum(), cov_non_n=(~par).sum(),
                       cover_all=cover.all(), inc_non_k=len(res.causal_set - parents))
    return recs


def clopper_pearson(k, n, level=0.95):
    a = (1 - level) / 2
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a, k + 1, n - k))
    return lo, hi


def summarise(rec, alpha):
    miss = np.array(rec.pop("miss"), dtype=bool)
    k, n = int(miss.sum()), len(miss)
    out = {"reps": n, "alpha": alpha, "fwer": k / n, "fwer_ci": clopper_pearson(k, n),
           "mean_seconds": float(np.mean(rec.pop("sec")))}
    out["violation"] = bool(out["fwer_ci"][0] > alpha)
    if "conf_parent" in rec:  # FWER split by whether H confounds a parent
        cp = np.array(rec.pop("conf_parent"), dtype=bool)
        out["fwer_h_parent"] = float(miss[cp].mean()) if cp.any() else float("nan")
        out["fwer_h_other"] = float(miss[~cp].mean()) if (~cp).any() else float("nan")
    for key, den in (("cov_par", "cov_par_n"), ("cov_non", "cov_non_n"),
                     ("inc_non", "cov_non_n")):  # pooled over the variables, with a CI
        if f"{key}_k" in rec:
            k, n = int(np.sum(rec.pop(f"{key}_k"))), int(np.sum(rec[den]))
            out[key], out[f"{key}_ci"] = k / max(n, 1), clopper_pearson(k, n)
            out[den] = n / len(miss)  # mean count per problem
    for key, v in rec.items():
        if not key.endswith("_n"):
            v = np.asarray(v, dtype=float)
            out[key] = float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
    return out


# --------------------------------------------------------------------------- reporting
def pct(x):
    return "–" if x is None or not np.isfinite(x) else f"{100 * x:.1f}%"


def pci(r, key):
    lo, hi = r[f"{key}_ci"]
    return f"{pct(r[key])} [{pct(lo)}, {pct(hi)}]"


def fmt_s(s):
    return f"{s * 1e3:.1f} ms" if s < 1 else f"{s:.2f} s"


def table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(str(c) for c in r) + " |" for r in rows])


def tables(results):
    rows = [[fam, m, r["reps"], r["alpha"], pci(r, "fwer"),
             "**YES**" if r["violation"] else "no", pct(r["frac"]), pct(r["exact"]),
             pct(r.get("oracle_frac")), pct(r.get("oracle_exact")), pct(r.get("rejected")),
             fmt_s(r["mean_seconds"])] for fam, ms in results.items() for m, r in ms.items()]
    out = [table(["family", "method", "problems", "alpha", "FWER [95% CI]",
                  "violation (CI > alpha)", "parents found", "exact recovery",
                  "oracle: parents found", "oracle: exact", "model rejected", "time / call"],
                 rows), "", "*Model rejected*: no set accepted (the estimate is then empty)."]
    if "preselection" in results:
        rows = [[m, pct(r["kept"]), pct(r["miss_kept"]), pct(r["fwer"])]
                for m, r in results["preselection"].items()]
        out += ["", "Preselection: how often every parent survives it, and the FWER on those "
                "problems alone (the oracle above is that of the preselected candidates).", "",
                table(["preselection", "all parents kept", "FWER given all kept",
                       "FWER (all)"], rows)]
    if "hidden" in results:
        rows = [[m, pct(r["fwer_h_parent"]), pct(r["fwer_h_other"])]
                + ([pci(r, "cov_par"), pci(r, "cov_non"), pct(r["cover_all"]),
                    pci(r, "inc_non")] if "cov_par" in r else ["–"] * 4)
                for m, r in results["hidden"].items()]
        out += ["", f"Hidden confounding (alpha = {HIDDEN_ALPHA}): FWER when H confounds a "
                "parent / a non-parent; per-variable coverage of the intervals (pooled; the "
                "CIs treat variables as independent) of the true coefficient (parents) and of "
                "0 (non-parents), of all p at once; non-parents' inclusion rate.", "",
                table(["method", "FWER, H -> parent", "FWER, H -> non-parent",
                       "coverage: parents", "coverage: non-parents", "all p covered",
                       "non-parent included"], rows)]
    return out


def reading(results):
    """One paragraph per family, from the numbers."""
    def verdict(fam):
        rs = results[fam]
        bad = [m for m, r in rs.items() if r["violation"]]
        worst = max(rs, key=lambda m: rs[m]["fwer"])
        return (f"alpha exceeded by {', '.join(bad)}" if bad else "no violation of alpha") \
            + f"; largest FWER {pci(rs[worst], 'fwer')} ({worst})"

    def each(fam, key):
        return ", ".join(f"{pct(r[key])} ({m})" for m, r in results[fam].items())

    def ratio(fam, m1, m2):
        return results[fam][m1]["mean_seconds"] / results[fam][m2]["mean_seconds"]

    out = []
    if "preselection" in results:
        out.append(
            f"**Preselection**: {verdict('preselection')}. The guarantee needs all parents "
            f"among the candidates: kept in {each('preselection', 'kept')} of the problems; "
            "a dropped parent can be stood in for by its ancestors or by children of Y, so "
            "the bound is alpha + P(a parent is dropped) (FWER where all were kept: "
            f"{each('preselection', 'miss_kept')}). Power is low through identifiability "
            "(the invariance oracle on the same candidates is exact in only "
            f"{each('preselection', 'oracle_exact')}) and the finite-sample tests. The three "
            f"perform alike; stability takes {ratio('preselection', 'stability', 'lasso'):.0f}x"
            " the lasso's time (20 half-samples).")
    if "binary" in results:
        out.append(
            f"**Binary targets**: {verdict('binary')}. The tests (Welch t-test, or R's "
            "bootstrap, of the mean logistic residuals of each environment against the rest) "
            "are asymptotic but keep the level with room to spare. Exact recovery "
            f"({each('binary', 'exact')}) is far below the oracle's "
            f"{pct(results['binary']['approximate']['oracle_exact'])}: a 0/1 response carries "
            "little information, and a wrong set with balanced mean residuals is not "
            "rejected. The bootstrap (all 64 sets, p = 6) gives nearly the same estimates in "
            f"{ratio('binary', 'bootstrap', 'approximate'):.0f}x the time.")
    if "hidden" in results:
        h = results["hidden"]
        hi, big, ref = h["hidden_icp"], h[BIG], h["icp (reference)"]
        low = hi["cov_par_ci"][1] < 1 - HIDDEN_ALPHA
        out.append(
            f"**Hidden confounding**: hiddenICP's FWER is {pci(hi, 'fwer')} at alpha = "
            f"{HIDDEN_ALPHA} ({pci(big, 'fwer')} at {BIG_ROWS} rows)"
            + (", a violation, but not of its guarantee" if hi["violation"] else "")
            + ": p-values are Bonferroni-corrected over the environment comparisons, not over "
            f"the variables, so only the per-variable rate is controlled ({pci(hi, 'inc_non')}"
            f" of non-parents included); with {hi['cov_non_n']:.1f} non-parents on average "
            "the family-wise rate is a few times alpha. The intervals cover 0 for non-parents "
            f"in {pci(hi, 'cov_non')}, the true coefficient of a parent in "
            f"{pci(hi, 'cov_par')} at {ROWS} rows"
            + (" (below 90%: beta is a ratio of differences of second moments between "
               "environments, whose normal approximation is poor in finite samples)"
               if low else "") + f" and {pci(big, 'cov_par')} at {BIG_ROWS} rows. Plain ICP "
            f"has FWER {pci(ref, 'fwer')}" + (" (a violation)" if ref["violation"] else "")
            + ": the noise interventions change the confounding bias between environments, so "
            "sets with a confounded variable are rejected and ICP returns smaller sets "
            f"(parents found {pct(ref['frac'])} vs {pct(hi['frac'])}).")
    if "nonlinear" in results:
        nl = results["nonlinear"]
        out.append(
            f"**Nonlinear ICP**: {verdict('nonlinear')}: conservative here. The model is "
            f"rarely rejected ({each('nonlinear', 'rejected')}), consistent with the true "
            "parent set being accepted almost always; the loss against the oracle (exact recovery "
            f"{each('nonlinear', 'exact')} vs {pct(nl['ks']['oracle_exact'])}) comes from "
            "wrong sets (subsets of the parents, the empty set) that the tests fail to "
            "reject: out-of-fold forest residuals on 900 rows are noisy, more so with the "
            "small forest used for run time. The level is only asymptotic: interventions that "
            "push a parent into sparsely sampled regions would make the forest's bias differ "
            "between environments, which these moderate shifts hardly probe. "
            "target_prediction is the weakest (its F-test sees only the 20% held out) but "
            f"{ratio('nonlinear', 'ks', 'target_prediction'):.1f}x faster than ks.")
    return out

def plot(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    items = [(f, m, r) for f, ms in results.items() for m, r in ms.items()]
    x, w = np.arange(len(items)), 0.38
    colors = [f"C{FAMILIES.index(fam)}" for fam, *_ in items]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 4.8))
    for j, (*_, r) in enumerate(items):
        lo, hi = r["fwer_ci"]
        a1.errorbar(x[j], r["fwer"], yerr=[[r["fwer"] - lo], [hi - r["fwer"]]], fmt="o",
                    color=colors[j], capsize=4)
        a1.hlines(r["alpha"], x[j] - 0.4, x[j] + 0.4, color="red", ls="--", lw=1)
    a1.set_ylabel("FWER (95% Clopper-Pearson CI)")
    a1.set_title("False inclusions (red dashes: alpha)")
    a2.bar(x - w / 2, [r["frac"] for *_, r in items], w, color=colors, label="parents found")
    a2.bar(x + w / 2, [r["exact"] for *_, r in items], w, color=colors, alpha=0.45,
           hatch="//", label="exact recovery")
    a2.plot(x + w / 2, [r.get("oracle_exact", np.nan) for *_, r in items], "k_", ms=14,
            mew=2, label="oracle: exact recovery")
    a2.set_ylim(0, 1.02)
    a2.set_title("Power")
    a2.legend(fontsize=8)
    for ax in (a1, a2):
        ax.set_xticks(x, [f"{f}\n{m}" for f, m, _ in items], rotation=60, ha="right",
                      fontsize=7)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"icp_rl extra ICP methods, {items[0][2]['reps']} random SCMs per method")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -------------------------------------------------------------------------------- main
def render(meta, results):
    viol = [(f, m) for f, ms in results.items() for m, r in ms.items() if r["violation"]]
    md = ["## ICP statistics, extra methods: preselection, binary, hidden, nonlinear"
          + (" (quick)" if meta["quick"] else ""), "",
          f"Command: `{meta['command']}`; total run time {meta['seconds'] / 60:.1f} min ("
          + ", ".join(f"{f} {s:.0f} s" for f, s in meta["family_seconds"].items()) + ").",
          "", meta["machine"], "",
          f"{meta['reps']} random problems per family, master seed {meta['seed']}, "
          f"nonlinear forest of {meta['trees']} trees.", "",
          *(re.sub(r"\n\s*(?!\* )", " ", par) + "\n" for par in __doc__.split("\n\n")[1:4]),
          f"**Violations of alpha: {len(viol)}**"
          + (" (" + ", ".join(f"{f} / {m}" for f, m in viol) + ")" if viol else "") + ".",
          "", *tables(results), "", "### Reading", ""]
    md += [p + "\n" for p in reading(results)]
    if meta["write"]:
        md.append(f"![icp_statistics_extra]({os.path.relpath(FIG, ROOT / 'benchmarks')})")
    return "\n".join(md)


def main(argv=None):
    args = parse_args(argv)
    if args.from_json:
        saved = json.loads(Path(args.from_json).read_text())
        meta, results = saved["meta"], saved["results"]
        meta["write"] = args.write
    else:
        t_start, results, fam_sec = time.perf_counter(), {}, {}
        for fam in args.families:
            t0 = time.perf_counter()
            alpha = HIDDEN_ALPHA if fam == "hidden" else ALPHA
            results[fam] = {m: summarise(r, alpha) for m, r in run_family(fam, args).items()}
            fam_sec[fam] = time.perf_counter() - t0
        exe = os.path.relpath(sys.executable, ROOT)
        meta = {"command": shlex.join([sys.executable if exe.startswith("..") else exe,
                                       "benchmarks/icp_statistics_extra.py"] + sys.argv[1:]),
                "seconds": time.perf_counter() - t_start, "family_seconds": fam_sec,
                "machine": machine_line(), "seed": args.seed, "reps": args.reps,
                "trees": args.trees, "quick": args.quick, "write": args.write}
    text = render(meta, results)
    print(text)
    if meta["write"]:
        plot(results, FIG)
        write_section("icp_statistics_extra", text)
        print(f"[icp_statistics_extra] wrote benchmarks/RESULTS.md, {os.path.relpath(FIG, ROOT)}",
              file=sys.stderr)
    if args.json and not args.from_json:
        Path(args.json).write_text(json.dumps({"meta": meta, "results": results}, indent=1))
        print(f"[icp_statistics_extra] wrote {args.json}", file=sys.stderr)


if __name__ == "__main__":
    main()
