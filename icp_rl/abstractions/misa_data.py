"""The data of linear MISA: per-environment moments computed once, or the rows.

Every linear ICP call of Algorithm 1 (the reward, then each next-state variable, on the
current state and actions) runs from a sub-block of the moments of ``[state, actions,
reward, next state]``, computed in one pass over any source
([`transition_moments`][icp_rl.rl.logged.transition_moments]). Only what needs the rows
themselves (the nonlinear model, a callable or robust ``test``,
``preselection="stability"``) keeps the in-memory table.
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from ..causal.invariance.registry import resolve_test
from ..rl.logged import TransitionMoments, is_streamed_source, table_moments, transition_moments
from ..rl.transitions import TransitionTable
from .causal_state import REWARD

__all__ = ["MisaData", "check_misa_data", "misa_data", "needs_rows"]

MisaData = TransitionMoments | TransitionTable


def needs_rows(test: Any, preselection: str | None) -> bool:
    """Whether the ICP options need the rows rather than their moments."""
    spec = resolve_test(test)
    return callable(spec) or spec == "robust" or preselection == "stability"


def misa_data(buffer: Any, environments: Any, every: int, rows: bool, convert) -> MisaData:
    """Moments (one pass) or, when ``rows``, the thinned table. ``convert`` builds a table
    from in-memory buffers (``as_environment_table``)."""
    if isinstance(buffer, TransitionMoments):
        if environments is not None or every != 1 or rows:
            raise ValueError("precomputed TransitionMoments take no environments= or every=, "
                             "and no test or preselection that needs the rows")
        return buffer
    episodic = _episode_sources(buffer)
    if episodic is not None and not rows and every == 1 and environments is None:
        out = None
        for label, source in episodic:  # one Minari dataset or HDF5 file per environment
            part = transition_moments(source, environment=label)
            out = part if out is None else out.merge(part)
        return out
    streamed = not isinstance(buffer, TransitionTable) and is_streamed_source(buffer)
    if streamed:
        if environments is not None:
            raise TypeError("environments= is for a single in-memory buffer; a table in the "
                            "transition layout carries its 'environment' column")
        if isinstance(buffer, pd.DataFrame) and (rows or every != 1):
            table = TransitionTable.from_dataframe(buffer).thin(every)
            return table if rows else table_moments(table)
        if every != 1:
            raise ValueError("every= thins episodes in memory; for a streamed source, thin "
                             "the rows when writing the files, or load them with "
                             "TransitionTable.read_parquet first")
        if rows:
            raise ValueError("a callable or 'robust' test and preselection='stability' need "
                             "the rows in memory; load them with "
                             "TransitionTable.read_parquet, or use test='approximate'/'exact' "
                             "and preselection='lasso'/'boosting'")
        return transition_moments(buffer)
    table = convert(buffer, environments).thin(every)
    return table if rows else table_moments(table)


def _episode_sources(buffer: Any) -> list[tuple[Any, Any]] | None:
    """``[(label, source)]`` for a mapping or list of Minari datasets / HDF5 episode files
    (streamed episode by episode), else None. Lists of episodes are in memory already and
    take the table path."""
    import os
    from collections.abc import Mapping

    if isinstance(buffer, Mapping):
        items = list(buffer.items())
    elif isinstance(buffer, (list, tuple)):
        items = list(enumerate(buffer))
    else:
        return None

    def episodic(src: Any) -> bool:
        if isinstance(src, (str, os.PathLike)):
            return os.fspath(src).lower().endswith((".h5", ".hdf5"))
        return hasattr(src, "iterate_episodes")

    return items if items and all(episodic(src) for _, src in items) else None


def check_misa_data(data: MisaData, actions: str) -> None:
    """Refuse data linear MISA cannot search: fewer than two environments, a state (or,
    with ``actions="candidate"``, action) variable named like the reward node, or no
    state variables."""
    labels = labels_of(data)
    if len(labels) < 2:
        raise ValueError(
            f"the buffer holds {len(labels)} environment(s); ICP needs transitions from at "
            "least 2 environments")
    clash = [n for n in data.state_names if n == REWARD]
    if actions == "candidate":
        clash += [n for n in data.action_names if n == REWARD]
    if clash:
        raise ValueError(
            f"buffer has a state or action variable named {REWARD!r}, the name of the reward "
            "node in the graph and in per_target; rename it (e.g. TransitionTable(..., "
            "state_names=...) or the obs_ column)")
    if data.state_dim == 0:
        raise ValueError("the transitions have no state variables (observations of shape "
                         f"({n_transitions(data)}, 0)); linear MISA selects among state "
                         "variables, so pass observations with at least one column")


def labels_of(data: MisaData) -> tuple:
    return data.labels if isinstance(data, TransitionMoments) else data.environment_labels


def n_transitions(data: MisaData) -> int:
    return data.n if isinstance(data, TransitionMoments) else len(data)


def accounting_of(data: MisaData) -> dict[str, int]:
    return dict(data.accounting)
