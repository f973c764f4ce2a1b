"""The torch-free parts of neural MISA: hyper-parameters (plain, JSON-serialisable values)
and the preparation of per-environment data."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np
import pandas as pd

from ...causal.results.base import json_label
from ...rl.transitions import TransitionTable
from ..linear_misa import as_environment_table

__all__ = ["MISAConfig", "ENCODER_KINDS", "ADVERSARY_INPUTS", "EnvironmentData",
           "split_environments", "plain_label", "standardisation", "check_count",
           "check_shape", "check_table", "flat_observations"]

ENCODER_KINDS = ("auto", "mlp", "conv")
ADVERSARY_INPUTS = ("z", "z,r", "z,z'", "z,z',r")


def _check_sizes(name: str, value: Any, *, allow_empty: bool = True) -> tuple[int, ...]:
    try:
        sizes = tuple(value)
    except TypeError:
        raise TypeError(f"{name} must be a sequence of positive ints, got {value!r}") from None
    if not allow_empty and not sizes:
        raise ValueError(f"{name} must hold at least one layer size")
    for s in sizes:
        if isinstance(s, bool) or not isinstance(s, int) or s < 1:
            raise ValueError(f"{name} must hold positive ints, got {value!r}")
    return sizes


@dataclass(frozen=True)
class MISAConfig:
    """Configuration of [`NeuralMISA`][icp_rl.abstractions.neural.NeuralMISA] (and the
    baselines).

    The objective of one training step is (Zhang, Lyle et al. 2020, eq. 5, plus optional
    grounding and sparsity terms; every term has its own weight, 0 switches it off)::

        dynamics_weight * J_D + alpha_R * J_R + latent_weight * J_Z
            + reconstruction_weight * J_X + l1_weight * |z|_1 - alpha_C(t) * H(C(...))

    and the environment classifier ``C`` minimises ``classifier_weight * CE``. The paper's
    exact objective is ``MISAConfig.paper()``: ``latent_weight=0``, ``l1_weight=0``,
    ``adversary_input="z"``, ``adversary_loss="entropy"``, one classifier update per step,
    constant ``alpha_C``.

    Parameters
    ----------
    z_dim, h_dim : int
        Sizes of the invariant latent state ``z = phi(x)`` and of the environment-specific
        latent ``h = psi_e(x)`` (the paper's encoders output 50 dimensions).
    encoder : {"auto", "mlp", "conv"}
        Encoder/decoder kind: "auto" picks "conv" for 3-d observation shapes ``(C, H, W)``
        and "mlp" otherwise.
    layer_norm : bool
        LayerNorm before the encoders' final tanh (as in the paper's pixel encoder). It
        removes the mean and scale of each latent vector, which costs little with 50
        dimensions but most of the information with very small latents (say below 8):
        switch it off there.
    hidden_sizes : tuple of int
        Hidden layers of the MLP encoders and of the MLP decoder (vector observations).
    dynamics_hidden : tuple of int
        Hidden layers of the latent dynamics ``f_s``, ``f_eta^e`` and the reward model
        (paper: two layers of 200 ReLU units).
    classifier_hidden : tuple of int
        Hidden layers of the environment classifier ``C``.
    conv_layers, conv_channels, conv_kernel : int
        Convolutional encoder per the paper's appendix: ``conv_layers`` 3x3 convolutions with
        32 channels, stride 2 in the first and 1 elsewhere, ReLU after each, then one linear
        layer, LayerNorm and tanh. The decoder mirrors it: one linear layer, then
        ``conv_layers`` transposed convolutions (stride 1, the last stride 2).
    lr, env_lr, classifier_lr : float
        Adam learning rates of the shared part (``phi``, ``f_s``, decoder, reward model), of
        the environment-specific part (``psi_e``, ``f_eta^e``) and of the classifier ``C``.
    weight_decay : float
        Adam weight decay of every optimiser.
    alpha_R : float
        Weight of the reward loss ``J_R``.
    alpha_C : float
        Weight of the adversarial entropy term: ``phi`` maximises ``alpha_C * H(C(phi(x)))``.
    dynamics_weight : float
        Weight of ``J_D``, the error of the next observation decoded from
        ``(f_s(a, phi(x)), f_eta^e(a, psi_e(x)))``.
    latent_weight : float
        Weight of ``J_Z``, the latent dynamics error ``|f_s(a, phi(x)) - phi(x')|^2`` (and
        ``|f_eta^e(a, psi_e(x)) - psi_e(x')|^2`` for the environment part). Not in the paper's
        objective (set 0 for the paper's objective), but it is what makes ``f_s`` a model of
        ``phi`` and ``model_error`` meaningful.
    reconstruction_weight : float
        Weight of ``J_X``, the error of ``x`` decoded from ``(phi(x), psi_e(x))``.
    classifier_weight : float
        Weight of the classifier's cross-entropy (0: ``C`` is never trained).
    adversary_input : {"z", "z,r", "z,z'", "z,z',r"}
        What the environment classifier reads. "z" (the paper): ``C(phi(x))``, so ``phi``
        only has to make the *marginal* distribution of ``z`` the same in every
        environment, which a spurious feature whose marginal matches passes. "z,r" (a
        conditional adversary): ``C(phi(x), r)``; maximising its entropy asks that
        ``p(r | z)`` be the same in every environment, which is what an invariant reward
        model needs. "z,z'": ``C(phi(x), phi(x'))`` (invariant latent dynamics);
        "z,z',r": both. ``r`` is the standardised reward; gradients reach ``phi`` through
        ``z`` (and ``z'``) only.
    adversary_loss : {"entropy", "cross_entropy"}
        What ``phi`` maximises: "entropy" (the paper, Tzeng et al.'s confusion) of
        ``C``'s output, or "cross_entropy", ``C``'s loss against the true environment
        (gradient reversal, as in domain-adversarial training). Near chance the entropy is
        flat (its gradient in the classifier's probability vanishes at 1/N), so a weakly
        informative spurious feature costs ``phi`` almost nothing; the cross-entropy's
        gradient does not vanish there. The term is logged as ``entropy`` /
        ``adversary`` respectively.
    classifier_steps : int
        Classifier updates per training step (on the same batch; the paper: 1).
    alpha_C_warmup : int
        Steps over which the adversarial weight rises linearly from 0 to ``alpha_C``
        (0: constant ``alpha_C``, as in the paper).
    l1_weight : float
        Weight of the mean absolute value of ``z`` (the paper's RL agent uses an L1 penalty
        on the latent, weight 1e-5 there; not part of eq. 5).
    latent_stop_gradient : bool
        Treat ``phi(x')`` (``psi_e(x')``) as a fixed target in ``J_Z``.
    batch_size : int
        Transitions sampled *per environment* per step (with replacement).
    normalize : bool
        Standardise observations (per feature for vectors, one scalar for pixels) and rewards
        with statistics of the first ``fit``'s data; losses are in standardised units.
    grad_clip : float or None
        Clip each optimiser's gradient norm to this value (None: no clipping).
    irm_weight, irm_anneal_steps : float, int
        IRM baseline only: penalty weight, used after ``irm_anneal_steps`` steps (weight 1
        before), as in Arjovsky et al. (2019).
    device : str
        "auto" (CUDA when available, else CPU), "cpu", "cuda", "cuda:1", ...
    num_threads : int or "auto"
        CPU threads torch uses inside ``fit``, ``encode`` and ``evaluate`` (the previous
        setting is restored afterwards). "auto": 1 for networks below 1 million parameters
        (small MLPs gain nothing from more threads and lose to their synchronisation on a
        shared machine), torch's current setting otherwise. Training is deterministic for a
        fixed seed *and* thread count: a different thread count changes the order of
        floating-point reductions, hence the results in the last digits and, over many steps,
        beyond.

    Examples
    --------
    >>> from icp_rl.abstractions.neural import MISAConfig
    >>> cfg = MISAConfig(z_dim=4, h_dim=2, hidden_sizes=(32,), alpha_C=0.0)
    >>> cfg.with_updates(alpha_C=0.5).alpha_C
    0.5
    >>> MISAConfig.from_dict(cfg.to_dict()) == cfg
    True
    """

    z_dim: int = 50
    h_dim: int = 50
    encoder: str = "auto"
    layer_norm: bool = True
    hidden_sizes: tuple[int, ...] = (256, 256)
    dynamics_hidden: tuple[int, ...] = (200, 200)
    classifier_hidden: tuple[int, ...] = (200,)
    conv_layers: int = 4
    conv_channels: int = 32
    conv_kernel: int = 3
    lr: float = 1e-3
    env_lr: float = 1e-3
    classifier_lr: float = 1e-3
    weight_decay: float = 0.0
    alpha_R: float = 1.0
    alpha_C: float = 0.1
    dynamics_weight: float = 1.0
    latent_weight: float = 1.0
    reconstruction_weight: float = 0.0
    classifier_weight: float = 1.0
    latent_stop_gradient: bool = True
    batch_size: int = 128
    normalize: bool = True
    grad_clip: float | None = None
    adversary_input: str = "z"
    adversary_loss: str = "entropy"
    classifier_steps: int = 1
    alpha_C_warmup: int = 0
    l1_weight: float = 0.0
    irm_weight: float = 1.0
    irm_anneal_steps: int = 0
    device: str = "auto"
    num_threads: int | str = "auto"

    def __post_init__(self) -> None:
        for name in ("z_dim", "h_dim", "conv_layers", "conv_channels", "conv_kernel",
                     "batch_size", "classifier_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        for name in ("irm_anneal_steps", "alpha_C_warmup"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be an int >= 0, got {value!r}")
        if self.adversary_input not in ADVERSARY_INPUTS:
            raise ValueError(f"adversary_input must be one of {ADVERSARY_INPUTS}, got "
                             f"{self.adversary_input!r}")
        if self.adversary_loss not in ("entropy", "cross_entropy"):
            raise ValueError(f"adversary_loss must be 'entropy' or 'cross_entropy', got "
                             f"{self.adversary_loss!r}")
        if self.num_threads != "auto" and (
                isinstance(self.num_threads, bool) or not isinstance(self.num_threads, int)
                or self.num_threads < 1):
            raise ValueError(f"num_threads must be 'auto' or a positive int, got "
                             f"{self.num_threads!r}")
        if self.encoder not in ENCODER_KINDS:
            raise ValueError(f"encoder must be one of {ENCODER_KINDS}, got {self.encoder!r}")
        object.__setattr__(self, "hidden_sizes", _check_sizes("hidden_sizes", self.hidden_sizes))
        object.__setattr__(self, "dynamics_hidden",
                           _check_sizes("dynamics_hidden", self.dynamics_hidden))
        object.__setattr__(self, "classifier_hidden",
                           _check_sizes("classifier_hidden", self.classifier_hidden))
        for name in ("lr", "env_lr", "classifier_lr"):
            value = getattr(self, name)
            if not _is_real(value) or not value > 0 or not math.isfinite(value):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        for name in ("weight_decay", "alpha_R", "alpha_C", "dynamics_weight", "latent_weight",
                     "reconstruction_weight", "classifier_weight", "irm_weight", "l1_weight"):
            value = getattr(self, name)
            if not _is_real(value) or not value >= 0 or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.grad_clip is not None and (not _is_real(self.grad_clip)
                                           or not self.grad_clip > 0):
            raise ValueError(f"grad_clip must be None or > 0, got {self.grad_clip!r}")
        if not isinstance(self.device, str) or not self.device:
            raise TypeError(f"device must be a string such as 'auto' or 'cpu', got "
                            f"{self.device!r}")
        object.__setattr__(self, "latent_stop_gradient", bool(self.latent_stop_gradient))
        object.__setattr__(self, "normalize", bool(self.normalize))
        object.__setattr__(self, "layer_norm", bool(self.layer_norm))

    @classmethod
    def paper(cls, **changes: Any) -> MISAConfig:
        """The paper's objective (eq. 5 and Algorithm 2): no latent consistency term, no L1,
        the marginal adversary ``C(z)``, one classifier update per step, constant
        ``alpha_C``; ``changes`` set other fields (sizes, rates, weights)."""
        values: dict[str, Any] = dict(
            latent_weight=0.0, l1_weight=0.0, adversary_input="z", adversary_loss="entropy",
            classifier_steps=1, alpha_C_warmup=0, reconstruction_weight=0.0)
        values.update(changes)
        return cls(**values)

    def with_updates(self, **changes: Any) -> MISAConfig:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable values (tuples become lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> MISAConfig:
        """Inverse of ``to_dict``; unknown keys raise ``ValueError``."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown MISAConfig field(s) {unknown}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def plain_label(label: Any) -> Any:
    """A JSON-able stand-in for an environment label (numpy scalars -> Python, non-finite
    floats -> "inf"/"-inf"/"nan", others str)."""
    return None if label is None else json_label(label)


def split_environments(data: Any) -> list[tuple[Any, TransitionTable]]:
    """``(label, table)`` per environment, in order of first appearance.

    ``data`` is a TransitionTable (grouped by its environment labels), a mapping
    ``{label: table}`` or a sequence of tables (labelled 0, 1, ...), as accepted by
    ``icp_rl.abstractions.as_environment_table``.
    """
    table = as_environment_table(data)
    if len(table) == 0:
        raise ValueError("data holds no transitions")
    codes, uniques = pd.factorize(pd.Series(table.environment, dtype=object))
    return [(plain_label(label), table.select(codes == k)) for k, label in enumerate(uniques)]


@dataclass
class EnvironmentData:
    """One environment's transitions (float32 arrays or tensors), with its model index."""

    index: int
    observations: Any
    actions: Any
    rewards: Any
    next_observations: Any

    @property
    def n(self) -> int:
        """Number of transitions."""
        return len(self.rewards)


def _host(values: Any) -> np.ndarray:
    """A numpy view/copy of an array or (CPU or GPU) tensor."""
    if hasattr(values, "detach"):
        values = values.detach().cpu().numpy()
    return np.asarray(values)


def standardisation(envs: list[EnvironmentData], per_feature: bool
                    ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Mean and standard deviation of observations (per feature, or one scalar) and of
    rewards; standard deviations below 1e-8 become 1. Two passes (mean, then squared
    deviations) accumulated per environment in float64: precise for data far from 0, and
    nothing as large as all the data is allocated at once."""
    def flat(e: EnvironmentData) -> np.ndarray:
        obs = _host(e.observations).astype(np.float64)
        return obs if per_feature else obs.reshape(-1)
    count = sum(e.n * (1 if per_feature else int(np.prod(_host(e.observations).shape[1:])))
                for e in envs)
    mean = sum(flat(e).sum(0) for e in envs) / count
    var = sum(((flat(e) - mean) ** 2).sum(0) for e in envs) / count
    mean, std = np.atleast_1d(mean), np.atleast_1d(np.sqrt(var))
    std = np.where(std > 1e-8, std, 1.0)
    rew = np.concatenate([_host(e.rewards).astype(np.float64) for e in envs])
    return mean, std, float(rew.mean()), float(rew.std()) if rew.std() > 1e-8 else 1.0


def check_count(name: str, value: Any, low: int) -> None:
    """Raise ``ValueError`` unless ``value`` is an int (not bool) of at least ``low``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an int >= {low}, got {value!r}")


def check_shape(observation_shape: Any) -> tuple[int, ...]:
    """``observation_shape`` as a tuple of positive ints (an int ``d`` means ``(d,)``)."""
    if isinstance(observation_shape, (int, np.integer)):
        observation_shape = (int(observation_shape),)
    shape = tuple(int(s) for s in observation_shape)
    if not shape or min(shape) < 1:
        raise ValueError(f"observation_shape must hold positive sizes, got {shape}")
    return shape


def check_table(table: TransitionTable, shape: tuple[int, ...], action_dim: int) -> None:
    """Raise ``ValueError`` unless ``table`` has ``prod(shape)`` state and ``action_dim``
    action columns."""
    d = math.prod(shape)
    if table.state_dim != d:
        raise ValueError(f"observations have {table.state_dim} columns but "
                         f"observation_shape {shape} needs {d}")
    if table.action_dim != action_dim:
        raise ValueError(f"actions have {table.action_dim} columns, the model expects "
                         f"{action_dim}")


def flat_observations(observations: Any, shape: tuple[int, ...]) -> np.ndarray:
    """Observations of shape (n, prod(shape)) or (n, *shape) as float32 (n, prod(shape))."""
    obs = np.asarray(observations, dtype=np.float32)
    d = math.prod(shape)
    if obs.ndim == 1 + len(shape) and obs.shape[1:] == shape:
        obs = obs.reshape(len(obs), d)
    if obs.ndim != 2 or obs.shape[1] != d:
        raise ValueError(f"observations must have shape (n, {d}) or (n, "
                         f"{', '.join(map(str, shape))}), got {obs.shape}")
    return obs
