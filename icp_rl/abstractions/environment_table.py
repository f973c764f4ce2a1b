"""One environment-tagged TransitionTable from any supported buffer layout: the input of
[`select_causal_state`][icp_rl.abstractions.linear_misa.select_causal_state] and of
[`model_irrelevance_test`][icp_rl.abstractions.model_irrelevance.model_irrelevance_test]."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..rl.transitions import TransitionTable

__all__ = ["as_environment_table"]

_D4RL_KEYS = {"observations", "actions", "rewards"}


def _convert(source: Any, label: Any) -> TransitionTable:
    if isinstance(source, TransitionTable):
        return source if label is None else source.with_environment(label)
    from ..rl.adapters import as_transition_table

    return as_transition_table(source, environment=label)


def as_environment_table(buffer: Any, environments: Any = None) -> TransitionTable:
    """Turn any supported buffer layout into one environment-tagged TransitionTable.

    ``buffer`` is a TransitionTable; a mapping ``{environment label: source}``; a sequence
    of sources (labelled 0, 1, ...); or one source with ``environments`` giving one label
    per transition. A source is anything
    [`icp_rl.rl.adapters.as_transition_table`][icp_rl.rl.adapters.dispatch.as_transition_table]
    accepts (D4RL-style mappings, Stable-Baselines3, Minari, TorchRL, Tianshou, ...).
    """
    if isinstance(buffer, TransitionTable) or (
            isinstance(buffer, Mapping) and _D4RL_KEYS <= set(map(str, buffer))) or not (
            isinstance(buffer, (Mapping, Sequence)) and not isinstance(buffer, (str, bytes))):
        if environments is None:
            if isinstance(buffer, TransitionTable):
                return buffer
            raise TypeError(
                "a single buffer needs environments= (one label per transition); or pass "
                "{label: buffer} or a list of buffers, one per environment")
        table = _convert(buffer, None if isinstance(buffer, TransitionTable) else "_")
        labels = np.asarray(environments)
        if labels.ndim == 0:
            return table.with_environment(labels.item())
        if labels.shape != (len(table),):
            raise ValueError(
                f"environments has {labels.size} labels but the buffer holds {len(table)} "
                "transitions; pass one label per transition")
        return table.with_environment(labels)
    if environments is not None:
        raise TypeError("environments= is only for a single buffer; a mapping or sequence "
                        "already says which environment each buffer comes from")
    items = list(buffer.items()) if isinstance(buffer, Mapping) else list(enumerate(buffer))
    if not items:
        raise ValueError("buffer is empty; pass at least two environments' transitions")
    return TransitionTable.concatenate([_convert(src, label) for label, src in items])
