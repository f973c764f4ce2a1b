"""How much of the package a call walks through before its first ICP search.

Counts the Python function calls into ``icp_rl`` (``sys.setprofile`` 'call' events whose
code lives under ``icp_rl/``), the distinct files they are in, and the switches from one
file to another, from the entry point up to the first call of the ICP engine on moments
(``icp_from_block``/``icp_from_moments``) and up to the first subset walk, for
``select_causal_state`` on three in-memory TransitionTables and ``icp`` on three arrays.
A maintainer reading the path reads these calls; fewer files and switches mean a path
that reads in one place.

Usage: ``python tools/trace_entry.py [--list]`` (``--list`` prints the files in order).
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = str(ROOT / "icp_rl")
#: Where tracing stops: the first call of the ICP engine on moments, or of the subset walk.
STOPS = {"the first ICP engine call": {"icp_from_block", "icp_from_moments"},
         "the first subset walk": {"walk_subsets", "_lattice_pvalues", "_lattice_log"}}


class Stop(Exception):
    pass


def trace(call, stops: set[str]) -> tuple[list[str], list[str]]:
    """(function names, files) of every call into icp_rl before the first call of a
    function named in ``stops``."""
    names: list[str] = []
    files: list[str] = []

    def profiler(frame, event, arg):
        if event != "call":
            return
        filename = frame.f_code.co_filename
        if not filename.startswith(PACKAGE):
            return
        if frame.f_code.co_name in stops:
            sys.setprofile(None)
            raise Stop
        names.append(frame.f_code.co_name)
        files.append(str(Path(filename).relative_to(ROOT)))

    sys.setprofile(profiler)
    try:
        call()
    except Stop:
        pass
    finally:
        sys.setprofile(None)
    return names, files


def three_tables():
    from icp_rl.rl import TransitionTable

    rng = np.random.default_rng(0)
    tables = []
    for e, scale in enumerate([0.5, 1.0, 2.0]):
        x = rng.normal(size=(300, 3)) * scale
        nxt = x + rng.normal(size=(300, 3))
        tables.append(TransitionTable(x, np.zeros((300, 0)), x[:, 1], nxt, environment=e))
    return tables


def three_arrays():
    rng = np.random.default_rng(0)
    env = np.repeat([0, 1, 2], 300)
    X = rng.normal(size=(900, 4)) + env[:, None]
    return X, X[:, 0] + rng.normal(size=900), env


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--list", action="store_true", help="print the files in call order")
    args = parser.parse_args(argv)
    import icp_rl

    tables = three_tables()
    X, y, env = three_arrays()
    icp_rl.icp(X, y, env)  # imports done before tracing: count calls, not module loads
    icp_rl.select_causal_state(tables, alpha=0.05)
    cases = {"select_causal_state(three TransitionTables)":
             lambda: icp_rl.select_causal_state(tables, alpha=0.05),
             "icp(X, y, environments)": lambda: icp_rl.icp(X, y, env)}
    for (label, call), (where, stops) in itertools.product(cases.items(), STOPS.items()):
        names, files = trace(call, stops)
        switches = sum(a != b for a, b in zip(files, files[1:]))
        print(f"{label}: {len(names)} calls, {len(set(files))} files, {switches} file "
              f"switches before {where}")
        if args.list:
            seen: list[str] = []
            for f in files:
                if f not in seen:
                    seen.append(f)
            print("  " + "\n  ".join(seen))
    return 0


if __name__ == "__main__":
    sys.exit(main())
