"""Writing one benchmark's section of benchmarks/RESULTS.md between its markers."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "RESULTS.md"


def write_section(name: str, text: str, path: Path = RESULTS) -> None:
    """Replace (or append) the block between ``<!-- name:start -->`` and ``:end``."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    block = f"{start}\n{text.rstrip()}\n{end}"
    old = path.read_text() if path.exists() else "# Benchmark results\n"
    i, j = old.find(start), old.find(end)
    new = old[:i] + block + old[j + len(end):] if i >= 0 and j > i else \
        old.rstrip("\n") + "\n\n" + block + "\n"
    path.write_text(new)


def machine_line() -> str:
    return (f"Machine: {os.cpu_count()} cores, {platform.machine()}, Python "
            f"{platform.python_version()}, numpy {np.__version__}.")
