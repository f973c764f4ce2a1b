"""ICP speed benchmark: `icp_rl.icp` against Python's `causalicp` 0.1.1, on the same data.

Measurements, one run:

1. compare: p = 12 predictors, 3 environments x 1000 rows, all 4096 sets. icp_rl best of
   `--repeats`, causalicp once; time ratio; are the accepted sets and estimates identical?
2. big:     p = 20, all 1,048,576 sets, 5 environments, 200,000 rows. icp_rl wall time and
   peak RSS of a child process that runs only that call (target: < 10 s, < 1 GiB).
   causalicp is skipped here: at its per-set speed it would need hours.
2b. engine: p = 16 and 20 on the numpy engine and the compiled kernels, each next to the
   floor (one batched Cholesky of 2^p 10x10 matrices) in the same run.
2c. huge:  p = 24, all 16.8 million sets, in a child process (target < 60 s), next to the
   floor (batched Cholesky in slices of 2^20).
3. scaling: p = 8, 3 environments, n = 1e4 .. 1e6 rows. icp_rl time next to one BLAS
   pass `Z.T @ Z` over the same data (Z = [X, y]); fitted seconds-per-row slopes compared.

Usage (causalicp lives only in the separate benchmark virtualenv, never in the project):

    python3 -m venv .venv-bench
    .venv-bench/bin/pip install numpy scipy pandas networkx scikit-learn tqdm causalicp==0.1.1
    .venv-bench/bin/pip install -e . --no-deps
    .venv-bench/bin/python benchmarks/icp_speed.py            # full run, writes RESULTS.md
    .venv-bench/bin/python benchmarks/icp_speed.py --quick    # < 1 min, prints only
    .venv/bin/python benchmarks/icp_speed.py --no-causalicp   # project venv, icp_rl only
    .venv-bench/bin/python benchmarks/icp_speed.py --r        # + R's ICP, where installed

The markdown goes to stdout and, with `--out` (default benchmarks/RESULTS.md for a full
run, nothing for `--quick`), replaces the block between the icp_speed markers there.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _causalicp_runner import causalicp_set_pvalue, make_problem, run_causalicp
from _r_runner import r_available, run_r_icp  # noqa: E402
from _results import write_section  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
FULL = dict(compare=(12, 3, 1000), big=(20, 5, 200_000), engine=((16, 20), 5, 200_000),
            huge=(24, 5, 200_000),
            scaling=(8, 3, (10_000, 30_000, 100_000, 300_000, 1_000_000)),
            wide=(200, 3, 10_000, 10))
QUICK = dict(compare=(10, 3, 500), big=(14, 5, 50_000), engine=((12, 16), 5, 50_000),
             huge=(18, 5, 50_000),
             scaling=(8, 3, (10_000, 30_000, 100_000, 300_000)),
             wide=(100, 3, 3_000, 10))


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes, under a minute")
    ap.add_argument("--no-causalicp", action="store_true", help="skip the causalicp runs")
    ap.add_argument("--no-icp-rl", action="store_true", help="skip icp_rl (debugging)")
    ap.add_argument("--r", action="store_true",
                    help="also time R's InvariantCausalPrediction where Rscript and the "
                         "package are installed (optional; not a project dependency)")
    ap.add_argument("--only", choices=("compare", "big", "engine", "huge", "scaling", "wide"),
                    action="append",
                    help="run only these measurements (repeatable)")
    ap.add_argument("--out", default=None,
                    help="markdown file to update (default: benchmarks/RESULTS.md for a full "
                         "run, none for --quick); '-' to write nothing")
    ap.add_argument("--alpha", type=float, default=0.05)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3, help="icp_rl timings are best of this")
    ap.add_argument("--child", nargs=4, type=float, metavar=("P", "K", "N", "SEED"),
                    help=argparse.SUPPRESS)  # internal: one icp call, JSON on stdout
    args = ap.parse_args(argv)
    if args.out is None:
        args.out = "-" if args.quick else str(ROOT / "benchmarks" / "RESULTS.md")
    return args


def import_icp_rl():
    try:
        import icp_rl
    except ImportError:  # not installed in this venv: use the checkout this file is in
        sys.path.insert(0, str(ROOT))
        import icp_rl
    return icp_rl


def best_of(fn, repeats):
    """(best wall seconds, last result) over `repeats` calls of fn()."""
    best, _, out = best_and_median(fn, repeats)
    return best, out


#: The p = 12 comparison times this many icp_rl calls (milliseconds each) and reports the
#: best and the median: three calls are at the mercy of one noisy moment on a shared VM.
COMPARE_CALLS = 25


def best_and_median(fn, calls):
    """(best, median wall seconds, last result) over `calls` calls of fn()."""
    times, out = [], None
    for _ in range(max(1, calls)):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times)), out


def fmt_set(s):
    return "{" + ", ".join(str(j) for j in sorted(s)) + "}"


def fmt_s(t):
    return "-" if t is None else (f"{t:.3f} s" if t >= 0.1 else f"{t * 1e3:.2f} ms")


def table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def machine_info():
    info = {"nproc": os.cpu_count(), "usable cores": len(os.sched_getaffinity(0))}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info["python"] = platform.python_version()
    info["numpy"] = np.__version__
    try:
        import scipy

        info["scipy"] = scipy.__version__
    except ImportError:
        pass
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        info["BLAS"] = f"{blas.get('name')} {blas.get('version', '')}".strip()
    except Exception:  # older numpy has no mode="dicts"
        pass
    threads = {k: os.environ[k] for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                           "MKL_NUM_THREADS") if k in os.environ}
    if threads:
        info["thread env"] = " ".join(f"{k}={v}" for k, v in threads.items())
    info["os"] = f"{os.uname().sysname} {os.uname().release} {os.uname().machine}"
    info["load average at start"] = " ".join(f"{v:.2f}" for v in os.getloadavg())
    return info


# --------------------------------------------------------------------------- 1. compare
def bench_compare(args, sizes):
    p, K, m = sizes
    prob = make_problem(p, K, m, args.seed)
    row = {"p": p, "envs": K, "rows": K * m, "sets": 2**p, "parents": fmt_set(prob.parents)}
    icp_res = cic = None
    if not args.no_icp_rl:
        icp = import_icp_rl().icp
        from icp_rl.causal import _kernels

        call = lambda: icp(prob.X, prob.y, prob.environments, alpha=args.alpha,  # noqa: E731
                           progress=False)
        calls = max(args.repeats, COMPARE_CALLS)
        disabled = _kernels._DISABLED
        _kernels._DISABLED = True
        row["numpy"], row["numpy_median"], icp_res = best_and_median(call, calls)
        _kernels._DISABLED = disabled
        row["icp_rl"] = row["numpy"]
        # a search this small uses the kernels once they are loaded
        if _kernels.load_compiled_kernels():
            call()
            row["icp_rl"], row["compiled_median"], res2 = best_and_median(call, calls)
            assert set(res2.accepted_sets) == set(icp_res.accepted_sets)
            row["compiled"] = row["icp_rl"]
    if not args.no_causalicp:
        cic = run_causalicp(prob.X, prob.y, prob.environments, args.alpha)
        row["causalicp"] = cic["seconds"]
    r_note = ("R's InvariantCausalPrediction: not installed here (optional: `Rscript` with "
              "the CRAN package; see benchmarks/_r_runner.py).")
    if args.r and r_available():
        r_res = run_r_icp(prob.X, prob.y, prob.environments, args.alpha)
        same = icp_res is not None and set(icp_res.accepted_sets) == set(r_res["accepted_sets"])
        r_note = (f"R's InvariantCausalPrediction {r_res['version']} (once, `system.time` of "
                  f"the ICP call, `selection = \"all\"`): {fmt_s(r_res['seconds'])}"
                  + (f", {r_res['seconds'] / row['icp_rl']:.0f}x icp_rl" if "icp_rl" in row
                     else "") + f"; identical accepted sets: {'yes' if same else 'no'} "
                  f"({len(r_res['accepted_sets'])} accepted by R; R 0.7-1 multiplies the "
                  "smallest p-value by K, not K - 1: benchmarks/_r_runner.py).")
    notes = []
    if icp_res is not None and cic is not None:
        ours, theirs = set(icp_res.accepted_sets), set(cic["accepted_sets"])
        row["identical"] = ours == theirs and frozenset(icp_res.causal_set) == cic["estimate"]
        for S in sorted(ours ^ theirs, key=lambda s: (len(s), sorted(s)))[:5]:
            pv = causalicp_set_pvalue(prob.X, prob.y, prob.environments, S, args.alpha)
            side = "icp_rl only" if S in ours else "causalicp only"
            notes.append(f"accepted by {side}: {fmt_set(S)} (causalicp p-value {pv:.4g})")
        if len(ours ^ theirs) > 5:
            notes.append(f"... {len(ours ^ theirs)} differing sets in all")
    est = icp_res.causal_set if icp_res is not None else cic["estimate"] if cic else None
    n_acc = len(icp_res.accepted_sets) if icp_res is not None else (
        len(cic["accepted_sets"]) if cic else None)
    def ratio(key):
        return (f"{row['causalicp'] / row[key]:.0f}x" if key in row and "causalicp" in row
                else "-")

    def timing(key):  # best / median
        return (f"{fmt_s(row.get(key))} / {fmt_s(row.get(key + '_median'))}" if key in row
                else "-")

    def ratios(key):
        return f"{ratio(key)} / {ratio(key + '_median')}" if key in row else "-"

    calls = max(args.repeats, COMPARE_CALLS)
    ident = {True: "yes", False: "**NO**"}.get(row.get("identical"), "-")
    md = [f"### icp_rl vs causalicp 0.1.1: p = {p}, {K} environments x {m} rows, "
          f"all {2**p} sets, alpha = {args.alpha}", "",
          table([f"icp_rl numpy engine (best / median of {calls} calls)", "speed-up",
                 f"icp_rl compiled, kernels loaded (best / median of {calls})", "speed-up",
                 "causalicp (once)", "accepted sets", "identical sets + estimate",
                 "estimate", "true parents"],
                [[timing("numpy"), ratios("numpy"), timing("compiled"), ratios("compiled"),
                  fmt_s(row.get("causalicp")), n_acc, ident,
                  "-" if est is None else fmt_set(est), row["parents"]]]),
          "", "A search this small loads numba's kernels only if they are loaded already "
          "(importing them costs about a second, once per process; "
          "`icp_rl.causal.load_compiled_kernels()`, or any search of 2^17 sets or more, "
          "loads them)."]
    if args.no_causalicp:
        md += ["", "causalicp not run (`--no-causalicp`)."]
    if args.r:
        md += ["", r_note]
    if notes:
        md += [""] + [f"- {n}" for n in notes]
    return "\n".join(md)


# ------------------------------------------------------------------------------- 2. big
def _peak_rss_kib() -> int:
    """This process's peak RSS (VmHWM of /proc/self/status: its own address space since
    exec; ``ru_maxrss`` would include the parent's RSS at the fork), else ru_maxrss."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def child(args):
    """Runs in a fresh interpreter: build the data, one icp call, report JSON."""
    p, K, n, seed = (int(v) for v in args.child)
    prob = make_problem(p, K, n // K, seed)
    icp = import_icp_rl().icp
    rss_before = _peak_rss_kib()
    t0 = time.perf_counter()
    res = icp(prob.X, prob.y, prob.environments, alpha=args.alpha, progress=False)
    seconds = time.perf_counter() - t0
    print(json.dumps({"seconds": seconds, "rss_before_kib": rss_before,
                      "peak_rss_kib": _peak_rss_kib(),
                      "n_accepted": len(res.accepted_sets),
                      "estimate": sorted(int(j) for j in res.causal_set),
                      "parents": sorted(prob.parents)}))


def run_child(args, p: int, K: int, n: int):
    """One icp call in a fresh interpreter: (its JSON report, peak RSS MiB, RSS before the
    call MiB, wall seconds of the child), or None if it failed."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(p), str(K), str(n),
           str(args.seed), "--alpha", str(args.alpha)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    out = proc.stdout.read()
    proc.stdout.close()
    _, status, _ = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        return None
    r = json.loads(out.strip().splitlines()[-1])
    return r, r["peak_rss_kib"] / 1024, r["rss_before_kib"] / 1024, time.perf_counter() - t0


def bench_big(args, sizes):
    p, K, n = sizes
    head = (f"### icp_rl alone: p = {p}, all {2**p:,} sets, {K} environments, "
            f"{n:,} rows in all")
    if args.no_icp_rl:
        return head + "\n\nskipped (`--no-icp-rl`)."
    got = run_child(args, p, K, n)
    if got is None:
        return head + "\n\nchild process failed."
    r, peak_mib, base_mib, wall = got
    ok_t, ok_m = r["seconds"] < 10, peak_mib < 1024
    return "\n".join([head, "", table(
        ["icp call", "peak RSS (child)", "RSS before call", "child wall (incl. start-up, "
         "data)", "accepted sets", "estimate", "true parents", "target < 10 s, < 1 GiB"],
        [[fmt_s(r["seconds"]), f"{peak_mib:.0f} MiB", f"{base_mib:.0f} MiB", fmt_s(wall),
          f"{r['n_accepted']:,}", fmt_set(r["estimate"]), fmt_set(r["parents"]),
          ("met" if ok_t and ok_m else "**MISSED**")
          + f" ({'ok' if ok_t else 'slow'}, {'ok' if ok_m else 'memory'})"]]), "",
        "Peak RSS is the high-water mark (`VmHWM`) of a child process that only builds the "
        "data and makes this one call (its own address space: `ru_maxrss` would include the "
        "parent's RSS at the fork); it includes the interpreter, numpy and the data. "
        "causalicp is not run here: it tests sets one by one in Python (about 2 ms per set "
        "at p = 12), so 2^20 sets would take hours."])


def bench_huge(args, sizes):
    """The largest exhaustive search of issue 13 (p = 24), with the floor in the same run:
    the batched Cholesky of 2^p 10x10 matrices, in slices of 2^20 (one stack of 2^24 would
    need 13 GB)."""
    p, K, n = sizes
    head = (f"### Largest exhaustive search: p = {p}, all {2**p:,} sets, {K} environments, "
            f"{n:,} rows in all")
    if args.no_icp_rl:
        return head + "\n\nskipped (`--no-icp-rl`)."
    got = run_child(args, p, K, n)
    if got is None:
        return head + "\n\nchild process failed."
    slice_p = min(p, 20)
    A = np.random.default_rng(0).normal(size=(2**slice_p, 10, 12))
    A = A @ A.transpose(0, 2, 1)
    t_slice, _ = best_of(lambda A=A: np.linalg.cholesky(A), args.repeats)
    del A
    floor = t_slice * 2 ** (p - slice_p)
    r, peak_mib, base_mib, wall = got
    ok = r["seconds"] < 60
    return "\n".join([head, "", table(
        ["icp call", "floor: batched Cholesky of 2^p 10x10", "/ floor", "peak RSS (child)",
         "RSS before call", "accepted sets", "estimate", "true parents", "target < 60 s"],
        [[fmt_s(r["seconds"]), fmt_s(floor), f"{r['seconds'] / floor:.1f}x",
          f"{peak_mib:.0f} MiB", f"{base_mib:.0f} MiB", f"{r['n_accepted']:,}",
          fmt_set(r["estimate"]), fmt_set(r["parents"]), "met" if ok else "**MISSED**"]]),
        "", f"The floor is {2 ** (p - slice_p)} x the best of {args.repeats} "
        f"`np.linalg.cholesky` calls on a (2^{slice_p}, 10, 10) stack (same run). The icp "
        "call runs in a child process, as above (compiled kernels when numba is installed; "
        f"child wall {fmt_s(wall)} with start-up and data)."])


# ------------------------------------------------------------------- 2b. engine paths
def blas_threads() -> str:
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return "?"
    return ", ".join(f"{d['internal_api']} {d['num_threads']}" for d in threadpool_info())


def bench_engine(args, sizes):
    """numpy engine vs compiled kernels vs the batched-Cholesky floor, same run."""
    ps, K, n = sizes
    icp_rl = import_icp_rl()
    from icp_rl.causal import _kernels

    rows = []
    for p in ps:
        prob = make_problem(p, K, n // K, args.seed)
        call = lambda prob=prob: icp_rl.icp(prob.X, prob.y, prob.environments,  # noqa: E731
                                            alpha=args.alpha, progress=False)
        A = np.random.default_rng(0).normal(size=(2**p, 10, 12))
        A = A @ A.transpose(0, 2, 1)
        t_floor, _ = best_of(lambda A=A: np.linalg.cholesky(A), args.repeats)
        _kernels._DISABLED = True
        t_np, res = best_of(call, args.repeats)
        _kernels._DISABLED = False
        t_kern = None
        if _kernels.load_compiled_kernels():  # p = 16 alone would not load them
            call()  # compile (cached on disk) outside the timing
            t_kern, res2 = best_of(call, args.repeats)
            assert set(res2.accepted_sets) == set(res.accepted_sets)
        rows.append([p, f"{2**p:,}", fmt_s(t_floor), fmt_s(t_np), f"{t_np / t_floor:.1f}x",
                     fmt_s(t_kern), "-" if t_kern is None else f"{t_kern / t_floor:.1f}x"])
    threads = "?"
    if _kernels.available():
        import numba

        threads = str(numba.get_num_threads())
    return "\n".join([
        f"### Engine paths: exhaustive search, {K} environments, {n:,} rows", "", table(
            ["p", "sets", f"floor: one batched Cholesky of 2^p 10x10 (best of "
             f"{args.repeats})", "numpy engine", "/ floor", "compiled kernels (numba)",
             "/ floor"], rows), "",
        "Same run, same data; the two paths give the same accepted sets (checked). BLAS "
        f"threads outside the search: {blas_threads()} (the search runs BLAS on one "
        f"thread); numba threads: {threads}. The floor is the figure issue 13 names: "
        "`np.linalg.cholesky` on a (2^p, 10, 10) stack."])


# --------------------------------------------------------------------------- 3. scaling
def bench_wide(args, sizes):
    """Many predictors: preselection to a few candidates, then the exhaustive search."""
    p, K, n, keep = sizes
    if args.no_icp_rl:
        return "### Many predictors\n\n(skipped: --no-icp-rl)"
    icp = import_icp_rl().icp
    prob = make_problem(p, K, n // K, args.seed)
    rows = []
    for method in ("lasso", "boosting", "stability"):
        best, result = np.inf, None
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            result = icp(prob.X, prob.y, prob.environments, alpha=args.alpha,
                         preselection=method, max_preselected=keep, progress=False)
            best = min(best, time.perf_counter() - t0)
        kept = set(result.preselected)
        rows.append([method, fmt_s(best), f"{len(kept)}",
                     f"{len(kept & set(prob.parents))}/{len(prob.parents)}",
                     fmt_set(result.causal_set), fmt_set(prob.parents),
                     "met" if best < 2.0 or method == "stability" else "MISSED"])
    head = [f"### Many predictors: p = {p}, {K} environments, {n:,} rows, preselection to "
            f"{keep}", ""]
    note = ["", "Target (lasso, the default choice): under 2 s. Stability runs the lasso walk "
            "on 20 half-samples of the rows, so it costs 20 passes over the data."]
    return "\n".join(head + [table(["method", f"icp_rl (best of {args.repeats})",
                                     "kept", "parents kept", "estimate", "true parents",
                                     "target < 2 s"], rows)] + note)


def bench_scaling(args, sizes):
    p, K, ns = sizes
    rows, t_icp, t_blas, n_real = [], [], [], []
    icp = None if args.no_icp_rl else import_icp_rl().icp
    for n in ns:
        prob = make_problem(p, K, n // K, args.seed)
        Z = np.column_stack([prob.X, prob.y])
        tb, _ = best_of(lambda Z=Z: Z.T @ Z, max(5, args.repeats))
        ti = None
        if icp is not None:
            ti, _ = best_of(lambda prob=prob: icp(prob.X, prob.y, prob.environments,
                                                   alpha=args.alpha, progress=False),
                            args.repeats)
            t_icp.append(ti)
        n_real.append(len(prob.y))
        t_blas.append(tb)
        rows.append([f"{len(prob.y):,}", fmt_s(ti), fmt_s(tb),
                     "-" if ti is None else f"{ti / tb:.1f}"])
    md = [f"### Time vs n: p = {p}, {K} environments, all {2**p} sets", "",
          table(["rows", f"icp_rl (best of {args.repeats})", "one `Z.T @ Z` pass",
                 "ratio"], rows)]
    if len(n_real) >= 2:
        b_blas = np.polyfit(n_real, t_blas, 1)[0]
        fit = f"Least-squares fit t = a + b n: `Z.T @ Z` b = {b_blas * 1e9:.2f} ns/row"
        if t_icp:
            a_icp, b_icp = np.polyfit(n_real, t_icp, 1)[::-1]
            fit += (f"; icp_rl b = {b_icp * 1e9:.2f} ns/row ({b_icp / b_blas:.1f}x the BLAS "
                    f"pass), a = {fmt_s(max(a_icp, 0.0))} fixed cost of the {2**p} sets")
        md += ["", fit + "."]
    return "\n".join(md)


# -------------------------------------------------------------------------------- main
def main(argv=None):
    args = parse_args(argv)
    if args.child:
        return child(args)
    sizes = QUICK if args.quick else FULL
    todo = args.only or ["compare", "big", "engine", "huge", "scaling", "wide"]
    exe = os.path.relpath(sys.executable)
    exe = sys.executable if exe.startswith("..") else exe
    command = shlex.join([exe, os.path.relpath(__file__)] + sys.argv[1:])
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    info = machine_info()
    parts = ["## ICP speed" + (" (quick sizes)" if args.quick else ""), "",
             f"Command: `{command}` ({stamp})", "",
             table(list(info), [list(info.values())])]
    benches = {"compare": bench_compare, "big": bench_big, "engine": bench_engine,
               "huge": bench_huge,
               "scaling": bench_scaling, "wide": bench_wide}
    for name in todo:
        t0 = time.perf_counter()
        print(f"[icp_speed] {name} ...", file=sys.stderr, flush=True)
        parts += ["", benches[name](args, sizes[name])]
        print(f"[icp_speed] {name} done in {time.perf_counter() - t0:.1f} s",
              file=sys.stderr, flush=True)
    text = "\n".join(parts)
    print(text)
    if args.out != "-":
        write_section("icp_speed", text, Path(args.out))
        print(f"[icp_speed] wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
