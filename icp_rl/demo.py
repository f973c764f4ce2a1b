"""``make demo``: invariant causal prediction on a built-in example.

Three environments of a small linear structural causal model over five predictors: the
response Y has causes X1 and X2; X3 and X4 are effects of Y; X5 is unrelated noise.
Environments shift X1 and X4 and scale the noise of X2. ICP should find {X1, X2}
(with probability at least 1 - alpha it finds no variable outside it).

Run ``python -m icp_rl.demo --help`` for options.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import pandas as pd

from .causal import icp


def example_data(n_per_environment: int = 500, seed: int = 0) -> tuple[pd.DataFrame,
                                                                      np.ndarray, np.ndarray]:
    """The demo dataset: returns (X, y, environments)."""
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alpha", type=float, default=0.05)
    parser.add_argument("--n", type=int, default=500, help="rows per environment")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", metavar="OUT", help="also save the result as JSON")
    args = parser.parse_args(argv)
    X, y, env = example_data(args.n, args.seed)
    result = icp(X, y, env, alpha=args.alpha)
    print(result.summary())
    print("\ntrue causal parents of Y: X1, X2")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result.to_dict(), fh, indent=2)
        print(f"saved {args.json}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
