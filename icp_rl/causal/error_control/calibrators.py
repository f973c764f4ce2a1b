"""p-to-e calibrators for the e-Closure FDR procedure."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


# ---------------------------------------------------------------------- calibrators
@dataclass(frozen=True)
class StepCalibrator:
    """A non-increasing step p-to-e calibrator: ``f(p) = values[i]`` for
    ``thresholds[i-1] < p <= thresholds[i]`` (``thresholds[-1] = 0``), 0 above the last.

    A calibrator turns a p-value into an e-value: f non-increasing with
    ``integral_0^1 f <= 1``, so that ``E f(P) <= 1`` whenever ``P(P <= t) <= t``.

    Examples
    --------
    >>> f = StepCalibrator((0.025, 0.075), (20.0, 10.0))
    >>> f(np.array([0.01, 0.05, 0.5])).tolist(), round(f.integral, 12)
    ([20.0, 10.0, 0.0], 1.0)
    """

    thresholds: tuple[float, ...]
    values: tuple[float, ...]
    name: str = "step"

    def __post_init__(self) -> None:
        t, v = np.asarray(self.thresholds, float), np.asarray(self.values, float)
        if t.ndim != 1 or t.shape != v.shape or not t.size:
            raise ValueError("thresholds and values must be equally long, non-empty")
        if np.any(np.diff(t) <= 0) or t[0] <= 0 or t[-1] > 1:
            raise ValueError(f"thresholds must increase within (0, 1], got {self.thresholds}")
        if np.any(np.diff(v) > 0) or np.any(v < 0) or not np.all(np.isfinite(v)):
            raise ValueError(f"values must be finite, >= 0, non-increasing, got {self.values}")
        if self.integral > 1 + 1e-12:
            raise ValueError(f"not a calibrator: its integral {self.integral:.6g} exceeds 1")

    @property
    def integral(self) -> float:
        widths = np.diff(np.concatenate([[0.0], self.thresholds]))
        return float(np.dot(widths, self.values))

    def __call__(self, pvalues: np.ndarray) -> np.ndarray:
        p = np.asarray(pvalues, dtype=float)
        out = np.zeros(p.shape)
        for t, v in zip(self.thresholds[::-1], self.values[::-1]):
            out[p <= t] = v
        return out


def icp_calibrator(alpha: float) -> StepCalibrator:
    """``f(p) = 1{p <= alpha} / alpha``: the e-Closure family is then exactly the subsets
    of ICP's estimate (FDR control that reproduces ICP).

    Examples
    --------
    >>> icp_calibrator(0.05)(np.array([0.05, 0.06])).round(12).tolist()
    [20.0, 0.0]
    """
    return StepCalibrator((float(alpha),), (1.0 / alpha,), "icp")


def step_calibrator(alpha: float, gamma: float = 0.5, lam: float = 0.5) -> StepCalibrator:
    """Two steps: ``1/alpha`` on ``[0, gamma alpha]``, ``lam/alpha`` up to
    ``gamma alpha + (1 - gamma) alpha / lam`` (capped at 1), 0 beyond; integral <= 1.

    Every set rejected at ``gamma alpha`` gets the full e-value ``1/alpha``, so ICP's
    estimate at level ``gamma alpha`` is in the e-Closure family and inside every largest
    member of it; a set with p-value up to ``gamma alpha + (1 - gamma) alpha / lam`` lets
    a discovery set R leave out at most a fraction ``lam`` of R. (Defaults
    ``gamma = lam = 1/2``: ICP at alpha/2 kept, half-weight up to 1.5 alpha.)

    Examples
    --------
    >>> f = step_calibrator(0.05)
    >>> f(np.array([0.02, 0.07, 0.08])).round(12).tolist(), round(f.integral, 12)
    ([20.0, 10.0, 0.0], 1.0)
    """
    if not (0 < gamma <= 1 and 0 < lam <= 1):
        raise ValueError(f"gamma and lam must be in (0, 1], got {gamma}, {lam}")
    first = gamma * alpha
    second = min(1.0, first + (1 - gamma) * alpha / lam)
    if gamma == 1 or second <= first:
        return StepCalibrator((first,), (1.0 / alpha,), "step")
    return StepCalibrator((first, second), (1.0 / alpha, lam / alpha), "step")


def power_calibrator(kappa: float = 0.5) -> Callable[[np.ndarray], np.ndarray]:
    """Vovk & Wang's ``f(p) = kappa p^(kappa - 1)``, 0 < kappa < 1 (``f(0) = inf``).

    Examples
    --------
    >>> power_calibrator(0.5)(np.array([0.0, 0.25, 1.0])).tolist()
    [inf, 1.0, 0.5]
    """
    if not 0 < kappa < 1:
        raise ValueError(f"kappa must be in (0, 1), got {kappa}")

    def f(pvalues: np.ndarray) -> np.ndarray:
        p = np.asarray(pvalues, dtype=float)
        with np.errstate(divide="ignore"):
            return np.where(p > 0, kappa * np.power(np.maximum(p, 1e-300), kappa - 1), np.inf)

    return f


def _calibrator(calibrator: str | Callable, alpha: float) -> Callable:
    if callable(calibrator):
        return calibrator
    makers = {"icp": icp_calibrator, "step": step_calibrator,
              "power": lambda _alpha: power_calibrator()}
    if calibrator not in makers:
        raise ValueError(f"calibrator must be one of {sorted(makers)} or a callable, "
                         f"got {calibrator!r}")
    return makers[calibrator](alpha)


def _evalues(calibrator: Callable, pvalues: np.ndarray) -> np.ndarray:
    e = np.asarray(calibrator(np.asarray(pvalues, dtype=float)), dtype=float)
    if e.shape != np.shape(pvalues) or np.any(np.isnan(e) | (e < 0)):
        raise ValueError("the calibrator must map p-values to e-values >= 0 of the same shape")
    return e
