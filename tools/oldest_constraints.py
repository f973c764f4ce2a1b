"""Print pip constraints that pin the lower bound of every range in pyproject.toml.

``make test-oldest`` installs the core with these constraints (the oldest releases the
ranges allow, for the core dependencies and for the test tools of the ``dev`` and ``plot``
extras) and runs ``make test-core`` on them, so that a lower bound we declare is one the
suite has passed with. A range without a lower bound (``>=``) is an error: it would let pip
choose anything.

Usage: ``python tools/oldest_constraints.py [--extras dev,plot] > oldest.txt``
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    sys.exit("tools/oldest_constraints.py needs Python >= 3.11 (tomllib); run it with "
             "PYTHON=python3.11 make test-oldest")

ROOT = Path(__file__).resolve().parent.parent
#: Tools that only lint or build documentation: they do not run the suite, so their oldest
#: release says nothing about ours.
NOT_PINNED = {"ruff"}
_REQUIREMENT = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)(\[[^\]]*\])?\s*(.*)$")


def lower_bound(requirement: str) -> tuple[str, str]:
    """``("numpy", "1.24")`` for ``"numpy>=1.24"``; ValueError without a ``>=`` bound."""
    match = _REQUIREMENT.match(requirement.split(";")[0])
    if match is None:
        raise ValueError(f"cannot parse requirement {requirement!r} in pyproject.toml")
    name, _, spec = match.groups()
    bounds = [part.strip()[2:].strip() for part in spec.split(",")
              if part.strip().startswith(">=")]
    if len(bounds) != 1:
        raise ValueError(f"requirement {requirement!r} in pyproject.toml needs exactly one "
                         f"'>=' lower bound for test-oldest, found {len(bounds)}")
    return name, bounds[0]


def oldest_constraints(extras: list[str]) -> list[str]:
    """One ``name==lower_bound`` line per dependency of the core and of ``extras``."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    requirements = list(project["dependencies"])
    optional = project.get("optional-dependencies", {})
    for extra in extras:
        if extra not in optional:
            raise ValueError(f"--extras names {extra!r}, which pyproject.toml does not "
                             f"define (known: {', '.join(sorted(optional))})")
        requirements += optional[extra]
    pins = {}
    for requirement in requirements:
        name, bound = lower_bound(requirement)
        if name.lower() not in NOT_PINNED:
            pins[name.lower()] = f"{name}=={bound}"
    return list(pins.values())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--extras", default="dev,plot",
                        help="comma-separated extras whose lower bounds are pinned too")
    args = parser.parse_args(argv)
    try:
        lines = oldest_constraints([e for e in args.extras.split(",") if e])
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
