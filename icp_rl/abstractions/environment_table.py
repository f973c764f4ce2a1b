"""One environment-tagged TransitionTable from any supported input: the rows behind
[`select_causal_state`][icp_rl.select_causal_state] and
[`model_irrelevance_test`][icp_rl.model_irrelevance_test]
when they need them."""

from __future__ import annotations

from typing import Any

from ..rl.layout import TransitionLayout
from ..rl.logged import load_transitions, open_transitions
from ..rl.transitions import TransitionTable

__all__ = ["as_environment_table"]


def as_environment_table(buffer: Any, environments: Any = None, *,
                         layout: TransitionLayout | None = None) -> TransitionTable:
    """Turn any supported input into one environment-tagged TransitionTable (in memory).

    ``buffer`` is a TransitionTable; a mapping ``{environment label: source}``; a sequence
    of sources (labelled 0, 1, ...); or one source with ``environments`` giving one label
    per transition (or one label for all). A source is anything
    [`icp_rl.io.open_source`][icp_rl.io.open_source] recognises once ``icp_rl.rl``
    has registered its kinds ([`icp_rl.rl.sources`][icp_rl.rl.sources]): a replay buffer
    ([`as_transition_table`][icp_rl.rl.as_transition_table]'s kinds:
    D4RL-style mappings, Stable-Baselines3, Minari, TorchRL, Tianshou, d3rlpy), an HDF5
    episode file, or a table in the transition layout (a DataFrame, Parquet files, a
    Dask DataFrame: read into memory here; ``layout`` names its columns).

    In a mapping or sequence, a buffer (a TransitionTable included) holds the transitions
    of the environment of its key (or position); a table whose own environment column
    holds another label is an error, never relabelled.

    Examples
    --------
    >>> import numpy as np
    >>> t = TransitionTable(np.zeros((3, 1)), np.zeros((3, 0)), np.ones(3), np.ones((3, 1)),
    ...                     environment="lab")
    >>> as_environment_table({"a": t, "b": t}).environment_labels
    ('a', 'b')
    >>> as_environment_table(t, environments=[0, 0, 1]).environment_labels
    (0, 1)
    """
    return load_transitions(open_transitions(buffer, environments=environments,
                                             layout=layout), layout)
