"""Adapters: logged RL data (arrays, D4RL, DataFrames, SB3, Tianshou, TorchRL, Minari,
d3rlpy) and live gymnasium environments to a
[`TransitionTable`][icp_rl.rl.TransitionTable].

Every adapter accounts for every transition it reads: ``table.accounting`` holds ``read``,
``kept`` and one ``dropped_<reason>`` count per reason, with
``read == kept + sum(dropped_*)``. Only
[`collect_transitions`][icp_rl.rl.collect_transitions] imports a third-party
library (gymnasium, the ``icp_rl[rl]`` extra); the buffer adapters read their sources by duck
typing, so neither torch, Stable-Baselines3, Tianshou, TorchRL, Minari nor d3rlpy is needed.

Discrete actions are one-hot encoded when ``discrete_actions=True``, or by default when
there is one integer action component per transition (or the source's action space is
``Discrete``); see [`from_arrays`][icp_rl.rl.from_arrays].
"""

from .arrays import from_arrays, from_d4rl
from .d3rlpy_data import from_d3rlpy
from .dataframe import from_dataframe
from .dispatch import SUPPORTED_SOURCES, as_transition_table
from .gym_collect import collect_transitions
from .minari_data import from_minari
from .sb3_buffer import from_sb3_replay_buffer
from .tianshou_buffer import from_tianshou
from .torchrl_data import from_torchrl

__all__ = [
    "SUPPORTED_SOURCES", "as_transition_table", "collect_transitions", "from_arrays",
    "from_d3rlpy", "from_d4rl", "from_dataframe", "from_minari", "from_sb3_replay_buffer",
    "from_tianshou", "from_torchrl",
]
