"""How well a state abstraction generalises: least-squares models on phi(x) versus x.

Given training transitions and a set of state columns, fit by least squares (with an
intercept) a reward model ``r ~ phi(x)``, a dynamics model ``phi(x') ~ phi(x)`` of the
*causal* next state, and a linear value function by LSTD(0); then measure their errors on
held-out transitions. Comparing the fit on the selected columns with the fit on every
column shows what spurious variables cost out of distribution.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..rl.transitions import TransitionTable

__all__ = ["LinearModels", "fit_linear_models", "evaluate_linear_models"]


def _design(X: np.ndarray) -> np.ndarray:
    return np.column_stack([np.ones(len(X)), X])


@dataclass(frozen=True)
class LinearModels:
    """Least-squares reward, dynamics and value models on a subset of state columns.

    Attributes
    ----------
    columns : tuple of int
        State columns the models read (the abstraction phi).
    target_columns : tuple of int
        Next-state columns the dynamics model predicts.
    reward_coef : ndarray of shape (1 + len(columns),)
        Intercept first.
    dynamics_coef : ndarray of shape (1 + len(columns), len(target_columns))
    value_coef : ndarray of shape (1 + len(columns),)
        LSTD(0) solution for discount ``gamma``.
    gamma : float
    """

    columns: tuple[int, ...]
    target_columns: tuple[int, ...]
    reward_coef: np.ndarray
    dynamics_coef: np.ndarray
    value_coef: np.ndarray
    gamma: float

    def features(self, observations: np.ndarray) -> np.ndarray:
        return _design(np.asarray(observations)[:, list(self.columns)])


def fit_linear_models(table: TransitionTable, columns: Sequence[int],
                      target_columns: Sequence[int], *, gamma: float = 0.9,
                      ridge: float = 1e-8) -> LinearModels:
    """Fit the three models on ``table`` using the state columns ``columns``.

    Parameters
    ----------
    table : TransitionTable
    columns : sequence of int
        The abstraction: which state columns the models may use.
    target_columns : sequence of int
        Which next-state columns the dynamics model predicts (the causal state).
    gamma : float, default 0.9
        Discount of the value function.
    ridge : float
        Tiny ridge term for numerical stability of LSTD.

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.rl import TransitionTable
    >>> rng = np.random.default_rng(0)
    >>> x = rng.normal(size=(500, 2)); nxt = x + rng.normal(size=(500, 2))
    >>> t = TransitionTable(x, np.zeros((500, 0)), 2 * x[:, 0], nxt, environment=0)
    >>> m = fit_linear_models(t, [0], [0])
    >>> bool(abs(m.reward_coef[1] - 2) < 1e-9)
    True
    """
    if not 0 <= gamma < 1:
        raise ValueError(f"gamma must lie in [0, 1), got {gamma}")
    columns = tuple(int(c) for c in columns)
    target_columns = tuple(int(c) for c in target_columns)
    F = _design(table.observations[:, list(columns)])
    Fn = _design(table.next_observations[:, list(columns)])
    reward_coef = np.linalg.lstsq(F, table.rewards, rcond=None)[0]
    Y = table.next_observations[:, list(target_columns)]
    dynamics_coef = np.linalg.lstsq(F, Y, rcond=None)[0].reshape(F.shape[1], len(target_columns))
    # LSTD(0): A w = b with A = F'(F - gamma F_next), b = F' r (terminal steps: no bootstrap).
    cont = (~table.terminated).astype(float)[:, None]
    A = F.T @ (F - gamma * cont * Fn) + ridge * np.eye(F.shape[1])
    b = F.T @ table.rewards
    value_coef = np.linalg.solve(A, b)
    return LinearModels(columns, target_columns, reward_coef, dynamics_coef, value_coef, gamma)


def evaluate_linear_models(models: LinearModels, table: TransitionTable) -> dict[str, float]:
    """Mean squared errors of the models on ``table``.

    Returns ``reward_mse``, ``dynamics_mse`` (averaged over the target columns) and
    ``bellman_mse``: the mean squared TD error ``r + gamma V(x') - V(x)`` of the value model.
    """
    F = models.features(table.observations)
    Fn = models.features(table.next_observations)
    reward_err = table.rewards - F @ models.reward_coef
    Y = table.next_observations[:, list(models.target_columns)]
    dyn_err = Y - F @ models.dynamics_coef
    cont = (~table.terminated).astype(float)
    td = table.rewards + models.gamma * cont * (Fn @ models.value_coef) - F @ models.value_coef
    return {
        "reward_mse": float(np.mean(reward_err ** 2)),
        "dynamics_mse": float(np.mean(dyn_err ** 2)) if dyn_err.size else 0.0,
        "bellman_mse": float(np.mean(td ** 2)),
    }
