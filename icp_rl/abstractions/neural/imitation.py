"""Behaviour cloning from rich observations across environments (the paper's imitation
experiment, Sec. 6.3): an action head ``pi(z) -> a`` on the encoders of neural MISA and of
its baselines, trained on expert ``(observation, action)`` pairs of several environments
(e.g. cameras) and scored by the action error on environments never seen in training.

* [`MISABehaviourCloning`][icp_rl.abstractions.neural.imitation.MISABehaviourCloning]: neural
  MISA (Algorithm 2: invariant ``phi``, environment-specific ``psi_e``, latent dynamics,
  reward model, adversarial environment classifier) with the behaviour-cloning loss
  ``mse(pi(phi(x)), a)`` added to its shared objective: the action is predicted from the
  invariant latent alone;
* [`PooledBehaviourCloning`][icp_rl.abstractions.neural.imitation.PooledBehaviourCloning]:
  one encoder and head fitted on every environment pooled (plain behaviour cloning when the
  config's model-loss weights ``dynamics_weight``, ``latent_weight``, ``alpha_R`` are 0, see
  [`bc_config`][icp_rl.abstractions.neural.imitation.bc_config]);
* ``SingleEnvironmentBehaviourCloning``: the same on one environment only;
* [`IRMBehaviourCloning`][icp_rl.abstractions.neural.imitation.IRMBehaviourCloning]: pooled
  behaviour cloning with the IRMv1 penalty (Arjovsky et al. 2019) on each environment's
  action risk.

The data are [`TransitionTable`][icp_rl.rl.TransitionTable]s as for the model
classes (observations flattened; actions are the expert's labels). All classes add
``predict_actions`` and ``action_error`` to the interface of
[`NeuralMISA`][icp_rl.abstractions.neural.NeuralMISA] (``fit``, ``encode``, ``save``/``load``
with ``weights_only=True``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from ...rl.transitions import TransitionTable
from .baselines import IRMModel, PooledModel, select_one_environment
from .config import MISAConfig, split_environments
from .misa import NeuralMISA
from .model import Batch, MISANetwork, misa_eval_terms, misa_step, mlp, mse

__all__ = ["MISABehaviourCloning", "PooledBehaviourCloning",
           "SingleEnvironmentBehaviourCloning", "IRMBehaviourCloning", "bc_config"]


def bc_config(**changes: Any) -> MISAConfig:
    """A ``MISAConfig`` for plain behaviour cloning: the model-loss weights
    (``dynamics_weight``, ``latent_weight``, ``alpha_R``, ``reconstruction_weight``) are 0,
    so the pooled, single-environment and IRM classes fit the action loss alone.

    Examples
    --------
    >>> from icp_rl.abstractions.neural.imitation import bc_config
    >>> cfg = bc_config(z_dim=8)
    >>> cfg.z_dim, cfg.dynamics_weight, cfg.alpha_R
    (8, 0.0, 0.0)
    """
    base = {"dynamics_weight": 0.0, "latent_weight": 0.0, "alpha_R": 0.0,
            "reconstruction_weight": 0.0}
    base.update(changes)
    return MISAConfig(**base)


def _check_head(head_hidden: Any, bc_weight: Any) -> tuple[tuple[int, ...], float]:
    try:
        hidden = tuple(int(h) for h in head_hidden)
    except (TypeError, ValueError):
        raise TypeError(f"head_hidden must be a sequence of layer widths, got "
                        f"{head_hidden!r}") from None
    if any(h < 1 for h in hidden):
        raise ValueError(f"head_hidden widths must be >= 1, got {hidden}")
    if isinstance(bc_weight, bool) or not isinstance(bc_weight, (int, float)) or \
            not np.isfinite(bc_weight) or bc_weight <= 0:
        raise ValueError(f"bc_weight must be a finite number > 0, got {bc_weight!r}")
    return hidden, float(bc_weight)


class _ActionHead:
    """Adds the action head ``pi: z -> a`` to a model of ``icp_rl.abstractions.neural``."""

    network: MISANetwork
    config: MISAConfig
    action_dim: int

    def _setup_head(self, head_hidden: Sequence[int], bc_weight: float) -> None:
        self.head_hidden, self.bc_weight = _check_head(head_hidden, bc_weight)

    def _head_kwargs(self) -> dict[str, Any]:
        return {"head_hidden": list(self.head_hidden), "bc_weight": self.bc_weight}

    def _make_network(self) -> MISANetwork:
        net = super()._make_network()  # type: ignore[misc]
        net.action_head = mlp(self.config.z_dim, self.head_hidden, self.action_dim)
        return net

    def _make_optimizers(self) -> dict[str, torch.optim.Optimizer]:
        opts = super()._make_optimizers()  # type: ignore[misc]
        opts["shared"].add_param_group({"params": list(self.network.action_head.parameters())})
        return opts

    def _loss_weights(self) -> dict[str, float]:
        return {**super()._loss_weights(), "action": self.bc_weight}  # type: ignore[misc]

    def _action_term(self, z: torch.Tensor, b: Batch) -> torch.Tensor:
        return mse(self.network.action_head(z), b.a)

    def predict_actions(self, observations: Any) -> np.ndarray:
        """The action ``pi(phi(x))`` for each observation.

        Parameters
        ----------
        observations : array-like of shape (n, prod(observation_shape)) or
            (n, *observation_shape), or a TransitionTable (its observations)

        Returns
        -------
        numpy.ndarray of shape (n, action_dim)
        """
        with self._threads(), torch.no_grad():  # type: ignore[attr-defined]
            z = torch.as_tensor(self._encode(observations), dtype=torch.float32,
                                device=self.device)  # type: ignore[attr-defined]
            return self.network.action_head(z).cpu().numpy().astype(np.float64)

    def action_error(self, data: Any, *, per_environment: bool = False
                     ) -> float | dict[Any, float]:
        """Mean squared action error (mean over rows and action dimensions) on ``data``
        (environments seen in training or not).

        Parameters
        ----------
        data : TransitionTable, mapping {label: TransitionTable} or sequence of tables
            Observations with the expert's actions.
        per_environment : bool
            Return ``{label: error}`` for each environment of ``data`` instead of the error
            over all rows.
        """
        out: dict[Any, float] = {}
        total, n = 0.0, 0
        for label, table in split_environments(data):
            self._check_table(table)  # type: ignore[attr-defined]
            sq = (self.predict_actions(table.observations) - table.actions) ** 2
            out[label] = float(sq.mean())
            total, n = total + float(sq.mean(1).sum()), n + len(sq)
        return out if per_environment else total / n


class MISABehaviourCloning(_ActionHead, NeuralMISA):
    """Neural MISA with an action head on the invariant latent (the paper's imitation model).

    Each step is one step of Algorithm 2 (see
    [`NeuralMISA`][icp_rl.abstractions.neural.NeuralMISA]) whose shared objective
    (``phi``, ``f_s``, decoder, reward model and now ``pi``) also holds
    ``action = bc_weight * mse(pi(phi(x)), a)``; the environment classifier's entropy keeps
    ``phi`` from encoding which environment (camera) an observation came from, and the
    environment-specific ``psi_e`` takes up what only one environment's pixels need.

    Parameters
    ----------
    observation_shape, action_dim, n_environments, config
        As for [`NeuralMISA`][icp_rl.abstractions.neural.NeuralMISA].
    head_hidden : sequence of int
        Hidden widths of the action head (ReLU MLP).
    bc_weight : float
        Weight of the action loss in the shared objective.

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.rl import TransitionTable
    >>> from icp_rl.abstractions.neural import MISAConfig
    >>> from icp_rl.abstractions.neural.imitation import MISABehaviourCloning
    >>> rng = np.random.default_rng(0)
    >>> x = rng.normal(size=(200, 4)); a = np.tanh(x[:, :1])
    >>> data = TransitionTable(x, a, x[:, 0], x, environment=np.repeat(["c1", "c2"], 100))
    >>> cfg = MISAConfig(z_dim=2, h_dim=2, hidden_sizes=(16,), dynamics_hidden=(16,),
    ...                  classifier_hidden=(8,), batch_size=16)
    >>> model = MISABehaviourCloning(4, 1, 2, cfg, head_hidden=(16,))
    >>> history = model.fit(data, 5, seed=0, progress=False)
    >>> len(history["action"]), model.predict_actions(x[:3]).shape
    (5, (3, 1))
    """

    _kind = "misa_bc"
    _init_kwargs_names = ("n_environments", "head_hidden", "bc_weight")

    def __init__(self, observation_shape: int | Sequence[int], action_dim: int,
                 n_environments: int, config: MISAConfig | None = None, *,
                 head_hidden: Sequence[int] = (200, 200), bc_weight: float = 1.0) -> None:
        self._setup_head(head_hidden, bc_weight)
        super().__init__(observation_shape, action_dim, n_environments, config)

    def _init_kwargs(self) -> dict[str, Any]:
        return {"n_environments": self.n_environments, **self._head_kwargs()}

    def _train_step(self, b: Batch) -> dict[str, torch.Tensor]:
        def auxiliary(z: torch.Tensor, batch: Batch) -> dict[str, torch.Tensor]:
            return {"action": self.bc_weight * self._action_term(z, batch)}

        return misa_step(self.network, b, self.config, self._update,
                         self.alpha_C_at(self.steps_trained), auxiliary=auxiliary)

    def _eval_terms(self, b: Batch) -> dict[str, torch.Tensor]:
        terms = misa_eval_terms(self.network, b, self.config)
        terms["action"] = self._action_term(self.network.phi(b.x), b)
        return terms


class _PooledHead(_ActionHead):
    """The action head on a pooled model (pooled or IRM): its constructor, and the action
    term among the model's predictions."""

    def __init__(self, observation_shape: int | Sequence[int], action_dim: int,
                 n_environments: int | None = None, config: MISAConfig | None = None, *,
                 head_hidden: Sequence[int] = (200, 200), bc_weight: float = 1.0) -> None:
        self._setup_head(head_hidden, bc_weight)
        super().__init__(observation_shape, action_dim, n_environments, config)

    def _init_kwargs(self) -> dict[str, Any]:
        return {**super()._init_kwargs(), **self._head_kwargs()}

    def _predictions(self, b: Batch) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
        out = super()._predictions(b)  # type: ignore[misc]
        out["action"] = (self.network.action_head(self.network.phi(b.x)), b.a)
        return out


class PooledBehaviourCloning(_PooledHead, PooledModel):
    """Behaviour cloning on every environment pooled: one encoder ``phi`` and action head
    ``pi``, loss ``bc_weight * mse(pi(phi(x)), a)`` plus the pooled model's prediction terms
    weighted by the config (0 with [`bc_config`][icp_rl.abstractions.neural.imitation.bc_config]:
    plain behaviour cloning). Batches hold ``batch_size`` rows of each environment.

    Parameters
    ----------
    observation_shape, action_dim, config
        As for [`NeuralMISA`][icp_rl.abstractions.neural.NeuralMISA].
    n_environments : int, optional
        Most environments ``fit`` accepts (default: no limit).
    head_hidden, bc_weight
        As for [`MISABehaviourCloning`][icp_rl.abstractions.neural.imitation.MISABehaviourCloning].

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.rl import TransitionTable
    >>> from icp_rl.abstractions.neural.imitation import PooledBehaviourCloning, bc_config
    >>> rng = np.random.default_rng(0)
    >>> x = rng.normal(size=(100, 3)); a = np.tanh(x[:, :1])
    >>> data = TransitionTable(x, a, x[:, 0], x, environment=np.repeat([0, 1], 50))
    >>> cfg = bc_config(z_dim=4, hidden_sizes=(16,), batch_size=16)
    >>> model = PooledBehaviourCloning(3, 1, config=cfg, head_hidden=(16,))
    >>> _ = model.fit(data, 3, seed=0, progress=False)
    >>> sorted(model.action_error(data, per_environment=True))
    [0, 1]
    """

    _kind = "pooled_bc"
    _init_kwargs_names = ("n_environments", "head_hidden", "bc_weight")


class SingleEnvironmentBehaviourCloning(PooledBehaviourCloning):
    """[`PooledBehaviourCloning`][icp_rl.abstractions.neural.imitation.PooledBehaviourCloning]
    fitted on one environment only (the single-camera baseline).

    Parameters
    ----------
    observation_shape, action_dim, config, head_hidden, bc_weight
        As for
        [PooledBehaviourCloning][icp_rl.abstractions.neural.imitation.PooledBehaviourCloning].
    n_environments : int, optional
        Accepted for a uniform constructor; ignored.
    environment : label, optional
        The environment to train on; default the first one in the data of the first ``fit``.

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.rl import TransitionTable
    >>> from icp_rl.abstractions.neural.imitation import (SingleEnvironmentBehaviourCloning,
    ...                                                   bc_config)
    >>> x = np.random.default_rng(0).normal(size=(100, 3)); a = x[:, :1]
    >>> data = TransitionTable(x, a, x[:, 0], x, environment=np.repeat(["c1", "c2"], 50))
    >>> model = SingleEnvironmentBehaviourCloning(3, 1, config=bc_config(z_dim=2,
    ...     hidden_sizes=(8,), batch_size=8), head_hidden=(8,), environment="c2")
    >>> _ = model.fit(data, 2, seed=0, progress=False)
    >>> model.environment_labels
    ['c2']
    """

    _kind = "single_bc"
    _init_kwargs_names = ("n_environments", "head_hidden", "bc_weight", "environment")

    def __init__(self, observation_shape: int | Sequence[int], action_dim: int,
                 n_environments: int | None = None, config: MISAConfig | None = None, *,
                 head_hidden: Sequence[int] = (200, 200), bc_weight: float = 1.0,
                 environment: Any = None) -> None:
        self.environment = environment
        super().__init__(observation_shape, action_dim, 1, config, head_hidden=head_hidden,
                         bc_weight=bc_weight)

    def _init_kwargs(self) -> dict[str, Any]:
        return {**super()._init_kwargs(), "environment": self.environment}

    def _select(self, envs: list[tuple[Any, TransitionTable]]
                ) -> list[tuple[Any, TransitionTable]]:
        return select_one_environment(self, envs)


class IRMBehaviourCloning(_PooledHead, IRMModel):
    """Pooled behaviour cloning with the IRMv1 penalty (Arjovsky et al. 2019): each
    environment's risk (the action loss, plus any model terms the config weights) at a dummy
    scale ``w = 1`` of the predictions, penalty ``mean_e |dR_e/dw|^2`` weighted by
    ``config.irm_weight`` after ``config.irm_anneal_steps`` steps (see
    ``icp_rl.abstractions.neural.IRMModel``).

    Parameters
    ----------
    observation_shape, action_dim, n_environments, config, head_hidden, bc_weight
        As for
        [PooledBehaviourCloning][icp_rl.abstractions.neural.imitation.PooledBehaviourCloning].

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.rl import TransitionTable
    >>> from icp_rl.abstractions.neural.imitation import IRMBehaviourCloning, bc_config
    >>> x = np.random.default_rng(0).normal(size=(100, 3)); a = x[:, :1]
    >>> data = TransitionTable(x, a, x[:, 0], x, environment=np.repeat([0, 1], 50))
    >>> cfg = bc_config(z_dim=2, hidden_sizes=(8,), batch_size=8, irm_weight=10.0)
    >>> history = IRMBehaviourCloning(3, 1, config=cfg, head_hidden=(8,)).fit(
    ...     data, 3, seed=0, progress=False)
    >>> "penalty" in history and "action" in history
    True
    """

    _kind = "irm_bc"
    _init_kwargs_names = ("n_environments", "head_hidden", "bc_weight")
