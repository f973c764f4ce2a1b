"""Families of classic-control environments that differ in one physical parameter.

Each function returns ``{label: env}`` with one ``gymnasium.make`` environment per parameter
value (or per combination, for grids), the label naming the values, e.g. ``"g=8.0"``. Keyword
arguments go to ``gymnasium.make`` (``max_episode_steps``, ``render_mode``, ...). The
unwrapped environments also get ``state_names`` (read by
[`SpuriousCorrelationWrapper`][icp_rl.rl.envs.SpuriousCorrelationWrapper]) and
``environment_label``.

Parameters that change:

* Pendulum-v1: ``g`` (gravity), passed to the constructor.
* CartPole-v1: ``length`` (half the pole length, as gymnasium defines it), ``masspole`` and
  ``masscart``, set on the unwrapped env, with the derived ``total_mass = masspole +
  masscart`` and ``polemass_length = masspole * length`` recomputed. The termination
  thresholds are unchanged.
* MountainCar-v0: ``gravity`` and ``force`` (the push of an action), set on the unwrapped env.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from itertools import product
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["cartpole_family", "mountain_car_family", "pendulum_family"]

_NAMES = {
    "Pendulum-v1": ("cos_theta", "sin_theta", "theta_dot"),
    "CartPole-v1": ("cart_position", "cart_velocity", "pole_angle", "pole_angular_velocity"),
    "MountainCar-v0": ("position", "velocity"),
}


def _values(name: str, values: Iterable[float]) -> list[float]:
    out = [float(v) for v in values]
    if not out:
        raise ValueError(f"{name} must not be empty")
    if any(not (np.isfinite(v) and v > 0) for v in out):
        raise ValueError(f"{name} must be positive and finite, got {out}")
    if len(set(out)) != len(out):
        raise ValueError(f"{name} has repeated values: {out}")
    return out


def _make(env_id: str, label: str, make_kw: dict[str, Any], **attributes: float) -> gym.Env:
    env = gym.make(env_id, **make_kw)
    base = env.unwrapped
    for key, value in attributes.items():
        if not hasattr(base, key):
            raise AttributeError(f"{env_id} has no attribute {key!r}")
        setattr(base, key, value)
    base.state_names = _NAMES[env_id]  # type: ignore[attr-defined]
    base.environment_label = label  # type: ignore[attr-defined]
    return env


def pendulum_family(
    gravities: Sequence[float] = (8.0, 10.0, 12.0), **make_kw: Any
) -> dict[str, gym.Env]:
    """``Pendulum-v1`` environments with gravity ``g``; labels ``"g=<value>"``.

    Linear MISA rejects this task's reward model (and reports the reward as unresolved):
    the reward ``-(theta^2 + 0.1 theta_dot^2 + 0.001 u^2)`` is quadratic in the angle, and
    the observation is ``(cos theta, sin theta, theta_dot)``. Map the observations to
    features in which the mechanism is linear (docs/rl.md shows ``theta^2, theta_dot^2``),
    or use ``select_causal_state(..., model="nonlinear")``.

    Examples
    --------
    >>> envs = pendulum_family((9.0, 11.0))
    >>> sorted(envs), envs["g=11.0"].unwrapped.g
    (['g=11.0', 'g=9.0'], 11.0)
    """
    return {
        f"g={g}": _make("Pendulum-v1", f"g={g}", {"g": g, **make_kw})
        for g in _values("gravities", gravities)
    }


def cartpole_family(
    pole_lengths: Sequence[float] = (0.25, 0.5, 1.0),
    masses: Sequence[float] = (0.1,),
    cart_masses: Sequence[float] = (1.0,),
    **make_kw: Any,
) -> dict[str, gym.Env]:
    """``CartPole-v1`` over the grid of pole half-lengths, pole masses and cart masses.

    Labels are ``"length=<l>,masspole=<m>,masscart=<M>"``. ``pole_lengths`` are gymnasium's
    ``length`` (half the pole; default 0.5), ``masses`` its ``masspole`` (default 0.1),
    ``cart_masses`` its ``masscart`` (default 1.0).

    Examples
    --------
    >>> envs = cartpole_family((0.5, 1.0))
    >>> env = envs["length=1.0,masspole=0.1,masscart=1.0"].unwrapped
    >>> env.length, env.polemass_length, env.total_mass
    (1.0, 0.1, 1.1)
    """
    out: dict[str, gym.Env] = {}
    grid = product(
        _values("pole_lengths", pole_lengths),
        _values("masses", masses),
        _values("cart_masses", cart_masses),
    )
    for length, masspole, masscart in grid:
        label = f"length={length},masspole={masspole},masscart={masscart}"
        out[label] = _make(
            "CartPole-v1",
            label,
            dict(make_kw),
            length=length,
            masspole=masspole,
            masscart=masscart,
            total_mass=masspole + masscart,
            polemass_length=masspole * length,
        )
    return out


def mountain_car_family(
    gravities: Sequence[float] = (0.002, 0.0025, 0.003),
    forces: Sequence[float] = (0.001,),
    **make_kw: Any,
) -> dict[str, gym.Env]:
    """``MountainCar-v0`` over the grid of ``gravity`` (default 0.0025) and ``force`` (0.001).

    Labels are ``"gravity=<g>,force=<f>"``.

    Examples
    --------
    >>> envs = mountain_car_family((0.002, 0.003))
    >>> [env.unwrapped.gravity for env in envs.values()]
    [0.002, 0.003]
    """
    return {
        f"gravity={g},force={f}": _make(
            "MountainCar-v0", f"gravity={g},force={f}", dict(make_kw), gravity=g, force=f
        )
        for g, f in product(_values("gravities", gravities), _values("forces", forces))
    }
