"""Reinforcement-learning adapters: replay buffers and logged datasets to transition tables.

Importing this package registers the replay buffers, ``TransitionTable`` and HDF5 episode
files as kinds of [`icp_rl.io.open_source`][icp_rl.io.open_source]
([`icp_rl.rl.sources`][icp_rl.rl.sources]), so every entry point recognises them in the
same place. Environments live in [`icp_rl.rl.envs`][icp_rl.rl.envs] (needs the ``rl`` extra,
gymnasium).
"""

from .adapters import (
    SUPPORTED_SOURCES,
    as_transition_table,
    collect_transitions,
    from_arrays,
    from_d3rlpy,
    from_d4rl,
    from_dataframe,
    from_minari,
    from_sb3_replay_buffer,
    from_tianshou,
    from_torchrl,
)
from .layout import TransitionLayout
from .logged import (
    TransitionMoments,
    from_moment_records,
    moment_records,
    transition_moments,
)
from .sources import EpisodeSource, TransitionSource
from .transitions import TransitionTable, one_hot_actions

__all__ = [
    "TransitionTable",
    "TransitionLayout",
    "TransitionMoments",
    "TransitionSource",
    "EpisodeSource",
    "transition_moments",
    "moment_records",
    "from_moment_records",
    "one_hot_actions",
    "as_transition_table",
    "SUPPORTED_SOURCES",
    "collect_transitions",
    "from_arrays",
    "from_d3rlpy",
    "from_d4rl",
    "from_dataframe",
    "from_minari",
    "from_sb3_replay_buffer",
    "from_tianshou",
    "from_torchrl",
]
