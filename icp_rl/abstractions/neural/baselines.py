"""Baselines of the paper's rich-observation experiment (Sec. 6.1.2), with the interface of
[`NeuralMISA`][icp_rl.abstractions.neural.NeuralMISA] (``fit``, ``encode``, ``model_error``,
``evaluate``, ``save``/``load``):

* [`SingleEnvironmentMISA`][icp_rl.abstractions.neural.SingleEnvironmentMISA] ("MISA - 1
  env"): MISA trained on one environment only;
* [`PooledModel`][icp_rl.abstractions.neural.PooledModel] ("Baseline - 1 decoder"): one
  encoder, latent dynamics, reward model
  and one decoder from ``z'`` to ``x'`` fitted on all environments pooled, with no
  environment-specific parts and no classifier;
* [`IRMModel`][icp_rl.abstractions.neural.IRMModel]: the pooled model with the IRMv1
  penalty of Arjovsky et al. (2019) on each
  environment's dynamics and reward risks.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from ...rl.transitions import TransitionTable
from .config import MISAConfig
from .misa import NeuralMISA
from .model import Batch, mse
from .training import _NeuralModel

__all__ = ["SingleEnvironmentMISA", "PooledModel", "IRMModel"]


def select_one_environment(model: Any, envs: list[tuple[Any, TransitionTable]]
                           ) -> list[tuple[Any, TransitionTable]]:
    """The environment a single-environment model trains on: ``model.environment``, else
    its first known label, else the data's first; it is then fixed on the model."""
    wanted = model.environment if model.environment is not None else (
        model.environment_labels[0] if model.environment_labels else envs[0][0])
    kept = [(label, table) for label, table in envs if label == wanted]
    if not kept:
        raise ValueError(f"environment {wanted!r} is not in the data "
                         f"(it holds {[label for label, _ in envs]})")
    model.environment = kept[0][0]
    return kept


class SingleEnvironmentMISA(NeuralMISA):
    """MISA fitted on the transitions of one environment only ("MISA - 1 env").

    With a single environment the classifier and its entropy are trivial (one class), so
    nothing separates invariant from environment-specific features. ``evaluate`` decodes
    every environment with the one ``psi``/``f_eta`` it has.

    Parameters
    ----------
    observation_shape, action_dim, config
        As for [`NeuralMISA`][icp_rl.abstractions.neural.NeuralMISA].
    n_environments : int, optional
        Accepted for a uniform constructor; ignored (the model holds one environment).
    environment : label, optional
        The environment to train on; default the first one in the data of the first ``fit``.

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.rl import TransitionTable
    >>> from icp_rl.abstractions.neural import MISAConfig, SingleEnvironmentMISA
    >>> rng = np.random.default_rng(0)
    >>> x = rng.normal(size=(100, 3)); a = rng.normal(size=(100, 1))
    >>> data = TransitionTable(x, a, x[:, 0], x + a, environment=np.repeat(["e1", "e2"], 50))
    >>> cfg = MISAConfig(z_dim=2, h_dim=2, hidden_sizes=(8,), dynamics_hidden=(8,),
    ...                  classifier_hidden=(4,), batch_size=8)
    >>> model = SingleEnvironmentMISA(3, 1, config=cfg, environment="e2")
    >>> _ = model.fit(data, 3, seed=0, progress=False)
    >>> model.environment_labels
    ['e2']
    """

    _kind = "misa_single"
    _init_kwargs_names = ("environment",)

    def __init__(self, observation_shape: int | Sequence[int], action_dim: int,
                 n_environments: int | None = None, config: MISAConfig | None = None, *,
                 environment: Any = None) -> None:
        self.environment = environment
        super().__init__(observation_shape, action_dim, 1, config)

    def _select(self, envs: list[tuple[Any, TransitionTable]]
                ) -> list[tuple[Any, TransitionTable]]:
        return select_one_environment(self, envs)

    def _init_kwargs(self) -> dict[str, Any]:
        return {"environment": self.environment}

    def _predict_next(self, x: torch.Tensor, a: torch.Tensor, z_pred: torch.Tensor,
                      env_index: int | None) -> torch.Tensor | None:
        return super()._predict_next(x, a, z_pred, 0)  # its one psi for every environment


class PooledModel(_NeuralModel):
    """One encoder, latent dynamics, reward model and decoder ``z' -> x'`` for all
    environments pooled ("Baseline - 1 decoder").

    Losses (standardised units, batches balanced over environments): ``dynamics``
    ``(dec(f_s(a, phi(x))) - x')^2``, ``reward``, ``latent`` and ``reconstruction``
    (``dec(phi(x))`` vs ``x``) as for [`NeuralMISA`][icp_rl.abstractions.neural.NeuralMISA],
    weighted by ``dynamics_weight``, ``alpha_R``, ``latent_weight`` and
    ``reconstruction_weight``; ``total`` is their weighted sum. ``alpha_C``,
    ``classifier_weight`` and ``h_dim`` are unused.

    Parameters
    ----------
    observation_shape, action_dim, config
        As for [`NeuralMISA`][icp_rl.abstractions.neural.NeuralMISA].
    n_environments : int, optional
        Most environments ``fit`` accepts (default: no limit); the networks do not depend
        on it.

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.rl import TransitionTable
    >>> from icp_rl.abstractions.neural import MISAConfig, PooledModel
    >>> rng = np.random.default_rng(0)
    >>> x = rng.normal(size=(100, 3)); a = rng.normal(size=(100, 1))
    >>> data = TransitionTable(x, a, x[:, 0], x + a, environment=np.repeat([0, 1], 50))
    >>> cfg = MISAConfig(z_dim=2, hidden_sizes=(8,), dynamics_hidden=(8,), batch_size=8)
    >>> model = PooledModel(3, 1, config=cfg)
    >>> _ = model.fit(data, 3, seed=0, progress=False)
    >>> sorted(model.evaluate(data))
    ['latent', 'model_error', 'next_observation', 'reward']
    """

    _kind = "pooled"

    def __init__(self, observation_shape: int | Sequence[int], action_dim: int,
                 n_environments: int | None = None,
                 config: MISAConfig | None = None) -> None:
        self._limit = n_environments
        super().__init__(observation_shape, action_dim,
                         2**31 - 1 if n_environments is None else n_environments, config)

    def _init_kwargs(self) -> dict[str, Any]:
        return {"n_environments": self._limit}

    def _network_kwargs(self) -> dict[str, Any]:
        return {"n_environments": 1, "environment_specific": False, "classifier": False}

    def _eval_terms(self, b: Batch) -> dict[str, torch.Tensor]:
        return {name: mse(p, t) for name, (p, t) in self._predictions(b).items()}

    def _make_optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"shared": self._adam(self.network.shared_parameters(), self.config.lr)}

    def _predict_next(self, x: torch.Tensor, a: torch.Tensor, z_pred: torch.Tensor,
                      env_index: int | None) -> torch.Tensor | None:
        return self.network.decoder(z_pred)

    def _predictions(self, b: Batch) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
        """``name -> (prediction, target)`` of every term with a positive weight."""
        cfg, net = self.config, self.network
        z = net.phi(b.x)
        z_pred = net.f_s(z, b.a)
        z2 = net.phi(b.x2) if cfg.latent_weight > 0 or cfg.alpha_R > 0 else None
        out: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
        decode = [(name, lat, target) for name, w, lat, target in
                  (("dynamics", cfg.dynamics_weight, z_pred, b.x2),
                   ("reconstruction", cfg.reconstruction_weight, z, b.x)) if w > 0]
        if decode:
            preds = net.decoder(torch.cat([lat for _, lat, _ in decode]))
            for (name, _, target), pred in zip(decode, preds.split(len(b.x))):
                out[name] = (pred, target)
        if cfg.alpha_R > 0:
            out["reward"] = (net.reward(z, b.a, z2), b.r)
        if cfg.latent_weight > 0:
            out["latent"] = (z_pred, z2.detach() if cfg.latent_stop_gradient else z2)
        return out

    def _weights(self) -> dict[str, float]:
        return self._loss_weights()

    def _train_step(self, b: Batch) -> dict[str, torch.Tensor]:
        weights = self._weights()
        logs = {name: mse(p, t) for name, (p, t) in self._predictions(b).items()}
        total = sum((weights[k] * v for k, v in logs.items()),
                    torch.zeros((), device=self.device))
        if total.requires_grad:
            self._update("shared", total)
        logs["total"] = total
        return {k: v.detach() for k, v in logs.items()}


class IRMModel(PooledModel):
    """The pooled model trained with the IRMv1 penalty (Arjovsky et al. 2019).

    Each environment's risk ``R_e(w) = sum_k weight_k * mse(w * prediction_k, target_k)``
    over the prediction terms (``dynamics``, ``reward``, ``latent``) is evaluated at a dummy
    scale ``w = 1``; the penalty is ``mean_e |dR_e/dw|^2``. The loss is
    ``mean_e R_e + reconstruction + lambda * penalty`` with ``lambda = 1`` for the first
    ``config.irm_anneal_steps`` steps and ``config.irm_weight`` afterwards (divided by
    ``lambda`` when it exceeds 1, as in the reference implementation). Logged: the terms of
    [`PooledModel`][icp_rl.abstractions.neural.PooledModel], ``risk``, ``penalty`` and
    ``total``.

    Examples
    --------
    >>> import numpy as np
    >>> from icp_rl.rl import TransitionTable
    >>> from icp_rl.abstractions.neural import IRMModel, MISAConfig
    >>> rng = np.random.default_rng(0)
    >>> x = rng.normal(size=(100, 3)); a = rng.normal(size=(100, 1))
    >>> data = TransitionTable(x, a, x[:, 0], x + a, environment=np.repeat([0, 1], 50))
    >>> cfg = MISAConfig(z_dim=2, hidden_sizes=(8,), dynamics_hidden=(8,), batch_size=8,
    ...                  irm_weight=10.0)
    >>> history = IRMModel(3, 1, config=cfg).fit(data, 3, seed=0, progress=False)
    >>> "penalty" in history
    True
    """

    _kind = "irm"

    def _train_step(self, b: Batch) -> dict[str, torch.Tensor]:
        cfg = self.config
        weights = self._weights()
        predictions = self._predictions(b)
        scale = torch.ones((), device=self.device, requires_grad=True)
        risks, penalties = [], []
        for _, rows in b.slices:
            risk = torch.zeros((), device=self.device)
            for name, (pred, target) in predictions.items():
                if name != "reconstruction":
                    risk = risk + weights[name] * mse(scale * pred[rows], target[rows])
            if risk.requires_grad:
                (grad,) = torch.autograd.grad(risk, scale, create_graph=True)
                penalties.append(grad**2)
            risks.append(risk)
        risk = torch.stack(risks).mean()
        penalty = torch.stack(penalties).mean() if penalties else torch.zeros_like(risk)
        lam = cfg.irm_weight if self.steps_trained >= cfg.irm_anneal_steps else 1.0
        total = risk + lam * penalty
        logs = {name: mse(p, t) for name, (p, t) in predictions.items()}
        if "reconstruction" in logs:
            total = total + weights["reconstruction"] * logs["reconstruction"]
        if lam > 1.0:
            total = total / lam
        if total.requires_grad:
            self._update("shared", total)
        logs.update(risk=risk, penalty=penalty, total=total)
        return {k: v.detach() for k, v in logs.items()}
