"""What the first compiled ICP search costs in a new environment, and every one after it.

numba compiles the engine's kernels on the first search of at least 2^17 sets and caches
their machine code; later processes load the cache. Each measurement below is a fresh
Python process running one exhaustive search (``icp_rl.icp`` on ``--p`` predictors, three
environments of ``--rows`` rows), timed inside the process from before ``import icp_rl``:

- ``cold``: an empty numba cache (``NUMBA_CACHE_DIR`` set to a new directory), as right
  after ``pip install``: the search compiles the kernels;
- ``warm``: the same cache directory again: the search loads the cached kernels;
- ``numpy``: the numpy engine (``ICP_RL_NO_NUMBA=1``), the same search without numba.

The three answers must agree (accepted sets and estimate), or the script exits non-zero.
Writes the "first_compile" section of benchmarks/RESULTS.md and a JSON record.

Usage: ``python benchmarks/first_compile.py [--p 17] [--rows 1000] [--repeats 2]``
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import ROOT, machine_line, write_section  # noqa: E402

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy as np
import icp_rl
t_import = time.perf_counter() - t0
p, rows = int(sys.argv[1]), int(sys.argv[2])
rng = np.random.default_rng(0)
env = np.repeat([0, 1, 2], rows)
X = rng.normal(size=(3 * rows, p)) + 0.5 * env[:, None] * (np.arange(p) % 2)
y = X[:, 0] - 0.5 * X[:, 1] + rng.normal(size=3 * rows)
t1 = time.perf_counter()
result = icp_rl.icp(X, y, env, alpha=0.05, progress=False)
t_search = time.perf_counter() - t1
from icp_rl.causal import _kernels
print(json.dumps({"import_s": t_import, "search_s": t_search,
                  "total_s": time.perf_counter() - t0, "compiled": _kernels.active(),
                  "n_accepted": len(result.accepted_sets),
                  "estimate": [int(i) for i in sorted(result.causal_set)]}))
"""


def run_child(p: int, rows: int, env: dict) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(p), str(rows)], env=env,
                         capture_output=True, text=True, check=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure(p: int, rows: int, repeats: int) -> dict:
    base = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "ICP_RL_NO_NUMBA")}
    base["OMP_NUM_THREADS"] = base.get("OMP_NUM_THREADS", "1")
    runs: dict[str, list[dict]] = {"cold": [], "warm": [], "numpy": []}
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
            env = dict(base, NUMBA_CACHE_DIR=cache)
            runs["cold"].append(run_child(p, rows, env))
            runs["warm"].append(run_child(p, rows, env))
        runs["numpy"].append(run_child(p, rows, dict(base, ICP_RL_NO_NUMBA="1")))
    answers = {(r["n_accepted"], tuple(r["estimate"])) for rs in runs.values() for r in rs}
    if len(answers) != 1:
        raise SystemExit(f"the engines disagree: {answers}")
    if not all(r["compiled"] for r in runs["cold"] + runs["warm"]):
        raise SystemExit("the cold and warm runs did not use the compiled kernels "
                         "(numba missing?)")
    return runs


def report(runs: dict, p: int, rows: int, command: str) -> str:
    def best(kind: str, key: str) -> float:
        return min(r[key] for r in runs[kind])

    cold, warm, numpy_ = (best(k, "search_s") for k in ("cold", "warm", "numpy"))
    lines = [
        "## First compiled search in a new environment (benchmarks/first_compile.py)",
        "",
        f"`{command}`. {machine_line()} One exhaustive search of 2^{p} = {2 ** p:,} sets "
        f"(3 environments x {rows:,} rows), each in a fresh process; best of "
        f"{len(runs['cold'])} (cold, warm and numpy alternate).",
        "",
        "| run | search (s) | whole process (s) |",
        "|---|---:|---:|",
    ]
    for kind, label in (("cold", "empty numba cache (first search after install)"),
                        ("warm", "cache filled (every later process)"),
                        ("numpy", "numpy engine (`ICP_RL_NO_NUMBA=1`)")):
        lines.append(f"| {label} | {best(kind, 'search_s'):.2f} | "
                     f"{best(kind, 'total_s'):.2f} |")
    lines += ["", f"Compiling costs {cold - warm:.1f} s once per environment (the cold search "
              f"is {cold / warm:.1f}x the warm one). With the cache, this search takes "
              f"{warm / numpy_:.2f}x the numpy engine's time (loading numba and the cached "
              f"kernels included). All runs gave the same accepted sets and estimate."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--p", type=int, default=17, help="predictors (2^p sets; >= 17 "
                        "loads the kernels)")
    parser.add_argument("--rows", type=int, default=1000, help="rows per environment")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--json", default=str(ROOT / "benchmarks" / "output" /
                                              "first_compile.json"))
    parser.add_argument("--no-write", action="store_true", help="do not touch RESULTS.md")
    args = parser.parse_args(argv)
    if args.p < 17:
        parser.error("--p must be >= 17: smaller searches do not load the kernels")
    runs = measure(args.p, args.rows, args.repeats)
    command = "python benchmarks/first_compile.py " + " ".join(map(shlex.quote, argv or
                                                                   sys.argv[1:]))
    text = report(runs, args.p, args.rows, command.strip())
    print(text)
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps({"p": args.p, "rows": args.rows, "runs": runs},
                                          indent=2))
    if not args.no_write:
        write_section("first_compile", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
