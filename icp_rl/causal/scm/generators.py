"""Random SCMs and interventions, for simulations with known causal truth.

[`random_scm`][icp_rl.causal.scm.random_scm] draws an [`SCM`][icp_rl.causal.scm.SCM] on an
Erdős–Rényi DAG, [`random_interventions`][icp_rl.causal.scm.random_interventions] draws the
interventions of one environment and [`random_environments`][icp_rl.causal.scm.random_environments]
those of several. All three are exported by [`icp_rl.causal.scm`][icp_rl.causal.scm].
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from typing import Any

import networkx as nx
import numpy as np

from .interventions import INTERVENTION_KINDS, NOISE_KINDS, Intervention, RNGLike, _as_rng, _pos_int
from .model import SCM

__all__ = ["random_environments", "random_interventions", "random_scm"]


def _range(pair: Any, name: str, positive: bool = True) -> tuple[float, float]:
    try:
        low, high = (float(v) for v in pair)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a pair (low, high) of numbers, got {pair!r}") from None
    if not (np.isfinite(low) and np.isfinite(high)) or low > high or (positive and low <= 0):
        raise ValueError(f"{name} must be finite with {'0 < ' if positive else ''}low <= high, "
                         f"got {pair!r}")
    return low, high


def random_scm(n_variables: int, expected_degree: float, *,
               n_parents_of_target: int | None = None, n_children_of_target: int | None = None,
               nonlinear: bool = False, noise: str = "gaussian",
               weight_range: tuple[float, float] = (0.5, 2.0),
               noise_scale_range: tuple[float, float] = (0.5, 1.5),
               intercept_range: tuple[float, float] = (-1.0, 1.0),
               t_df: float = 5.0,
               rng: RNGLike = None) -> SCM:
    """Random SCM on an Erdős–Rényi DAG with target ``"Y"`` and predictors ``"X0", ...``.

    Parameters
    ----------
    n_variables : int
        Number of variables including the target (>= 2).
    expected_degree : float
        Expected neighbours per node (edge probability ``degree / (n - 1)``).
    n_parents_of_target, n_children_of_target : int, optional
        Exact counts; by default random, at least 1 each if ``n_variables >= 3``.
    nonlinear : bool
        Draw a nonlinearity per node from ``"tanh"``, ``"sin"``, ``"rational"``.
    noise : str
        A kind in [`NOISE_KINDS`][icp_rl.causal.scm.NOISE_KINDS], or ``"mixed"`` (random kind per
        node).
    weight_range, noise_scale_range, intercept_range : (low, high)
        Uniform ranges of ``|weight|`` (random sign), noise sd and intercepts.
    t_df : float, default 5
        Degrees of freedom of ``"t"`` noise (> 2).
    rng : int or numpy.random.Generator, optional

    Examples
    --------
    >>> scm = random_scm(6, 2.0, n_parents_of_target=2, n_children_of_target=1, rng=0)
    >>> len(scm.parents()), len(scm.children()), scm.target
    (2, 1, 'Y')
    """
    gen, n = _as_rng(rng), _pos_int(n_variables, "n_variables", 2)
    if not np.isfinite(expected_degree) or expected_degree < 0:
        raise ValueError(f"expected_degree must be finite and >= 0, got {expected_degree}")
    w_lo, w_hi = _range(weight_range, "weight_range")
    s_lo, s_hi = _range(noise_scale_range, "noise_scale_range")
    c_lo, c_hi = _range(intercept_range, "intercept_range", positive=False)
    if noise not in (*NOISE_KINDS, "mixed"):
        raise ValueError(f"noise must be one of {(*NOISE_KINDS, 'mixed')}, got {noise!r}")
    need_p = 1 if n_parents_of_target is None else _pos_int(n_parents_of_target,
                                                            "n_parents_of_target", 0)
    need_c = int(n >= 3) if n_children_of_target is None else _pos_int(
        n_children_of_target, "n_children_of_target", 0)
    if need_p + need_c > n - 1:
        raise ValueError(f"n_parents_of_target + n_children_of_target = {need_p + need_c} "
                         f"exceeds the {n - 1} predictors")
    predictors = [f"X{i}" for i in range(n - 1)]
    order = [str(v) for v in gen.permutation(predictors)]
    pos = int(gen.integers(need_p, n - need_c))  # position of the target in the causal order
    order.insert(pos, "Y")
    prob = min(1.0, expected_degree / (n - 1))
    graph = nx.DiGraph()
    graph.add_nodes_from([*predictors, "Y"])
    graph.add_edges_from((order[i], order[j]) for i, j in itertools.combinations(range(n), 2)
                         if "Y" not in (order[i], order[j]) and gen.random() < prob)
    for is_parent, k, need, pool in ((True, n_parents_of_target, need_p, order[:pos]),
                                     (False, n_children_of_target, need_c, order[pos + 1:])):
        if k is None:
            chosen = [v for v in pool if gen.random() < prob]
            if not chosen and need:
                chosen = [pool[int(gen.integers(len(pool)))]]
        else:
            chosen = [str(v) for v in gen.choice(pool, size=k, replace=False)] if k else []
        graph.add_edges_from((v, "Y") if is_parent else ("Y", v) for v in chosen)
    for u, v in graph.edges:
        graph.edges[u, v]["weight"] = float(gen.uniform(w_lo, w_hi) * gen.choice([-1.0, 1.0]))
    nodes = list(graph.nodes)
    kinds = {v: str(gen.choice(NOISE_KINDS)) if noise == "mixed" else noise for v in nodes}
    nonlin = {v: str(gen.choice(["tanh", "sin", "rational"])) for v in nodes} if nonlinear else None
    return SCM(graph, "Y", noise=kinds, nonlinearity=nonlin,
               noise_scale={v: float(gen.uniform(s_lo, s_hi)) for v in nodes},
               intercept={v: float(gen.uniform(c_lo, c_hi)) for v in nodes}, t_df=t_df)


def random_interventions(scm: SCM, variables: Iterable[str] | None = None, *,
                         n_variables: int | None = None,
                         kinds: Sequence[str] = INTERVENTION_KINDS, allow_target: bool = False,
                         shift_range: tuple[float, float] = (1.0, 3.0),
                         scale_range: tuple[float, float] = (1.5, 3.0),
                         do_mean_range: tuple[float, float] = (-2.0, 2.0),
                         do_sd_range: tuple[float, float] = (0.5, 2.0),
                         rng: RNGLike = None) -> list[Intervention]:
    """Random interventions for one environment, one per intervened variable.

    Parameters
    ----------
    scm : SCM
    variables : iterable of str, optional
        Variables to intervene on; default ``n_variables`` random predictors
        (uniform on ``1..max(1, n // 2)``), the target only if ``allow_target``.
    kinds : sequence of {"do", "shift", "noise"}
        Each kind is drawn from these: ``"do"`` draws from a Gaussian with mean in
        ``do_mean_range`` and sd in ``do_sd_range``; ``"shift"`` has ``|shift|``
        in ``shift_range`` (random sign); ``"noise"`` has scale in ``scale_range``.
    rng : int or numpy.random.Generator, optional

    Examples
    --------
    >>> ivs = random_interventions(random_scm(5, 1.5, rng=0), n_variables=2, rng=1)
    >>> len(ivs), any("Y" in iv.variables for iv in ivs)
    (2, False)
    """
    if not isinstance(scm, SCM):
        raise TypeError(f"scm must be an SCM, got {type(scm).__name__}")
    gen, kinds = _as_rng(rng), [kinds] if isinstance(kinds, str) else list(kinds)
    if not kinds or any(k not in INTERVENTION_KINDS for k in kinds):
        raise ValueError(f"kinds must be a non-empty subset of {INTERVENTION_KINDS}, got {kinds}")
    shift_r, scale_r = _range(shift_range, "shift_range"), _range(scale_range, "scale_range")
    mean_r = _range(do_mean_range, "do_mean_range", positive=False)
    sd_r = _range(do_sd_range, "do_sd_range")
    if variables is not None:
        chosen = [variables] if isinstance(variables, str) else list(variables)
        if any(v not in scm.variables for v in chosen):
            raise ValueError(f"variables has unknown names "
                             f"{[v for v in chosen if v not in scm.variables]!r}")
        if scm.target in chosen and not allow_target:
            raise ValueError(f"variables includes the target {scm.target!r}; "
                             "pass allow_target=True to allow it")
    else:
        pool = list(scm.variables if allow_target else scm.predictors)
        if n_variables is None:
            n_variables = int(gen.integers(1, max(1, len(pool) // 2) + 1))
        if _pos_int(n_variables, "n_variables") > len(pool):
            raise ValueError(f"n_variables={n_variables} exceeds the {len(pool)} eligible "
                             "variables")
        chosen = [str(v) for v in gen.choice(pool, size=n_variables, replace=False)]
    out = []
    for var in chosen:
        kind = str(gen.choice(kinds))
        if kind == "do":
            dist = ("gaussian", float(gen.uniform(*mean_r)), float(gen.uniform(*sd_r)))
            out.append(Intervention("do", var, distribution=dist))
        elif kind == "shift":
            shift = float(gen.uniform(*shift_r) * gen.choice([-1.0, 1.0]))
            out.append(Intervention("shift", var, shift=shift))
        else:
            out.append(Intervention("noise", var, scale=float(gen.uniform(*scale_r))))
    return out


def random_environments(scm: SCM, n_environments: int, *, observational: bool = True,
                        rng: RNGLike = None, **kwargs: Any) -> dict[int, list[Intervention]]:
    """Interventions for environments ``0 .. n_environments - 1``.

    Environment 0 is observational (no interventions) if ``observational``; each
    other one gets [`random_interventions`][icp_rl.causal.scm.random_interventions]
    (``kwargs`` are passed on).

    Examples
    --------
    >>> envs = random_environments(random_scm(5, 1.5, rng=0), 3, rng=0)
    >>> sorted(envs), envs[0]
    ([0, 1, 2], [])
    """
    n_env, gen = _pos_int(n_environments, "n_environments"), _as_rng(rng)
    return {e: [] if observational and e == 0 else random_interventions(scm, rng=gen, **kwargs)
            for e in range(n_env)}
