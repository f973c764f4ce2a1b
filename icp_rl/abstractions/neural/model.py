"""Networks and losses of neural MISA (Zhang, Lyle et al. 2020, Sec. 5.2 and App. C.1).

* encoders ``phi`` (invariant, to ``z``) and ``psi_e`` (one per environment, to ``h``): an MLP
  for vector observations, or the paper's convolutional trunk for pixels; both end in
  Linear -> LayerNorm (optional) -> tanh;
* latent dynamics ``f_s(a, z) -> z'`` and ``f_eta^e(a, h) -> h'``, reward model
  ``R(z, a, z')`` and environment classifier ``C(z)``: MLPs with ReLU;
* decoder from ``(z', h')`` (or ``z'`` alone for the pooled baseline) to the next observation:
  an MLP, or one linear layer and transposed convolutions mirroring the encoder.

All networks take and return flattened observations ``(n, prod(observation_shape))``.
Also here: batch sampling ([`make_batch`][icp_rl.abstractions.neural.model.make_batch]), the loss
helpers and one step of Algorithm 2
([`misa_step`][icp_rl.abstractions.neural.model.misa_step]).
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .config import MISAConfig

__all__ = [
    "mlp", "MLPEncoder", "ConvEncoder", "MLPDecoder", "ConvDecoder", "LatentDynamics",
    "RewardModel", "MISANetwork", "resolve_encoder_kind", "conv_output_shape", "Batch",
    "mse", "entropy", "misa_step", "misa_eval_terms", "resolve_device", "deterministic",
    "make_batch", "standardised_batch", "adversary_width", "adversary_features",
    "parameter_count",
]


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int) -> nn.Sequential:
    """Linear layers with ReLU between them: ``in_dim -> *hidden -> out_dim``."""
    layers: list[nn.Module] = []
    prev = in_dim
    for width in hidden:
        layers += [nn.Linear(prev, width), nn.ReLU()]
        prev = width
    layers.append(nn.Linear(prev, out_dim))
    return nn.Sequential(*layers)


def resolve_encoder_kind(observation_shape: Sequence[int], kind: str) -> str:
    """"mlp" or "conv" for ``kind`` in {"auto", "mlp", "conv"}."""
    if kind == "auto":
        return "conv" if len(observation_shape) == 3 else "mlp"
    if kind == "conv" and len(observation_shape) != 3:
        raise ValueError(f"encoder='conv' needs observation_shape (channels, height, width), "
                         f"got {tuple(observation_shape)}")
    return kind


def conv_output_shape(height: int, width: int, layers: int, kernel: int) -> tuple[int, int]:
    """Spatial size after the conv trunk (first layer stride 2, the others stride 1).

    Examples
    --------
    >>> from icp_rl.abstractions.neural.model import conv_output_shape
    >>> conv_output_shape(64, 64, layers=4, kernel=3), conv_output_shape(84, 84, 4, 3)
    ((25, 25), (35, 35))
    """
    h, w = (height - kernel) // 2 + 1, (width - kernel) // 2 + 1
    shrink = (layers - 1) * (kernel - 1)
    return h - shrink, w - shrink


class MLPEncoder(nn.Module):
    """``x -> tanh(LayerNorm(MLP(x)))`` (LayerNorm optional)."""

    def __init__(self, in_dim: int, hidden: Sequence[int], latent_dim: int,
                 layer_norm: bool = True) -> None:
        super().__init__()
        self.trunk = mlp(in_dim, hidden, latent_dim)
        self.norm = nn.LayerNorm(latent_dim) if layer_norm else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.norm(self.trunk(x.flatten(1))))


class ConvEncoder(nn.Module):
    """The paper's pixel encoder: 3x3 convolutions (stride 2 first, then 1) with ReLU, one
    linear layer, LayerNorm and tanh."""

    def __init__(self, observation_shape: Sequence[int], latent_dim: int, layers: int = 4,
                 channels: int = 32, kernel: int = 3, layer_norm: bool = True) -> None:
        super().__init__()
        c, height, width = (int(s) for s in observation_shape)
        out_h, out_w = conv_output_shape(height, width, layers, kernel)
        if out_h < 1 or out_w < 1:
            need = kernel + 2 * (layers - 1) * (kernel - 1)
            raise ValueError(
                f"images of {height}x{width} are too small for {layers} conv layers of kernel "
                f"{kernel}; use at least {need}x{need} pixels or fewer conv_layers")
        self.observation_shape = (c, height, width)
        convs = [nn.Conv2d(c, channels, kernel, stride=2)]
        convs += [nn.Conv2d(channels, channels, kernel, stride=1) for _ in range(layers - 1)]
        self.convs = nn.ModuleList(convs)
        self.fc = nn.Linear(channels * out_h * out_w, latent_dim)
        self.norm = nn.LayerNorm(latent_dim) if layer_norm else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.reshape(-1, *self.observation_shape)
        for conv in self.convs:
            x = torch.relu(conv(x))
        return torch.tanh(self.norm(self.fc(x.flatten(1))))


class MLPDecoder(nn.Module):
    """``latent -> MLP -> flattened observation``."""

    def __init__(self, in_dim: int, hidden: Sequence[int], out_dim: int) -> None:
        super().__init__()
        self.net = mlp(in_dim, tuple(reversed(tuple(hidden))), out_dim)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        return self.net(latent)


class ConvDecoder(nn.Module):
    """The paper's pixel decoder: one linear layer, then transposed 3x3 convolutions with 32
    channels and ReLU (stride 1; the last has stride 2 and no activation)."""

    def __init__(self, in_dim: int, observation_shape: Sequence[int], layers: int = 4,
                 channels: int = 32, kernel: int = 3) -> None:
        super().__init__()
        c, height, width = (int(s) for s in observation_shape)
        out_h, out_w = conv_output_shape(height, width, layers, kernel)
        self.start = (channels, out_h, out_w)
        self.fc = nn.Linear(in_dim, channels * out_h * out_w)
        first_h, first_w = (height - kernel) // 2 + 1, (width - kernel) // 2 + 1
        pad = (height - (first_h - 1) * 2 - kernel, width - (first_w - 1) * 2 - kernel)
        deconvs = [nn.ConvTranspose2d(channels, channels, kernel, stride=1)
                   for _ in range(layers - 1)]
        deconvs.append(nn.ConvTranspose2d(channels, c, kernel, stride=2, output_padding=pad))
        self.deconvs = nn.ModuleList(deconvs)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        x = torch.relu(self.fc(latent)).reshape(-1, *self.start)
        for deconv in self.deconvs[:-1]:
            x = torch.relu(deconv(x))
        return self.deconvs[-1](x).flatten(1)


class LatentDynamics(nn.Module):
    """``f(a, z) -> z'``: an MLP on the concatenation of latent and action."""

    def __init__(self, latent_dim: int, action_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(latent_dim + action_dim, hidden, latent_dim)

    def forward(self, latent: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([latent, action], dim=1))


class RewardModel(nn.Module):
    """``R(z, a, z') -> r``: an MLP on ``[z, a, z']``."""

    def __init__(self, latent_dim: int, action_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(2 * latent_dim + action_dim, hidden, 1)

    def forward(self, latent: torch.Tensor, action: torch.Tensor,
                next_latent: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([latent, action, next_latent], dim=1)).squeeze(1)


def adversary_width(config: MISAConfig) -> int:
    """Input width of the environment classifier for ``config.adversary_input``."""
    parts = config.adversary_input.split(",")
    return config.z_dim * sum(p in ("z", "z'") for p in parts) + ("r" in parts)


def adversary_features(kind: str, z: torch.Tensor, z2: torch.Tensor | None,
                       r: torch.Tensor) -> torch.Tensor:
    """What the classifier reads: ``z``, ``[z, r]``, ``[z, z']`` or ``[z, z', r]``."""
    parts = kind.split(",")
    cols = [z] + ([z2] if "z'" in parts else []) + ([r[:, None]] if "r" in parts else [])
    return cols[0] if len(cols) == 1 else torch.cat(cols, dim=1)


def make_encoder(observation_shape: Sequence[int], latent_dim: int, config: MISAConfig,
                 kind: str) -> nn.Module:
    """The encoder of the given kind ("mlp" or "conv")."""
    if kind == "conv":
        return ConvEncoder(observation_shape, latent_dim, config.conv_layers,
                           config.conv_channels, config.conv_kernel, config.layer_norm)
    return MLPEncoder(math.prod(observation_shape), config.hidden_sizes, latent_dim,
                      config.layer_norm)


def make_decoder(in_dim: int, observation_shape: Sequence[int], config: MISAConfig,
                 kind: str) -> nn.Module:
    """The decoder of the given kind ("mlp" or "conv")."""
    if kind == "conv":
        return ConvDecoder(in_dim, observation_shape, config.conv_layers, config.conv_channels,
                           config.conv_kernel)
    return MLPDecoder(in_dim, config.hidden_sizes, math.prod(observation_shape))


class MISANetwork(nn.Module):
    """Every network of neural MISA, plus the data standardisation as buffers.

    Parameters
    ----------
    observation_shape : tuple of int
    action_dim : int
    n_environments : int
        Number of environment-specific encoders/dynamics and of classifier outputs.
    config : MISAConfig
    environment_specific : bool
        Build ``psi_e`` and ``f_eta^e`` (the decoder then reads ``[z', h']``); False gives the
        pooled model (decoder reads ``z'`` alone).
    classifier : bool
        Build the environment classifier ``C``.
    """

    def __init__(self, observation_shape: Sequence[int], action_dim: int, n_environments: int,
                 config: MISAConfig, *, environment_specific: bool = True,
                 classifier: bool = True) -> None:
        super().__init__()
        shape = tuple(int(s) for s in observation_shape)
        kind = resolve_encoder_kind(shape, config.encoder)
        self.kind = kind
        self.phi = make_encoder(shape, config.z_dim, config, kind)
        self.f_s = LatentDynamics(config.z_dim, action_dim, config.dynamics_hidden)
        self.reward = RewardModel(config.z_dim, action_dim, config.dynamics_hidden)
        self.environment_specific = environment_specific
        if environment_specific:
            self.psi = nn.ModuleList(make_encoder(shape, config.h_dim, config, kind)
                                     for _ in range(n_environments))
            self.f_eta = nn.ModuleList(
                LatentDynamics(config.h_dim, action_dim, config.dynamics_hidden)
                for _ in range(n_environments))
        decoder_in = config.z_dim + (config.h_dim if environment_specific else 0)
        self.decoder = make_decoder(decoder_in, shape, config, kind)
        self.adversary_input = config.adversary_input
        self.classifier = mlp(adversary_width(config), config.classifier_hidden,
                              n_environments) if classifier else None
        stat_shape = (1,) if kind == "conv" else (math.prod(shape),)
        self.register_buffer("obs_mean", torch.zeros(stat_shape))
        self.register_buffer("obs_std", torch.ones(stat_shape))
        self.register_buffer("reward_mean", torch.zeros(()))
        self.register_buffer("reward_std", torch.ones(()))

    # ------------------------------------------------------------ parameters
    def shared_parameters(self) -> list[nn.Parameter]:
        """``phi``, ``f_s``, the decoder and the reward model."""
        mods = [self.phi, self.f_s, self.decoder, self.reward]
        return [p for m in mods for p in m.parameters()]

    def environment_parameters(self) -> list[nn.Parameter]:
        """``psi_e`` and ``f_eta^e`` of every environment."""
        if not self.environment_specific:
            return []
        return list(self.psi.parameters()) + list(self.f_eta.parameters())

    # --------------------------------------------------------- standardising
    def normalize_observations(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.obs_mean) / self.obs_std

    def normalize_rewards(self, r: torch.Tensor) -> torch.Tensor:
        return (r - self.reward_mean) / self.reward_std

    def denormalize_rewards(self, r: torch.Tensor) -> torch.Tensor:
        return r * self.reward_std + self.reward_mean

    # --------------------------------------------------------------- helpers
    def environment_latents(self, x: torch.Tensor, a: torch.Tensor,
                            slices: Sequence[tuple[int, slice]]
                            ) -> tuple[torch.Tensor, torch.Tensor]:
        """``psi_e(x)`` and ``f_eta^e(a, psi_e(x))`` for rows grouped by environment."""
        hs, preds = [], []
        for e, rows in slices:
            h = self.psi[e](x[rows])
            hs.append(h)
            preds.append(self.f_eta[e](h, a[rows]))
        return torch.cat(hs), torch.cat(preds)

    def environment_encode(self, x: torch.Tensor,
                           slices: Sequence[tuple[int, slice]]) -> torch.Tensor:
        """``psi_e(x)`` for rows grouped by environment."""
        return torch.cat([self.psi[e](x[rows]) for e, rows in slices])

    def decode_pairs(self, pairs: list[tuple[torch.Tensor, torch.Tensor]]) -> list[torch.Tensor]:
        """Decode several ``(z, h)`` batches with one decoder call."""
        out = self.decoder(torch.cat([torch.cat(p, dim=1) for p in pairs]))
        return list(out.split([len(p[0]) for p in pairs]))


def parameter_count(observation_shape: Sequence[int], action_dim: int, n_environments: int,
                    config: MISAConfig, **kwargs: Any) -> int:
    """Parameters ``MISANetwork`` would have, counted
    without allocating memory
    (networks built on the meta device for 1 and 2 environments; the count is linear in
    ``n_environments``)."""
    with torch.device("meta"):
        one, two = (sum(p.numel() for p in MISANetwork(observation_shape, action_dim, n,
                                                        config, **kwargs).parameters())
                    for n in (1, 2))
    return one + (two - one) * (int(n_environments) - 1)


def resolve_device(device: str) -> torch.device:
    """``"auto"`` -> CUDA when available, else CPU; anything else as ``torch.device``."""
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    dev = torch.device(device)
    if dev.type == "cuda":  # deterministic cuBLAS (read when CUDA initialises)
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    return dev


@dataclass
class Batch:
    """Standardised tensors of one step, rows grouped by environment (``slices``)."""

    x: torch.Tensor
    a: torch.Tensor
    r: torch.Tensor
    x2: torch.Tensor
    env: torch.Tensor
    slices: list[tuple[int, slice]]


def make_batch(net: MISANetwork, envs: Sequence[Any], rng: np.random.Generator,
               batch_size: int) -> Batch:
    """Sample ``batch_size`` transitions (with replacement) of each environment in ``envs``
    ([`EnvironmentData`][icp_rl.abstractions.neural.config.EnvironmentData]: standardised tensors on
    the model's device)."""
    device = net.obs_mean.device
    idx = [torch.as_tensor(rng.integers(0, e.n, size=batch_size), device=device)
           for e in envs]
    x, a, r, x2 = (torch.cat([getattr(e, col)[i] for e, i in zip(envs, idx)])
                   for col in ("observations", "actions", "rewards", "next_observations"))
    return standardised_batch(net, envs, x, a, r, x2, [batch_size] * len(envs))


def standardised_batch(net: MISANetwork, envs: Sequence[Any], x: torch.Tensor,
                       a: torch.Tensor, r: torch.Tensor, x2: torch.Tensor,
                       sizes: Sequence[int]) -> Batch:
    """A ``Batch`` of standardised rows grouped by
    environment (``sizes[k]`` rows of
    ``envs[k]``)."""
    env = torch.cat([torch.full((n,), e.index, dtype=torch.long) for e, n in zip(envs, sizes)])
    ends = np.cumsum([0, *sizes])
    slices = [(e.index, slice(int(ends[k]), int(ends[k + 1]))) for k, e in enumerate(envs)]
    return Batch(x, a, r, x2, env.to(x.device), slices)


@contextlib.contextmanager
def deterministic() -> Iterator[None]:
    """Enable ``torch.use_deterministic_algorithms`` (warn-only) inside the block."""
    enabled = torch.are_deterministic_algorithms_enabled()
    warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(enabled, warn_only=warn_only)


def mse(prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean squared error over every element."""
    return F.mse_loss(prediction, target)


def entropy(logits: torch.Tensor) -> torch.Tensor:
    """Mean entropy (nats) of the softmax of ``logits``."""
    logp = F.log_softmax(logits, dim=1)
    return -(logp.exp() * logp).sum(1).mean()


def misa_step(net: MISANetwork, b: Batch, cfg: MISAConfig,
              update: Callable[[str, torch.Tensor], None],
              alpha_c: float | None = None,
              auxiliary: Callable[[torch.Tensor, Batch], dict[str, torch.Tensor]] | None = None
              ) -> dict[str, torch.Tensor]:
    """One step of Algorithm 2 (see [`NeuralMISA`][icp_rl.abstractions.neural.NeuralMISA]);
    ``update(name, loss)`` steps optimiser ``name`` ("env", "shared", "classifier") on
    ``loss``; ``alpha_c`` is this step's adversarial weight (default ``cfg.alpha_C``);
    ``auxiliary(z, batch)``, when given, returns further named terms on ``z = phi(x)`` (e.g.
    a behaviour-cloning loss) that are logged and added, as returned, to the shared
    objective. Returns the detached loss terms."""
    alpha_c = cfg.alpha_C if alpha_c is None else alpha_c
    w_dyn, w_lat, w_rec = cfg.dynamics_weight, cfg.latent_weight, cfg.reconstruction_weight
    adv = cfg.adversary_input
    need_next = w_lat > 0 or cfg.alpha_R > 0 or "z'" in adv
    z = net.phi(b.x)
    z2 = net.phi(b.x2) if need_next else None
    z_pred = net.f_s(z, b.a)
    logs: dict[str, torch.Tensor] = {}

    # (1) environment-specific encoders and dynamics, J_D with z fixed
    h, h_pred = net.environment_latents(b.x, b.a, b.slices)
    terms = [(w_dyn, (z_pred.detach(), h_pred), b.x2), (w_rec, (z.detach(), h), b.x)]
    terms = [t for t in terms if t[0] > 0]
    env_loss = torch.zeros((), device=b.x.device)
    if terms:
        preds = net.decode_pairs([pair for _, pair, _ in terms])
        for (w, _, target), pred in zip(terms, preds):
            env_loss = env_loss + w * mse(pred, target)
    if w_lat > 0:
        h2 = net.environment_encode(b.x2, b.slices)
        env_loss = env_loss + w_lat * mse(h_pred, h2.detach() if cfg.latent_stop_gradient
                                          else h2)
    if env_loss.requires_grad:
        update("env", env_loss)
    logs["env_dynamics"] = env_loss.detach()

    # (2) phi, f_s, decoder, R on J_ALL (with the updated psi_e, f_eta^e)
    total = torch.zeros((), device=b.x.device)
    if w_dyn > 0 or w_rec > 0:
        with torch.no_grad():
            h, h_pred = net.environment_latents(b.x, b.a, b.slices)
        terms = [("dynamics", w_dyn, (z_pred, h_pred), b.x2),
                 ("reconstruction", w_rec, (z, h), b.x)]
        terms = [t for t in terms if t[1] > 0]
        preds = net.decode_pairs([pair for _, _, pair, _ in terms])
        for (name, w, _, target), pred in zip(terms, preds):
            logs[name] = mse(pred, target)
            total = total + w * logs[name]
    if cfg.alpha_R > 0:
        logs["reward"] = mse(net.reward(z, b.a, z2), b.r)
        total = total + cfg.alpha_R * logs["reward"]
    if w_lat > 0:
        logs["latent"] = mse(z_pred, z2.detach() if cfg.latent_stop_gradient else z2)
        total = total + w_lat * logs["latent"]
    if cfg.l1_weight > 0:
        logs["l1"] = z.abs().mean()
        total = total + cfg.l1_weight * logs["l1"]
    for name, term in (auxiliary(z, b) if auxiliary is not None else {}).items():
        logs[name] = term
        total = total + term
    logits = net.classifier(adversary_features(adv, z, z2, b.r))
    if cfg.adversary_loss == "entropy":
        logs["entropy"] = entropy(logits)
        total = total - alpha_c * logs["entropy"]
    else:
        logs["adversary"] = F.cross_entropy(logits, b.env)
        total = total - alpha_c * logs["adversary"]
    if total.requires_grad:
        update("shared", total)
    logs["total"] = total

    # (3) the classifier C on phi(x) (and r, phi(x')), cross-entropy, fixed inputs
    features = adversary_features(adv, z.detach(), None if z2 is None else z2.detach(), b.r)
    for _ in range(cfg.classifier_steps):
        ce = F.cross_entropy(net.classifier(features), b.env)
        if cfg.classifier_weight > 0:
            update("classifier", cfg.classifier_weight * ce)
    logs["classifier"] = ce
    return {k: v.detach() for k, v in logs.items()}


def misa_eval_terms(net: MISANetwork, b: Batch, cfg: MISAConfig) -> dict[str, torch.Tensor]:
    """The prediction terms of [`misa_step`][icp_rl.abstractions.neural.model.misa_step] on ``b``
    without any update (validation)."""
    z, z2 = net.phi(b.x), net.phi(b.x2)
    z_pred = net.f_s(z, b.a)
    h, h_pred = net.environment_latents(b.x, b.a, b.slices)
    dyn, rec = net.decode_pairs([(z_pred, h_pred), (z, h)])
    return {"dynamics": mse(dyn, b.x2), "reconstruction": mse(rec, b.x),
            "reward": mse(net.reward(z, b.a, z2), b.r), "latent": mse(z_pred, z2)}
