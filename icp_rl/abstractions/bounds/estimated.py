"""The paper's bound ingredients estimated from transitions, for any abstraction.

For an encoder ``phi`` (a linear selection of state columns, a trained neural encoder, any
callable on observations), a latent model ``(f, R)`` of it (the encoder's own, or by
default least squares ``phi(x') ~ [1, phi(x), a]`` and ``r ~ [1, phi(x), a]`` fitted on the
training transitions) and held-out transitions of one or more environments, report per
environment:

* ``J_R``: ``|R(phi(x), a, phi(x')) - r|`` over held-out transitions (max, mean, 95th
  percentile). The max estimates ``J_R^inf`` from below (a sample of the states) and
  includes reward noise;
* ``J_D``: ``||f(phi(x), a) - phi(x')||``. For a deterministic model ``f`` the distance
  ``W1(delta_f, phi_# P(x, a)) = E ||f - phi(x')||``, so the mean is an unbiased estimate
  of ``E_x W1``; the max over single transitions also contains the spread of
  ``phi_# P(x, a)`` and so tends to overstate ``J_D^inf``;
* ``W1`` between the training embeddings (all training environments pooled) and the
  environment's embeddings, on subsamples of at most ``max_w1_samples`` points each: exact
  with POT (``ot.emd2``) when installed or with scipy's LP when small enough, else the
  sliced estimator, a lower bound (the report names the method used);
* Theorem 2's right-hand side ``delta + 2 L W1`` with ``delta`` the training ``J_D`` (max)
  and ``L`` the Lipschitz constant of the model ``f`` in ``z`` (exact for the linear model:
  the spectral norm of its ``z`` block; else the largest finite-difference ratio over
  random pairs of training embeddings, a lower bound). The theorem also needs the true
  dynamics to be L-Lipschitz in ``phi``, which data alone cannot check: read it as a
  diagnostic, not a guarantee;
* with ``gamma`` and ``value_lipschitz`` given, Theorem 3's
  ``(J_R + gamma L_V J_D) / (1 - gamma)`` from the max estimates.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ...causal.results.base import ResultBase
from ...rl.transitions import TransitionTable
from .exact import embed
from .wasserstein import LP_MAX_CELLS, have_pot, sliced_wasserstein1, wasserstein1

__all__ = ["EnvironmentDiagnostics", "GeneralizationReport", "generalization_report",
           "LinearLatentModel"]


def _tables(name: str, data: Any) -> list[tuple[Any, TransitionTable]]:
    if isinstance(data, TransitionTable):
        return [(label, data.select(data.environment == label))
                if len(data.environment_labels) > 1 else (label, data)
                for label in data.environment_labels]
    if isinstance(data, Mapping):
        items = list(data.items())
    elif isinstance(data, Sequence) and not isinstance(data, (str, bytes)):
        items = [(None, t) for t in data]
    else:
        raise TypeError(f"{name} must be a TransitionTable, a mapping {{label: table}} or a "
                        f"sequence of tables, got {type(data).__name__}")
    out = []
    for label, t in items:
        if not isinstance(t, TransitionTable):
            raise TypeError(f"{name} holds a {type(t).__name__}, expected TransitionTable")
        if label is None:
            out.extend(_tables(name, t))
        else:
            out.append((label, t))
    if not out or any(len(t) == 0 for _, t in out):
        raise ValueError(f"{name} holds no transitions (or an empty environment)")
    return out


def _design(Z: np.ndarray, A: np.ndarray) -> np.ndarray:
    return np.column_stack([np.ones(len(Z)), Z, A])


@dataclass(frozen=True)
class LinearLatentModel:
    """Least-squares latent model ``z' ~ [1, z, a]`` and ``r ~ [1, z, a]``."""

    dynamics_coef: np.ndarray
    reward_coef: np.ndarray
    z_dim: int

    @classmethod
    def fit(cls, Z: np.ndarray, A: np.ndarray, R: np.ndarray, Z2: np.ndarray,
            ridge: float = 1e-8) -> LinearLatentModel:
        X = _design(Z, A)
        G = X.T @ X + ridge * np.eye(X.shape[1])
        return cls(np.linalg.solve(G, X.T @ Z2), np.linalg.solve(G, X.T @ R), Z.shape[1])

    def dynamics(self, Z: np.ndarray, A: np.ndarray) -> np.ndarray:
        return _design(Z, A) @ self.dynamics_coef

    def reward(self, Z: np.ndarray, A: np.ndarray, Z2: np.ndarray) -> np.ndarray:
        return _design(Z, A) @ self.reward_coef

    @property
    def lipschitz(self) -> float:
        """Spectral norm of the ``z`` block: the exact Lipschitz constant of ``f`` in z."""
        block = self.dynamics_coef[1:1 + self.z_dim]
        return float(np.linalg.norm(block, 2)) if block.size else 0.0


@dataclass(frozen=True)
class EnvironmentDiagnostics:
    """Estimated bound ingredients on one environment's held-out transitions."""

    environment: Any
    n_transitions: int
    seen_in_training: bool
    j_r_max: float
    j_r_mean: float
    j_r_q95: float
    j_d_max: float
    j_d_mean: float
    j_d_q95: float
    w1: float
    w1_method: str
    model_error_bound: float
    value_bound: float | None


@dataclass(frozen=True)
class GeneralizationReport(ResultBase):
    """Per-environment estimates of ``J_R``, ``J_D``, ``W1`` and the paper's bounds.

    Attributes
    ----------
    environments : tuple of EnvironmentDiagnostics
    delta : float
        Max ``J_D`` on the training transitions (Theorem 2's ``delta``).
    dynamics_lipschitz : float
        Lipschitz constant of the latent dynamics model in ``z``.
    training_environments : tuple
    notes : tuple of str

    The report follows the contract of
    [`ResultBase`][icp_rl.causal.results.base.ResultBase]: ``to_frame`` has one row per
    environment; no ``plot``.
    """

    environments: tuple[EnvironmentDiagnostics, ...]
    delta: float
    dynamics_lipschitz: float
    lipschitz_method: str
    training_environments: tuple
    gamma: float | None = None
    value_lipschitz: float | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    def __getitem__(self, label: Any) -> EnvironmentDiagnostics:
        for row in self.environments:
            if row.environment == label:
                return row
        raise KeyError(f"no environment {label!r} in the report; have "
                       f"{[r.environment for r in self.environments]}")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dictionary."""
        def plain(v: Any) -> Any:
            if isinstance(v, (float, np.floating)):
                return float(v) if np.isfinite(v) else None
            if isinstance(v, (int, str, bool)) or v is None:
                return v
            return str(v)
        return {
            "delta": plain(self.delta), "dynamics_lipschitz": plain(self.dynamics_lipschitz),
            "lipschitz_method": self.lipschitz_method,
            "training_environments": [plain(e) for e in self.training_environments],
            "gamma": self.gamma, "value_lipschitz": self.value_lipschitz,
            "environments": [{k: plain(v) for k, v in asdict(r).items()}
                             for r in self.environments],
            "notes": list(self.notes),
        }

    def to_frame(self):
        """One row per environment (a pandas DataFrame)."""
        import pandas as pd

        return pd.DataFrame([asdict(r) for r in self.environments])

    def summary_frame(self):
        """Same as ``to_frame()``: the report estimates no coefficients, its table is the
        per-environment diagnostics (``J_R``, ``J_D``, ``W1`` and the bounds)."""
        return self.to_frame()

    def summary(self) -> str:
        """A readable table."""
        lines = [
            "Generalisation diagnostics (Zhang, Lyle et al. 2020, Theorems 2 and 3)",
            f"  training environments: {list(self.training_environments)}   delta (train "
            f"J_D max): {self.delta:.4g}   L(f): {self.dynamics_lipschitz:.4g} "
            f"({self.lipschitz_method})",
            f"  {'environment':<14}{'n':>7}{'seen':>6}{'J_R mean':>10}{'J_R max':>10}"
            f"{'J_D mean':>10}{'J_D max':>10}{'W1':>9}{'d+2LW1':>10}",
        ]
        for r in self.environments:
            lines.append(
                f"  {str(r.environment):<14}{r.n_transitions:>7}{str(r.seen_in_training):>6}"
                f"{r.j_r_mean:>10.4g}{r.j_r_max:>10.4g}{r.j_d_mean:>10.4g}{r.j_d_max:>10.4g}"
                f"{r.w1:>9.4g}{r.model_error_bound:>10.4g}")
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)


def _subsample(Z: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    return Z if len(Z) <= k else Z[rng.choice(len(Z), size=k, replace=False)]


def _empirical_lipschitz(dynamics: Callable, Z: np.ndarray, A: np.ndarray,
                         rng: np.random.Generator, n_pairs: int = 2000) -> float:
    i = rng.integers(0, len(Z), size=n_pairs)
    j = rng.integers(0, len(Z), size=n_pairs)
    fz = np.asarray(dynamics(Z[i], A[i]), dtype=np.float64)
    fz2 = np.asarray(dynamics(Z[j], A[i]), dtype=np.float64)   # same action, other state
    d = np.linalg.norm(Z[i] - Z[j], axis=1)
    keep = d > 1e-9
    return float((np.linalg.norm(fz - fz2, axis=1)[keep] / d[keep]).max()) \
        if keep.any() else 0.0


def generalization_report(encode: Any, train: Any, heldout: Any, *,
                          dynamics: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                          reward: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
                          | None = None,
                          gamma: float | None = None, value_lipschitz: float | None = None,
                          w1_method: str = "auto", max_w1_samples: int = 1000,
                          seed: int = 0) -> GeneralizationReport:
    """Estimate ``J_R``, ``J_D``, ``W1`` and the paper's bounds from transitions.

    Parameters
    ----------
    encode : callable, column indices or (d, k) matrix
        The abstraction ``phi`` applied to (n, d) observation arrays.
    train : TransitionTable, mapping {label: table} or sequence of tables
        Training transitions: they fit the default linear latent model and give the
        training embedding distribution and ``delta``.
    heldout : same types
        Held-out transitions; one report row per environment label (seen or new).
    dynamics : callable ``(Z, A) -> Z'``, optional
        The abstraction's latent dynamics; default least squares on ``train``.
    reward : callable ``(Z, A, Z') -> r``, optional
        Its reward model; default least squares ``r ~ [1, z, a]`` on ``train``.
    gamma, value_lipschitz : float, optional
        Discount and Lipschitz constant of the value function, for Theorem 3's bound.
    w1_method : {"auto", "pot", "lp", "sliced"}
    max_w1_samples : int
        Subsample size per side for ``W1``.
    seed : int

    Returns
    -------
    GeneralizationReport

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.rl import TransitionTable
    >>> rng = np.random.default_rng(0)
    >>> def env(shift, n=150):
    ...     x = rng.normal(size=(n, 2)) + [0.0, shift]
    ...     return TransitionTable(x, np.zeros((n, 0)), x[:, 0], 0.5 * x, environment=shift)
    >>> rep = generalization_report([0], env(0.0), {"same": env(0.0), "shifted": env(3.0)})
    >>> rep["same"].j_r_max < 1e-8, rep["shifted"].j_r_max < 1e-8  # phi = x1 suffices
    (True, True)
    >>> rep2 = generalization_report([0, 1], env(0.0), {"shifted": env(3.0)})
    >>> bool(rep2["shifted"].w1 > 2.5)   # the spurious column moves the embeddings
    True
    """
    if isinstance(max_w1_samples, bool) or not isinstance(max_w1_samples, (int, np.integer)) \
            or max_w1_samples < 2:
        raise ValueError(f"max_w1_samples must be an int >= 2, got {max_w1_samples!r}")
    if gamma is not None and not 0 <= gamma < 1:
        raise ValueError(f"gamma must lie in [0, 1), got {gamma}")
    if (gamma is None) != (value_lipschitz is None):
        raise ValueError("give both gamma and value_lipschitz for the value bound, or neither")
    rng = np.random.default_rng(seed)
    train_tables = _tables("train", train)
    test_tables = _tables("heldout", heldout)
    tr = TransitionTable.concatenate([t for _, t in train_tables]) if len(train_tables) > 1 \
        else train_tables[0][1]
    for label, t in test_tables:
        if t.state_dim != tr.state_dim or t.action_dim != tr.action_dim:
            raise ValueError(f"heldout environment {label!r} has state/action dimensions "
                             f"({t.state_dim}, {t.action_dim}), train "
                             f"({tr.state_dim}, {tr.action_dim})")
    phi = encode if callable(encode) else (lambda X, _p=encode: embed(_p, X))
    Z, Z2 = embed(phi, tr.observations), embed(phi, tr.next_observations)
    notes = []
    linear = None
    if dynamics is None or reward is None:
        linear = LinearLatentModel.fit(Z, tr.actions, tr.rewards, Z2)
        notes.append("default least-squares latent model on the training transitions: "
                     + ", ".join(n for n, f in (("dynamics", dynamics), ("reward", reward))
                                 if f is None))
    dyn = dynamics if dynamics is not None else linear.dynamics
    rew = reward if reward is not None else linear.reward
    if dynamics is None:
        lip, lip_method = linear.lipschitz, "exact (linear model)"
    else:
        lip, lip_method = _empirical_lipschitz(dyn, Z, tr.actions, rng), \
            "finite differences over 2000 random training pairs (a lower bound)"

    def errors(table: TransitionTable) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z, z2 = embed(phi, table.observations), embed(phi, table.next_observations)
        jr = np.abs(np.asarray(rew(z, table.actions, z2), dtype=np.float64).reshape(-1)
                    - table.rewards)
        jd = np.linalg.norm(np.asarray(dyn(z, table.actions), dtype=np.float64) - z2, axis=1)
        return jr, jd, z

    delta = float(errors(tr)[1].max())
    z_train = _subsample(Z, max_w1_samples, rng)
    train_labels = tuple(label for label, _ in train_tables)
    rows = []
    for label, table in test_tables:
        jr, jd, z = errors(table)
        z_test = _subsample(z, max_w1_samples, rng)
        method = w1_method
        if method == "auto":
            method = "pot" if have_pot() else \
                ("lp" if len(z_train) * len(z_test) <= LP_MAX_CELLS else "sliced")
        w1 = sliced_wasserstein1(z_train, z_test, seed=seed) if method == "sliced" else \
            wasserstein1(z_train, z_test, method=method)
        bound2 = delta + 2 * lip * w1
        vb = None if gamma is None else \
            float((jr.max() + gamma * value_lipschitz * jd.max()) / (1 - gamma))
        rows.append(EnvironmentDiagnostics(
            label, len(table), label in train_labels, float(jr.max()), float(jr.mean()),
            float(np.quantile(jr, 0.95)), float(jd.max()), float(jd.mean()),
            float(np.quantile(jd, 0.95)), float(w1), method, float(bound2), vb))
        if method == "sliced":
            notes.append(f"W1 of {label!r} is the sliced estimate (a lower bound of W1)")
    return GeneralizationReport(tuple(rows), delta, float(lip), lip_method, train_labels,
                                gamma, value_lipschitz, tuple(notes))
