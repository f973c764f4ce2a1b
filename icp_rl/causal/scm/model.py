"""The structural causal model: [`SCM`][icp_rl.causal.scm.SCM], its sampler and its causal truth.

Mechanisms are ``X_j := c_j + sum_i w_ij * f_j(X_i) + sd_j * eps_j`` on a DAG of
named variables with a designated ``target``: ``f_j`` is the identity (linear
SCM) or a smooth nonlinearity chosen per node, and ``eps_j`` has mean 0 and
variance 1 (Gaussian, Laplace, uniform or Student t, rescaled). Environments
are sets of [`Intervention`][icp_rl.causal.scm.Intervention]; the model knows which predictor sets
``S`` make ``P(target | X_S)`` invariant across environments.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Hashable, Iterable, Mapping, Sequence
from typing import Any

import networkx as nx
import numpy as np
import pandas as pd

from .interventions import (
    INTERVENTION_KINDS,
    NOISE_KINDS,
    NONLINEARITIES,
    EnvironmentLike,
    Intervention,
    InterventionsLike,
    RNGLike,
    _as_rng,
    _draw_noise,
    _is_int,
    _pos_int,
    compile_environment,
    draw_do,
    intervened_variables,
)

__all__ = ["INTERVENTION_KINDS", "NOISE_KINDS", "NONLINEARITIES", "SCM", "Intervention",
           "LinearSCM", "intervened_variables"]

_ENV = "__environment__"


def _per_node(spec: Any, nodes: Sequence[str], name: str, default: Any) -> dict[str, Any]:
    if not isinstance(spec, Mapping):
        return dict.fromkeys(nodes, default if spec is None else spec)
    unknown = set(spec) - set(nodes)
    if unknown:
        raise ValueError(f"{name} has unknown variables {sorted(map(str, unknown))}")
    return {v: spec.get(v, default) for v in nodes}


class SCM:
    """Additive-noise structural causal model on a DAG with a designated target.

    Parameters
    ----------
    graph : networkx.DiGraph
        Acyclic graph over ``str`` names; edge attribute ``"weight"`` (default 1).
    target : str
        The response variable.
    weights : mapping of (parent, child) -> float, optional
        Overrides edge weights.
    noise_scale, intercept : float or mapping of variable -> float
        Noise standard deviation (> 0, default 1) and intercept (default 0).
    noise, nonlinearity : str or mapping of variable -> str, optional
        Noise family in [`NOISE_KINDS`][icp_rl.causal.scm.NOISE_KINDS] (default ``"gaussian"``) and
        the function in [`NONLINEARITIES`][icp_rl.causal.scm.NONLINEARITIES] a node applies to each
        of its parents (default ``"identity"``: a linear SCM).
    t_df : float
        Degrees of freedom (> 2) of Student t noise.

    Examples
    --------
    >>> scm = SCM.from_weights({("X0", "Y"): 1.5, ("Y", "X1"): -0.8}, target="Y")
    >>> scm.parents(), scm.children(), scm.predictors
    ({'X0'}, {'X1'}, ('X0', 'X1'))
    >>> scm.sample(4, rng=0).shape
    (4, 3)
    """

    def __init__(self, graph: nx.DiGraph, target: str, *,
                 weights: Mapping[tuple[str, str], float] | None = None,
                 noise_scale: float | Mapping[str, float] = 1.0,
                 intercept: float | Mapping[str, float] = 0.0,
                 noise: str | Mapping[str, str] = "gaussian",
                 nonlinearity: str | Mapping[str, str] | None = None,
                 t_df: float = 5.0) -> None:
        if not isinstance(graph, nx.DiGraph) or graph.is_multigraph():
            raise TypeError(f"graph must be a networkx.DiGraph, got {type(graph).__name__}")
        if not all(isinstance(v, str) for v in graph.nodes):
            raise TypeError("graph node names must all be str")
        if not nx.is_directed_acyclic_graph(graph):
            raise ValueError(f"graph must be acyclic; found cycle {nx.find_cycle(graph)}")
        if target not in graph or _ENV in graph:
            raise ValueError(f"target {target!r} is not a node of graph" if target not in graph
                             else f"{_ENV!r} is a reserved variable name")
        if not float(t_df) > 2:
            raise ValueError(f"t_df must be > 2 so that t noise has a variance, got {t_df}")
        self._graph = nx.freeze(nx.DiGraph(graph))
        self.target, self.t_df = target, float(t_df)
        self.variables: tuple[str, ...] = tuple(graph.nodes)
        self.predictors: tuple[str, ...] = tuple(v for v in self.variables if v != target)
        self._order = list(nx.topological_sort(self._graph))
        w = {(u, v): float(d.get("weight", 1.0)) for u, v, d in graph.edges(data=True)}
        for edge, value in (weights or {}).items():
            if edge not in w:
                raise ValueError(f"weights key {edge!r} is not an edge of graph")
            w[edge] = float(value)
        if not np.all(np.isfinite(list(w.values()))):
            raise ValueError("weights must be finite")
        self.weights: dict[tuple[str, str], float] = w
        nodes = self.variables
        self.noise_scale = {k: float(v) for k, v in
                            _per_node(noise_scale, nodes, "noise_scale", 1.0).items()}
        if not all(np.isfinite(s) and s > 0 for s in self.noise_scale.values()):
            raise ValueError("noise_scale must be finite and > 0 for every variable")
        self.intercept = {k: float(v) for k, v in
                          _per_node(intercept, nodes, "intercept", 0.0).items()}
        if not np.all(np.isfinite(list(self.intercept.values()))):
            raise ValueError("intercept must be finite for every variable")
        self.noise = _per_node(noise, nodes, "noise", "gaussian")
        self.nonlinearity = _per_node(nonlinearity, nodes, "nonlinearity", "identity")
        for name, spec, allowed in (("noise", self.noise, NOISE_KINDS),
                                    ("nonlinearity", self.nonlinearity, tuple(NONLINEARITIES))):
            bad = {v: k for v, k in spec.items() if k not in allowed}
            if bad:
                raise ValueError(f"{name} must be one of {allowed}, got {bad}")

    @classmethod
    def from_weights(cls, weights: Mapping[tuple[str, str], float], target: str, *,
                     variables: Sequence[str] = (), **kwargs: Any) -> SCM:
        """Build from ``{(parent, child): weight}``; ``variables`` fixes the node order."""
        graph = nx.DiGraph()
        graph.add_nodes_from(variables)
        graph.add_weighted_edges_from((u, v, float(wt)) for (u, v), wt in weights.items())
        graph.add_node(target)
        return cls(graph, target, **kwargs)

    @property
    def graph(self) -> nx.DiGraph:
        """The (frozen) causal graph."""
        return self._graph

    @property
    def is_linear(self) -> bool:
        """Whether every mechanism is linear."""
        return all(f == "identity" for f in self.nonlinearity.values())

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(n_variables={len(self.variables)}, target={self.target!r},"
                f" n_edges={self._graph.number_of_edges()}, linear={self.is_linear})")

    # ------------------------------------------------------------------ sampling
    def sample(self, n: int, environment: EnvironmentLike = None, *,
               rng: RNGLike = None) -> pd.DataFrame:
        """Draw ``n`` i.i.d. rows, variable by variable in topological order.

        Parameters
        ----------
        n : int
            Number of rows (>= 1).
        environment : Intervention or sequence of Intervention, optional
            Interventions active in this environment; ``None`` is observational.
        rng : int or numpy.random.Generator, optional

        Returns
        -------
        pandas.DataFrame
            One column per variable, in ``variables`` order.

        Examples
        --------
        >>> scm = SCM.from_weights({("X0", "Y"): 1.0}, target="Y")
        >>> scm.sample(3, [Intervention("do", "X0", value=2.0)], rng=1)["X0"].tolist()
        [2.0, 2.0, 2.0]
        """
        n, gen = _pos_int(n, "n"), _as_rng(rng)
        spec = compile_environment(environment, self._graph)
        data: dict[str, np.ndarray] = {}
        for node in self._order:
            s = spec.get(node, {"do": None, "shift": 0.0, "scale": 1.0})
            if s["do"] is not None:
                data[node] = draw_do(s["do"], gen, n, self.t_df)
                continue
            f = NONLINEARITIES[self.nonlinearity[node]]
            x = np.full(n, self.intercept[node] + s["shift"])
            for parent in self._graph.predecessors(node):
                x = x + self.weights[(parent, node)] * f(data[parent])
            sd = self.noise_scale[node] * s["scale"]
            data[node] = x + _draw_noise(self.noise[node], gen, n, sd, self.t_df)
        return pd.DataFrame({v: data[v] for v in self.variables})

    def sample_environments(self, sizes: Mapping[Hashable, int],
                            interventions: Mapping[Hashable, EnvironmentLike] | None = None, *,
                            rng: RNGLike = None) -> tuple[pd.DataFrame, np.ndarray, np.ndarray]:
        """Sample several environments and stack them.

        Parameters
        ----------
        sizes : mapping of label -> int
            Rows per environment.
        interventions : mapping of label -> sequence of Intervention, optional
            Environments missing here or with an empty list are observational.
        rng : int or numpy.random.Generator, optional

        Returns
        -------
        X, y, env : pandas.DataFrame, numpy.ndarray, numpy.ndarray
            Predictors (columns ``predictors``), target, environment labels.

        Examples
        --------
        >>> scm = SCM.from_weights({("X0", "Y"): 1.0, ("Y", "X1"): 1.0}, target="Y")
        >>> X, y, env = scm.sample_environments(
        ...     {"obs": 5, "int": 5}, {"int": [Intervention("shift", "X1", shift=3.0)]}, rng=0)
        >>> X.shape, y.shape, env.tolist().count("int")
        ((10, 2), (10,), 5)
        """
        if not isinstance(sizes, Mapping) or not sizes:
            raise TypeError("sizes must be a non-empty mapping {environment label: n}")
        interventions = {} if interventions is None else interventions
        if not isinstance(interventions, Mapping):
            raise TypeError("interventions must be a mapping {environment label: [Intervention]}")
        unknown = [k for k in interventions if k not in sizes]
        if unknown:
            raise ValueError(f"interventions has labels not in sizes: {unknown!r}")
        gen = _as_rng(rng)
        frames = [self.sample(_pos_int(n, f"sizes[{label!r}]"), interventions.get(label), rng=gen)
                  for label, n in sizes.items()]
        df = pd.concat(frames, ignore_index=True)
        labels = np.array(list(sizes)) if len({type(k) for k in sizes}) == 1 else None
        if labels is None or labels.ndim != 1:  # mixed or tuple labels: keep the objects
            labels = np.empty(len(sizes), dtype=object)
            for i, k in enumerate(sizes):
                labels[i] = k
        env = np.repeat(labels, [len(f) for f in frames])
        return df.loc[:, list(self.predictors)], df[self.target].to_numpy(), env

    # --------------------------------------------------------------------- truth
    def parents(self) -> set[str]:
        """Direct causes of the target."""
        return set(self._graph.predecessors(self.target))

    def children(self) -> set[str]:
        """Direct effects of the target."""
        return set(self._graph.successors(self.target))

    def ancestors(self) -> set[str]:
        """All causes of the target."""
        return set(nx.ancestors(self._graph, self.target))

    def descendants(self) -> set[str]:
        """All effects of the target."""
        return set(nx.descendants(self._graph, self.target))

    def markov_blanket(self) -> set[str]:
        """Parents, children and the children's other parents of the target."""
        spouses = {p for c in self.children() for p in self._graph.predecessors(c)}
        return (self.parents() | self.children() | spouses) - {self.target}

    def feature_indices(self, names: Iterable[str]) -> list[int]:
        """Sorted column indices in ``X`` (i.e. in ``predictors``) of ``names``.

        Examples
        --------
        >>> scm = SCM.from_weights({("A", "Y"): 1.0, ("Y", "B"): 1.0}, target="Y")
        >>> scm.feature_indices(scm.children())
        [1]
        """
        names = list(names)
        missing = [v for v in names if v not in self.predictors]
        if missing:
            raise ValueError(f"names must be predictors (not the target), unknown: {missing!r}")
        return sorted(self.predictors.index(v) for v in names)

    def feature_names(self, indices: Iterable[int]) -> set[str]:
        """Names of the ``X`` columns at ``indices``."""
        indices = list(indices)
        if not all(_is_int(i) and 0 <= i < len(self.predictors) for i in indices):
            raise ValueError(f"indices must be ints in [0, {len(self.predictors)}), got {indices}")
        return {self.predictors[int(i)] for i in indices}

    def _augmented(self, interventions: InterventionsLike) -> nx.DiGraph:
        targets = intervened_variables(interventions)
        if targets - set(self.variables):
            raise ValueError(f"interventions name unknown variables "
                             f"{sorted(targets - set(self.variables))}")
        aug = nx.DiGraph(self._graph)
        aug.add_node(_ENV)
        aug.add_edges_from((_ENV, v) for v in targets)
        return aug

    def _dsep(self, aug: nx.DiGraph, S: set[str]) -> bool:
        if hasattr(nx, "is_d_separator"):  # networkx >= 3.3
            return bool(nx.is_d_separator(aug, {_ENV}, {self.target}, S))
        return bool(nx.d_separated(aug, {_ENV}, {self.target}, S))  # pragma: no cover

    def is_invariant(self, S: Iterable[str | int], interventions: InterventionsLike) -> bool:
        """Whether ``P(target | X_S)`` is the same in all environments.

        Criterion: add an environment node ``E`` with an edge ``E -> v`` for every
        variable ``v`` intervened on in any environment; ``S`` is invariant iff
        ``E`` and the target are d-separated given ``S`` in this augmented graph.
        By the Markov property of the augmented model, d-separation implies
        invariance for any SCM (linear or not, any intervention kind); the
        converse holds for generic (faithful) parameters. An intervention on the
        target makes every set non-invariant. The parents of the target are
        invariant whenever the target is not intervened on.

        Parameters
        ----------
        S : iterable of str or int
            Predictor names, or column indices into ``X``.
        interventions : mapping of label -> interventions, or iterable
            As for [`sample_environments`][icp_rl.causal.scm.SCM.sample_environments], or
            Interventions / variable names.

        Examples
        --------
        >>> scm = SCM.from_weights({("X0", "Y"): 1.0, ("Y", "X1"): 1.0}, target="Y")
        >>> ivs = {1: [Intervention("shift", "X1", shift=2.0)]}
        >>> scm.is_invariant({"X0"}, ivs), scm.is_invariant({"X0", "X1"}, ivs)
        (True, False)
        """
        S = list(S)
        names = self.feature_names([s for s in S if _is_int(s)])
        for s in (s for s in S if not _is_int(s)):
            if s not in self.predictors:
                raise ValueError(f"S must hold predictor names or X column indices, got {s!r}")
            names.add(s)
        return self._dsep(self._augmented(interventions), names)

    def invariant_sets(self, interventions: InterventionsLike, *,
                       max_size: int | None = None) -> list[frozenset[str]]:
        """All invariant subsets of ``predictors`` (see
        [`is_invariant`][icp_rl.causal.scm.SCM.is_invariant]).

        Subsets of size <= ``max_size`` (default: all), ordered by size then name.

        Examples
        --------
        >>> scm = SCM.from_weights({("X0", "Y"): 1.0, ("Y", "X1"): 1.0}, target="Y")
        >>> [sorted(s) for s in scm.invariant_sets([Intervention("shift", "X0", shift=1.0)])]
        [['X0'], ['X0', 'X1']]
        """
        p = len(self.predictors)
        k = p if max_size is None else min(_pos_int(max_size, "max_size", 0), p)
        if sum(math.comb(p, r) for r in range(k + 1)) > 2**20:
            raise ValueError(f"too many subsets of {p} predictors; pass a smaller max_size")
        aug = self._augmented(interventions)
        return [frozenset(c) for r in range(k + 1)
                for c in itertools.combinations(sorted(self.predictors), r)
                if self._dsep(aug, set(c))]

    def oracle_icp(self, interventions: InterventionsLike) -> frozenset[str]:
        """ICP's output under a perfect invariance oracle: the intersection of all
        invariant sets (empty if none). Always a subset of
        [`parents`][icp_rl.causal.scm.SCM.parents]."""
        sets = self.invariant_sets(interventions)
        return frozenset.intersection(*sets) if sets else frozenset()


LinearSCM = SCM
"""Alias of [`SCM`][icp_rl.causal.scm.SCM] (linear unless a ``nonlinearity`` is given)."""
