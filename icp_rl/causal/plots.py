"""Plots of ICP results (matplotlib, the optional ``plot`` extra), imported lazily."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["plot_icp_result", "pyplot", "finish"]


def pyplot():
    """matplotlib.pyplot, on the Agg backend when there is no display."""
    try:
        import os

        import matplotlib

        if not os.environ.get("DISPLAY") and os.name != "nt":
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("plotting needs matplotlib: pip install icp_rl[plot]") from exc
    return plt


def finish(fig, ax, path: str | None):
    """Save the figure when a path is given; return the axes."""
    if path is not None:
        fig.tight_layout()
        fig.savefig(path, dpi=120)
    return ax


def plot_icp_result(result, ax=None, path: str | None = None) -> Any:
    """Per-variable p-values (bars) and confidence intervals (error bars) of an ICPResult."""
    plt = pyplot()
    if ax is None:
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    else:
        fig = ax.figure if not isinstance(ax, np.ndarray) else ax.flat[0].figure
        axes = ax
    names = result.feature_names
    x = np.arange(len(names))
    left, right = axes[0], axes[1]
    colours = ["#2a9d8f" if j in result.causal_set else "#adb5bd" for j in range(len(names))]
    left.bar(x, np.maximum(result.pvalues, 1e-300), color=colours)
    left.set_yscale("log")
    left.axhline(result.alpha, color="#e76f51", ls="--", label=f"alpha = {result.alpha:g}")
    left.set_xticks(x, names, rotation=45, ha="right")
    left.set_ylabel("p-value (j is a causal predictor)")
    left.legend(fontsize=8)
    if result.conf_int is not None:
        lo, hi = result.conf_int[:, 0], result.conf_int[:, 1]
        finite = np.isfinite(lo) & np.isfinite(hi)
        mid = np.where(finite, (lo + hi) / 2, 0.0)
        right.errorbar(x[finite], mid[finite], yerr=[mid[finite] - lo[finite],
                                                     hi[finite] - mid[finite]],
                       fmt="none", ecolor="#264653", capsize=4)
        right.axhline(0.0, color="#888888", lw=0.8)
        right.set_title(f"{100 * (1 - result.alpha):g}% confidence intervals", fontsize=9)
    else:
        right.text(0.5, 0.5, "model rejected: no intervals", ha="center",
                   transform=right.transAxes)
    right.set_xticks(x, names, rotation=45, ha="right")
    return finish(fig, axes, path)
