"""``make demo``: the paper's linear experiment at a small size, end to end.

Collects transitions in three training environments of the linear block MDP, selects the
causal state with linear MISA (``icp_rl.select_causal_state``), fits least-squares models
on phi(x) and on all of x, and measures their errors in test environments with x3 := v far
outside the training range. Prints the selected state and the error table and saves the
plot and a JSON record under ``--out`` (default ``demo_output/``).

``python -m icp_rl.demo --icp`` runs plain ICP on a built-in three-environment example
instead. ``--help`` lists the options.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ._argparse import OneLineErrorParser, UsageError, int_at_least
from .causal import icp_from_arrays


def example_data(n_per_environment: int = 500, seed: int = 0) -> tuple[pd.DataFrame,
                                                                      np.ndarray, np.ndarray]:
    """A small ICP dataset: Y has causes X1, X2; X3, X4 are effects; X5 is noise.

    Environments shift X1 and X4 and scale the noise of X2. Returns (X, y, environments).
    """
    rng = np.random.default_rng(seed)
    frames, ys, envs = [], [], []
    for e, (shift1, scale2, shift4) in enumerate([(0.0, 1.0, 0.0), (1.5, 1.0, 0.0),
                                                   (0.0, 2.5, -2.0)]):
        n = n_per_environment
        x1 = shift1 + rng.normal(size=n)
        x2 = 0.5 * x1 + scale2 * rng.normal(size=n)
        y = 1.0 * x1 - 0.8 * x2 + rng.normal(size=n)
        x3 = 0.7 * y + 0.5 * rng.normal(size=n)
        x4 = shift4 - 0.6 * y + 0.3 * x3 + 0.5 * rng.normal(size=n)
        x5 = rng.normal(size=n)
        frames.append(pd.DataFrame({"X1": x1, "X2": x2, "X3": x3, "X4": x4, "X5": x5}))
        ys.append(y)
        envs.append(np.full(n, ["observational", "shift X1", "noise X2, shift X4"][e]))
    return pd.concat(frames, ignore_index=True), np.concatenate(ys), np.concatenate(envs)


def run_icp_example(alpha: float, n: int, seed: int, json_path: str | None) -> int:
    X, y, env = example_data(n, seed)
    result = icp_from_arrays(X, y, env, alpha=alpha)
    print(result.summary())
    print("\ntrue causal parents of Y: X1, X2")
    if json_path:
        text = json.dumps(result.to_dict(), indent=2, allow_nan=False)
        with open(json_path, "w") as fh:
            fh.write(text)
        print(f"saved {json_path}")
    return 0


def run_linear_demo(out: str, seeds: int, quiet: bool) -> int:
    from .experiments.linear_misa import (
        LinearExperimentConfig,
        format_report,
        run_linear_experiment,
    )

    config = LinearExperimentConfig.demo()
    if seeds:
        config = LinearExperimentConfig(**{**config.__dict__, "n_seeds": seeds})
    start = time.perf_counter()
    result = run_linear_experiment(config, progress=not quiet)
    seconds = time.perf_counter() - start
    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    plot_path = outdir / "linear_misa.png"
    try:
        result.plot(str(plot_path))
    except ImportError as exc:
        print(f"(no plot: {exc})")
        plot_path = None
    result.save(str(outdir / "linear_misa.json"))
    print("Linear MISA on the paper's linear block MDP (x1' = x1 + e1, x2' = x1 + e2, "
          "x3' = x3 + e3, r = x2)")
    print(format_report(result, seconds=seconds))
    print(f"\nsaved {outdir / 'linear_misa.json'}" + (f" and {plot_path}" if plot_path else ""))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = OneLineErrorParser(
        prog="python -m icp_rl.demo",
        description="icp_rl demo: the paper's linear MISA experiment at a small size.",
        epilog="Example: python -m icp_rl.demo --seeds 3 --out /tmp/demo")
    parser.add_argument("--out", help="folder for the plot and JSON (default demo_output)")
    parser.add_argument("--seeds", type=int_at_least(1), help="seeds (default 5)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--icp", action="store_true",
                        help="run plain ICP on a built-in example instead")
    parser.add_argument("--alpha", type=float, help="with --icp (default 0.05)")
    parser.add_argument("--n", type=int_at_least(3),
                        help="with --icp: rows per environment (default 500)")
    parser.add_argument("--seed", type=int_at_least(0), help="with --icp (default 0)")
    parser.add_argument("--json", metavar="OUT", help="with --icp: save the result as JSON")
    try:
        args = parser.parse_args(argv)
        # an option of the other mode would be silently ignored: refuse it instead
        other = ("out", "seeds") if args.icp else ("alpha", "n", "seed", "json")
        given = [f"--{name}" for name in other if getattr(args, name) is not None]
        if given:
            parser.error(f"{', '.join(given)} cannot be used "
                         f"{'with' if args.icp else 'without'} --icp")
    except UsageError as exc:
        print(exc, file=sys.stderr)
        return 2
    if args.icp:
        return run_icp_example(0.05 if args.alpha is None else args.alpha,
                               500 if args.n is None else args.n,
                               0 if args.seed is None else args.seed, args.json)
    return run_linear_demo(args.out or "demo_output", args.seeds or 0, args.quiet)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
