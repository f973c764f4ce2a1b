"""ICP's estimate next to its true discovery bound and the e-Closure FDR procedure.

After Li & Goeman, "On the error control of invariant causal prediction" (arXiv:2401.03834),
as implemented in `icp_rl.causal.error_control`. Per design, `--reps` problems are drawn;
on each, exhaustive ICP (`icp_rl.icp`, alpha = `--alpha`, the approximate test) gives the
set p-values, and from them

* ICP: its estimate S_hat (the intersection of the accepted sets);
* TD bound: `true_discovery_bound` of the full predictor set, a 1 - alpha lower bound on the
  number of causal predictors among all p, simultaneous over all queries;
* FDR (step) / FDR (power): `fdr_discoveries` at FDR level alpha with the step calibrator
  (1/alpha up to alpha/2, 1/(2 alpha) up to 1.5 alpha) and with kappa p^(kappa - 1),
  kappa = 1/2.

Against the truth S* (the parents of the target): ICP's FWER P(S_hat not inside S*); the
bound's violation rate P(bound(R) > |R & S*| for some query R), which happens exactly when
bound(complement of S*) >= 1 (then no accepted set lies inside S*, and conversely), so one
query decides it; the FDR, mean |R - S*| / max(|R|, 1). Rates are given with their standard
errors sqrt(r (1 - r) / reps) (FDR: sd / sqrt(reps)).

Designs:

* "Li-Goeman": the simulation of the authors' public code (github.com/Jinzhou-Li/
  ICPsimultaneousBounds, Simulations/Simu.R): 10 variables in causal order, the target the
  6th (so 9 predictors), a lower-triangular weight matrix with entries U(1, 2) of which 80%
  are kept, noise variances U(0.5, 1.5); 5 environments of 100 rows, environment 0
  observational, each other one shifts 3 random non-target variables by N(10, 5^2) (mean
  shifts of the mechanism); 500 replicates in the paper.
* "LG, weak shifts": the same with shifts N(1, 0.5^2), where ICP finds less.
* "random SCM": `random_scm(p + 1, 2.0)` (target "Y"), 3 environments of 300 rows
  (`random_environments`: environment 0 observational, the others shift or do interventions
  on 1..p/2 random predictors), p = 6.
* "random SCM, noise": the same with 4 environments of 200 rows and only noise-scale
  (soft) interventions, p = 6.

    .venv/bin/python benchmarks/error_control.py            # 500 problems per design
    .venv/bin/python benchmarks/error_control.py --quick    # 200 per design, about a minute

It prints a markdown table (nothing is written).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import machine_line, write_section  # noqa: E402

import icp_rl  # noqa: E402
from icp_rl.causal.error_control import fdr_discoveries, true_discovery_bound  # noqa: E402
from icp_rl.causal.scm import SCM, Intervention, random_environments, random_scm  # noqa: E402

DESIGNS = ("Li-Goeman", "LG, weak shifts", "random SCM", "random SCM, noise")


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="200 problems per design")
    ap.add_argument("--reps", type=int, default=None, help="problems per design (default 500)")
    ap.add_argument("--alpha", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-write", dest="write", action="store_false",
                    help="do not write the error_control section of benchmarks/RESULTS.md")
    args = ap.parse_args(argv)
    args.reps = args.reps or (200 if args.quick else 500)
    return args


def li_goeman_problem(gen, shift_mean=10.0, shift_sd=5.0, p=10, target=5, n=100, k=3,
                      keep=0.8):
    """One draw of the authors' design; returns (X, y, env, causal set as column indices)."""
    names = [f"V{i + 1}" for i in range(p)]
    pairs = [(j, i) for i in range(p) for j in range(i)]  # edge V_j -> V_i, j < i
    drop = gen.choice(len(pairs), size=int(np.floor((1 - keep) * len(pairs))), replace=False)
    weights = {(names[j], names[i]): float(gen.uniform(1, 2))
               for t, (j, i) in enumerate(pairs) if t not in set(drop.tolist())}
    sd = {v: float(np.sqrt(gen.uniform(0.5, 1.5))) for v in names}
    scm = SCM.from_weights(weights, target=names[target], variables=names, noise_scale=sd)
    others = [v for v in names if v != names[target]]
    envs = {0: []}
    for e in range(1, 5):
        chosen = gen.choice(others, size=k, replace=False)
        envs[e] = [Intervention("shift", str(v), shift=float(gen.normal(shift_mean, shift_sd)))
                   for v in chosen]
    X, y, env = scm.sample_environments(dict.fromkeys(envs, n), envs, rng=gen)
    return X.to_numpy(), y, env, frozenset(scm.feature_indices(scm.parents()))


def random_problem(gen, p=6, noise=False):
    scm = random_scm(p + 1, 2.0, rng=gen)
    if noise:
        ivs = random_environments(scm, 4, rng=gen, kinds=("noise",))
        rows = 200
    else:
        ivs = random_environments(scm, 3, rng=gen, kinds=("shift", "do"),
                                  shift_range=(1.0, 2.0))
        rows = 300
    X, y, env = scm.sample_environments(dict.fromkeys(ivs, rows), ivs, rng=gen)
    return X.to_numpy(), y, env, frozenset(scm.feature_indices(scm.parents()))


def draw(design, gen):
    if design == "Li-Goeman":
        return li_goeman_problem(gen)
    if design == "LG, weak shifts":
        return li_goeman_problem(gen, shift_mean=1.0, shift_sd=0.5)
    return random_problem(gen, noise=design == "random SCM, noise")


def one_problem(design, gen, alpha):
    X, y, env, truth = draw(design, gen)
    res = icp_rl.icp(X, y, env, alpha=alpha, progress=False)
    p = X.shape[1]
    sets = res.set_pvalues
    icp_set = frozenset(res.causal_set)
    outside = [j for j in range(p) if j not in truth]
    step = fdr_discoveries(sets, p, alpha, gof=res.gof)
    power = fdr_discoveries(sets, p, alpha, calibrator="power", gof=res.gof)
    fdp = {k: len(r - truth) / max(len(r), 1) for k, r in (("step", step), ("power", power))}
    return {"truth": len(truth), "icp": len(icp_set), "icp_err": not icp_set <= truth,
            "td": true_discovery_bound(sets, p, alpha, gof=res.gof),
            "violated": true_discovery_bound(sets, p, alpha, outside, gof=res.gof) >= 1,
            "step": len(step), "fdp_step": fdp["step"], "power": len(power),
            "fdp_power": fdp["power"], "rejected": res.model_rejected}


def rate(values):
    v = np.asarray(values, dtype=float)
    return f"{100 * v.mean():.1f} ± {100 * v.std(ddof=1) / np.sqrt(len(v)):.1f}%" \
        if len(v) > 1 else f"{100 * v.mean():.1f}%"


def run(args):
    header = ["design", "reps", "mean S*", "ICP disc.", "ICP FWER", "TD bound (all p)",
              "TD > ICP", "bound violation", "FDR step disc.", "FDR step", "FDR power disc.",
              "FDR power", "model rejected", "s"]
    rows = []
    for d, design in enumerate(DESIGNS):
        t0 = time.perf_counter()
        recs = [one_problem(design, np.random.default_rng([args.seed, d, i]), args.alpha)
                for i in range(args.reps)]
        col = {k: [r[k] for r in recs] for k in recs[0]}
        rows.append([design, args.reps, f"{np.mean(col['truth']):.2f}",
                     f"{np.mean(col['icp']):.2f}", rate(col["icp_err"]),
                     f"{np.mean(col['td']):.2f}",
                     rate([t > i for t, i in zip(col["td"], col["icp"])]),
                     rate(col["violated"]), f"{np.mean(col['step']):.2f}",
                     rate(col["fdp_step"]), f"{np.mean(col['power']):.2f}",
                     rate(col["fdp_power"]), rate(col["rejected"]),
                     f"{time.perf_counter() - t0:.0f}"])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    return "\n".join(lines)


def main(argv=None):
    args = parse_args(argv)
    getattr(icp_rl.causal, "load_compiled_kernels", lambda: None)()  # compiled engine if any
    table = run(args)
    command = "python benchmarks/error_control.py " + " ".join(sys.argv[1:] if argv is None
                                                               else argv)
    text = "\n".join([
        "## ICP error control: simultaneous true discovery bounds and FDR "
        "(benchmarks/error_control.py)", "",
        f"`{command.strip()}`. {machine_line()} alpha = {args.alpha}, {args.reps} problems "
        f"per design, seed {args.seed}. Columns: mean size of the true causal set, ICP's "
        "mean discoveries and FWER, the mean simultaneous true discovery bound for the whole "
        "predictor set, how often it exceeds ICP's discoveries, how often the bound for the "
        "non-causal variables is >= 1 (a violation), and the e-Closure FDR procedure's mean "
        "discoveries and FDR with the step and power calibrators (rates ± one standard "
        "error).", "", table])
    print(text)
    if args.write:
        write_section("error_control", text)


if __name__ == "__main__":
    main()
