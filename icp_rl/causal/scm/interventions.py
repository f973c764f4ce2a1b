"""Interventions and noise: what an environment does to an [`SCM`][icp_rl.causal.scm.SCM].

[`Intervention`][icp_rl.causal.scm.Intervention] describes one intervention,
[`intervened_variables`][icp_rl.causal.scm.intervened_variables] collects their targets, and the
private helpers compile an environment into per-variable changes and draw noise; the
simulator ([`model`][icp_rl.causal.scm.model]) and the random generators
([`generators`][icp_rl.causal.scm.generators]) both build on this module.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Hashable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["INTERVENTION_KINDS", "NOISE_KINDS", "NONLINEARITIES", "Intervention",
           "intervened_variables"]

RNGLike = int | np.random.Generator | None
NOISE_KINDS = ("gaussian", "laplace", "uniform", "t", "lognormal")
"""Noise distributions a node can draw from (each scaled to the requested sd)."""
INTERVENTION_KINDS = ("do", "shift", "noise")
NONLINEARITIES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "identity": lambda x: x,
    "tanh": np.tanh,
    "sin": np.sin,
    "rational": lambda x: x * x / (1.0 + x * x),  # x^2 / (1 + x^2)
}
"""Functions a node applies to each of its parents (before weighting), by name."""


def _as_rng(rng: RNGLike) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or (isinstance(rng, numbers.Integral) and not isinstance(rng, bool)):
        return np.random.default_rng(None if rng is None else int(rng))
    raise TypeError(f"rng must be an int seed, a numpy.random.Generator or None, "
                    f"got {type(rng).__name__}")


def _is_int(x: Any) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


def _pos_int(value: Any, name: str, minimum: int = 1) -> int:
    if not _is_int(value):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _draw_noise(kind: str, rng: np.random.Generator, n: int, sd: float, df: float) -> np.ndarray:
    """``n`` mean-zero draws with standard deviation ``sd`` from the family ``kind``."""
    if kind == "gaussian":
        return rng.normal(0.0, sd, n)
    if kind == "laplace":
        return rng.laplace(0.0, sd / np.sqrt(2.0), n)
    if kind == "uniform":
        return rng.uniform(-sd * np.sqrt(3.0), sd * np.sqrt(3.0), n)
    if kind == "lognormal":  # centred and scaled exp(N(0, 1)): skewness 6.2
        e = np.e
        return (rng.lognormal(0.0, 1.0, n) - np.sqrt(e)) * (sd / np.sqrt((e - 1.0) * e))
    return rng.standard_t(df, n) * (sd * np.sqrt((df - 2.0) / df))


@dataclass(frozen=True)
class Intervention:
    """An intervention on one or more variables, active in one environment.

    Parameters
    ----------
    kind : {"do", "shift", "noise"}
        ``"do"`` (hard): the variable := ``value``, or := independent draws from
        ``distribution``; ``"shift"``: add ``shift`` to the mechanism; ``"noise"``
        (soft): multiply the noise standard deviation by ``scale`` (> 0).
    variables : str or sequence of str
        Intervened variables (all get the same parameter).
    value, shift, scale : float, optional
    distribution : tuple or callable, optional
        ``(noise_kind, mean, sd)`` with ``noise_kind`` in
        [`NOISE_KINDS`][icp_rl.causal.scm.NOISE_KINDS], a callable ``f(rng, size)``, or an object
        with ``rvs(size=, random_state=)``.

    Examples
    --------
    >>> Intervention("do", "X1", distribution=("uniform", 0.0, 1.0)).variables
    ('X1',)
    """

    kind: str
    variables: tuple[str, ...]
    value: float | None = None
    shift: float | None = None
    scale: float | None = None
    distribution: Any = None

    def __post_init__(self) -> None:
        if self.kind not in INTERVENTION_KINDS:
            raise ValueError(f"kind must be one of {INTERVENTION_KINDS}, got {self.kind!r}")
        var = (self.variables,) if isinstance(self.variables, str) else self.variables
        var = tuple(var) if isinstance(var, Iterable) else ()
        if not var or not all(isinstance(v, str) for v in var) or len(set(var)) < len(var):
            raise ValueError("variables must be a str or a non-empty sequence of distinct str, "
                             f"got {self.variables!r}")
        object.__setattr__(self, "variables", var)
        needed = {"do": "value", "shift": "shift", "noise": "scale"}[self.kind]
        allowed = {needed, "distribution"} if self.kind == "do" else {needed}
        for attr in ("value", "shift", "scale", "distribution"):
            if attr not in allowed and getattr(self, attr) is not None:
                raise ValueError(f"{attr} is not used by a {self.kind!r} intervention")
        if self.kind == "do" and (self.value is None) == (self.distribution is None):
            raise ValueError("a 'do' intervention needs exactly one of value or distribution")
        d = self.distribution
        if isinstance(d, tuple):
            if len(d) != 3 or d[0] not in NOISE_KINDS or not float(d[2]) > 0:
                raise ValueError("distribution tuple must be (noise_kind, mean, sd) with "
                                 f"noise_kind in {NOISE_KINDS} and sd > 0, got {d!r}")
        elif d is not None and not (callable(d) or hasattr(d, "rvs")):
            raise TypeError("distribution must be a (kind, mean, sd) tuple, a callable "
                            "f(rng, size) or an object with .rvs")
        param = getattr(self, needed)
        if param is not None:
            if isinstance(param, bool) or not isinstance(param, numbers.Real):
                raise TypeError(f"{needed} must be a number, got {type(param).__name__}")
            if not np.isfinite(param) or (needed == "scale" and param <= 0):
                raise ValueError(f"{needed} must be finite{' and > 0' * (needed == 'scale')}, "
                                 f"got {param}")
            object.__setattr__(self, needed, float(param))


EnvironmentLike = Intervention | Iterable[Intervention] | None
InterventionsLike = Mapping[Hashable, EnvironmentLike] | Iterable[Intervention | str]


def _as_list(environment: EnvironmentLike) -> list[Intervention]:
    if environment is None:
        return []
    items = [environment] if isinstance(environment, Intervention) else list(environment)
    for item in items:
        if not isinstance(item, Intervention):
            raise TypeError(f"an environment must hold Intervention objects, "
                            f"got {type(item).__name__}")
    return items


def intervened_variables(interventions: InterventionsLike) -> set[str]:
    """Variables intervened on in any environment.

    ``interventions`` is ``{label: [Intervention, ...]}`` or an iterable of
    [`Intervention`][icp_rl.causal.scm.Intervention] objects and/or variable names.

    Examples
    --------
    >>> sorted(intervened_variables({0: [], 1: [Intervention("shift", "X1", shift=1.0)]}))
    ['X1']
    """
    if isinstance(interventions, Mapping):
        return {v for env in interventions.values() for iv in _as_list(env) for v in iv.variables}
    if isinstance(interventions, (str, Intervention)):
        interventions = [interventions]
    out: set[str] = set()
    for item in interventions:
        if not isinstance(item, (str, Intervention)):
            raise TypeError("interventions must hold Intervention objects or variable names, "
                            f"got {type(item).__name__}")
        out.update([item] if isinstance(item, str) else item.variables)
    return out


def compile_environment(environment: EnvironmentLike, variables: Iterable[str]
                        ) -> dict[str, dict[str, Any]]:
    """Per intervened variable: its ``do`` value or distribution, total shift and noise scale."""
    known = set(variables)
    spec: dict[str, dict[str, Any]] = {}
    for iv in _as_list(environment):
        for var in iv.variables:
            if var not in known:
                raise ValueError(f"intervention on unknown variable {var!r}")
            s = spec.setdefault(var, {"do": None, "shift": 0.0, "scale": 1.0})
            if iv.kind == "do" or s["do"] is not None:
                if s["do"] is not None or s["shift"] != 0.0 or s["scale"] != 1.0:
                    raise ValueError(f"a 'do' on {var!r} cannot be combined with another "
                                     "intervention on it in the same environment")
                s["do"] = iv.value if iv.distribution is None else iv.distribution
            elif iv.kind == "shift":
                s["shift"] += iv.shift
            else:
                s["scale"] *= iv.scale
    return spec


def draw_do(do: Any, rng: np.random.Generator, n: int, t_df: float) -> np.ndarray:
    """``n`` values of a variable set by a ``do``: a constant, a noise tuple or a distribution."""
    if isinstance(do, float):
        return np.full(n, do)
    if isinstance(do, tuple):
        return float(do[1]) + _draw_noise(do[0], rng, n, float(do[2]), t_df)
    out = do.rvs(size=n, random_state=rng) if hasattr(do, "rvs") else do(rng, n)
    out = np.asarray(out, dtype=float).reshape(-1)
    if out.shape != (n,):
        raise ValueError(f"do distribution returned shape {out.shape}, expected ({n},)")
    return out
