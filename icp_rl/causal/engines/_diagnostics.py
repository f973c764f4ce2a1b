"""Residuals from the rows and the diagnostics that ICP results report in their notes."""

from __future__ import annotations

import numpy as np

from ..moments import power_of_two_scale
from ._gram import LinearEngine

__all__ = ["row_residuals", "conditioning_notes", "heavy_tail_note", "NOTE_ROWS"]

#: The heavy-tail note reads at most this many (evenly spaced) rows.
NOTE_ROWS = 1 << 15


def row_residuals(X: np.ndarray, y: np.ndarray, cols: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """Centred residuals ``y - X_S coef`` of one set, computed on rows shifted by the first
    row (exact) and divided by a power of two, so offsets of 1e13 and scales of 1e155 keep
    their digits and squares stay finite. Invariance tests are scale-free."""
    cols = np.asarray(cols, dtype=np.intp)
    with np.errstate(over="ignore", invalid="ignore"):
        r = (y - y[0]) - (X[:, cols] - X[0, cols]) @ coef if len(cols) else y - y[0]
        r = r - r.mean()
    peak = float(np.max(np.abs(r))) if len(r) else 0.0
    return r / float(power_of_two_scale(np.array(peak))) if peak > 0 else r


def conditioning_notes(engine: LinearEngine, names: tuple[str, ...] = ()) -> tuple[str, ...]:
    """Say which fits the Gram matrix could not be trusted with, and what was done."""
    out = []
    if engine.n_refit:
        out.append(f"{engine.n_refit} ill-conditioned set(s) (near-collinear columns or a "
                   "near-exact fit) were refitted by QR from the rows")
    if engine.n_suspect:
        p = len(names)

        def label(cols: tuple[int, ...]) -> str:  # covariates (j >= p) are in every set
            return "{" + ", ".join(names[j] for j in cols if j < p) + "}"

        shown = ", ".join(label(cols) for cols in engine.suspect_sets)
        more = "" if engine.n_suspect <= len(engine.suspect_sets) else ", ..."
        out.append(f"{engine.n_suspect} set(s) are ill-conditioned (condition number of the "
                   "scaled Gram block above ~1e5, or a near-exact fit) and were fitted from "
                   f"the moments alone: {shown}{more}; their p-values may have lost digits: "
                   "pass rows= (or call icp() on the rows) to refit them by QR")
    return tuple(out)


def heavy_tail_note(engine: LinearEngine, rows, best: np.ndarray,
                    coef: np.ndarray | None = None) -> tuple[str, ...]:
    """Suggest the robust test when the best set's residuals are clearly non-normal
    (``best``: its columns; ``coef``: its ``(1, s)`` coefficients, fitted here if None).

    The F-test of variances holds its level only for normal residuals; a skewness or
    excess kurtosis beyond both a practical size (0.5, 1) and four standard errors
    (``sqrt(6/n)``, ``sqrt(24/n)``) is reported. Beyond ``NOTE_ROWS`` rows the moments
    are computed on evenly spaced rows (at most ``NOTE_ROWS``): their standard errors are
    then below 0.014 and 0.03, far below the practical sizes, and the note costs no pass
    over a large table.
    """
    X, y, _ = rows
    if len(y) > NOTE_ROWS:  # evenly spaced rows: the moments' standard errors stay < 0.03
        step = -(-len(y) // NOTE_ROWS)
        X, y = X[::step], y[::step]
    full = best[None, :]
    if coef is None:
        coef, _, _ = engine.coefficients(full, engine.pooled_fit(full))
    r = row_residuals(X, y, full[0], coef[0])
    n = len(r)
    sd = r.std()
    if n < 20 or not sd > 0:
        return ()
    z = r / sd
    z2 = z * z
    skew = float(np.mean(z2 * z))
    kurt = float(np.mean(z2 * z2) - 3.0)
    if abs(skew) > max(0.5, 4 * np.sqrt(6 / n)) or kurt > max(1.0, 4 * np.sqrt(24 / n)):
        return (f"the best set's residuals are far from normal (skewness {skew:.2g}, excess "
                f"kurtosis {kurt:.2g}); the F-test of variances then rejects invariant sets "
                "too often: consider test='robust'",)
    return ()
