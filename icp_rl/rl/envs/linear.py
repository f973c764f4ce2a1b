"""Linear-Gaussian block MDPs with per-environment soft and hard interventions.

The state ``x`` has ``d`` real variables. One step of environment ``e`` is

.. math::

    r_t = w^\\top x_t + u^\\top a_t + r_0 + \\sigma_r \\eta_t, \\qquad
    x_{t+1} = A x_t + B a_t + c + m^e + \\sigma \\odot s^e \\odot \\epsilon_t,

with ``eps_t, eta_t ~ N(0, 1)``; ``s^e`` (noise scale multipliers) and ``m^e`` (noise mean
shifts) are soft interventions, and a hard intervention ``do(x_j := N(mu, sd))`` replaces the
structural equation of ``x_j`` (in the initial state too) by a fresh draw at every step
(``sd = 0``: the constant ``mu``). The reward is a function of the state the action is taken in,
so ``(x_t, a_t, r_t, x_{t+1})`` is the transition an ICP of ``r`` or ``x'_j`` on ``x`` reads.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = [
    "PAPER_FAITHFUL_TRAIN_ENVIRONMENTS",
    "PAPER_TRAIN_NOISE_MULTIPLIERS",
    "LinearBlockMDP",
    "LinearBlockMDPConfig",
    "paper_linear_config",
    "paper_faithful_linear_family",
    "paper_linear_family",
    "paper_linear_test_env",
    "transition_matrix_from_edges",
]

Index = int | str
ArrayLike = float | Sequence[float] | np.ndarray
PerVariable = ArrayLike | Mapping[Index, float]


def _index(key: Index, names: Sequence[str]) -> int:
    if isinstance(key, str):
        if key not in names:
            raise KeyError(f"unknown state variable {key!r}; names are {list(names)}")
        return list(names).index(key)
    if isinstance(key, bool) or not isinstance(key, (int, np.integer)):
        raise TypeError(f"state variables are named by int index or str name, got {key!r}")
    if not -len(names) <= key < len(names):
        raise IndexError(f"state index {key} out of range for {len(names)} variables")
    return int(key) % len(names)


def transition_matrix_from_edges(
    edges: Mapping[tuple[Index, Index], float], state_names: Sequence[str]
) -> np.ndarray:
    """Build ``A`` (``x' = A x``) from weighted edges ``{(parent, child): weight}``.

    ``A[child, parent] = weight``; ``(j, j)`` is the autoregressive weight of ``x_j``.

    Examples
    --------
    >>> transition_matrix_from_edges({("x1", "x1"): 1.0, ("x1", "x2"): 0.5}, ["x1", "x2"])
    array([[1. , 0. ],
           [0.5, 0. ]])
    """
    a = np.zeros((len(state_names), len(state_names)))
    for (parent, child), weight in edges.items():
        a[_index(child, state_names), _index(parent, state_names)] = float(weight)
    return a


def _vector(name: str, value: PerVariable | None, names: Sequence[str], default: float):
    d = len(names)
    out = np.full(d, float(default))
    if value is None:
        return out
    if isinstance(value, Mapping):
        for key, v in value.items():
            out[_index(key, names)] = float(v)
    else:
        arr = np.asarray(value, dtype=np.float64)
        if arr.ndim == 0:
            out[:] = arr
        elif arr.shape == (d,):
            out = arr.copy()
        else:
            raise ValueError(f"{name} must be a scalar or have shape ({d},), got {arr.shape}")
    if not np.isfinite(out).all():
        raise ValueError(f"{name} must be finite, got {out}")
    return out


@dataclass(frozen=True, eq=False)
class LinearBlockMDPConfig:
    """Parameters of a [`LinearBlockMDP`][icp_rl.rl.envs.LinearBlockMDP] (see the module
    docstring for the equations).

    Parameters
    ----------
    transition : array-like of shape (d, d) or mapping {(parent, child): weight}
        ``A``; variables in edge keys are int indices or names from ``state_names``.
    state_names : sequence of str, optional
        Default ``x1..xd``.
    n_state : int, optional
        ``d`` for an edge mapping without ``state_names`` (default: largest index + 1).
    action_matrix : array-like of shape (d, k), optional
        ``B``; default zeros of shape ``(d, action_dim)``.
    action_dim : int, optional
        ``k``; default from ``action_matrix``, else 0 (an uncontrolled system: ``step(None)``).
    action_low, action_high : float
        Bounds of the Box action space (actions are used as given, never clipped).
    offset, noise_scale : float or array-like of shape (d,)
        ``c`` and the base noise sd ``sigma``.
    reward_weights, reward_action_weights : array-like of shape (d,) and (k,), optional
        ``w`` (or a mapping {variable: weight}) and ``u``; default zeros.
    reward_offset, reward_noise_scale : float
        ``r_0`` and ``sigma_r``.
    init_mean, init_scale : float or array-like of shape (d,)
        The initial state is ``N(init_mean, diag(init_scale**2))``.
    noise_multipliers, noise_shift : array-like of shape (d,) or mapping {variable: value}, optional
        Soft interventions ``s^e`` (default 1) and ``m^e`` (default 0).
    hard_interventions : mapping {variable: value or (mean, sd)}, optional
        ``do(x_j := value)`` or ``do(x_j := N(mean, sd))``, redrawn at every step.
    max_episode_steps : int, optional
        Truncate after this many steps (default: never).
    label : hashable
        The environment label, reported in ``info["environment"]``.
    """

    transition: ArrayLike | Mapping[tuple[Index, Index], float]
    state_names: Sequence[str] | None = None
    n_state: int | None = None
    action_matrix: ArrayLike | None = None
    action_dim: int | None = None
    action_low: float = -1.0
    action_high: float = 1.0
    offset: ArrayLike = 0.0
    noise_scale: ArrayLike = 1.0
    reward_weights: PerVariable | None = None
    reward_action_weights: ArrayLike | None = None
    reward_offset: float = 0.0
    reward_noise_scale: float = 0.0
    init_mean: ArrayLike = 0.0
    init_scale: ArrayLike = 1.0
    noise_multipliers: PerVariable | None = None
    noise_shift: PerVariable | None = None
    hard_interventions: Mapping[Index, float | tuple[float, float]] | None = None
    max_episode_steps: int | None = None
    label: Hashable = "default"


class LinearBlockMDP(gym.Env):
    """Linear-Gaussian MDP over named state variables, one environment of a family.

    Parameters
    ----------
    config : LinearBlockMDPConfig, optional
    **overrides
        Fields of [`LinearBlockMDPConfig`][icp_rl.rl.envs.LinearBlockMDPConfig] replacing
        those of ``config`` (or building one when ``config`` is omitted).

    Attributes
    ----------
    transition_matrix, action_matrix, offset, reward_weights, reward_action_weights : ndarray
    noise_sd : ndarray of shape (d,)
        Effective noise sd ``sigma * s^e``; ``noise_mean`` is ``m^e``.
    hard_interventions : dict of int -> (mean, sd)
    state_names : tuple of str
    label : hashable

    Examples
    --------
    >>> env = LinearBlockMDP(transition={(0, 0): 0.5, (0, 1): 1.0}, n_state=2,
    ...                      reward_weights=[0.0, 1.0], hard_interventions={"x1": 3.0})
    >>> obs, info = env.reset(seed=0)
    >>> float(obs[0]), info["environment"]
    (3.0, 'default')
    >>> obs, reward, terminated, truncated, info = env.step(None)
    >>> float(obs[0]), env.edges
    (3.0, {('x1', 'x1'): 0.5, ('x1', 'x2'): 1.0})
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, config: LinearBlockMDPConfig | None = None, /, **overrides: Any) -> None:
        super().__init__()
        if config is None:
            config = LinearBlockMDPConfig(**overrides)
        elif overrides:
            config = replace(config, **overrides)
        self.config = config
        self.label = config.label
        self._set_structure(config)
        names = self.state_names
        self.noise_sd = _vector("noise_scale", config.noise_scale, names, 1.0) * _vector(
            "noise_multipliers", config.noise_multipliers, names, 1.0
        )
        if (self.noise_sd < 0).any():
            raise ValueError(f"noise sd must be >= 0, got {self.noise_sd}")
        self.noise_mean = _vector("noise_shift", config.noise_shift, names, 0.0)
        self.init_mean = _vector("init_mean", config.init_mean, names, 0.0)
        self.init_scale = _vector("init_scale", config.init_scale, names, 1.0)
        self.hard_interventions: dict[int, tuple[float, float]] = {}
        for key, spec in (config.hard_interventions or {}).items():
            mean, sd = (spec, 0.0) if np.ndim(spec) == 0 else tuple(spec)  # type: ignore[misc]
            if not (np.isfinite(mean) and np.isfinite(sd) and sd >= 0):
                raise ValueError(f"hard intervention on {key!r} needs finite mean and sd >= 0")
            self.hard_interventions[_index(key, names)] = (float(mean), float(sd))
        self.reward_offset = float(config.reward_offset)
        self.reward_noise_scale = float(config.reward_noise_scale)
        if not self.reward_noise_scale >= 0:
            raise ValueError("reward_noise_scale must be >= 0")
        steps = config.max_episode_steps
        if steps is not None and (int(steps) != steps or steps < 1):
            raise ValueError(f"max_episode_steps must be a positive int or None, got {steps}")
        self.max_episode_steps = None if steps is None else int(steps)
        for arr in (self.noise_sd, self.noise_mean, self.init_mean, self.init_scale):
            arr.setflags(write=False)
        d, k = len(names), self.action_matrix.shape[1]
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(d,), dtype=np.float64)
        self.action_space = spaces.Box(
            float(config.action_low), float(config.action_high), shape=(k,), dtype=np.float64
        )
        self._state: np.ndarray | None = None
        self._t = 0

    def _set_structure(self, config: LinearBlockMDPConfig) -> None:
        if isinstance(config.transition, Mapping):
            names = config.state_names
            if names is None:
                n = config.n_state
                if n is None:
                    if any(isinstance(k, str) for edge in config.transition for k in edge):
                        raise ValueError("edges use names: pass state_names")
                    n = 1 + max((max(edge) for edge in config.transition), default=-1)
                names = [f"x{i + 1}" for i in range(n)]
            a = transition_matrix_from_edges(config.transition, names)
        else:
            a = np.array(config.transition, dtype=np.float64)
            if a.ndim != 2 or a.shape[0] != a.shape[1]:
                raise ValueError(f"transition must be a square matrix, got shape {a.shape}")
            names = config.state_names or [f"x{i + 1}" for i in range(a.shape[0])]
        d = a.shape[0]
        if d < 1 or len(names) != d or len(set(names)) != d:
            raise ValueError(f"need {d} >= 1 distinct state names, got {list(names)}")
        self.state_names = tuple(str(n) for n in names)
        if config.action_matrix is None:
            b = np.zeros((d, int(config.action_dim or 0)))
        else:
            b = np.array(config.action_matrix, dtype=np.float64).reshape(d, -1)
            if config.action_dim is not None and b.shape[1] != config.action_dim:
                raise ValueError(f"action_matrix has {b.shape[1]} columns, not {config.action_dim}")
        k = b.shape[1]
        self.transition_matrix, self.action_matrix = a, b
        self.offset = _vector("offset", config.offset, names, 0.0)
        self.reward_weights = _vector("reward_weights", config.reward_weights, names, 0.0)
        u = np.zeros(k) if config.reward_action_weights is None else config.reward_action_weights
        self.reward_action_weights = np.array(u, dtype=np.float64).reshape(k)
        for arr in (a, b, self.offset, self.reward_weights, self.reward_action_weights):
            if not np.isfinite(arr).all():
                raise ValueError("transition, action and reward coefficients must be finite")
            arr.setflags(write=False)

    @property
    def n_state(self) -> int:
        """Number of state variables ``d``."""
        return len(self.state_names)

    @property
    def action_dim(self) -> int:
        """Dimension ``k`` of the action (0: uncontrolled)."""
        return self.action_matrix.shape[1]

    @property
    def edges(self) -> dict[tuple[str, str], float]:
        """Nonzero entries of ``A`` as ``{(parent, child): weight}`` (before interventions)."""
        a, names = self.transition_matrix, self.state_names
        return {
            (names[p], names[c]): float(a[c, p]) for c in range(len(names))
            for p in range(len(names)) if a[c, p] != 0
        }

    def with_interventions(self, label: Hashable, **overrides: Any) -> LinearBlockMDP:
        """A new environment with this configuration, ``label`` and replaced fields.

        Examples
        --------
        >>> base = LinearBlockMDP(transition=np.eye(2))
        >>> base.with_interventions("do(x2=5)", hard_interventions={"x2": 5.0}).label
        'do(x2=5)'
        """
        return LinearBlockMDP(replace(self.config, label=label, **overrides))

    def _info(self) -> dict[str, Any]:
        return {"environment": self.label, "step": self._t}

    def _apply_hard(self, x: np.ndarray) -> None:
        for j, (mean, sd) in self.hard_interventions.items():
            x[j] = mean + sd * self.np_random.standard_normal()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw the initial state (``options`` is accepted and ignored)."""
        super().reset(seed=seed)
        x = self.init_mean + self.init_scale * self.np_random.standard_normal(self.n_state)
        self._apply_hard(x)
        self._state, self._t = x, 0
        return x.copy(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Advance one step; ``action`` may be ``None`` when ``action_dim == 0``."""
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        k = self.action_dim
        a = np.zeros(0) if action is None and k == 0 else np.asarray(action, dtype=np.float64)
        if a.size != k or not np.isfinite(a).all():
            raise ValueError(f"action must hold {k} finite value(s), got {action!r}")
        a = a.reshape(k)
        x = self._state
        eps = self.np_random.standard_normal(self.n_state)
        eta = self.np_random.standard_normal()
        reward = float(
            self.reward_weights @ x + self.reward_action_weights @ a + self.reward_offset
            + self.reward_noise_scale * eta
        )
        nxt = (
            self.transition_matrix @ x + self.action_matrix @ a + self.offset + self.noise_mean
            + self.noise_sd * eps
        )
        self._apply_hard(nxt)
        self._state = nxt
        self._t += 1
        truncated = self.max_episode_steps is not None and self._t >= self.max_episode_steps
        return nxt.copy(), reward, False, bool(truncated), self._info()


PAPER_TRAIN_NOISE_MULTIPLIERS: dict[str, tuple[float, float, float]] = {
    "train_0": (1.0, 1.0, 1.0),
    "train_1": (2.0, 1.0, 0.5),
    "train_2": (0.5, 1.0, 2.0),
}
"""Noise-scale multipliers of the paper's three training environments, by label."""


def paper_linear_config(
    *,
    noise_scale: float = 0.5,
    reward_noise_scale: float = 0.1,
    max_episode_steps: int | None = 10,
    label: Hashable = "base",
) -> LinearBlockMDPConfig:
    """Configuration of the paper's linear experiment, before interventions.

    ``x1' = x1 + e1``, ``x2' = x1 + e2``, ``x3' = x3 + e3``, ``r = x2 + reward noise``, no
    action, initial state ``N(0, I)``. This is the process of the authors' code
    (``model_learning/ICPAbstractMDP.ipynb``, ``generate_replay_buffer``) and the one whose
    reward ancestors are the reported abstraction ``{x1, x2}``. The paper's printed equations
    (Section 6.1) read ``x2' = x2 + e2`` and ``x3' = x2 + e3``, which would make ``{x2}`` the
    causal set. ``x1`` and ``x3`` are random walks: keep episodes short.
    """
    return LinearBlockMDPConfig(
        transition={("x1", "x1"): 1.0, ("x1", "x2"): 1.0, ("x3", "x3"): 1.0},
        state_names=("x1", "x2", "x3"),
        noise_scale=noise_scale,
        reward_weights={"x2": 1.0},
        reward_noise_scale=reward_noise_scale,
        max_episode_steps=max_episode_steps,
        label=label,
    )


def paper_linear_family(
    noise_multipliers: Mapping[Hashable, PerVariable] | None = None, **config_kw: Any
) -> dict[Hashable, LinearBlockMDP]:
    """Training environments of the paper's linear experiment: soft noise interventions.

    This preset **violates the paper's own condition** (appendix, "Technical notes"):
    environments may intervene only outside the ancestors of the reward, and ``x1`` is an
    ancestor. The mechanism of ``x1'`` changes between environments, so ICP rejects its
    invariant model in practically every run;
    [`icp_rl.select_causal_state`][icp_rl.select_causal_state] then lists
    ``x1`` in ``result.unresolved`` and takes its parents from the ``on_rejected`` fallback.
    It is kept as the example of what ``unresolved`` looks like (and as the authors' set-up);
    [`paper_faithful_linear_family`][icp_rl.rl.envs.paper_faithful_linear_family] satisfies
    the condition.

    Parameters
    ----------
    noise_multipliers : mapping label -> per-variable sd multipliers, optional
        Default
        [`PAPER_TRAIN_NOISE_MULTIPLIERS`][icp_rl.rl.envs.PAPER_TRAIN_NOISE_MULTIPLIERS]:
        three environments that scale the noise sd of ``x1`` and ``x3`` (``x1`` by 1, 2, 0.5). The
        noise of ``x2`` and of the reward is the same everywhere, so the mechanisms of ``r`` and
        ``x2'`` are invariant and the changing distribution of ``x1`` identifies the parents (ICP's
        conditions). The authors' code instead switches one noise term off per environment.
    **config_kw
        Passed to [`paper_linear_config`][icp_rl.rl.envs.paper_linear_config]
        (``noise_scale``, ``reward_noise_scale``, ``max_episode_steps``).

    Examples
    --------
    >>> envs = paper_linear_family()
    >>> sorted(envs), envs["train_1"].noise_sd.tolist()
    (['train_0', 'train_1', 'train_2'], [1.0, 0.5, 0.25])
    >>> obs, info = envs["train_1"].reset(seed=0)
    >>> obs.shape, info["environment"]
    ((3,), 'train_1')
    """
    multipliers = PAPER_TRAIN_NOISE_MULTIPLIERS if noise_multipliers is None else noise_multipliers
    base = paper_linear_config(**config_kw)
    return {
        label: LinearBlockMDP(base, label=label, noise_multipliers=m)
        for label, m in multipliers.items()
    }


#: Per training environment: ``(initial sd of x1, initial sd of x3, noise multiplier of x3)``.
PAPER_FAITHFUL_TRAIN_ENVIRONMENTS: dict[str, tuple[float, float, float]] = {
    "train_0": (1.0, 1.0, 1.0),
    "train_1": (2.0, 0.5, 0.5),
    "train_2": (0.5, 2.0, 2.0),
}


def paper_faithful_linear_family(
    environments: Mapping[Hashable, tuple[float, float, float]] | None = None,
    **config_kw: Any,
) -> dict[Hashable, LinearBlockMDP]:
    """Training environments of the linear experiment that meet the paper's conditions.

    The same process as [`paper_linear_family`][icp_rl.rl.envs.paper_linear_family] (``x1' =
    x1 + e1``, ``x2' = x1 + e2``,
    ``x3' = x3 + e3``, ``r = x2``), but the environments never change the mechanism of an
    ancestor of the reward (the appendix's requirement for a block MDP): they differ in
    the **initial-state distribution** of ``x1`` (an intervention on the start state, not
    on the latent dynamics, which moves the distribution of ``x1`` that ICP needs to
    vary) and in the noise of ``x3``, a non-ancestor. The mechanisms of ``r``, ``x1'`` and
    ``x2'`` are then invariant, ICP accepts them, and ``select_causal_state`` returns
    ``{x1, x2}`` with ``result.complete``. Keep episodes short (the default 10 steps): the
    initial spread is what distinguishes the environments, and the random walks forget it.

    Parameters
    ----------
    environments : mapping label -> (initial sd of x1, initial sd of x3, x3 noise multiplier)
        Default ``PAPER_FAITHFUL_TRAIN_ENVIRONMENTS``.
    **config_kw
        Passed to [`paper_linear_config`][icp_rl.rl.envs.paper_linear_config].

    Examples
    --------
    >>> envs = paper_faithful_linear_family()
    >>> envs["train_1"].init_scale.tolist(), envs["train_1"].noise_sd.tolist()
    ([2.0, 1.0, 0.5], [0.5, 0.5, 0.25])
    """
    spec = PAPER_FAITHFUL_TRAIN_ENVIRONMENTS if environments is None else environments
    base = paper_linear_config(**config_kw)
    out = {}
    for label, values in spec.items():
        if len(values) != 3:
            raise ValueError(f"environments[{label!r}] must be (initial sd of x1, initial sd "
                             f"of x3, noise multiplier of x3), got {values!r}")
        x1_sd, x3_sd, x3_noise = (float(v) for v in values)
        out[label] = LinearBlockMDP(base, label=label, init_scale=[x1_sd, 1.0, x3_sd],
                                    noise_multipliers={"x3": x3_noise})
    return out


def paper_linear_test_env(
    value: float, *, sd: float = 0.0, label: Hashable | None = None, **config_kw: Any
) -> LinearBlockMDP:
    """Test environment of the paper's linear experiment: ``do(x3 := value)`` (``+ N(0, sd)``).

    Noise is the unintervened base noise; ``config_kw`` go to
    [`paper_linear_config`][icp_rl.rl.envs.paper_linear_config].

    Examples
    --------
    >>> env = paper_linear_test_env(100.0)
    >>> obs, info = env.reset(seed=1)
    >>> float(obs[2]), info["environment"]
    (100.0, 'do(x3=100.0)')
    """
    if label is None:
        label = f"do(x3={value})" if sd == 0 else f"do(x3=N({value},{sd}))"
    base = paper_linear_config(**config_kw)
    return LinearBlockMDP(base, label=label, hard_interventions={"x3": (value, sd)})
