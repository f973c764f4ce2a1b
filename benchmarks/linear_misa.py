"""The paper's linear experiment (Section 6.1.1), reproduced at full size.

Three training environments of the linear block MDP x1' = x1 + e1, x2' = x1 + e2,
x3' = x3 + e3, r = x2 (soft interventions on the noise of x1 and x3); linear MISA selects
the causal state; least-squares reward, dynamics and LSTD value models are fitted on phi(x)
and on all of x; their errors are measured in test environments with x3 := v, v up to
10,000 (the training range of |x3| is about 10), over 20 seeds.

    .venv/bin/python benchmarks/linear_misa.py            # full run, updates RESULTS.md
    .venv/bin/python benchmarks/linear_misa.py --quick    # 3 seeds, prints only
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _results import ROOT, machine_line, write_section  # noqa: E402

from icp_rl.experiments.linear_misa import (  # noqa: E402
    LinearExperimentConfig,
    format_report,
    run_linear_experiment,
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 seeds, smaller buffers")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--steps", type=int, default=3000, help="transitions per training env")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--json", help="save per-seed results as JSON")
    ap.add_argument("--no-results", action="store_true", help="do not update RESULTS.md")
    args = ap.parse_args(argv)
    if args.quick:
        config = LinearExperimentConfig(n_seeds=3, steps_per_environment=1000,
                                        test_steps=500, seed=args.seed)
    else:
        config = LinearExperimentConfig(n_seeds=args.seeds, steps_per_environment=args.steps,
                                        seed=args.seed)
    start = time.perf_counter()
    result = run_linear_experiment(config, progress=not args.quiet)
    seconds = time.perf_counter() - start
    figure = ROOT / "benchmarks" / "figures" / "linear_misa.png"
    figure.parent.mkdir(parents=True, exist_ok=True)
    write_results = not (args.quick or args.no_results)
    if write_results:
        result.plot(str(figure))
    if args.json:
        result.save(args.json)
    command = shlex.join(["python", "benchmarks/linear_misa.py"] + sys.argv[1:])
    text = "\n".join([
        "## Linear MISA: the paper's linear experiment", "",
        f"Command: `{command}`. {machine_line()}", "",
        format_report(result, "figures/linear_misa.png" if write_results else None, seconds),
        "",
        "Reading: the models on phi(x) = {x1, x2} keep their training error in every test "
        "environment, because they do not read x3; the models on all of x carry a small "
        "least-squares weight on x3 (pure estimation noise, x3 is irrelevant), and the error "
        "grows with v^2 once v leaves the training range. The Bellman error includes the "
        "irreducible noise of the TD target on both (the level of the phi(x) column).",
    ])
    print(text)
    if write_results:
        write_section("linear_misa", text)
        print("updated benchmarks/RESULTS.md", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
