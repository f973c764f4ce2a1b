"""One entry point for every supported replay buffer, and the buffer kinds themselves.

``BUFFER_KINDS`` lists the replay buffers and logged datasets by name, with the predicate
that recognises one and the adapter that converts it.
[`icp_rl.rl.sources`][icp_rl.rl.sources] registers them, in this order, with
[`icp_rl.io.register_source_kind`][icp_rl.io.register_source_kind] when
``icp_rl.rl`` is imported, so every input is recognised once, by
[`icp_rl.io.recognise`][icp_rl.io.recognise], and
[`as_transition_table`][icp_rl.rl.as_transition_table] asks that same
list.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pandas as pd

from ...io.kinds import recognise
from ..transitions import TransitionTable
from .arrays import from_d4rl
from .d3rlpy_data import from_d3rlpy, is_d3rlpy_source
from .dataframe import from_dataframe
from .gym_collect import collect_transitions, is_gym_env
from .minari_data import from_minari, is_minari_source
from .sb3_buffer import from_sb3_replay_buffer, is_sb3_buffer
from .tianshou_buffer import from_tianshou, is_tianshou_buffer
from .torchrl_data import from_torchrl, is_torchrl_buffer, is_torchrl_data

__all__ = ["SUPPORTED_SOURCES", "BUFFER_KINDS", "BufferKind", "as_transition_table"]

SUPPORTED_SOURCES = (
    "TransitionTable (returned as is)",
    "pandas DataFrame in the transition layout (obs_<name>, next_obs_<name>, "
    "action_<name>, reward, environment, [episode, terminated, truncated]), or any "
    "DataFrame with state_columns=, action_columns=, reward_column=, ...",
    "Stable-Baselines3 ReplayBuffer (observations, actions, rewards, dones, pos, full)",
    "Tianshou ReplayBuffer / VectorReplayBuffer (obs, act, rew, _index, len())",
    "TorchRL TensorDict or mapping (observation, ('next', 'observation'), ...) or replay "
    "buffer (_storage, _writer)",
    "D4RL-style mapping of arrays (observations, actions, rewards, [next_observations, "
    "terminals, timeouts])",
    "Minari dataset (iterate_episodes), EpisodeData, or a list of EpisodeData",
    "d3rlpy MDPDataset / ReplayBuffer (episodes of observations, actions, rewards, "
    "terminated)",
    "gymnasium Env / VectorEnv (with n_steps=, seed=, optional policy=)",
)


def is_d4rl_mapping(obj: Any) -> bool:
    """Whether ``obj`` is mapping-like with the D4RL key ``observations``."""
    if not (hasattr(obj, "keys") and hasattr(obj, "__getitem__")):
        return False
    try:
        return "observations" in set(obj.keys())
    except TypeError:
        return False


def is_torchrl_source(obj: Any) -> bool:
    """A TorchRL replay buffer or storage, or TensorDict-like data."""
    return is_torchrl_buffer(obj) or is_torchrl_data(obj)


def _collect(source: Any, *, environment: Any, **kw: Any) -> TransitionTable:
    missing = [k for k in ("n_steps", "seed") if k not in kw]
    if missing:
        raise TypeError(f"a gymnasium environment is collected from: pass {missing} "
                        "(and optionally policy=)")
    policy = kw.pop("policy", None)
    n_steps = kw.pop("n_steps")
    return collect_transitions(source, policy, n_steps, environment=environment, **kw)


@dataclass(frozen=True)
class BufferKind:
    """A kind of replay buffer or logged dataset.

    Attributes
    ----------
    name, description : str
        The kind's name in ``icp_rl.io.source_kinds()`` and its words in messages.
    predicate : callable
        ``predicate(obj) -> bool`` by duck typing (nothing is imported).
    adapter : callable
        ``adapter(obj, environment=label, **options) -> TransitionTable``.
    """

    name: str
    description: str
    predicate: Callable[[Any], bool]
    adapter: Callable[..., TransitionTable]


#: The buffers, in the order they are recognised (after ``TransitionTable``; the kinds of
#: ``icp_rl.io`` come first). A gymnasium environment is recognised so that its message
#: can say to collect transitions from it first.
BUFFER_KINDS: tuple[BufferKind, ...] = (
    BufferKind("sb3_buffer", "Stable-Baselines3 ReplayBuffer", is_sb3_buffer,
               from_sb3_replay_buffer),
    BufferKind("tianshou_buffer", "Tianshou ReplayBuffer", is_tianshou_buffer, from_tianshou),
    BufferKind("torchrl", "TorchRL TensorDict or replay buffer", is_torchrl_source,
               from_torchrl),
    BufferKind("d4rl", "D4RL-style mapping of arrays (observations, actions, rewards, ...)",
               is_d4rl_mapping, from_d4rl),
    BufferKind("minari", "Minari dataset or EpisodeData (list)", is_minari_source,
               from_minari),
    BufferKind("d3rlpy", "d3rlpy MDPDataset / ReplayBuffer", is_d3rlpy_source, from_d3rlpy),
    BufferKind("gymnasium", "gymnasium Env (collect_transitions from it first)", is_gym_env,
               _collect),
)
_ADAPTERS = {k.name: k.adapter for k in BUFFER_KINDS}


def as_transition_table(source: Any, *, environment: Any = None, **kw: Any) -> TransitionTable:
    """Convert any supported source to a [`TransitionTable`][icp_rl.rl.TransitionTable].

    A ``TransitionTable`` is returned unchanged (no other argument allowed), a pandas
    ``DataFrame`` is read in the transition layout of
    [`TransitionLayout`][icp_rl.rl.TransitionLayout] when no other argument is given,
    else by [`from_dataframe`][icp_rl.rl.from_dataframe]. Every other
    source is recognised by [`icp_rl.io.recognise`][icp_rl.io.recognise], the one
    ordered list of input kinds, where ``BUFFER_KINDS`` are registered in this order: a
    Stable-Baselines3 replay
    buffer ([`from_sb3_replay_buffer`][icp_rl.rl.from_sb3_replay_buffer]), a
    Tianshou replay buffer ([`from_tianshou`][icp_rl.rl.from_tianshou]),
    TorchRL data or buffer ([`from_torchrl`][icp_rl.rl.from_torchrl]), a
    D4RL-style mapping ([`from_d4rl`][icp_rl.rl.from_d4rl]), Minari data
    ([`from_minari`][icp_rl.rl.from_minari]), d3rlpy datasets
    ([`from_d3rlpy`][icp_rl.rl.from_d3rlpy]), and a gymnasium environment
    ([`collect_transitions`][icp_rl.rl.collect_transitions], needs ``n_steps``
    and ``seed``).

    Parameters
    ----------
    source : object
    environment : label, optional
        Required for every source but a ``TransitionTable`` (and a DataFrame read with
        ``environment_column``).
    **kw
        Passed on to the adapter.

    Returns
    -------
    TransitionTable

    Raises
    ------
    TypeError
        For an unrecognised source (the message lists the supported kinds), or a missing
        ``environment``.

    Examples
    --------
    >>> import numpy as np
    >>> data = {"observations": np.zeros((3, 2)), "actions": np.zeros((3, 1)),
    ...         "rewards": np.ones(3), "next_observations": np.ones((3, 2))}
    >>> as_transition_table(data, environment="train")
    TransitionTable(3 transitions, state_dim=2, action_dim=1, environments=['train'])
    """
    if isinstance(source, TransitionTable):
        if environment is not None or kw:
            raise TypeError("source is already a TransitionTable; environment and other "
                            "options do not apply to it")
        return source
    if isinstance(source, pd.DataFrame):
        if environment is None and not kw:
            return TransitionTable.from_dataframe(source)
        return from_dataframe(source, environment=environment, **kw)
    if environment is None:
        raise TypeError("environment is required: the label of the environment the data "
                        "came from (e.g. environment='train')")
    kind = recognise(source, nested=False)
    adapter = _ADAPTERS.get(kind.name) if kind is not None else None
    if adapter is None:
        kinds = "\n  - ".join(SUPPORTED_SOURCES)
        raise TypeError(f"cannot make transitions from a {type(source).__name__}; supported "
                        f"sources:\n  - {kinds}")
    return adapter(source, environment=environment, **kw)
